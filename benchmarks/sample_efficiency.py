"""Sample efficiency of CACTO-BIC: the Hard-Region scores against the TO problems solved, at the same updates.

    python -m benchmarks.sample_efficiency [--tasks CactoPointMass-v0] [--algos cacto-sl cacto-bic cacto-bic-uniform]
        [--seeds 5] [--updates 10000] [--schedule 1000,1500,1500,2000,2000,2000] [--cached-only]

The three configurations of the CACTO-BIC paper's Fig. 4, with the same number of network updates each:
  cacto-sl            N TO problems every iteration, uniform start states;
  cacto-bic           N, then N' = N / 4 per iteration, the highest std-critic variance of 10 N' candidates;
  cacto-bic-uniform   the ablation: N, then N' = N / 4 per iteration, uniform start states (no std-critic).
Each cell (task, algo, seed) is one ``cacto_algo.train`` run with the per-task defaults except the update budget
and schedule (the CPU cannot afford the authors' 30 000 updates x 15 runs here: the budget used is written into
the result), evaluated after every iteration on the Hard Region grid (policy-warm-started iLQR scored against
the committed reference optimum). Cells run in fresh subprocesses, seeds outermost, and are stored in
``out/sample_efficiency/cells/`` (``benchmarks.cells``): an interrupted benchmark resumes where it stopped.

Writes benchmarks/results/sample_efficiency_<backend>.json: every curve, the reference rows, and per algo the TO
problems each seed needed to first reach 95% of the best-basin rate R that CACTO-SL reaches by its end (the
median over CACTO-SL's seeds of their final R); and a PNG of the median and quartiles over seeds of the mean
TO cost, R and the gap closed G against the TO problems solved.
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
CELLS = Path("out/sample_efficiency/cells")
RUNS = Path("out/sample_efficiency/runs")
#: The algos of the benchmark: (configuration, overrides).
ALGOS = {
    "cacto-sl": ("cacto-sl", {}),
    "cacto-bic": ("cacto-bic", {}),
    "cacto-bic-uniform": ("cacto-bic", {"start_sampling": "uniform", "std_critic": False}),
}
#: The share of CACTO-SL's final best-basin rate the "TO problems to reach" count asks for.
TARGET_SHARE = 0.95
DEFAULT_UPDATES = 10_000
DEFAULT_SCHEDULE = (1000, 1500, 1500, 2000, 2000, 2000)
METRICS = (
    ("mean_cost", "Hard-Region mean TO cost"),
    ("best_basin_rate", "best-basin rate R"),
    ("gap_closed", "gap closed G"),
)


def _cell_name(task_id: str, algo: str, seed: int, updates: int, schedule: tuple[int, ...]) -> str:
    return f"{task_id}-{algo}-s{seed}-u{updates}-k{'_'.join(map(str, schedule))}"


def config_of(task_id: str, algo: str, updates: int, schedule: tuple[int, ...]) -> CactoConfig:
    """The configuration of a cell."""
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; choose from {', '.join(ALGOS)}")
    base, overrides = ALGOS[algo]
    return CactoConfig.for_task(task_id, base, total_updates=updates, updates_schedule=schedule, **overrides)


def run_cell(task_id: str, algo: str, seed: int, updates: int, schedule: tuple[int, ...]) -> dict:
    """One training run (or its stored result), in this process."""
    name = _cell_name(task_id, algo, seed, updates, schedule)
    path = CELLS / f"{name}.json"
    if path.is_file():
        return json.loads(path.read_text())
    config = config_of(task_id, algo, updates, schedule)
    start = time.perf_counter()
    result = train(task_id, config, seed=seed, run_dir=RUNS / name, resume=True, progress=False)
    curve = cells.eval_curve(result.metrics)
    cell = {
        "task": task_id,
        "algo": algo,
        "seed": seed,
        "config": config.to_dict(),
        "curve": curve,
        "final": curve[-1] if curve else None,
        "to_capped_rate": [m.get("to_capped_rate") for m in result.metrics],
        "reference_rows": {k: v for k, v in result.final_eval.items() if k != "policy"},
        "wall_seconds": time.perf_counter() - start,
        "load_average_end": os.getloadavg(),  # the machine is shared: how busy it was over the last minutes
    }
    cells.write_json(path, cell)
    return cell


def run_cell_isolated(task_id: str, algo: str, seed: int, updates: int, schedule: tuple[int, ...]) -> dict:
    path = CELLS / f"{_cell_name(task_id, algo, seed, updates, schedule)}.json"
    argv = ["--cell", task_id, algo, str(seed), "--updates", str(updates), "--schedule", ",".join(map(str, schedule))]
    return cells.run_isolated(path, "benchmarks.sample_efficiency", argv)


def _number(v) -> float:
    return np.nan if v is None else float(v)


def problems_to_reach(curve: list[dict], target: float) -> int | None:
    """The TO problems solved when the curve's best-basin rate first reaches ``target`` (None: never)."""
    for row in curve:
        if _number(row["best_basin_rate"]) >= target:
            return row["to_problems"]
    return None


