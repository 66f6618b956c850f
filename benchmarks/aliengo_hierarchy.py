"""CactoAlienGo-v0, the AlienGO hierarchy: the step planner's phases walked in MuJoCo by the CaT-PPO tracking policy
(or, with ``--tracker model``, by the model-based tracker, which needs no run).

    cacto train CactoAlienGoPlanner-v1 --minutes 80 --out runs/aliengo-v1-actor                    # the planner
    python -m benchmarks.aliengo_tracking --minutes 120 --out runs/aliengo-tracking ...               # the tracker
    python -m benchmarks.aliengo_hierarchy --planner-run runs/aliengo-v1-actor \\
        --tracking-run runs/aliengo-tracking [--episodes 20] [--phases 60]
    python -m benchmarks.aliengo_hierarchy --planner-run runs/aliengo-v1-actor --tracker model \\
        --out benchmarks/results/aliengo_hierarchy_model_tracker_cpu.json

For ``--episodes`` rooms of CactoAlienGoPlanner-v1's evaluation set (outcomes.evaluation_rooms, seed 1000), one
episode of CactoAlienGo-v0 (cacto_envs.tasks.aliengo.hierarchy) per high-level controller:
  * "policy alone": the planner's CACTO-BIC policy on the env's observation;
  * "policy-warm-started TO": at every phase, iLQR on the planner model from the measured state, warm-started by
    the policy's rollout (the naive budget), its first control applied (receding horizon);
  * "naive TO": the same from the naive (standing-still) warm start.
Scored as the env scores an episode: success = the trunk within 0.15 m of the moving target at a phase end with
no collision (the planner's trunk-rectangle test against the moving obstacle and the walls) and no fall (trunk
or thigh on the floor, upside down). Next to it, for the policy alone, the same rooms walked on the planner's own
LIPM (outcomes.walk): what the hierarchy would reach if the tracker followed every phase perfectly.
Also the touch-down foot-placement errors (|planned foothold - foot xy| when a foot's contact begins).

The controllers, the episodes and their summary are the library's (cacto_algo.aliengo: controllers, episodes;
the tracker from tracker_runs.load_policy); this script parses, calls them and writes the results and plots.
Writes benchmarks/results/aliengo_hierarchy_cpu.json and benchmarks/results/plots/aliengo_hierarchy/
(paths.png: the trunk paths of the first rooms per controller; episode.gif: the episode the video shows -- the
first success of the controller with the most, else the one that lasted longest).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cacto_algo import training
from cacto_algo.aliengo import episodes, tracker_runs
from cacto_algo.aliengo.controllers import CONTROLLERS, POLICY_ALONE, env_controller, high_level_controllers
from cacto_envs.tasks.aliengo import hierarchy, outcomes

RESULTS = Path(__file__).resolve().parent / "results"


def plot_paths(task, params, rooms, rows: dict, path: Path, n_rooms: int = 6) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    n = min(n_rooms, len(rooms))
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 3.4), squeeze=False)
    colors = {"policy alone": "tab:blue", "policy-warm-started TO": "tab:orange", "naive TO": "tab:green"}
    for i, ax in enumerate(axes[0]):
        s = task.split(jnp.asarray(rooms[i]), params)
        xp, yp, xm, ym = np.asarray(s.walls)
        ax.add_patch(Rectangle((xm, ym), xp - xm, yp - ym, fill=False, linewidth=2, edgecolor="0.4"))
        ax.add_patch(Circle(np.asarray(s.obstacle), 0.5, color="tab:red", alpha=0.3))
        ax.plot(*np.asarray(s.target), marker="*", color="black", markersize=10)
        for name, eps in rows.items():
            ep = eps[i]
            ax.plot(*ep["_path"].T, color=colors[name], linewidth=1.2, label=name)
            end = "o" if ep["success"] else ("x" if ep["fell"] else "s")
            ax.plot(*ep["_path"][-1], marker=end, color=colors[name])
        ax.set_aspect("equal")
        ax.set_title(f"room {i}", fontsize=9)
        if i == 0:
            ax.legend(fontsize=6, loc="best")
    fig.suptitle("CactoAlienGo-v0: trunk paths (o success, x fell, square other end; star: target start)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _strip(episodes: list[dict]) -> list[dict]:
    return [{k: v for k, v in ep.items() if not k.startswith("_")} for ep in episodes]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--planner-run", required=True, help="a CACTO run directory of CactoAlienGoPlanner-v1")
    parser.add_argument("--tracking-run", help="a CaT-PPO run directory (benchmarks.aliengo_tracking)")
    parser.add_argument(
        "--tracker",
        choices=("cat", "model"),
        default="cat",
        help="cat: the CaT-PPO policy of --tracking-run; model: the model-based tracker (model_tracker.ModelTracker, "
        "no learning; the env's default)",
    )
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--phases", type=int, default=60, help="phases before an episode is truncated")
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    parser.add_argument("--out", default=str(RESULTS / "aliengo_hierarchy_cpu.json"))
    parser.add_argument("--plots", default=str(RESULTS / "plots" / "aliengo_hierarchy"))
    parser.add_argument("--video-size", type=int, nargs=2, default=(320, 240), metavar=("W", "H"))
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.phases < 1:
        parser.error("--episodes and --phases must be positive")
    if args.tracker == "cat" and not args.tracking_run:
        parser.error("--tracker cat needs --tracking-run")
    result = training.load_run(Path(args.planner_run))
    if result.task_id not in hierarchy.PLANNER_IDS:
        parser.error(f"--planner-run trained {result.task_id}; the hierarchy plans with one of {hierarchy.PLANNER_IDS}")
    # the model-based tracker: None, the env's default (each env binds a fresh one to its own tracking env)
    tracking_policy = tracker_runs.load_policy(args.tracking_run) if args.tracker == "cat" else None
    config = hierarchy.HierarchyConfig(
        max_phases=args.phases, size=tuple(args.video_size), render_every=2, planner_id=result.task_id
    )
    env = hierarchy.AlienGoHierarchyEnv(tracking_policy=tracking_policy, config=config)
    task, params = env.task, env.params
    rooms = outcomes.evaluation_rooms(task, params, args.episodes)
    controllers = high_level_controllers(task, params, result.policy())
    agents = {name: env_controller(task, params, controllers[name]) for name in CONTROLLERS}
    chosen_agents = {name: agents[name] for name in args.controllers}
    rows = episodes.run_episodes(env, chosen_agents, rooms, progress=not args.no_progress)
    # the policy alone on the planner's own LIPM, the same rooms and phases (a perfect tracker)
    model = episodes.perfect_tracking(task, params, controllers[POLICY_ALONE], rooms, args.phases)

    plots = Path(args.plots)
    plot_paths(task, params, rooms, rows, plots / "paths.png")
    best = max(rows, key=lambda name: sum(ep["success"] for ep in rows[name]))
    successes = [i for i, ep in enumerate(rows[best]) if ep["success"]]
    chosen = successes[0] if successes else int(np.argmax([ep["phases"] for ep in rows[best]]))
    video_env = hierarchy.AlienGoHierarchyEnv(
        tracking_policy=tracking_policy, config=config, render_mode="rgb_array_list"
    )
    replay = episodes.run_episode(video_env, agents[best], rooms[chosen], record=True)
    video_env.close()
    video = hierarchy.write_video(
        plots / "episode.gif", replay["_frames"][::4], fps=video_env.metadata["render_fps"] // 4
    )

    report = {
        "what": "CactoAlienGo-v0: planner phases walked in MuJoCo by "
        + ("the CaT-PPO tracking policy" if args.tracker == "cat" else "the model-based tracker (no learning)"),
        "tracker": args.tracker,
        "command": " ".join(["python -m benchmarks.aliengo_hierarchy", *(argv if argv is not None else sys.argv[1:])]),
        "planner_run": args.planner_run,
        "planner_updates": int(result.progress.updates),
        "planner_wall_minutes": round(result.progress.wall_seconds / 60, 1),
        "tracking_run": args.tracking_run,
        "tracking_env_steps": None if tracking_policy is None else tracking_policy.env_steps,
        "episodes": args.episodes,
        "phases": args.phases,
        "eval_seed": outcomes.EVAL_SEED,
        "tolerance_m": config.tolerance,
        "hierarchy": {name: episodes.summary(eps) for name, eps in rows.items()},
        "policy alone on the LIPM (perfect tracking)": model,
        "episodes_detail": {name: _strip(eps) for name, eps in rows.items()},
        "video": {"file": str(video.name), "controller": best, "room": chosen, "success": replay["success"]},
        "machine": {"platform": platform.platform(), "processor": platform.processor(), "devices": str(jax.devices())},
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=2) + "\n")
    print(
        json.dumps(
            {k: report[k] for k in ("hierarchy", "policy alone on the LIPM (perfect tracking)", "video")}, indent=2
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
