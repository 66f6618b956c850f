"""The ``cacto`` command line: ``cacto list``, ``cacto demo``.

    cacto list                      # the registered tasks and their sizes
    cacto demo [--out out/demo]     # roll out every task from sampled starts, print costs, save a picture
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np


def _cmd_list(args: argparse.Namespace) -> int:
    import cacto_envs

    print(f"{'id':<28} {'n':>3} {'m':>3} {'T':>5} {'dt':>6}")
    for task_id in cacto_envs.list_tasks():
        t = cacto_envs.make_task(task_id)
        print(f"{task_id:<28} {t.state_dim:>3} {t.control_dim:>3} {t.horizon:>5} {t.dt:>6.3f}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    """Roll out each task with zero and with random controls from the same sampled starts (the JAX hooks,
    vmapped), print the mean TO objective of each, and draw the trajectories in one figure."""
    import jax
    import jax.numpy as jnp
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
        x0s = jax.vmap(lambda k: task.sample_initial_state(k, params))(jax.random.split(k_start, args.starts))
        low, high = task.control_bounds(params)
        zero = jnp.zeros((args.starts, task.horizon, task.control_dim))
        rand = jax.random.uniform(k_u, zero.shape, minval=low, maxval=high)
        start = time.perf_counter()
        rollouts = jax.jit(jax.vmap(lambda x0, us: functional.rollout(task, params, x0, us)))
        costs = jax.jit(jax.vmap(lambda x0, us: functional.objective(task, params, x0, us)))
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
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    print(f"{'task':<28} {'cost (zero u)':>14} {'cost (random u)':>16}")
    for task_id, row in summary.items():
        print(f"{task_id:<28} {row['mean_cost_zero_controls']:>14.3f} {row['mean_cost_random_controls']:>16.3f}")
    print(f"wrote {picture} and {out / 'demo.json'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cacto", description="Trajectory-optimization-guided RL (CACTO-BIC).")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the registered tasks").set_defaults(func=_cmd_list)
    demo = sub.add_parser("demo", help="roll out every task and save a picture")
    demo.add_argument("--out", default="out/demo")
    demo.add_argument("--tasks", nargs="*", help="task ids (default: every built-in Cacto* task)")
    demo.add_argument("--starts", type=int, default=16)
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(func=_cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
