"""Naive MPC on the AlienGO planner with longer planning windows: how much of the walks' failures is the window's.

    python -m benchmarks.aliengo_planner_window --horizon 20 [--task CactoAlienGoPlanner-v1] [--walk-phases 60]

The planner task plans 10 phases (its horizon); the walks of ``benchmarks.aliengo_planner`` apply the first control
of every plan in receding horizon. This walks the same evaluation rooms (``outcomes.evaluation_rooms``, seed 1000)
with naive MPC (iLQR from standing still at every phase, the task's calibrated naive budget) on the same task with
``--horizon`` phases per window, and scores the walks as ``benchmarks.aliengo_planner`` does. No learning is
involved: it measures what the planning problem itself gives when solved from scratch at every phase.

Writes ``benchmarks/results/aliengo_planner_window_<task>_h<H>_cpu.json`` (the summary, the per-room successes, the
time and the machine).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax
from tqdm import tqdm

import cacto_envs
from cacto_algo.config import ILQRConfig
from cacto_algo.provenance import provenance
from cacto_algo.trajopt import solve_batch
from cacto_envs.tasks.aliengo import outcomes

RESULTS = Path(__file__).resolve().parent / "results"


def naive_mpc_walks(task_id: str, horizon: int, rooms: int, phases: int, progress: bool = True) -> dict:
    """60-phase (``phases``) naive-MPC walks with ``horizon``-phase windows on the evaluation rooms, scored."""
    task = cacto_envs.make_task(task_id, horizon=horizon)
    params = task.default_params()
    x0s = outcomes.evaluation_rooms(task, params, rooms)
    budget = ILQRConfig.for_task(task.id, warm_start="naive")
    bar = tqdm(total=phases, desc=f"naive MPC, {horizon}-phase windows", file=sys.stderr, disable=not progress)
    solved = []

    def controller(xs, j):
        sol = solve_batch(task, xs, None, params=params, config=budget)
        solved.append(float(sol.success.mean()))
        bar.update()
        return sol.us[:, 0]

    start = time.perf_counter()
    xs, us = outcomes.walk(task, params, x0s, controller, phases)
    bar.close()
    o = outcomes.outcome(task, params, xs, us)
    return {
        "task": task.id,
        "horizon": horizon,
        "rooms": rooms,
        "eval_seed": outcomes.EVAL_SEED,
        "walk_phases": phases,
        "tolerance_m": outcomes.TOLERANCE,
        "ilqr_max_iter": budget.max_iter,
        "to_success_rate": sum(solved) / len(solved),
        "naive MPC": o.summary(),
        "per_room_success": o.success.tolist(),
        "seconds": time.perf_counter() - start,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="CactoAlienGoPlanner-v1")
    parser.add_argument("--horizon", type=int, required=True, help="phases per planning window (the task's: 10)")
    parser.add_argument("--rooms", type=int, default=outcomes.EVAL_ROOMS)
    parser.add_argument("--walk-phases", type=int, default=60)
    parser.add_argument("--out", default=None, help="default: benchmarks/results/aliengo_planner_window_...json")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.horizon < 1 or args.rooms < 1 or args.walk_phases < 1:
        parser.error("--horizon, --rooms and --walk-phases must be positive")
    report = naive_mpc_walks(args.task, args.horizon, args.rooms, args.walk_phases, progress=not args.no_progress)
    report["machine"] = {"platform": platform.platform(), "devices": str(jax.devices())}
    report["provenance"] = provenance()
    out = Path(args.out or RESULTS / f"aliengo_planner_window_{args.task}_h{args.horizon}_cpu.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps({k: v for k, v in report.items() if k not in ("per_room_success", "provenance")}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
