"""CactoAlienGo-v0, the AlienGO hierarchy: the step planner's phases walked in MuJoCo by the CaT-PPO tracking policy.

    cacto train CactoAlienGoPlanner-v1 --minutes 80 --out runs/aliengo-v1-actor                    # the planner
    python -m benchmarks.aliengo_tracking --minutes 120 --out runs/aliengo-tracking ...               # the tracker
    python -m benchmarks.aliengo_hierarchy --planner-run runs/aliengo-v1-actor \\
        --tracking-run runs/aliengo-tracking [--episodes 20] [--phases 60]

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

Writes benchmarks/results/aliengo_hierarchy_cpu.json and benchmarks/results/plots/aliengo_hierarchy/
(paths.png: the trunk paths of the first rooms per controller; episode.gif: the episode the video shows -- the
first success of the controller with the most, else the one that lasted longest).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from benchmarks.aliengo_planner import _policy_controls
from benchmarks.aliengo_tracking import load_policy
from cacto_algo import evaluate, training
from cacto_algo.config import ILQRConfig
from cacto_algo.trajopt import solve_batch
from cacto_envs import functional
from cacto_envs.tasks.aliengo import hierarchy, outcomes

RESULTS = Path(__file__).resolve().parent / "results"
CONTROLLERS = ("policy alone", "policy-warm-started TO", "naive TO")


def high_level_controllers(task, params, policy) -> dict:
    """name -> (env observation [n + 1] -> Gymnasium action [m]) of the three controllers (module docstring)."""
    budget = ILQRConfig.for_task(task.id, warm_start="naive")
    to_action = jax.jit(lambda u: functional.control_to_action(task, params, u))
    act = _policy_controls(task, params, policy)

    def policy_alone(obs):
        return np.asarray(to_action(act(jnp.asarray(obs[None, :-1]))[0]))

    def trajopt(warm_from_policy: bool):
        def controller(obs):
            xs = jnp.asarray(obs[None, :-1])
            us_init = evaluate.policy_warm_starts(task, policy, xs, params) if warm_from_policy else None
            solution = solve_batch(task, xs, us_init, params=params, config=budget)
            return np.asarray(to_action(solution.us[0, 0]))

        return controller

    return {"policy alone": policy_alone, "policy-warm-started TO": trajopt(True), "naive TO": trajopt(False)}


def run_episode(env, controller, x0, record: bool = False) -> dict:
    """One episode from planner state x0; the trunk's path, the outcome, the touch-down errors (and the frames)."""
    obs, _ = env.reset(seed=0, options={"planner_state": x0})
    path, errors, tracking_rewards = [env.tracker.data.qpos[0:2].copy()], [], []
    frames = env.render() if record else []
    start = time.perf_counter()
    while True:
        obs, _, terminated, truncated, info = env.step(controller(obs))
        path.append(env.tracker.data.qpos[0:2].copy())
        errors.extend(info["touchdown_errors"].tolist())
        tracking_rewards.append(info["tracking_reward"])
        if record:
            frames.extend(env.render())
        if terminated or truncated:
            break
    return {
        "success": bool(info["success"]),
        "collided": bool(info["collided"]),
        "fell": bool(info["fell"]),
        "phases": int(info["phase"]),
        "final_distance": float(info["distance"]),
        "seconds": time.perf_counter() - start,
        "mean_tracking_reward": float(np.mean(tracking_rewards)),
        "_path": np.asarray(path),
        "_touchdown_errors": errors,
        "_frames": frames,
    }


