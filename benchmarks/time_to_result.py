"""Time to result: best-basin rate R, gap closed G and mean TO cost against wall time, for the CACTO family.

    python -m benchmarks.time_to_result [--tasks CactoPointMass-v0 CactoSingleIntegrator-v0] \
        [--algos cacto-sl cacto cacto-sl-relu cacto-siren] [--seeds 3] [--minutes 8] [--cached-only]

Each cell (task, algo, seed) is one ``cacto_algo.train`` run with the per-task defaults and a wall-time budget
(``max_minutes``, TO and evaluation included), evaluated after every iteration on the Hard Region grid
(policy-warm-started iLQR, scored against the committed reference optimum). Cells run one after another in this
process, each in a fresh subprocess (the machine has 2 cores: parallel cells would only share them; a fresh
process pays its own compilation, as a user's run does); a finished cell's curve is stored in
``out/time_to_result/cells/`` and never run again, so an interrupted benchmark resumes where it stopped.
Writes benchmarks/results/time_to_result_<backend>.json (every curve, the reference rows, the time each cell
first reached R >= 0.95 and G >= 0.99) and a PNG of median and quartiles over seeds.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np

from benchmarks import cells
from cacto_algo.config import CactoConfig
from cacto_algo.plots import REFERENCE_LINESTYLES, reference_label
from cacto_algo.training import train

RESULTS = Path(__file__).parent / "results"
CELLS = Path("out/time_to_result/cells")
TARGET_R, TARGET_G = 0.95, 0.99
#: Named ablations usable as an algo: (configuration, overrides). They separate the two changes CACTO-SL makes
#: to CACTO: the SIREN critic and the Sobolev loss.
ABLATIONS = {
    "cacto-sl-relu": ("cacto-sl", {"network": {"critic_activation": "relu"}}),  # Sobolev loss, ReLU critic
    "cacto-siren": ("cacto", {"network": {"critic_activation": "siren"}}),  # value loss, SIREN critic
    # the authors' TD(50) targets through the target critic, where the point mass's default is Monte-Carlo
    "cacto-bic-td50": ("cacto-bic", {"td_n": 50}),
}


def _cell_name(task_id: str, algo: str, seed: int, minutes: float) -> str:
    return f"{task_id}-{algo}-s{seed}-{minutes:g}min"


def run_cell_isolated(task_id: str, algo: str, seed: int, minutes: float, overrides: dict) -> dict:
    """:func:`run_cell` in a fresh process (or its stored result), see ``benchmarks.cells``."""
    path = CELLS / f"{_cell_name(task_id, algo, seed, minutes)}.json"
    argv = ["--cell", task_id, algo, str(seed), "--minutes", str(minutes), "--override", json.dumps(overrides)]
    return cells.run_isolated(path, "benchmarks.time_to_result", argv)


def run_cell(task_id: str, algo: str, seed: int, minutes: float, overrides: dict) -> dict:
    """One training run (or its stored result)."""
    name = _cell_name(task_id, algo, seed, minutes)
    path = CELLS / f"{name}.json"
    if path.is_file():
        return json.loads(path.read_text())
    base, variant = ABLATIONS.get(algo, (algo, {}))
    config = CactoConfig.for_task(task_id, base, max_minutes=minutes, **{**variant, **overrides})
    run_dir = Path("out/time_to_result/runs") / name
    start = time.perf_counter()
    result = train(task_id, config, seed=seed, run_dir=run_dir, resume=True, progress=False)
    curve = cells.eval_curve(result.metrics)
    reached = [
        r["wall_seconds"]
        for r in curve
        if (r["best_basin_rate"] or 0) >= TARGET_R and (r["gap_closed"] or 0) >= TARGET_G
    ]
    cell = {
        "task": task_id,
        "algo": algo,
        "seed": seed,
        "minutes": minutes,
        "config": config.to_dict(),
        "curve": curve,
        "final": curve[-1] if curve else None,
        "seconds_to_target": reached[0] if reached else None,
        "reference_rows": {k: v for k, v in result.final_eval.items() if k != "policy"},
        "wall_seconds": time.perf_counter() - start,
        "load_average_end": os.getloadavg(),  # the machine is shared: how busy it was over the last minutes
    }
    cells.write_json(path, cell)
    return cell


def _plot(runs: list[dict], path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    tasks = sorted({c["task"] for c in runs})
    fig = Figure(figsize=(15, 4.2 * len(tasks)), dpi=90)
    FigureCanvasAgg(fig)
    metrics = [("best_basin_rate", "best-basin rate R"), ("gap_closed", "gap closed G"), ("mean_cost", "mean TO cost")]
    for row, task in enumerate(tasks):
        group = [c for c in runs if c["task"] == task]
        for col, (key, label) in enumerate(metrics):
            ax = fig.add_subplot(len(tasks), 3, 3 * row + col + 1)
            for algo in sorted({c["algo"] for c in group}):
                curves = [c["curve"] for c in group if c["algo"] == algo and c["curve"]]
                grid = np.linspace(0, max(r["wall_seconds"] for cv in curves for r in cv), 60)
                vals = np.array(
                    [
                        np.interp(
                            grid,
                            [r["wall_seconds"] for r in cv],
                            [np.nan if r[key] is None else r[key] for r in cv],
                            left=np.nan,
                        )
                        for cv in curves
                    ]
                )
                q1, med, q3 = np.nanpercentile(vals, [25, 50, 75], axis=0)
                (line,) = ax.plot(grid / 60, med, label=f"{algo} (median of {len(curves)})")
                ax.fill_between(grid / 60, q1, q3, color=line.get_color(), alpha=0.2)
            refs = group[0]["reference_rows"]
            for name, style in REFERENCE_LINESTYLES.items():
                if name in refs and refs[name].get(key) is not None:
                    ax.axhline(refs[name][key], color="gray", linestyle=style, label=reference_label(name))
            ax.set_xlabel("wall time [min] (TO and evaluation included)")
            ax.set_ylabel(label)
            ax.set_title(task)
            ax.grid(alpha=0.3)
            if col == 0:
                ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


def main(tasks, algos, seeds: int, minutes: float, overrides: dict, out: str = "", cached_only: bool = False) -> dict:
    """Run every cell (seeds outermost, so a partial benchmark covers every task and algo); the result file and
    the plot are rewritten after each cell."""
    path = Path(out) if out else RESULTS / f"time_to_result_{jax.default_backend()}.json"
    targets = {"R": TARGET_R, "G": TARGET_G}
    stored = (lambda t, a, s: CELLS / f"{_cell_name(t, a, s, minutes)}.json") if cached_only else None
    result = cells.run_grid(
        path,
        "time_to_result",
        (tasks, algos, seeds),
        lambda task_id, algo, seed: run_cell_isolated(task_id, algo, seed, minutes, overrides),
        lambda done: {"targets": targets, "minutes": minutes, "overrides": overrides},
        lambda done, result, png: _plot(done, png),
        lambda cell: f"to target {cell['seconds_to_target']} s",
        stored,
    )
    print(f"wrote {path} and {path.with_suffix('.png')}")
    return result


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tasks", nargs="+", default=["CactoPointMass-v0", "CactoSingleIntegrator-v0"])
    p.add_argument("--algos", nargs="+", default=["cacto-sl", "cacto"])
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--override", default="{}", help="JSON of CactoConfig overrides for every cell")
    p.add_argument("--out", default="")
    p.add_argument("--cached-only", action="store_true", help="aggregate the stored cells only, run none")
    p.add_argument("--cell", nargs=3, metavar=("TASK", "ALGO", "SEED"), help="run one cell in this process")
    a = p.parse_args()
    if a.cell:
        run_cell(a.cell[0], a.cell[1], int(a.cell[2]), a.minutes, json.loads(a.override))
        sys.exit(0)
    main(a.tasks, a.algos, a.seeds, a.minutes, json.loads(a.override), a.out, a.cached_only)
