"""Where the hierarchy's robot leaves the planner's model, phase by phase: CactoAlienGo walked by the model-based
tracker with naive TO deciding each phase, and at every phase the planner's LIPM prediction of the phase's end set
against what MuJoCo measured.

    python -m benchmarks.aliengo_phase_drift --rooms 8 17 [--velocity-source planned measured] [--room-seed 1000]

For each room and each ``--velocity-source`` (``HierarchyConfig.velocity_source``) one episode, recorded per phase:

* ``com_error``: |the LIPM's CoM at the phase end (``task.dynamics`` of the planner state and the applied, clipped
  control) - the measured trunk xy| (m);
* ``velocity_error``: the same for the CoM velocity (m/s), the LIPM's against the trunk's measured one;
* ``planned_speed``: |the LIPM's CoM velocity at the phase end| (m/s; the velocity barrier sits at 0.7 / 0.3 m/s);
* ``saturated``: how many of the plan's first controls the action bounds clipped;
* ``tracking_error``: the largest |trunk xy - the plan's reference xy| over the phase's control steps (m): how far
  the tracker was from what it was asked.

Summaries per episode (the ending, medians and maxima). Writes
``benchmarks/results/aliengo_phase_drift_<planner>_cpu.json`` (``--out``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cacto_algo.aliengo import model_tracker_eval
from cacto_algo.aliengo.controllers import MPCController
from cacto_algo.provenance import provenance
from cacto_algo.run import write_json
from cacto_envs import functional
from cacto_envs.tasks.aliengo import hierarchy, model_tracker, outcomes, trot_plan

RESULTS = Path(__file__).resolve().parent / "results"


def drift_episode(env, controller, x0) -> dict:
    """One episode of ``env`` from planner state x0, naive TO (``controller``) deciding each phase; the per-phase
    records of the module docstring and the episode's ending."""
    task, params = env.task, env.params
    to_action = jax.jit(lambda u: functional.control_to_action(task, params, u))
    to_control = jax.jit(lambda a: functional.action_to_control(task, params, jnp.clip(a, -1.0, 1.0)))
    predict = jax.jit(lambda x, u: task.dynamics(x, u, params))
    reference = jax.jit(trot_plan.reference)
    tracking_errors = []
    step = env.tracker.step

    def recorded(action):
        out = step(action)
        ref = reference(env.tracker.plan, np.float32(env.tracker.t))
        tracking_errors.append(float(np.linalg.norm(env.tracker.data.qpos[0:2] - np.asarray(ref.base))))
        return out

    env.tracker.step = recorded
    try:
        obs, _ = env.reset(seed=0, options={"planner_state": x0})
        phases = []
        while True:
            x = jnp.asarray(obs[:-1])
            u = controller(x[None])[0]
            action = np.asarray(to_action(u))
            applied = to_control(jnp.asarray(action))
            predicted = task.split(predict(x, applied), params)
            tracking_errors.clear()
            obs, _, terminated, truncated, info = env.step(action)
            data = env.tracker.data
            phases.append(
                {
                    "com_error": float(np.linalg.norm(np.asarray(predicted.com) - data.qpos[0:2])),
                    "velocity_error": float(np.linalg.norm(np.asarray(predicted.com_velocity) - data.qvel[0:2])),
                    "planned_speed": float(np.linalg.norm(np.asarray(predicted.com_velocity))),
                    "saturated": int(np.sum(np.abs(np.asarray(action)) > 1.0)),
                    "tracking_error": max(tracking_errors) if tracking_errors else 0.0,
                }
            )
            if terminated or truncated:
                break
    finally:
        env.tracker.step = step
    ending = model_tracker_eval.ending(info)
    table = {k: np.asarray([p[k] for p in phases], float) for k in phases[0]}
    return {
        "ending": ending,
        "phases": len(phases),
        "summary": {
            **{f"{k}_median": float(np.median(v)) for k, v in table.items() if k != "saturated"},
            **{f"{k}_max": float(np.max(v)) for k, v in table.items() if k != "saturated"},
            "saturated_phases": int(np.sum(table["saturated"] > 0)),
        },
        "per_phase": phases,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rooms", type=int, nargs="+", required=True, help="evaluation room indices")
    parser.add_argument("--room-seed", type=int, default=outcomes.EVAL_SEED)
    parser.add_argument("--planner", choices=hierarchy.PLANNER_IDS, default="CactoAlienGoPlanner-v2")
    parser.add_argument("--phases", type=int, default=120)
    parser.add_argument(
        "--velocity-source", nargs="+", choices=hierarchy.VELOCITY_SOURCES, default=list(hierarchy.VELOCITY_SOURCES)
    )
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    if not all(0 <= i < outcomes.EVAL_ROOMS for i in args.rooms) or args.phases < 1:
        parser.error(f"--rooms must be indices of the {outcomes.EVAL_ROOMS} evaluation rooms, --phases positive")
    report = {
        "command": " ".join(["python -m benchmarks.aliengo_phase_drift", *(sys.argv[1:] if argv is None else argv)]),
        "planner": args.planner,
        "eval_seed": args.room_seed,
        "episodes": {},
    }
    for source in args.velocity_source:
        config = hierarchy.HierarchyConfig(max_phases=args.phases, planner_id=args.planner, velocity_source=source)
        env = hierarchy.AlienGoHierarchyEnv(tracking_policy=model_tracker.ModelTracker(), config=config)
        rooms = outcomes.evaluation_rooms(env.task, env.params, outcomes.EVAL_ROOMS, seed=args.room_seed)
        controller = MPCController(env.task, env.params, None)
        for i in args.rooms:
            episode = drift_episode(env, controller, rooms[i])
            report["episodes"][f"{source}, room {i}"] = episode
            print(json.dumps({f"{source}, room {i}": {"ending": episode["ending"], **episode["summary"]}}), flush=True)
    report["environment"] = provenance()
    write_json(args.out or RESULTS / f"aliengo_phase_drift_{args.planner}_cpu.json", report, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