def summary(episodes: list[dict]) -> dict:
    errors = np.asarray([e for ep in episodes for e in ep["_touchdown_errors"]])
    quantiles = (0.1, 0.25, 0.5, 0.75, 0.9)
    return {
        "success_rate": float(np.mean([ep["success"] for ep in episodes])),
        "collision_rate": float(np.mean([ep["collided"] for ep in episodes])),
        "fall_rate": float(np.mean([ep["fell"] for ep in episodes])),
        "mean_phases": float(np.mean([ep["phases"] for ep in episodes])),
        "median_final_distance": float(np.median([ep["final_distance"] for ep in episodes])),
        "mean_tracking_reward": float(np.mean([ep["mean_tracking_reward"] for ep in episodes])),
        "touchdowns": int(errors.size),
        "touchdown_error_quantiles": {str(q): float(np.quantile(errors, q)) for q in quantiles} if errors.size else {},
        "touchdown_fraction_under_5cm": float(np.mean(errors < 0.05)) if errors.size else None,
        "seconds": float(sum(ep["seconds"] for ep in episodes)),
        "n": len(episodes),
    }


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
        for name, episodes in rows.items():
            ep = episodes[i]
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
    parser.add_argument("--tracking-run", required=True, help="a CaT-PPO run directory (benchmarks.aliengo_tracking)")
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
    result = training.load_run(Path(args.planner_run))
    if result.task_id != hierarchy.PLANNER_ID:
        parser.error(f"--planner-run trained {result.task_id}; the hierarchy plans with {hierarchy.PLANNER_ID}")
    tracking_policy = load_policy(args.tracking_run)
    config = hierarchy.HierarchyConfig(max_phases=args.phases, size=tuple(args.video_size), render_every=2)
    env = hierarchy.AlienGoHierarchyEnv(tracking_policy=tracking_policy, config=config)
    task, params = env.task, env.params
    policy = result.policy()
    rooms = outcomes.evaluation_rooms(task, params, args.episodes)
    controllers = high_level_controllers(task, params, policy)
    rows = {}
    bar = tqdm(total=len(args.controllers) * args.episodes, desc="episodes", file=sys.stderr, disable=args.no_progress)
    for name in args.controllers:
        rows[name] = []
        for x0 in rooms:
            rows[name].append(run_episode(env, controllers[name], x0))
            bar.update()
    bar.close()

    # the policy alone on the planner's own LIPM, the same rooms and phases (a perfect tracker)
    act = _policy_controls(task, params, policy)
    xs, us = outcomes.walk(task, params, rooms, lambda window, j: act(window), args.phases)
    model = outcomes.outcome(task, params, xs, us).summary()

    plots = Path(args.plots)
    plot_paths(task, params, rooms, rows, plots / "paths.png")
    best = max(rows, key=lambda name: sum(ep["success"] for ep in rows[name]))
    successes = [i for i, ep in enumerate(rows[best]) if ep["success"]]
    chosen = successes[0] if successes else int(np.argmax([ep["phases"] for ep in rows[best]]))
    video_env = hierarchy.AlienGoHierarchyEnv(
        tracking_policy=tracking_policy, config=config, render_mode="rgb_array_list"
    )
    replay = run_episode(video_env, controllers[best], rooms[chosen], record=True)
    video_env.close()
    video = hierarchy.write_video(
        plots / "episode.gif", replay["_frames"][::4], fps=video_env.metadata["render_fps"] // 4
    )

    report = {
        "what": "CactoAlienGo-v0: planner phases walked in MuJoCo by the CaT-PPO tracking policy",
        "command": " ".join(["python -m benchmarks.aliengo_hierarchy", *(argv if argv is not None else sys.argv[1:])]),
        "planner_run": args.planner_run,
        "planner_updates": int(result.progress.updates),
        "planner_wall_minutes": round(result.progress.wall_seconds / 60, 1),
        "tracking_run": args.tracking_run,
        "tracking_env_steps": tracking_policy.env_steps,
        "episodes": args.episodes,
        "phases": args.phases,
        "eval_seed": outcomes.EVAL_SEED,
        "tolerance_m": config.tolerance,
        "hierarchy": {name: summary(episodes) for name, episodes in rows.items()},
        "policy alone on the LIPM (perfect tracking)": model,
        "episodes_detail": {name: _strip(episodes) for name, episodes in rows.items()},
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
