"""A pool of trot plans from a trained step planner's walks, for training the tracker on the planner's phases.

    python -m benchmarks.aliengo_plan_pool --planner-run runs/aliengo-v1-actor --plans 2000 --out runs/plan-pool.npz
    python -m benchmarks.aliengo_tracking ... --plan-pool runs/plan-pool.npz --pool-fraction 0.5

The rooms are drawn from the planner task's start distribution (seed ``--seed``, 0 by default; the evaluation rooms
of the planner and the hierarchy use seed 1000), the robot at rest at each room's CoM; the planner policy walks
``--phases`` phases (the tracking env's plan length by default) in receding horizon on its LIPM
(``cacto_algo.aliengo.plan_pool.build`` over ``cacto_envs.tasks.aliengo.plan_pool.planner_plans``); walks
that fall are dropped. Prints the kept share and writes the pool (.npz, ``plan_pool.load``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cacto_algo.aliengo import plan_pool as planner_pool
from cacto_envs.tasks.aliengo import plan_pool, trot_plan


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
    pool, summary = planner_pool.build(args.planner_run, args.plans, args.phases, args.seed)
    if plan_pool.size(pool) == 0:
        raise SystemExit("every walk fell: no pool written")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    plan_pool.save(args.out, pool)
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
