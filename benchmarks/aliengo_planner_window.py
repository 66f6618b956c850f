"""Naive MPC on the AlienGO planner with longer planning windows: how much of the walks' failures is the window's.

    python -m benchmarks.aliengo_planner_window --horizon 20 [--task CactoAlienGoPlanner-v1] [--walk-phases 60]

The planner task plans 10 phases (its horizon); the walks of ``benchmarks.aliengo_planner`` apply the first control
of every plan in receding horizon. This walks the same evaluation rooms (``outcomes.evaluation_rooms``, seed 1000)
with naive MPC (iLQR from standing still at every phase, the task's calibrated naive budget) on the same task with
``--horizon`` phases per window, and scores the walks as ``benchmarks.aliengo_planner`` does. No learning is
involved: it measures what the planning problem itself gives when solved from scratch at every phase.

The walks are ``cacto_algo.aliengo.walks.window_walks`` (the planner's MPC controller with a ``horizon``-phase
window); this script parses, calls it and writes the result,
``benchmarks/results/aliengo_planner_window_<task>_h<H>_cpu.json`` (the summary, the per-room successes, the time
and the machine).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import jax

from cacto_algo.aliengo.walks import window_walks
from cacto_algo.provenance import provenance
from cacto_envs.tasks.aliengo import outcomes

RESULTS = Path(__file__).resolve().parent / "results"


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
    report = window_walks(args.task, args.horizon, args.rooms, args.walk_phases, progress=not args.no_progress)
    report["machine"] = {"platform": platform.platform(), "devices": str(jax.devices())}
    report["provenance"] = provenance()
    out = Path(args.out or RESULTS / f"aliengo_planner_window_{args.task}_h{args.horizon}_cpu.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps({k: v for k, v in report.items() if k not in ("per_room_success", "provenance")}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
