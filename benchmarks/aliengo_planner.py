"""The AlienGO step planner, trained by CACTO-BIC, against naive TO on a fixed set of evaluation rooms.

    cacto train CactoAlienGoPlanner-v0 --minutes 30 --out runs/aliengo-v0      # train (or any run directory)
    python -m benchmarks.aliengo_planner --run runs/aliengo-v0 [--rooms 100] [--walk-phases 80]

What it measures, on ``--rooms`` rooms drawn once from the task's start distribution (seed 1000, never a training
seed's draw; ``--eval-seed`` draws another set):
  * plans (the task's 10-phase window): the TO cost from the naive warm start (standing still) and from the
    policy's rollout, both with the same iLQR budget (the naive p99), and the policy's own rollout cost; with
    their outcomes (cacto_envs.tasks.aliengo.outcomes: collisions along the CoM path, the target reached);
  * walks (receding horizon, as the hierarchy plans, ``--walk-phases`` phases): the policy alone, TO from the
    naive warm start re-solved at every phase (MPC), and TO warm-started by the policy at every phase; each
    scored by the share of rooms where the CoM reaches the target (0.15 m) before touching the obstacle or a
    wall, without falling; and which walkers succeed in which rooms (``walk_overlap``: the share of rooms any
    walker succeeds in, the rooms only one does, "A without B" counts, the per-room successes);
  * the training curve of the run (metrics.jsonl): the evaluation cost against wall time, and the time to a
    converged policy: the first evaluation whose policy-alone cost is within 5% of the way from the naive TO
    cost to the run's best policy-alone cost.

The measurements are the library's (cacto_algo.aliengo: planner_eval.plans, walks.planner_walks,
planner_eval.training_curve); this script parses, calls them, and writes the results and the plots.
Writes benchmarks/results/aliengo_planner_cpu.json and benchmarks/results/plots/aliengo_planner/ (plans.png,
walks.png, training.png, walk.gif: the successful walk that starts farthest from the target, of the walker with
the highest success rate).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax
import numpy as np

import cacto_envs
from cacto_algo import training
from cacto_algo.aliengo.planner_eval import plans, training_curve
from cacto_algo.aliengo.walks import planner_walks
from cacto_envs.tasks.aliengo import outcomes

RESULTS = Path(__file__).resolve().parent / "results"


def _plots(task, params, plan_rows, walk_rows, curve, out: Path, n_rooms: int = 6) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from cacto_envs import planner_render

    out.mkdir(parents=True, exist_ok=True)
    naive_xs, naive_us = plan_rows["naive TO"]["_trajectories"]
    warm_xs, warm_us = plan_rows["policy-warm-started TO"]["_trajectories"]
    naive_cost, warm_cost = plan_rows["naive TO"]["_costs"], plan_rows["policy-warm-started TO"]["_costs"]
    # half the panels: the rooms where the policy's warm start gains most; the other half: the first rooms
    best = [int(i) for i in np.argsort(warm_cost - naive_cost)[: n_rooms // 2]]
    rooms = best + [i for i in range(len(naive_cost)) if i not in best][: n_rooms - len(best)]
    fig = Figure(figsize=(4 * n_rooms // 2, 8))
    FigureCanvasAgg(fig)
    for j, i in enumerate(rooms):
        ax = fig.add_subplot(2, n_rooms // 2, j + 1)
        planner_render.draw_scene(
            ax,
            task,
            params,
            [(naive_xs[i], naive_us[i], "tab:red", "naive TO"), (warm_xs[i], warm_us[i], "tab:blue", "policy + TO")],
            title=f"room {i}: TO cost naive {naive_cost[i]:.1f} / policy-warm-started {warm_cost[i]:.1f}",
        )
        if j == 0:
            ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"{task.id}: 10-phase plans, naive TO (red) vs policy-warm-started TO (blue)")
    fig.tight_layout()
    fig.savefig(out / "plans.png", dpi=80)

    fig = Figure(figsize=(4 * n_rooms // 2, 8))
    FigureCanvasAgg(fig)
    colors = {"policy alone": "tab:green", "naive TO (MPC)": "tab:red", "policy-warm-started TO (MPC)": "tab:blue"}
    for j in range(n_rooms):
        ax = fig.add_subplot(2, n_rooms // 2, j + 1)
        scenes = [
            (walk_rows[k]["_trajectories"][0][j], walk_rows[k]["_trajectories"][1][j], c, k) for k, c in colors.items()
        ]
        planner_render.draw_scene(ax, task, params, scenes, title=f"room {j}")
        if j == 0:
            ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"{task.id}: receding-horizon walks")
    fig.tight_layout()
    fig.savefig(out / "walks.png", dpi=80)

    if curve and curve["wall_seconds"]:
        fig = Figure(figsize=(7, 4))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        ax.plot(curve["wall_seconds"], curve["policy_alone_cost"], marker="o", label="policy alone")
        ax.plot(curve["wall_seconds"], curve["policy_to_cost"], marker="o", label="policy-warm-started TO")
        ax.axhline(curve["naive_to_cost"], color="tab:red", linestyle="--", label="naive TO")
        if curve["seconds_to_converged_policy"] is not None:
            ax.axvline(curve["seconds_to_converged_policy"], color="0.5", linestyle=":", label="converged")
        ax.set_xlabel("wall time [s] (this CPU, 1 core)")
        ax.set_ylabel("mean cost on the run's evaluation set")
        ax.set_yscale("symlog")
        ax.legend(fontsize=8)
        ax.set_title(f"{task.id}: CACTO-BIC training")
        fig.tight_layout()
        fig.savefig(out / "training.png", dpi=80)

    # the animation of one walk: of the walker with the highest success rate, the successful walk that starts
    # farthest from the target
    best = max(walk_rows, key=lambda k: walk_rows[k]["success_rate"])
    xs, us = walk_rows[best]["_trajectories"]
    o = outcomes.outcome(task, params, xs, us)
    start_distance = np.linalg.norm(xs[:, 0, 4:6] - np.asarray(params.target), axis=-1)
    i = int(np.argmax(np.where(o.success, start_distance, -1.0))) if o.success.any() else 0
    last = int(o.phases_to_target[i]) + 2 if o.success[i] else xs.shape[1]
    frames = planner_render.animation_frames(task, params, xs[i, :last], us[i, : last - 1], frames_per_phase=4)
    planner_render.write_animation(out / "walk.gif", frames, fps=12)
    print(f"walk.gif: {best}, room {i}, {last - 1} phases", file=sys.stderr)


def _strip(rows: dict) -> dict:
    """The rows without their arrays, a non-finite number (a plan that fell) as null."""

    def clean(v):
        return None if isinstance(v, float) and not np.isfinite(v) else v

    return {k: {kk: clean(vv) for kk, vv in v.items() if not kk.startswith("_")} for k, v in rows.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", required=True, help="a CACTO run directory (cacto train ... --out DIR)")
    parser.add_argument("--rooms", type=int, default=outcomes.EVAL_ROOMS)
    parser.add_argument("--walk-phases", type=int, default=80)
    parser.add_argument(
        "--eval-seed",
        type=int,
        default=outcomes.EVAL_SEED,
        help=f"the rooms' seed (default {outcomes.EVAL_SEED}, the evaluation set; another seed gives a second set, "
        "e.g. to choose between checkpoints without looking at the evaluation rooms)",
    )
    parser.add_argument("--out", default=str(RESULTS / "aliengo_planner_cpu.json"))
    parser.add_argument("--plots", default=str(RESULTS / "plots" / "aliengo_planner"))
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.rooms < 1 or args.walk_phases < 1:
        parser.error("--rooms and --walk-phases must be positive")
    run_dir = Path(args.run)
    result = training.load_run(run_dir)
    task = cacto_envs.make_task(result.task_id)
    params = task.default_params()
    policy = result.policy()
    x0s = outcomes.evaluation_rooms(task, params, args.rooms, seed=args.eval_seed)
    start = time.perf_counter()
    plan_rows = plans(task, params, policy, x0s)
    walk_rows = planner_walks(task, params, policy, x0s, args.walk_phases, progress=not args.no_progress)
    curve = training_curve(run_dir)
    _plots(task, params, plan_rows, walk_rows, curve, Path(args.plots))
    report = {
        "task": task.id,
        "run": str(run_dir),
        "algo": result.config.algo,
        "rooms": args.rooms,
        "eval_seed": args.eval_seed,
        "walk_phases": args.walk_phases,
        "tolerance_m": outcomes.TOLERANCE,
        "plans": _strip(plan_rows),
        "walks": _strip(walk_rows),
        "walk_overlap": outcomes.overlap({k: v["_success"] for k, v in walk_rows.items()}),
        "training": curve,
        "seconds": time.perf_counter() - start,
        "machine": {"platform": platform.platform(), "processor": platform.processor(), "devices": str(jax.devices())},
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=2) + "\n")
    print(
        json.dumps(
            {
                "plans": report["plans"],
                "walks": report["walks"],
                "walk_overlap": {k: v for k, v in report["walk_overlap"].items() if k != "per_room"},
                "training": {k: curve[k] for k in ("seconds_to_converged_policy", "total_seconds", "total_updates")},
            },
            indent=2,
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
