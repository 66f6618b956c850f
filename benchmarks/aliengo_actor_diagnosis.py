"""Why CACTO-BIC's actor does not learn the AlienGO planner's gait (yet): one fixed TO dataset, three learners.

    python -m benchmarks.aliengo_actor_diagnosis [--rooms 1000] [--updates 15000]

On the TO solutions (naive warm start, the calibrated p99 budget) of ``--rooms`` start states (and those of 20%
more, held out, to score the critic's values):
  1. behaviour cloning: an actor of the same architecture regressed onto TO's controls (the Gymnasium actions),
     2000 Adam steps;
  2. CACTO's update (``cacto_algo.update.run_updates``, the cacto-bic config of the task: Sobolev SIREN critic,
     model-based actor) for ``--updates`` steps on the same samples, with the papers' Sobolev weight 1e3 and with
     the task's default (10), each scored by the held-out value RMSE;
  3. on the states of 200 of the solutions, the (default-weight) critic's own greedy action: 300 projected
     gradient steps on Q(x, u) = l(x, u) + V(f(x, u)) from TO's control, from the actor's and from zero.
Each actor is rolled out in closed loop on the 64 first evaluation rooms (``outcomes.evaluation_rooms``): the share
of rollouts whose cost stays finite and below 1e3 (a LIPM that is not stabilized falls: its speed grows by
cosh(w dt) ~ 2.7 per phase and its cost leaves float32).

The measurement is ``cacto_algo.aliengo.actor_diagnosis.diagnose``; this script parses, calls it and writes
benchmarks/results/aliengo_actor_diagnosis_cpu.json.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cacto_algo.aliengo.actor_diagnosis import diagnose
from cacto_algo.provenance import provenance

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rooms", type=int, default=1000)
    parser.add_argument("--updates", type=int, default=15000)
    parser.add_argument("--out", type=Path, default=RESULTS / "aliengo_actor_diagnosis_cpu.json")
    args = parser.parse_args(argv)
    report = diagnose(args.rooms, args.updates)
    report["provenance"] = provenance()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps({k: v for k, v in report.items() if k != "provenance"}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
