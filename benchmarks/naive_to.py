"""TO from the naive (zero) warm start on each task's evaluation set: the baseline every warm start must beat.

    python -m benchmarks.naive_to [--tasks CactoDubinsCar-v0 ...] [--reacher-states 64]

Evaluation sets: the Hard Region grid for navigation tasks (cacto_algo.evaluate.hard_region_grid: 176 points,
infeasible ones skipped and counted), ``reacher_eval_states`` for CactoReacher-v0, 41 evenly spaced x0 in
[-2, 2] for CactoToy1D-v0, the 100 fixed evaluation rooms for the AlienGO planners
(``outcomes.evaluation_rooms``). iLQR runs with ``ILQRConfig.for_task`` (the calibrated naive budget) in float32.
Reported per task: success rate, mean cost of the zero-control rollout and of the TO solution, iterations, and
the fraction of problems whose cost did not move (a stall of the line search at the start, counted as
"converged" by the solver's criterion but worth knowing). Writes benchmarks/results/naive_to.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import cacto_envs
from cacto_algo.config import ILQRConfig
from cacto_algo.evaluate import hard_region_grid
from cacto_algo.provenance import provenance
from cacto_algo.trajopt import solve_batch
from cacto_envs import functional

RESULTS = Path(__file__).parent / "results"


def evaluation_set(task, params, reacher_states: int = 64) -> tuple[np.ndarray, int]:
    """The start states [K, n] of a task's evaluation set and how many grid points were skipped."""
    if task.navigation:
        grid = hard_region_grid(task, params)
        return grid.x0s, grid.n_skipped
    if task.id.startswith("CactoReacher"):
        from cacto_envs.tasks.reacher import reacher_eval_states

        return np.asarray(reacher_eval_states(task, params, reacher_states)), 0
    if getattr(task, "footstep_planner", False):
        from cacto_envs.tasks.aliengo.outcomes import evaluation_rooms

        return evaluation_rooms(task, params), 0
    if task.id.startswith("CactoToy1D"):
        x = np.linspace(-2.0, 2.0, 41)
        return np.stack([x, np.zeros_like(x)], axis=1).astype(np.float32), 0
    keys = jax.random.split(jax.random.PRNGKey(0), reacher_states)
    return np.asarray(jax.vmap(lambda k: task.sample_initial_state(k, params))(keys)), 0


def evaluate_naive(task_id: str, reacher_states: int = 64) -> dict:
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    x0s, skipped = evaluation_set(task, params, reacher_states)
    x0s = jnp.asarray(x0s, jnp.float32)
    zero = jax.vmap(lambda x0: task.naive_controls(x0, params))(x0s)  # the naive warm start
    cost0 = np.asarray(jax.vmap(lambda x0, us: functional.objective(task, params, x0, us))(x0s, zero))
    config = ILQRConfig.for_task(task_id)
    start = time.perf_counter()
    sol = jax.block_until_ready(solve_batch(task, x0s, params=params, config=config))
    seconds = time.perf_counter() - start
    cost = np.asarray(sol.cost)
    unchanged = np.abs(cost - cost0) <= 1e-6 * np.maximum(1.0, np.abs(cost0))
    return {
        "task": task_id,
        "problems": int(x0s.shape[0]),
        "skipped": skipped,
        "max_iter": config.max_iter,
        "success_rate": float(np.mean(np.asarray(sol.success))),
        "converged_rate": float(np.mean(np.asarray(sol.converged))),
        "mean_cost_zero_rollout": float(cost0.mean()),
        "mean_cost_to": float(cost.mean()),
        "median_iterations": float(np.median(np.asarray(sol.iterations))),
        "p99_iterations": float(np.percentile(np.asarray(sol.iterations), 99)),
        "cost_unchanged_fraction": float(unchanged.mean()),
        "seconds_including_compilation": seconds,
    }


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="*", default=[])
    parser.add_argument("--reacher-states", type=int, default=64)
    parser.add_argument("--out", type=Path, default=RESULTS / "naive_to.json")
    args = parser.parse_args(argv)
    task_ids = args.tasks or [t for t in cacto_envs.list_tasks() if t.startswith("Cacto")]
    rows = []
    print(
        f"{'task':<26} {'N':>4} {'skip':>4} {'success':>8} {'J zero u':>9} {'J TO':>8} {'it p50':>6} "
        f"{'it p99':>6} {'stuck':>6} {'s':>6}"
    )
    for task_id in task_ids:
        r = evaluate_naive(task_id, args.reacher_states)
        rows.append(r)
        print(
            f"{task_id:<26} {r['problems']:>4} {r['skipped']:>4} {r['success_rate']:>8.1%} "
            f"{r['mean_cost_zero_rollout']:>9.2f} {r['mean_cost_to']:>8.2f} {r['median_iterations']:>6.0f} "
            f"{r['p99_iterations']:>6.0f} {r['cost_unchanged_fraction']:>6.1%} "
            f"{r['seconds_including_compilation']:>6.1f}",
            flush=True,
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if args.tasks and args.out.exists():  # a partial rerun keeps the other tasks' rows
        fresh = {r["task"] for r in rows}
        old = json.loads(args.out.read_text())["rows"]
        rows = sorted([r for r in old if r["task"] not in fresh] + rows, key=lambda r: r["task"])
    args.out.write_text(json.dumps({"benchmark": "naive_to", "rows": rows, "provenance": provenance()}, indent=2))
    print(f"wrote {args.out}")
    return rows


if __name__ == "__main__":
    main()
