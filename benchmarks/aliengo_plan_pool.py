"""A pool of trot plans from a trained step planner's walks, for training the tracker on the planner's phases.

    python -m benchmarks.aliengo_plan_pool --planner-run runs/aliengo-v1-actor --plans 2000 --out runs/plan-pool.npz
    python -m benchmarks.aliengo_tracking ... --plan-pool runs/plan-pool.npz --pool-fraction 0.5

The rooms are drawn from the planner task's start distribution (seed ``--seed``, 0 by default; the evaluation rooms
of the planner and the hierarchy use seed 1000), the robot at rest at each room's CoM; the planner policy walks
``--phases`` phases (the tracking env's plan length by default) in receding horizon on its LIPM
(``cacto_envs.tasks.aliengo.plan_pool.planner_plans``); walks that fall are dropped. Prints the kept share and
writes the pool (.npz, ``plan_pool.load``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

import cacto_envs
from benchmarks.aliengo_planner import _policy_controls
from cacto_algo import sampling, training
from cacto_envs.tasks.aliengo import plan_pool, trot_plan


def build(planner_run: str, plans: int, phases: int, seed: int):
    """(the pool, a summary dict) of ``plans`` walks of the planner policy of ``planner_run``."""
    result = training.load_run(planner_run)
    task = cacto_envs.make_task(result.task_id)
    params = task.default_params()
    act = _policy_controls(task, params, result.policy())
    x0s = sampling.uniform_start_states(task, params, jax.random.PRNGKey(seed), plans)
    t = time.perf_counter()
    pool, kept = plan_pool.planner_plans(task, params, lambda xs, j: act(xs), x0s, phases)
    durations = np.asarray(pool.durations)
    speed = np.linalg.norm(np.asarray(pool.base_velocity), axis=-1)
    summary = {
        "planner_run": planner_run,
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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--planner-run", required=True, help="a CACTO run directory of a step planner")
    parser.add_argument("--plans", type=int, default=2000, help="walks (rooms) to draw")
    parser.add_argument("--phases", type=int, default=trot_plan.RandomPlanConfig().n_phases)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", required=True, help="the pool file (.npz)")
    args = parser.parse_args(argv)
    if args.plans < 1 or args.phases < 1:
        parser.error("--plans and --phases must be positive")
    pool, summary = build(args.planner_run, args.plans, args.phases, args.seed)
    if plan_pool.size(pool) == 0:
        raise SystemExit("every walk fell: no pool written")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    plan_pool.save(args.out, pool)
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
