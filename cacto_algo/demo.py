"""``cacto demo``: roll out every task and solve TO from the naive warm start (no learning involved).

cacto demo [--out out/demo]     # roll out every task with zero and random controls, print the mean TO
                                # objective, draw the trajectories; then iLQR from the naive warm start on
                                # CactoPointMass-v0's Hard Region grid (the baseline a learned warm start beats)
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import time
from pathlib import Path

import numpy as np


def _sampler(task, params):
    """key -> a start state of ``task`` (bound here, not in a loop body)."""
    return lambda key: task.sample_initial_state(key, params)


def cmd_demo(args: argparse.Namespace) -> int:
    """Roll out each task with zero and with random controls from the same sampled starts (the JAX hooks,
    vmapped), print the mean TO objective of each, and draw the trajectories in one figure."""
    import jax
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from tqdm import tqdm

    import cacto_envs
    from cacto_envs import functional, render

    task_ids = args.tasks or [t for t in cacto_envs.list_tasks() if t.startswith("Cacto")]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cols = min(3, len(task_ids))
    rows = math.ceil(len(task_ids) / cols)
    fig = Figure(figsize=(5 * cols, 5 * rows), dpi=80)
    FigureCanvasAgg(fig)
    summary = {}
    key = jax.random.PRNGKey(args.seed)
    for i, task_id in enumerate(tqdm(task_ids, desc="tasks", file=sys.stderr)):
        task = cacto_envs.make_task(task_id)
        params = task.default_params()
        key, k_start, k_u = jax.random.split(key, 3)
        x0s = jax.vmap(_sampler(task, params))(jax.random.split(k_start, args.starts))
        low, high = task.control_bounds(params)
        zero = jax.vmap(task.naive_controls, in_axes=(0, None))(x0s, params)  # the naive warm start
        rand = jax.random.uniform(k_u, zero.shape, minval=low, maxval=high)
        start = time.perf_counter()
        rollouts = jax.jit(jax.vmap(functools.partial(functional.rollout, task, params)))
        costs = jax.jit(jax.vmap(functools.partial(functional.objective, task, params)))
        xs_zero = np.asarray(rollouts(x0s, zero))
        j_zero, j_rand = np.asarray(costs(x0s, zero)), np.asarray(costs(x0s, rand))
        summary[task_id] = {
            "starts": args.starts,
            "mean_cost_zero_controls": float(j_zero.mean()),
            "mean_cost_random_controls": float(j_rand.mean()),
            "seconds": time.perf_counter() - start,
        }
        ax = fig.add_subplot(rows, cols, i + 1)
        if task.navigation:
            render.draw_navigation_field(ax, params.cost)
            ax.set_aspect("equal")
            ax.set_xlim(-20, 20)
            ax.set_ylim(-20, 20)
        for xs in xs_zero:
            render.draw_trajectory(ax, task, params, xs, linewidth=0.8)
        ax.set_title(f"{task_id}\nzero controls: mean cost {j_zero.mean():.2f}")
    fig.tight_layout()
    picture = out / "demo.png"
    fig.savefig(picture)
    print(f"{'task':<28} {'cost (zero u)':>14} {'cost (random u)':>16}")
    for task_id, row in summary.items():
        print(f"{task_id:<28} {row['mean_cost_zero_controls']:>14.3f} {row['mean_cost_random_controls']:>16.3f}")
    if args.to_task:
        summary["trajopt"] = demo_trajopt(args.to_task, out)
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    print(f"wrote {picture} and {out / 'demo.json'}")
    return 0


def demo_trajopt(task_id: str, out: Path) -> dict:
    """iLQR from the naive (zero) warm start on the Hard Region grid: the baseline every learned warm start
    must beat. Prints the protocol's metric (mean TO cost over the feasible grid) and draws the solutions."""
    import jax
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    import cacto_envs
    from cacto_algo import trajopt
    from cacto_algo.evaluate import hard_region_grid
    from cacto_envs import render

    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    grid = hard_region_grid(task, params)
    print(
        f"iLQR on {task_id}: {grid.x0s.shape[0]} feasible Hard Region start states "
        f"({grid.n_skipped} skipped), naive warm start ...",
        flush=True,
    )
    start = time.perf_counter()
    sol = jax.block_until_ready(trajopt.solve_batch(task, grid.x0s, params=params))
    seconds = time.perf_counter() - start
    cost, success = np.asarray(sol.cost), np.asarray(sol.success)
    result = {
        "task": task_id,
        "problems": int(cost.size),
        "skipped": grid.n_skipped,
        "mean_to_cost": float(cost.mean()),
        "success_rate": float(success.mean()),
        "median_iterations": float(np.median(np.asarray(sol.iterations))),
        "seconds_including_compilation": seconds,
    }
    print(
        f"  mean TO cost {result['mean_to_cost']:.3f}, success {result['success_rate']:.0%}, "
        f"median iterations {result['median_iterations']:.0f}, {seconds:.1f} s (compilation included)"
    )
    fig = Figure(figsize=(6, 6), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    if task.navigation:
        render.draw_navigation_field(ax, params.cost)
        ax.set_aspect("equal")
        ax.set_xlim(-20, 20)
        ax.set_ylim(-20, 20)
    for xs in np.asarray(sol.xs):
        render.draw_trajectory(ax, task, params, xs, linewidth=0.7)
    ax.set_title(f"{task_id}: iLQR from zero warm starts, Hard Region grid\nmean TO cost {cost.mean():.2f}")
    fig.tight_layout()
    path = out / f"trajopt_{task_id}.png"
    fig.savefig(path)
    print(f"  wrote {path}")
    return result
