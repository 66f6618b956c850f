"""A pool of trot plans from a trained step planner's own walks, to train the tracker on the phases the hierarchy
asks of it.

The rooms are drawn from the planner task's start distribution (a seed of its own; the evaluation rooms use
``outcomes.EVAL_SEED``), the robot at rest at each room's CoM; the planner policy walks in receding horizon on its
LIPM (``cacto_envs.tasks.aliengo.plan_pool.planner_plans``: each walk becomes a TrotPlan); walks that fall are
dropped. The pool is saved and loaded with ``cacto_envs.tasks.aliengo.plan_pool.save`` / ``load``, and the
tracker's training draws from it (``TrackerOptions.plan_pool``).
"""

from __future__ import annotations

import time
from pathlib import Path

import jax
import numpy as np

import cacto_envs
from cacto_algo import sampling, training
from cacto_algo.aliengo.controllers import policy_alone
from cacto_envs.tasks.aliengo import plan_pool


def build(planner_run: str | Path, plans: int, phases: int, seed: int = 0):
    """A plan pool from ``plans`` walks of a planner run's policy (``plan_pool.planner_plans``); falls dropped.

    The rooms are drawn from the planner task's start distribution with ``seed`` (the evaluation rooms use
    ``outcomes.EVAL_SEED``), the robot at rest at each room's CoM.

    Returns:
      (the pool, a summary dict: the run, the task, its updates, walks, kept, phases, seed, the quantiles of the
      phase durations and of the base speeds, seconds).
    """
    result = training.load_run(planner_run)
    task = cacto_envs.make_task(result.task_id)
    params = task.default_params()
    act = policy_alone(task, params, result.policy())
    x0s = sampling.uniform_start_states(task, params, jax.random.PRNGKey(seed), plans)
    t = time.perf_counter()
    pool, kept = plan_pool.planner_plans(task, params, lambda xs, j: act(xs), x0s, phases)
    durations = np.asarray(pool.durations)
    speed = np.linalg.norm(np.asarray(pool.base_velocity), axis=-1)
    summary = {
        "planner_run": str(planner_run),
        "task": task.id,
        "planner_updates": int(result.progress.updates),
        "walks": int(plans),
        "kept": int(kept.sum()),
        "phases": int(phases),
        "seed": int(seed),
        "phase_duration_quantiles": {q: float(np.quantile(durations, q)) for q in (0.1, 0.5, 0.9)},
        "base_speed_quantiles": {q: float(np.quantile(speed, q)) for q in (0.5, 0.9, 0.99)},
        "seconds": round(time.perf_counter() - t, 1),
    }
    return pool, summary


__all__ = ["build"]
