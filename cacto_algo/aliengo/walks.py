"""The high-level controllers walked on the planner's own LIPM, in receding horizon, and scored.

A walk (``cacto_envs.tasks.aliengo.outcomes.walk``) applies a controller's first control at every phase for
``phases`` phases; its outcome (``outcomes.outcome``) is a success when the CoM reaches the target (0.15 m) at a
phase end before touching the obstacle or a wall, without falling. Three uses:

* :func:`lipm_walks`: any named batch controllers (:mod:`cacto_algo.aliengo.controllers`) from the same starts;
* :func:`planner_walks`: the three controllers of a planner policy, under the planner benchmark's row names;
* :func:`window_walks`: naive MPC with a ``horizon``-phase planning window, on the evaluation rooms.

(A planner policy's walks kept as trot plans for the tracker: :mod:`cacto_algo.aliengo.plan_pool`.)
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

import cacto_envs
from cacto_algo.aliengo.controllers import BatchController, MPCController, policy_alone
from cacto_envs.tasks.aliengo import outcomes

#: The planner benchmark's row names of the three controllers' walks (its result files use them).
WALKERS = ("policy alone", "naive TO (MPC)", "policy-warm-started TO (MPC)")


def until_done(task, params, controller: BatchController, tolerance: float = outcomes.TOLERANCE) -> BatchController:
    """``controller`` called only on the walks that are not over (``outcomes.settled``), for walks that hold the
    settled ones (``outcomes.walk(..., hold_settled=True)``, which replaces their controls).

    The live states are passed to ``controller`` padded (with copies of the first one) to a power of two, so that
    a jitted controller compiles for a few batch sizes only; the settled ones get the task's naive first control.
    """
    settled = jax.jit(
        jax.vmap(
            lambda x: (outcomes.settled(task, params, x, tolerance), task.naive_controls(x, params)[0].astype(x.dtype))
        )
    )

    def act(xs):
        xs = jnp.asarray(xs)
        done, naive = settled(xs)
        us = np.array(naive)
        rows = np.flatnonzero(~np.asarray(done))
        if rows.size:
            size = 1 << int(np.ceil(np.log2(rows.size)))
            padded = np.concatenate([rows, np.full(size - rows.size, rows[0])])
            us[rows] = np.asarray(controller(xs[padded]))[: rows.size]
        return us

    return act


def lipm_walks(
    task,
    params,
    x0s,
    controllers: Mapping[str, BatchController],
    phases: int,
    progress: bool = False,
    desc="walks",
    hold_settled: bool = False,
) -> dict:
    """Walk each controller ``phases`` phases from x0s [B, n] on the task's LIPM, one after the other.

    Args:
      task: the planner task.
      params: its parameters.
      x0s: the start states [B, n].
      controllers: name -> batch controller (states [B, n] -> physical controls [B, m]).
      phases: phases to walk.
      progress: a progress bar on stderr (one tick per controller call).
      desc: the bar's label.
      hold_settled: walks that are over stay where they are (``outcomes.walk``); their rates of collisions and
        falls then count only what happens before a walk is over.

    Returns:
      name -> the outcome's summary (``outcomes.Outcome.summary()``) plus ``seconds`` (the walk's wall time),
      ``_trajectories`` (xs [B, phases + 1, n], us [B, phases, m]) and ``_success`` [B] bool. Keys starting with
      ``_`` hold arrays, for plots and overlaps (strip them before writing JSON).
    """
    bar = tqdm(total=len(controllers) * phases, desc=desc, file=sys.stderr, disable=not progress)

    def ticking(controller):
        def step(xs, j):
            us = controller(xs)
            bar.update()
            return us

        return step

    rows = {}
    for name, controller in controllers.items():
        start = time.perf_counter()
        xs, us = outcomes.walk(task, params, x0s, ticking(controller), phases, hold_settled=hold_settled)
        o = outcomes.outcome(task, params, xs, us)
        rows[name] = {
            **o.summary(),
            "seconds": time.perf_counter() - start,
            "_trajectories": (xs, us),
            "_success": o.success,
        }
    bar.close()
    return rows


def planner_walks(task, params, policy, x0s, phases: int, progress: bool = True) -> dict:
    """The policy alone, naive MPC and policy-warm-started MPC walked from x0s, as :func:`lipm_walks` returns
    them, under the names :data:`WALKERS` (the TO controllers with the task's window and naive budget)."""
    alone, naive, warm = WALKERS
    controllers = {
        alone: policy_alone(task, params, policy),
        naive: MPCController(task, params, None),
        warm: MPCController(task, params, policy),
    }
    return lipm_walks(task, params, x0s, controllers, phases, progress=progress)


def window_walks(
    task_id: str,
    horizon: int,
    rooms: int = outcomes.EVAL_ROOMS,
    phases: int = 60,
    seed: int = outcomes.EVAL_SEED,
    progress: bool = False,
) -> dict:
    """Naive MPC with ``horizon``-phase planning windows, walked ``phases`` phases on ``rooms`` evaluation rooms.

    No learning is involved: what the planning problem itself gives when solved from scratch at every phase.

    Args:
      task_id: the planner task (its calibrated naive iLQR budget is used).
      horizon: phases per planning window (the task's own: 10).
      rooms: how many evaluation rooms (``outcomes.evaluation_rooms``).
      phases: phases to walk.
      seed: the rooms' seed.
      progress: a progress bar on stderr.

    Returns:
      The report: task, horizon, rooms, eval_seed, walk_phases, tolerance_m, ilqr_max_iter, to_success_rate (the
      mean over phases of the share of solves that succeeded), "naive MPC" (the outcome's summary),
      per_room_success and seconds.
    """
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    x0s = outcomes.evaluation_rooms(task, params, rooms, seed=seed)
    mpc = MPCController(task, params, None, horizon=horizon)
    start = time.perf_counter()
    row = lipm_walks(task, params, x0s, {"naive MPC": mpc}, phases, progress, f"naive MPC, {horizon}-phase windows")
    row = row["naive MPC"]
    return {
        "task": task.id,
        "horizon": horizon,
        "rooms": rooms,
        "eval_seed": seed,
        "walk_phases": phases,
        "tolerance_m": outcomes.TOLERANCE,
        "ilqr_max_iter": mpc.config.max_iter,
        "to_success_rate": sum(mpc.success_rates) / len(mpc.success_rates),
        "naive MPC": {k: v for k, v in row.items() if not k.startswith("_") and k != "seconds"},
        "per_room_success": row["_success"].tolist(),
        "seconds": time.perf_counter() - start,
    }


def reference_walks(
    task_id: str,
    walkers: Mapping[str, tuple[int, int]],
    rooms: int = outcomes.EVAL_ROOMS,
    phases: int = 120,
    seed: int = outcomes.EVAL_SEED,
    progress: bool = False,
    at_rest: bool = False,
) -> dict:
    """Planners that need no learning, walked on ``rooms`` rooms of the task (seed ``seed``) until done, each
    failure classified (``outcomes.classify``).

    Args:
      task_id: the planner task (its calibrated naive iLQR budget is used).
      walkers: name -> (planning window in phases, random-prefix explorations per phase): (10, 0) is naive MPC,
        (H, K) the best of the naive warm start and K explorations of it at every phase (``MPCController``).
      rooms, phases, seed: the rooms (``outcomes.evaluation_rooms``) and the walks' length in phases.
      progress: a progress bar on stderr.
      at_rest: start each room with the robot standing at rest (``outcomes.at_rest``: the CoM velocity and the
        offsets 0), as the hierarchy env starts it, instead of the task's random velocity and offsets.

    Returns:
      The report: task, rooms, eval_seed, walk_phases, at_rest, tolerance_m, ilqr_max_iter, and per walker its window,
      explorations, the outcome's summary (collision and fall rates counting what happens before a walk is over:
      the walks hold their settled rooms, ``outcomes.walk``), the count of each class, per_room_class,
      per_room_success and seconds; ``impassable_rooms`` (the rooms ``outcomes.passable`` rejects) and
      ``any_success_rate`` over the walkers.
    """
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    x0s = outcomes.evaluation_rooms(task, params, rooms, seed=seed)
    if at_rest:
        x0s = outcomes.at_rest(task, params, x0s)
    report = {"task": task.id, "rooms": rooms, "eval_seed": seed, "walk_phases": phases, "at_rest": at_rest}
    report["tolerance_m"] = outcomes.TOLERANCE
    successes = {}
    for name, (horizon, explore) in walkers.items():
        mpc = MPCController(task, params, None, horizon=horizon, explore=explore)
        controller = until_done(task, params, mpc)
        row = lipm_walks(task, params, x0s, {name: controller}, phases, progress, name, hold_settled=True)[name]
        xs, us = row.pop("_trajectories")
        scores = outcomes.outcome(task, params, xs, us)
        classes = outcomes.classify(task, params, xs, us, scores)
        successes[name] = row.pop("_success")
        report["ilqr_max_iter"] = mpc.config.max_iter
        report[name] = {
            "horizon": horizon,
            "explore": explore,
            **row,
            "classes": {c: classes.count(c) for c in outcomes.WALK_CLASSES},
            "per_room_class": classes,
            "per_room_success": successes[name].tolist(),
        }
    report["impassable_rooms"] = [i for i, x in enumerate(x0s) if not outcomes.passable(task, params, x)]
    report["any_success_rate"] = float(np.mean(np.any(np.stack(list(successes.values())), axis=0)))
    return report


__all__ = ["WALKERS", "lipm_walks", "planner_walks", "reference_walks", "until_done", "window_walks"]
