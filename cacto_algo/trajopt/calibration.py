"""Iteration-budget calibration of the batched iLQR (CACTO-BIC section IV-A).

A batched solve runs every problem for the same number of iterations, so the budget ``max_iter`` matters: too
low and problems stop unconverged, too high and the batch wastes time. The paper's recipe: solve a large set of
start states from the naive (zero) warm start with a high cap (1000), record the iterations each needed to
converge, and use the 99th percentile for the first CACTO iteration (naive warm starts) and the 50th percentile
later (actor warm starts, which start closer to a minimum).

    python -m cacto_algo.trajopt.calibration --task CactoPointMass-v0 [--starts 256] [--write]
    python -m cacto_algo.trajopt.calibration --all --write

``--write`` stores the result in ``cacto_algo/trajopt_defaults.py`` (a generated data module that
``ILQRConfig.for_task`` reads); the file is rewritten atomically.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from cacto_algo import trajopt_defaults
from cacto_algo.config import ILQRConfig
from cacto_algo.trajopt.ilqr import solve_batch
from cacto_algo.trajopt_defaults import IterationBudget
from cacto_envs.task import Params, Task

DEFAULT_CAP = 1000


@dataclasses.dataclass(frozen=True)
class Calibration:
    """The outcome of one calibration run.

    Attributes:
      budget: the table row (p99 -> naive, p50 -> actor, rounded up; at least 1).
      iterations: iterations each problem ran [N]; a problem that hit the cap counts as the cap.
      converged: whether each stopped on its own before the cap [N].
      seconds: wall time of the solve (compilation included).
    """

    budget: IterationBudget
    iterations: np.ndarray
    converged: np.ndarray
    seconds: float


def calibrate(
    task: Task,
    params: Params | None = None,
    n_starts: int = 256,
    cap: int = DEFAULT_CAP,
    seed: int = 0,
    config: ILQRConfig | None = None,
) -> Calibration:
    """Solve ``n_starts`` problems from ``task.sample_initial_state`` with the naive warm start and cap ``cap``.

    Args:
      task: any registered task.
      params: its parameters (default ``task.default_params()``).
      n_starts: how many start states (drawn with ``seed``).
      cap: the iteration cap of the calibration solve.
      seed: PRNG seed of the start states.
      config: base solver settings (its ``max_iter`` is replaced by ``cap``); default ``ILQRConfig()``.

    Returns:
      A Calibration. Unconverged problems count as ``cap`` in the percentiles, so a task where more than 1% of
      the problems do not converge within the cap gets the cap as its naive budget.
    """
    if n_starts < 1 or cap < 1:
        raise ValueError(f"n_starts and cap must be positive, got {n_starts} and {cap}")
    params = task.default_params() if params is None else params
    config = dataclasses.replace(config or ILQRConfig(), max_iter=cap)
    keys = jax.random.split(jax.random.PRNGKey(seed), n_starts)
    x0s = jax.vmap(lambda k: task.sample_initial_state(k, params))(keys)
    start = time.perf_counter()
    sol = jax.block_until_ready(solve_batch(task, x0s, params=params, config=config))
    seconds = time.perf_counter() - start
    converged = np.asarray(sol.converged, dtype=bool)
    iterations = np.where(converged, np.asarray(sol.iterations), cap).astype(int)
    budget = IterationBudget(
        naive=max(1, int(np.ceil(np.percentile(iterations, 99)))),
        actor=max(1, int(np.ceil(np.percentile(iterations, 50)))),
        n_starts=int(n_starts),
        dtype=str(x0s.dtype),
        converged_fraction=float(converged.mean()),
    )
    return Calibration(budget=budget, iterations=iterations, converged=converged, seconds=seconds)


def _render_table(table: dict[str, IterationBudget]) -> str:
    """The source of trajopt_defaults.py with ``table`` as its data."""
    source = Path(trajopt_defaults.__file__).read_text()
    head = source[: source.index("ILQR_ITERATION_BUDGETS")]
    rows = "".join(
        f"    {task_id!r}: IterationBudget(naive={b.naive}, actor={b.actor}, n_starts={b.n_starts}, "
        f"dtype={b.dtype!r}, converged_fraction={b.converged_fraction:.4f}),\n"
        for task_id, b in sorted(table.items())
    )
    return head + "ILQR_ITERATION_BUDGETS: dict[str, IterationBudget] = {\n" + rows + "}\n"


def write_budgets(updates: dict[str, IterationBudget], path: Path | None = None) -> Path:
    """Merge ``updates`` into the table of trajopt_defaults.py and rewrite the file atomically."""
    path = Path(trajopt_defaults.__file__) if path is None else path
    table = {**trajopt_defaults.ILQR_ITERATION_BUDGETS, **updates}
    text = _render_table(table)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".trajopt_defaults.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)
    trajopt_defaults.ILQR_ITERATION_BUDGETS.clear()
    trajopt_defaults.ILQR_ITERATION_BUDGETS.update(table)
    return path


def main(argv: list[str] | None = None) -> int:
    import cacto_envs

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--task", action="append", help="task id (repeatable)")
    which.add_argument("--all", action="store_true", help="every built-in Cacto* task")
    parser.add_argument("--starts", type=int, default=256)
    parser.add_argument("--cap", type=int, default=DEFAULT_CAP)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--write", action="store_true", help="store the budgets in cacto_algo/trajopt_defaults.py")
    args = parser.parse_args(argv)
    task_ids = [t for t in cacto_envs.list_tasks() if t.startswith("Cacto")] if args.all else args.task
    updates = {}
    print(f"{'task':<28} {'naive (p99)':>11} {'actor (p50)':>11} {'converged':>10} {'starts':>7} {'seconds':>8}")
    for task_id in task_ids:
        result = calibrate(cacto_envs.make_task(task_id), n_starts=args.starts, cap=args.cap, seed=args.seed)
        b = result.budget
        print(
            f"{task_id:<28} {b.naive:>11} {b.actor:>11} {b.converged_fraction:>10.1%} {b.n_starts:>7} "
            f"{result.seconds:>8.1f}",
            flush=True,
        )
        updates[task_id] = b
    if args.write:
        print(f"wrote {write_budgets(updates)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
