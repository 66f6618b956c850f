"""The reference optimum of the evaluation grid: the best TO cost that many diverse warm starts reach, per point.

    python -m benchmarks.reference_optimum [--tasks CactoPointMass-v0 ...] [--in-process] [--plot-only]
    python -m benchmarks.reference_optimum --rows-only [--tasks ...]   # only the constant rows, into the entries

The search itself (the warm-start families, the padded batched solves, the neighbour rounds, the per-family
scores, the atomic merge) is library code: ``cacto_algo.reference`` (its families in
``cacto_algo.warm_start_families``). This script runs it per task and writes the results. ``--rows-only`` keeps
each task's searched entry and only (re)computes its two rows of the held constant actions, "best constant" and the
oracle "best constant per point" (``cacto_algo.reference.update_constant_rows``: the 32 constants, 52 for the
manipulator, solved at the rows' budget on the grid, a minute or a few per task on one core).

Writes cacto_algo/data/reference_optimum.json (package data, ``evaluate.reference_path()``; merged per task:
``--tasks`` updates only those entries, atomically) and benchmarks/results/reference_optimum.png (per task: the grid
coloured by J_best and by J_naive - J_best; next to the JSON when ``--out`` names another file; the manipulator's
grid is in end-effector space, so it shares the axes). By default every
task runs in its own process (compiled programs of several tasks in one process exhaust LLVM's memory mappings,
see benchmarks/trajopt.py).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from cacto_algo.evaluate import reference_path
from cacto_algo.reference import merge_task, search_task, update_constant_rows

RESULTS = Path(__file__).parent / "results"
OUT_JSON = reference_path()
OUT_PNG = RESULTS / "reference_optimum.png"
DEFAULT_TASKS = ("CactoPointMass-v0", "CactoSingleIntegrator-v0", "CactoDubinsCar-v0", "CactoManipulator-v0")


def plot(path: Path = OUT_JSON, out: Path = OUT_PNG) -> None:
    """Per task: the grid coloured by J_best and by J_naive - J_best (obstacle outlines drawn)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse

    from cacto_envs import costs

    tasks = json.loads(path.read_text())["tasks"]
    fig, axes = plt.subplots(len(tasks), 2, figsize=(11, 3.6 * len(tasks)), squeeze=False)
    for row, (task_id, e) in zip(axes, tasks.items(), strict=True):
        p, best, naive = np.asarray(e["points"]), np.asarray(e["best"]), np.asarray(e["rows"]["naive"]["cost"])
        for ax, values, title, cmap in (
            (row[0], best, "best known TO cost $J_{best}$", "viridis"),
            (row[1], naive - best, "$J_{naive} - J_{best}$", "magma"),
        ):
            sc = ax.scatter(p[:, 0], p[:, 1], c=values, cmap=cmap, marker="s", s=110)
            fig.colorbar(sc, ax=ax)
            for c, a in zip(costs.PAPER_OBSTACLE_CENTERS, costs.PAPER_OBSTACLE_AXES, strict=True):
                ax.add_patch(Ellipse(c, a[0], a[1], fill=False, color="0.4"))
            ax.set_xlim(-1, 16)
            ax.set_ylim(-6, 6)
            ax.set_aspect("equal")
            rows = e["rows"]
            sub = ", ".join(
                f"{n}{' (oracle)' if rows[n].get('oracle') else ''}: R {rows[n]['best_basin_rate']:.2f} "
                f"G {rows[n]['gap_closed']:.2f}"
                for n in ("constant push", "side push", "best constant", "best constant per point")
                if n in rows
            )
            sub = sub.replace(", best constant:", ",\nbest constant:", 1)
            ax.set_title(f"{task_id}: {title}\n{sub}", fontsize=9)
    fig.tight_layout()
    tmp = out.with_name(out.stem + f".tmp{os.getpid()}" + out.suffix)
    fig.savefig(tmp, dpi=90)
    os.replace(tmp, out)
    print(f"wrote {out}")


def _summary(task_id: str, e: dict) -> str:
    rows = " | ".join(
        f"{n}: mean {r['mean_cost']:.2f} R {r['best_basin_rate']:.2f} G {r['gap_closed']:.2f}"
        for n, r in e["rows"].items()
    )
    return f"{task_id}: best mean {e['mean_best']:.2f}, {e['problems_total']} problems, {e['seconds']:.0f} s | {rows}"


def _rows_summary(task_id: str, out: dict) -> str:
    rows = " | ".join(
        f"{n}: mean {r['mean_cost']:.2f} R {r['best_basin_rate']:.2f} G {r['gap_closed']:.2f}"
        for n, r in out["rows"].items()
    )
    held = out["constant_rows"]
    return (
        f"{task_id}: constant rows at max_iter {held['max_iter']}, {held['problems']} problems, "
        f"{held['seconds']:.0f} s, below the stored best at {held['beats_best']} points | {rows}"
    )


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="*", default=list(DEFAULT_TASKS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--in-process", action="store_true", help="run the tasks in this process")
    parser.add_argument("--plot-only", action="store_true", help="only redraw the PNG from the JSON")
    parser.add_argument("--rows-only", action="store_true", help="only the constant rows of each task's searched entry")
    parser.add_argument("--no-plot", action="store_true", help="do not redraw the PNG")
    parser.add_argument("--out", type=Path, default=OUT_JSON)
    args = parser.parse_args(argv)
    if not args.plot_only:
        for task_id in args.tasks:
            if (args.in_process or len(args.tasks) == 1) and args.rows_only:
                print(_rows_summary(task_id, update_constant_rows(task_id, args.out)), flush=True)
            elif args.in_process or len(args.tasks) == 1:
                entry = search_task(task_id, args.seed)
                merge_task(task_id, entry, args.out)
                print(_summary(task_id, entry), flush=True)
            else:
                cmd = [sys.executable, "-m", "benchmarks.reference_optimum", "--tasks", task_id]
                cmd += ["--seed", str(args.seed), "--out", str(args.out), "--no-plot"]
                cmd += ["--rows-only"] if args.rows_only else []
                subprocess.run(cmd, check=True, cwd=Path(__file__).resolve().parent.parent)
    data = json.loads(args.out.read_text())
    if not args.no_plot:
        plot(args.out, OUT_PNG if args.out.resolve() == OUT_JSON.resolve() else args.out.with_suffix(".png"))
    return data


if __name__ == "__main__":
    main()
