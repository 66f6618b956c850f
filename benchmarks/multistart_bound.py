"""Multi-start TO without learning: on a task's Hard Region grid, the best of naive TO and K random-prefix
explorations of the naive warm start, scored against the task's reference optimum (no policy anywhere).

    python -m benchmarks.multistart_bound --task CactoDubinsCar-v0 [--counts 1 2 4 8] [--seed 0]

What the exploratory TO phases of ``to_explore`` (``cacto_algo.multistart``) can reach from the naive warm start
alone, per point the lowest-cost successful solve of 1 + K (``multistart.best_of``), every solve at the
evaluation's iLQR settings (``evaluate.default_config``: the calibrated naive budget). It is a provider a user could
run (multi-start TO needs no learning), at K + 1 solves a point where a learned warm start needs one: a row to
stand beside a trained policy's scores, with its cost in solves, not a row it must beat at one solve. The K
explorations of one seed are nested (K = 2 uses the first two of K = 8's per point). Writes
benchmarks/results/multistart_bound_<task>_cpu.json.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import cacto_envs
from cacto_algo import multistart
from cacto_algo.evaluate import default_config, hard_region_grid, load_reference
from cacto_algo.provenance import provenance
from cacto_algo.run import write_json
from cacto_algo.scores import score
from cacto_algo.trajopt import solve_batch

RESULTS = Path(__file__).parent / "results"


def multistart_scores(task_id: str, counts=(1, 2, 4, 8), seed: int = 0) -> dict:
    """Per K in ``counts``: the scores (R, G, mean cost) of the best of naive TO and K explorations on the grid."""
    counts = sorted({int(k) for k in counts})
    if not counts or counts[0] < 1:
        raise ValueError(f"counts must be positive ints, got {counts}")
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    reference = load_reference(task_id)
    if reference is None:
        raise ValueError(f"{task_id} has no reference optimum: R and G need one")
    grid = hard_region_grid(task, params)
    x0s = jnp.asarray(grid.x0s, jnp.float32)
    config = default_config(task)
    start = time.perf_counter()
    base = solve_batch(task, x0s, None, params=params, config=config)
    naive_us = jax.vmap(task.naive_controls, in_axes=(0, None))(x0s, params)
    low, high = task.control_bounds(params)
    k_max = counts[-1]
    us_exp = multistart.random_prefix_warm_starts(jax.random.PRNGKey(seed), naive_us, low, high, k_max)
    explored = solve_batch(task, jnp.repeat(x0s, k_max, axis=0), us_exp, params=params, config=config)
    seconds = time.perf_counter() - start
    n = x0s.shape[0]
    rows = {"naive TO": _row(score(np.asarray(base.cost), reference), np.asarray(base.success), 1)}
    for k in counts:
        take = (np.arange(n)[:, None] * k_max + np.arange(k)[None, :]).ravel()
        subset = jax.tree_util.tree_map(lambda a, rows=take: a[rows], explored)  # every field is batch-leading
        chosen, improved = multistart.best_of(base, subset, k)
        s = score(np.asarray(chosen.cost), reference)
        rows[f"best of 1 + {k}"] = _row(s, np.asarray(chosen.success), 1 + k, float(np.mean(improved)))
    return {
        "task": task_id,
        "points": int(n),
        "seed": seed,
        "max_iter": int(config.max_iter),
        "rows": rows,
        "solve_seconds_including_compilation": seconds,
    }


def _row(s, success: np.ndarray, solves: int, improved: float | None = None) -> dict:
    out = {
        "solves_per_point": solves,
        "best_basin_rate": s.best_basin_rate,
        "gap_closed": s.gap_closed,
        "mean_cost": s.mean_cost,
        "success_rate": float(np.mean(success)),
    }
    if improved is not None:
        out["explore_improved"] = improved
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="CactoDubinsCar-v0")
    parser.add_argument("--counts", type=int, nargs="+", default=[1, 2, 4, 8])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    result = multistart_scores(args.task, args.counts, args.seed)
    print(f"{args.task}: {result['points']} grid points, iLQR cap {result['max_iter']}")
    print(f"{'row':<16} {'solves':>6} {'R':>6} {'G':>7} {'mean J':>8}")
    for name, r in result["rows"].items():
        print(
            f"{name:<16} {r['solves_per_point']:>6} {r['best_basin_rate']:>6.3f} {r['gap_closed']:>7.3f} "
            f"{r['mean_cost']:>8.2f}"
        )
    out = args.out or RESULTS / f"multistart_bound_{args.task}_cpu.json"
    write_json(out, {"benchmark": "multistart_bound", **result, "provenance": provenance()})
    print(f"wrote {out}")
    return result


if __name__ == "__main__":
    main()