def summarize(runs: list[dict]) -> dict:
    """Per task: the target (TARGET_SHARE x CACTO-SL's median final R) and, per algo, the TO problems to reach it,
    the final scores (median, quartiles) and the total TO problems."""
    out = {}
    for task in sorted({c["task"] for c in runs}):
        group = [c for c in runs if c["task"] == task and c["final"]]
        sl = [_number(c["final"]["best_basin_rate"]) for c in group if c["algo"] == "cacto-sl"]
        target = TARGET_SHARE * float(np.median(sl)) if sl else None
        per_algo = {}
        for algo in sorted({c["algo"] for c in group}):
            mine = [c for c in group if c["algo"] == algo]
            reach = [problems_to_reach(c["curve"], target) if target is not None else None for c in mine]
            reached = [r for r in reach if r is not None]
            finals = {
                key: [float(q) for q in np.percentile([_number(c["final"][key]) for c in mine], [25, 50, 75])]
                for key, _ in METRICS
            }
            per_algo[algo] = {
                "seeds": [c["seed"] for c in mine],
                "to_problems_total": [c["final"]["to_problems"] for c in mine],
                "to_problems_to_target": reach,
                "reached": f"{len(reached)}/{len(mine)}",
                "to_problems_to_target_median": float(np.median(reached)) if reached else None,
                "final_quartiles": finals,
                # the calibrated budget's effect: iLQR success / share capped in the TO phases after the first
                "to_success_after_first_median": float(
                    np.median([np.mean([r["to_success_rate"] for r in c["curve"][1:]] or [np.nan]) for c in mine])
                ),
                "to_capped_after_first_median": float(
                    np.median(
                        [np.mean([v for v in c["to_capped_rate"][1:] if v is not None] or [np.nan]) for c in mine]
                    )
                ),
                "wall_seconds_median": float(np.median([c["wall_seconds"] for c in mine])),
            }
        out[task] = {"target_best_basin_rate": target, "algos": per_algo}
    return out


def _plot(runs: list[dict], summary: dict, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    tasks = sorted({c["task"] for c in runs})
    fig = Figure(figsize=(15, 4.4 * len(tasks)), dpi=90)
    FigureCanvasAgg(fig)
    for row, task in enumerate(tasks):
        group = [c for c in runs if c["task"] == task and c["curve"]]
        for col, (key, label) in enumerate(METRICS):
            ax = fig.add_subplot(len(tasks), 3, 3 * row + col + 1)
            for algo in [a for a in ALGOS if any(c["algo"] == a for c in group)]:
                curves = [c["curve"] for c in group if c["algo"] == algo]
                n = min(len(cv) for cv in curves)  # the same TO-problem counts for every seed of an algo
                x = [r["to_problems"] for r in curves[0][:n]]
                vals = np.array([[_number(r[key]) for r in cv[:n]] for cv in curves])
                q1, med, q3 = np.nanpercentile(vals, [25, 50, 75], axis=0)
                (line,) = ax.plot(x, med, marker="o", markersize=3, label=f"{algo} (median of {len(curves)})")
                ax.fill_between(x, q1, q3, color=line.get_color(), alpha=0.2)
            refs = group[0]["reference_rows"] if group else {}
            for name, style in REFERENCE_LINESTYLES.items():
                if name in refs and refs[name].get(key) is not None:
                    ax.axhline(refs[name][key], color="gray", linestyle=style, linewidth=1, label=reference_label(name))
            target = summary.get(task, {}).get("target_best_basin_rate")
            if key == "best_basin_rate" and target is not None:
                ax.axhline(target, color="black", linewidth=0.8, label=f"{TARGET_SHARE:.0%} of CACTO-SL's final R")
            ax.set_xscale("log")
            ax.set_xlabel("TO problems solved")
            ax.set_ylabel(label)
            ax.set_title(task)
            ax.grid(alpha=0.3, which="both")
            if col == 1:
                ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


def main(tasks, algos, seeds: int, updates: int, schedule, out: str = "", cached_only: bool = False) -> dict:
    """Run every cell (seeds outermost, so a partial benchmark covers every algo); the result file and the plot
    are rewritten after each cell."""
    path = Path(out) if out else RESULTS / f"sample_efficiency_{jax.default_backend()}.json"

    def fields(done: list[dict]) -> dict:
        summary = summarize(done)
        return {
            "updates": updates,
            "updates_schedule": list(schedule),
            "target_share": TARGET_SHARE,
            "summary": summary,
        }

    def run(task_id: str, algo: str, seed: int) -> dict:
        return run_cell_isolated(task_id, algo, seed, updates, schedule)

    def plot(done: list[dict], result: dict, png: Path) -> None:
        _plot(done, result["summary"], png)

    def note(cell: dict) -> str:
        return f"{(cell['final'] or {}).get('to_problems')} TO problems ({cell['wall_seconds']:.0f} s)"

    stored = (lambda t, a, s: CELLS / f"{_cell_name(t, a, s, updates, schedule)}.json") if cached_only else None
    result = cells.run_grid(path, "sample_efficiency", (tasks, algos, seeds), run, fields, plot, note, stored)
    print(json.dumps(result.get("summary", {}), indent=1))
    print(f"wrote {path} and {path.with_suffix('.png')}")
    return result


def _schedule(text: str) -> tuple[int, ...]:
    return tuple(int(v) for v in text.split(","))


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tasks", nargs="+", default=["CactoPointMass-v0"])
    p.add_argument("--algos", nargs="+", default=list(ALGOS), choices=list(ALGOS))
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--updates", type=int, default=DEFAULT_UPDATES)
    p.add_argument("--schedule", type=_schedule, default=DEFAULT_SCHEDULE, help="K per iteration, comma-separated")
    p.add_argument("--out", default="")
    p.add_argument("--cached-only", action="store_true", help="aggregate the stored cells only, run none")
    p.add_argument("--cell", nargs=3, metavar=("TASK", "ALGO", "SEED"), help="run one cell in this process")
    a = p.parse_args()
    if a.cell:
        run_cell(a.cell[0], a.cell[1], int(a.cell[2]), a.updates, a.schedule)
        sys.exit(0)
    main(a.tasks, a.algos, a.seeds, a.updates, a.schedule, a.out, a.cached_only)
