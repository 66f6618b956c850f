"""The model-based trot tracker (no learning) in MuJoCo: touch-down errors, falls, real time, on one core.

    taskset -c 1 python -m benchmarks.aliengo_model_tracker --random-plans 100 --rooms 100 [--planner-run DIR]

Two measurements (``cacto_algo.aliengo.model_tracker_eval``), the tracker
``cacto_envs.tasks.aliengo.model_tracker.ModelTracker`` at its default settings:

* ``random plans``: CactoAlienGoTracking-v0's random trot plans, seeds 20000, 20001, ... as the CaT tracker's
  ``--foot-placement`` evaluation draws them (benchmarks.aliengo_tracking), touch-down error against the plan's
  foothold, falls, the real-time factor and the tracker's milliseconds per control step; ``--ablation`` adds the
  same plans with the foothold corrections off (``raibert_gain = position_gain = 0``: the planned footholds
  exactly).
* ``planner walks``: CactoAlienGo-v0 (planning with ``--planner``, v1 by default) on the planner's evaluation rooms
  (outcomes.evaluation_rooms, seed 1000 as benchmarks.aliengo_hierarchy, or ``--room-seed``), ``--phases`` phases
  at most (``--velocity-source``: the planner state's CoM velocity after a phase, planned by default), each phase
  decided by the high-level controller
  ``--controller``: "naive TO" (iLQR from the standing-still warm start on the planner's model, every phase; no
  learning, the default) or, with ``--planner-run``, the planner policy alone or the policy-warm-started TO.
  Touch-down errors against the planned footholds, success (the target reached with no collision and no fall),
  collisions, falls, the real-time factor of the whole loop.

``--video-rooms I J ...`` first walks those rooms, rendered, and writes each as a GIF named for its room and how it
ended into ``--videos`` (benchmarks/results/plots/aliengo_model_tracker/, with videos.json: the command and the
endings); ``--videos-only`` stops there. Writes
benchmarks/results/aliengo_model_tracker_cpu.json (``--out``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path

from cacto_algo.aliengo import model_tracker_eval
from cacto_algo.aliengo.controllers import CONTROLLERS, NAIVE_TO, MPCController, env_controller
from cacto_algo.provenance import provenance
from cacto_algo.run import write_json
from cacto_envs.tasks.aliengo import hierarchy, model_tracker, outcomes

RESULTS = Path(__file__).resolve().parent / "results"


def _strip(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in row.items() if not k.startswith("_")} for row in rows]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--random-plans", type=int, default=16, help="random plans (0: none)")
    parser.add_argument("--seed", type=int, default=20_000, help="the first random plan's seed")
    parser.add_argument("--ablation", action="store_true", help="also the random plans without foothold corrections")
    parser.add_argument("--rooms", type=int, default=10, help="hierarchy episodes on the evaluation rooms (0: none)")
    parser.add_argument("--phases", type=int, default=60)
    parser.add_argument(
        "--room-seed", type=int, default=outcomes.EVAL_SEED, help="the rooms' seed (the evaluation rooms': 1000)"
    )
    parser.add_argument("--controller", choices=CONTROLLERS, default=NAIVE_TO)
    parser.add_argument(
        "--velocity-source",
        choices=hierarchy.VELOCITY_SOURCES,
        default=hierarchy.HierarchyConfig().velocity_source,
        help="the planner state's CoM velocity after a phase (HierarchyConfig.velocity_source)",
    )
    parser.add_argument(
        "--planner", choices=hierarchy.PLANNER_IDS, default=hierarchy.PLANNER_ID, help="the hierarchy's planner task"
    )
    parser.add_argument("--planner-run", help="a CACTO run of the --planner task (for the policy controllers)")
    parser.add_argument(
        "--video-rooms", type=int, nargs="+", default=[], help="evaluation rooms to record as GIFs (--videos)"
    )
    parser.add_argument("--videos", default=str(RESULTS / "plots" / "aliengo_model_tracker"), help="their folder")
    parser.add_argument("--videos-only", action="store_true", help="record --video-rooms, measure nothing")
    parser.add_argument("--video-frame-every", type=int, default=8, help="keep every K-th picture (the GIF's size)")
    parser.add_argument("--out", default=str(RESULTS / "aliengo_model_tracker_cpu.json"))
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.random_plans < 0 or args.rooms < 0 or args.phases < 1:
        parser.error("--random-plans and --rooms must be >= 0, --phases positive")
    if args.controller != NAIVE_TO and not args.planner_run:
        parser.error(f"--controller {args.controller!r} needs --planner-run")
    progress = not args.no_progress
    config = model_tracker.ModelTrackerConfig()
    report = {
        "what": "the model-based trot tracker (convex MPC on the single rigid body + swing curves to the planned "
        "footholds; no learning) in MuJoCo, one core",
        "command": _command(argv),
        "tracker_config": dataclasses.asdict(config),
    }
    if args.random_plans:
        report["random plans"] = model_tracker_eval.random_plan_walks(config, args.random_plans, args.seed, progress)
        print(json.dumps({"random plans": _brief(report["random plans"])}), flush=True)
        if args.ablation:
            plain = dataclasses.replace(config, raibert_gain=0.0, position_gain=0.0)
            row = model_tracker_eval.random_plan_walks(plain, args.random_plans, args.seed, progress)
            report["random plans, planned footholds exactly (no corrections)"] = row
            print(json.dumps({"no corrections": _brief(row)}), flush=True)
    if args.rooms:
        hierarchy_config = hierarchy.HierarchyConfig(
            max_phases=args.phases, planner_id=args.planner, velocity_source=args.velocity_source
        )
        env = hierarchy.AlienGoHierarchyEnv(tracking_policy=hierarchy.stand_still, config=hierarchy_config)  # task only
        task, params = env.task, env.params
        rooms = outcomes.evaluation_rooms(task, params, args.rooms, seed=args.room_seed)
        if args.controller == NAIVE_TO:
            controller = MPCController(task, params, None)
        else:
            from cacto_algo import training
            from cacto_algo.aliengo.controllers import high_level_controllers

            run = training.load_run(args.planner_run)
            if run.task_id != args.planner:
                parser.error(f"--planner-run trained {run.task_id}, not --planner {args.planner}")
            controller = high_level_controllers(task, params, run.policy())[args.controller]
        agent = env_controller(task, params, controller)
        if args.video_rooms:
            if not all(0 <= i < args.rooms for i in args.video_rooms):
                parser.error(f"--video-rooms must be among the {args.rooms} rooms")
            if args.video_frame_every < 1:
                parser.error("--video-frame-every must be positive")
            video_config = dataclasses.replace(hierarchy_config, size=(320, 240))
            chosen = args.video_rooms
            videos = model_tracker_eval.record_episodes(
                agent, rooms, chosen, video_config, args.videos, config, fps_divisor=args.video_frame_every
            )
            print(json.dumps({"videos": videos}), flush=True)
            write_json(
                Path(args.videos) / "videos.json",
                {"command": _command(argv), "eval_seed": args.room_seed, "videos": videos, "environment": provenance()},
                indent=1,
            )
            if args.videos_only:
                return 0
        walks = model_tracker_eval.hierarchy_walks(agent, rooms, hierarchy_config, config, progress)
        episodes_detail = _strip(walks.pop("_episodes"))
        report["planner walks"] = {
            "planner": args.planner,
            "controller": args.controller,
            "planner_run": args.planner_run,
            "rooms": args.rooms,
            "phases": args.phases,
            "eval_seed": args.room_seed,
            "velocity_source": args.velocity_source,
            **walks,
            "episodes_detail": episodes_detail,
        }
        print(json.dumps({"planner walks": _brief(walks)}), flush=True)
    report["environment"] = {
        **provenance(),
        "osqp": _version("osqp"),
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
    }
    write_json(args.out, report, indent=1)
    return 0


def _command(argv) -> str:
    return " ".join(["python -m benchmarks.aliengo_model_tracker", *(argv if argv is not None else sys.argv[1:])])


def _brief(row: dict) -> dict:
    keys = (
        "touchdowns",
        "touchdown_error_quantiles",
        "fell",
        "fell_fraction",
        "success_rate",
        "collision_rate",
        "fall_rate",
        "real_time_factor",
        "tracker_ms_per_step",
    )
    return {k: row[k] for k in keys if k in row}


def _version(name: str) -> str | None:
    import importlib.metadata

    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


if __name__ == "__main__":
    sys.exit(main())
