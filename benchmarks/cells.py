"""What the training benchmarks share: a cell (one ``cacto_algo.train`` run) in a fresh process, stored once.

A benchmark is a grid of cells (task, algo, seed, budget). Each cell runs in a fresh subprocess (it pays its own
compilation, as a user's run does; in one process a later cell would reuse the programs an earlier one
compiled) and stores its result as JSON in the benchmark's cell directory; a stored cell is never run again, so
an interrupted benchmark resumes where it stopped. The curve of a cell is one row per evaluated iteration.
:func:`run_grid` runs a benchmark's grid, seeds outermost, and rewrites its result file after every cell.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from cacto_algo.provenance import provenance

REPO = Path(__file__).resolve().parent.parent


def eval_curve(metrics: list) -> list[dict]:
    """One row per evaluated iteration of a run's metrics: budgets spent so far and the policy's scores."""
    rows = []
    for m in metrics:
        if "eval" not in m:
            continue
        p = m["eval"]["policy"]
        rows.append(
            {
                "iteration": m["iteration"],
                "updates": m["updates"],
                "to_problems": m["to_problems"],
                "wall_seconds": m["wall_seconds"],
                "mean_cost": p["mean_cost"],
                "best_basin_rate": p["best_basin_rate"],
                "gap_closed": p["gap_closed"],
                "policy_alone_cost": p.get("policy_alone_cost"),
                "to_success_rate": m["to_success_rate"],
                "to_batch": m.get("to_batch"),
            }
        )
    return rows


def write_json(path: Path, obj) -> None:
    """Write JSON atomically (a temporary file, then a rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(obj, indent=1, allow_nan=True))
    os.replace(tmp, path)


def pinned_env(n_cores: int) -> dict:
    """The environment of a process pinned to ``n_cores`` cores: its BLAS / OpenMP thread pools sized to match
    (torch reads OMP_NUM_THREADS; XLA sizes its pool from the CPU affinity itself)."""
    n = str(n_cores)
    return {**os.environ, "OMP_NUM_THREADS": n, "MKL_NUM_THREADS": n, "OPENBLAS_NUM_THREADS": n}


def run_isolated(path: Path, module: str, argv: list[str], cores: tuple[int, ...] | None = None) -> dict:
    """The stored cell at ``path``, after running ``python -m module *argv`` (which writes it) if it is missing.

    ``cores``: pin the subprocess to these CPU cores (Linux ``sched_setaffinity``; ignored where it is missing).
    """
    if not path.is_file():
        env, pin = None, None
        if cores and hasattr(os, "sched_setaffinity"):
            env = pinned_env(len(cores))

            def pin():
                os.sched_setaffinity(0, cores)

        subprocess.run([sys.executable, "-m", module, *argv], check=True, cwd=REPO, env=env, preexec_fn=pin)
    return json.loads(path.read_text())


def run_grid(
    path: Path,
    benchmark: str,
    grid: tuple[Sequence[str], Sequence[str], int],
    run: Callable[[str, str, int], dict],
    fields: Callable[[list[dict]], dict],
    plot: Callable[[list[dict], dict, Path], None],
    note: Callable[[dict], str],
    stored: Callable[[str, str, int], Path] | None = None,
) -> dict:
    """Run a benchmark's cells, seeds outermost (a partial benchmark covers every task and algo).

    After each cell: a progress line (the cell's final R, G and mean TO cost, then ``note(cell)``), then the
    benchmark's result ``{"benchmark", **fields(cells done), "cells", "provenance"}`` (the provenance with the
    load average) written to ``path`` and plotted.

    Args:
      path: the benchmark's result file (JSON); the plot goes next to it, as ``.png``.
      benchmark: the benchmark's name.
      grid: (tasks, algos, seeds): the cells, seeds 0 .. seeds - 1.
      run: (task, algo, seed) -> the cell (its stored result, or run now, e.g. with :func:`run_isolated`); a
        dict with at least "final" (the last curve row or None).
      fields: the cells done so far -> the benchmark's own fields of the result.
      plot: ``plot(cells done, result, png path)``.
      note: a cell -> the end of its progress line.
      stored: when given, (task, algo, seed) -> the path of the cell's stored result, and only the cells stored
        there are taken (none is run).

    Returns:
      The last result written ({} when no cell was taken).
    """
    tasks, algos, seeds = grid
    done, out = [], {}
    for seed in range(seeds):
        for task_id in tasks:
            for algo in algos:
                if stored is not None and not stored(task_id, algo, seed).is_file():
                    continue
                cell = run(task_id, algo, seed)
                f = cell["final"] or {}
                scores = f"R {f.get('best_basin_rate')}, G {f.get('gap_closed')}, cost {f.get('mean_cost')}"
                print(f"{task_id} {algo} seed {seed}: {scores}, {note(cell)}", flush=True)
                done.append(cell)
                out = {"benchmark": benchmark, **fields(done), "cells": done}
                out["provenance"] = {**provenance(), "load_average_end": os.getloadavg()}
                write_json(path, out)
                plot(done, out, path.with_suffix(".png"))
    return out


def available_cores() -> list[int]:
    """The CPU cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))


__all__ = ["eval_curve", "write_json", "run_isolated", "run_grid", "pinned_env", "available_cores", "REPO"]
