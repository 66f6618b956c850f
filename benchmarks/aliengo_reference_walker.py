"""The AlienGO planner's reference walkers: what planning with no learning reaches, room by room, and why the rest
fail.

    python -m benchmarks.aliengo_reference_walker [--task CactoAlienGoPlanner-v2] [--rooms 100] [--room-seed 1000]
        [--walk-phases 120] [--walker "naive MPC=10,0" "reference walker=10,4"] [--at-rest]

Each walker is MPC on the planner's own LIPM (``cacto_algo.aliengo.walks.reference_walks``): iLQR at every phase
with a planning window of H phases from the naive warm start (standing still) and K random-prefix explorations of
it, the cheapest plan's first control applied ("NAME=H,K"; K = 0 is naive MPC). ``--at-rest`` starts every room with
the robot standing at rest (CoM velocity and offsets 0), as the hierarchy env CactoAlienGo starts it: the LIPM
rate the hierarchy is compared with. Every failed room is classified
(``outcomes.classify``: impassable, fell, collided, timed out, stopped short). The best of them is the reference
walker, the ceiling a learned planner is scored against. Writes
``benchmarks/results/aliengo_reference_walker_<task>_s<seed>_cpu.json`` (``--out``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

from cacto_algo.aliengo.walks import reference_walks
from cacto_algo.provenance import provenance
from cacto_algo.run import write_json
from cacto_envs.tasks.aliengo import outcomes

RESULTS = Path(__file__).resolve().parent / "results"
DEFAULT_WALKERS = ("naive MPC=10,0", "reference walker=10,4")


def parse_walker(text: str) -> tuple[str, tuple[int, int]]:
    """ "NAME=H,K" -> (NAME, (H, K)); raises ValueError on anything else (H >= 1, K >= 0)."""
    name, sep, numbers = text.rpartition("=")
    parts = numbers.split(",")
    if not sep or not name or len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise ValueError(f"a walker is NAME=H,K (window H >= 1, explorations K >= 0), got {text!r}")
    horizon, explore = (int(p) for p in parts)
    if horizon < 1:
        raise ValueError(f"a walker's window H must be >= 1, got {text!r}")
    return name, (horizon, explore)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="CactoAlienGoPlanner-v2")
    parser.add_argument("--rooms", type=int, default=outcomes.EVAL_ROOMS)
    parser.add_argument("--room-seed", type=int, default=outcomes.EVAL_SEED)
    parser.add_argument("--walk-phases", type=int, default=120)
    parser.add_argument("--walker", nargs="+", default=list(DEFAULT_WALKERS), help='"NAME=H,K", see above')
    parser.add_argument("--at-rest", action="store_true", help="start at rest, as the hierarchy env does")
    parser.add_argument("--out", default=None)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.rooms < 1 or args.walk_phases < 1:
        parser.error("--rooms and --walk-phases must be positive")
    try:
        walkers = dict(parse_walker(w) for w in args.walker)
    except ValueError as error:
        parser.error(str(error))
    start = time.perf_counter()
    report = reference_walks(
        args.task,
        walkers,
        args.rooms,
        args.walk_phases,
        seed=args.room_seed,
        progress=not args.no_progress,
        at_rest=args.at_rest,
    )
    report["seconds"] = time.perf_counter() - start
    report["command"] = " ".join(
        ["python -m benchmarks.aliengo_reference_walker", *(argv if argv is not None else sys.argv[1:])]
    )
    report["machine"] = {"platform": platform.platform(), "cpu_affinity": sorted(os.sched_getaffinity(0))}
    report["provenance"] = provenance()
    rest = "_at_rest" if args.at_rest else ""
    out = Path(args.out or RESULTS / f"aliengo_reference_walker_{args.task}_s{args.room_seed}{rest}_cpu.json")
    write_json(out, report, indent=1)
    brief = {k: v for k, v in report.items() if isinstance(v, dict) and "classes" in v}
    print(json.dumps({k: {"success_rate": v["success_rate"], **v["classes"]} for k, v in brief.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
