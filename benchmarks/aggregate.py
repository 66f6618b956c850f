"""Aggregate the runner's cells: medians and quartiles over seeds, plots in the papers' style, ``leaderboard.md``.

    python -m benchmarks.aggregate            # rewrite leaderboard.md and benchmarks/results/plots/*.png
    python -m benchmarks.aggregate --check    # exit 1 if leaderboard.md differs from what the results give

Input: every ``benchmarks/results/runs/<suite>/*.json`` written by ``benchmarks.run``. Per (suite, task, algorithm):
  * final Hard-Region mean TO cost, best-basin rate R, gap closed G: median [first quartile, third quartile] over
    seeds of each seed's last checkpoint;
  * wall time and samples to reach R >= 0.9: per seed the first checkpoint that reaches it; the median over the
    seeds when at least half of them reached it, else "not reached (k/n)";
  * wall time to beat the no-learning rows on both scores (R and G strictly above those of EVERY reference row
    that is a provider: naive, the pushes, the best constant; the oracle "best constant per point",
    ``suites.ORACLE_ALGOS``, is shown but not counted): the same rule;
  * the standalone policy's mean episode cost (no TO).
Wall times are training times (evaluations excluded, see ``benchmarks.run``). Every row names its budget and the
device it ran on. The leaderboard is a pure function of the result files: regenerating it from the same files
gives the same bytes.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import numpy as np

from benchmarks.run import RESULTS
from benchmarks.suites import ORACLE_ALGOS, SUITES

LEADERBOARD = Path(__file__).resolve().parent.parent / "leaderboard.md"
PLOTS = Path(__file__).resolve().parent / "results" / "plots"
TARGET_R = 0.9
#: The display order of the algorithms (others follow alphabetically).
ORDER = (
    "cacto-bic",
    "cacto-sl",
    "cacto",
    "brax-ppo",
    "brax-sac",
    "sb3-ppo",
    "sb3-sac",
    "sb3-sac-her",
    "torchrl-ppo",
    "torchrl-sac",
    "cacto-bic-torchrl",
    "best constant per point",
    "side push",
    "best constant",
    "constant push",
    "naive",
)
#: What an oracle row is, said under a table that shows one.
ORACLE_NOTE = (
    "'(oracle)': per point the best of the 32 held constant actions of the reference search, picked with knowledge "
    "of the TO results: an upper bound of constant warm starts, not a provider (not among the rows to beat)."
)


def load_cells(results: Path = RESULTS) -> list[dict]:
    """Every stored cell, in a fixed order (suite, task, algorithm, seed)."""
    out = [json.loads(p.read_text()) for p in sorted(results.glob("*/*.json"))]
    return sorted(out, key=lambda c: (c["suite"], c["task"], _rank(c["algorithm"]), c["seed"]))


def _rank(algo: str) -> tuple:
    return (ORDER.index(algo), "") if algo in ORDER else (len(ORDER), algo)


def _num(v) -> float:
    return np.nan if v is None else float(v)


def quartiles(values) -> tuple[float, float, float]:
    """(q1, median, q3) of the finite values (NaN if none)."""
    v = np.asarray([x for x in map(_num, values) if np.isfinite(x)])
    if v.size == 0:
        return (np.nan, np.nan, np.nan)
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return float(q1), float(med), float(q3)


def first_reaching(curve: list[dict], predicate) -> dict | None:
    """The first curve row satisfying ``predicate`` (None: never)."""
    return next((row for row in curve if predicate(row)), None)


def time_to(cells: list[dict], predicate) -> dict:
    """Per seed, the wall time and samples of the first row satisfying ``predicate``; the medians if at least half
    the seeds got there."""
    hits = [first_reaching(c["curve"], predicate) for c in cells]
    reached = [h for h in hits if h is not None]
    ok = len(reached) * 2 >= len(cells) and reached
    return {
        "reached": len(reached),
        "of": len(cells),
        "wall_seconds": float(np.median([h["wall_seconds"] for h in reached])) if ok else None,
        "samples": float(np.median([h["samples"] for h in reached])) if ok else None,
    }


def _device(cell: dict) -> str:
    prov = cell.get("provenance", {})
    kinds = sorted(set(prov.get("devices") or ["?"]))
    total, used = prov.get("cpu_count", "?"), prov.get("cpu_affinity")
    cores = f"{total} cores" if used in (None, total) else f"{used} of {total} cores"
    return f"{prov.get('jax_backend', '?')} ({', '.join(kinds)}; {cores})"


def summarize(cells: list[dict]) -> list[dict]:
    """One summary per (suite, task, algorithm), in display order."""
    groups: dict[tuple, list] = {}
    for c in cells:
        groups.setdefault((c["suite"], c["task"], c["algorithm"]), []).append(c)
    to_beat = provider_rows(groups)
    best_ppo = _best_ppo(groups)
    out = []
    for (suite, task, algo), group in groups.items():
        finals = [c["final"] for c in group if c["final"]]
        refs = to_beat.get((suite, task))

        def beats_rows(row, refs=refs):
            return bool(refs) and all(
                _num(row["best_basin_rate"]) > _num(ref["best_basin_rate"])
                and _num(row["gap_closed"]) > _num(ref["gap_closed"])
                for ref in refs.values()
            )

        out.append(
            {
                "suite": suite,
                "task": task,
                "algorithm": algo,
                "kind": group[0]["kind"],
                "seeds": len(group),
                "budget": group[0]["budget"],
                "device": _device(group[0]),
                "sample_unit": group[0]["sample_unit"],
                "final": {
                    k: quartiles(f[k] for f in finals)
                    for k in ("mean_cost", "best_basin_rate", "gap_closed", "policy_alone_cost")
                },
                "to_target_r": time_to(group, lambda r: _num(r["best_basin_rate"]) >= TARGET_R),
                "oracle": algo in ORACLE_ALGOS,
                "rows_to_beat": sorted(refs, key=_rank) if refs else [],
                "to_beat_rows": time_to(group, beats_rows) if refs else None,
                "best_ppo": best_ppo.get((suite, task)),
                "to_best_ppo_r": (
                    time_to(group, lambda r, b=best_ppo[(suite, task)]: _num(r["best_basin_rate"]) >= b["r"])
                    if (suite, task) in best_ppo
                    else None
                ),
            }
        )
    return out


def provider_rows(groups: dict) -> dict:
    """Per (suite, task): the final rows of its reference cells that are providers (every no-learning row but the
    oracles, ``ORACLE_ALGOS``), algorithm -> row: the rows a method must beat on R and G."""
    out: dict = {}
    for (suite, task, algo), group in groups.items():
        if group[0]["kind"] == "reference" and algo not in ORACLE_ALGOS and group[0]["final"]:
            out.setdefault((suite, task), {})[algo] = group[0]["final"]
    return out


def _best_ppo(groups: dict) -> dict:
    """Per (suite, task): the PPO baseline with the highest median final R, its R and its median training time."""
    best: dict = {}
    for (suite, task, algo), group in groups.items():
        if group[0]["kind"] != "baseline" or not algo.endswith("ppo"):
            continue
        finals = [c["final"] for c in group if c["final"]]
        r = quartiles(f["best_basin_rate"] for f in finals)[1]
        if np.isfinite(r) and ((suite, task) not in best or r > best[(suite, task)]["r"]):
            seconds = float(np.median([f["wall_seconds"] for f in finals]))
            best[(suite, task)] = {"algorithm": algo, "r": float(r), "wall_seconds": seconds}
    return best


# ---- the leaderboard ------------------------------------------------------------------------------------------------


def _fmt(q: tuple[float, float, float], digits: int = 2) -> str:
    q1, med, q3 = q
    if not np.isfinite(med):
        return "n/a"
    return f"{med:.{digits}f} [{q1:.{digits}f}, {q3:.{digits}f}]"


def _fmt_time(t: dict | None, samples: bool = False) -> str:
    if t is None:
        return "n/a"
    if t["wall_seconds"] is None:
        return f"not reached ({t['reached']}/{t['of']})"
    value = f"{t['samples']:.0f}" if samples else f"{t['wall_seconds']:.0f} s"
    return value + ("" if t["reached"] == t["of"] else f" ({t['reached']}/{t['of']})")


def _fmt_share(t: dict | None, ppo: dict | None) -> str:
    """'44 s (15%)': the time to the best PPO's R and its share of that PPO's training time."""
    if t is None or ppo is None:
        return "n/a"
    if t["wall_seconds"] is None:
        return _fmt_time(t)
    share = f" ({100.0 * t['wall_seconds'] / ppo['wall_seconds']:.0f}%)" if ppo["wall_seconds"] > 0 else ""
    return _fmt_time(t) + share


def _budget(s: dict) -> str:
    if s["kind"] == "reference":
        return "none (no training)"
    b = s["budget"]
    steps = f", <= {b['env_steps']} steps" if b.get("env_steps") else ""
    cores = f" on {b['cores']} core{'s' if b['cores'] > 1 else ''}" if b.get("cores") else ""
    return f"{b['minutes']:g} min{cores}{steps}"


def leaderboard(summaries: list[dict]) -> str:
    """The markdown text of leaderboard.md (deterministic: a function of the summaries only)."""
    lines = [
        "# Leaderboard",
        "",
        "<!-- GENERATED by `python -m benchmarks.aggregate` from benchmarks/results/runs/*/*.json; do not edit by hand."
        " `python -m benchmarks.aggregate --check` (run by the tests) fails when this file is stale. -->",
        "",
        "Each cell: one method trained once per seed under its budget, evaluated along training on the task's "
        "evaluation set (`benchmarks/run.py`). Scores: median [quartiles] over seeds at the end of training. "
        "TO cost: iLQR warm-started by the policy's rollout; R: best-basin rate; G: gap closed; alone: the policy's "
        f"own mean episode cost, no TO. Times are training wall time (evaluations excluded); samples are env steps "
        f"(RL) or TO problems (CACTO). 'to R >= {TARGET_R}' and 'to beat the rows' (R and G above those of every "
        "no-learning row that is a provider: naive, the pushes, the best constant where shown) are medians over the "
        "seeds that got there, shown when at least half did.",
        "",
    ]
    by_table: dict[tuple, list] = {}
    for s in summaries:
        by_table.setdefault((s["suite"], s["task"]), []).append(s)
    for (suite, task), rows in sorted(by_table.items()):
        description = SUITES[suite].description if suite in SUITES else ""
        lines += [f"## {task} — suite `{suite}`", ""]
        if description:
            lines += [description + ".", ""]
        if not any(np.isfinite(r["final"]["best_basin_rate"][1]) for r in rows):
            lines += _standalone_table(rows)
            continue
        ppo = rows[0].get("best_ppo")
        if ppo is not None:
            lines += [
                f"'to best PPO's R': the training time to reach the final median R of the best PPO row "
                f"({ppo['algorithm']}: R {ppo['r']:.2f} after {ppo['wall_seconds']:.0f} s of training), and that "
                "time as a share of the PPO's.",
                "",
            ]
        beat = rows[0].get("rows_to_beat")
        if beat:
            lines += [f"'to beat the rows': R and G above each of {', '.join(beat)}.", ""]
        lines += [
            f"| method | seeds | TO cost | R | G | alone | to R >= {TARGET_R} (time) | to R >= {TARGET_R} (samples) "
            "| to beat the rows | to best PPO's R | budget | device |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for s in sorted(rows, key=lambda r: _rank(r["algorithm"])):
            f = s["final"]
            ref = s["kind"] == "reference"
            name = f"{s['algorithm']} (oracle)" if s.get("oracle") else s["algorithm"]
            lines.append(
                f"| {name} | {'-' if ref else s['seeds']} | {_fmt(f['mean_cost'])} | "
                f"{_fmt(f['best_basin_rate'])} | {_fmt(f['gap_closed'])} | {_fmt(f['policy_alone_cost'])} | "
                f"{'-' if ref else _fmt_time(s['to_target_r'])} | "
                f"{'-' if ref else _fmt_time(s['to_target_r'], samples=True)} | "
                f"{'-' if ref else _fmt_time(s['to_beat_rows'])} | "
                f"{'-' if ref else _fmt_share(s.get('to_best_ppo_r'), s.get('best_ppo'))} | {_budget(s)} | "
                f"{s['device']} |"
            )
        lines.append("")
        if any(s.get("oracle") for s in rows):
            lines += [ORACLE_NOTE, ""]
    if not by_table:
        lines += ["No results yet: run `python -m benchmarks.run --suite pointmass-paper`.", ""]
    return "\n".join(lines)


def _standalone_table(rows: list[dict]) -> list[str]:
    """A table for an evaluation set without a reference optimum (no R, G): the policy alone, and TO from it."""
    lines = [
        "Scored by the policy's own mean episode cost on the evaluation set ('alone', lower is better) and by the mean "
        "cost of TO warm-started by it (no reference optimum here, so no R or G).",
        "",
        "| method | seeds | alone | TO cost | budget | device |",
        "|---|---|---|---|---|---|",
    ]
    for s in sorted(rows, key=lambda r: _rank(r["algorithm"])):
        f, ref = s["final"], s["kind"] == "reference"
        lines.append(
            f"| {s['algorithm']} | {'-' if ref else s['seeds']} | {_fmt(f['policy_alone_cost'])} | "
            f"{_fmt(f['mean_cost'])} | {_budget(s)} | {s['device']} |"
        )
    return [*lines, ""]


# ---- plots ---------------------------------------------------------------------------------------------------------


def _hold(curve: list[dict], key: str, x_key: str, grid: np.ndarray) -> np.ndarray:
    """The curve's value at each grid point: the last checkpoint at or before it (NaN before the first)."""
    xs = np.asarray([r[x_key] for r in curve], float)
    ys = np.asarray([_num(r[key]) for r in curve], float)
    idx = np.searchsorted(xs, grid, side="right") - 1
    return np.where(idx >= 0, ys[np.clip(idx, 0, None)], np.nan)


def plot(cells: list[dict], out_dir: Path = PLOTS) -> list[Path]:
    """Per (suite, task): R, G and the TO cost (no reference optimum: the policy alone and the TO cost) against
    training wall time and against samples (median, quartiles over seeds)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for suite, task in sorted({(c["suite"], c["task"]) for c in cells}):
        group = [c for c in cells if c["suite"] == suite and c["task"] == task]
        fig = Figure(figsize=(15, 8.5), dpi=80)
        FigureCanvasAgg(fig)
        scored = any(np.isfinite(_num(r["best_basin_rate"])) for c in group for r in c["curve"])
        if scored:
            metrics = (
                ("best_basin_rate", "best-basin rate R"),
                ("gap_closed", "gap closed G"),
                ("mean_cost", "TO cost"),
            )
        else:  # no reference optimum: the policy alone and TO from it
            metrics = (("policy_alone_cost", "policy alone: mean episode cost"), ("mean_cost", "TO cost"))
        for row, x_key in enumerate(("wall_seconds", "samples")):
            for col, (key, label) in enumerate(metrics):
                ax = fig.add_subplot(2, len(metrics), len(metrics) * row + col + 1)
                for algo in sorted({c["algorithm"] for c in group}, key=_rank):
                    mine = [c for c in group if c["algorithm"] == algo and c["curve"]]
                    if not mine:
                        continue
                    if mine[0]["kind"] == "reference":
                        oracle = algo in ORACLE_ALGOS
                        ax.axhline(
                            _num(mine[0]["final"][key]), color="gray", linewidth=1, linestyle="--" if oracle else ":",
                            label=f"{algo} (oracle)" if oracle else algo,
                        )  # fmt: skip
                        continue
                    top = max(r[x_key] for c in mine for r in c["curve"])
                    lo = min(r[x_key] for c in mine for r in c["curve"])
                    grid = np.geomspace(max(lo, 1e-3), max(top, 1e-3), 80) if x_key == "samples" else None
                    grid = np.linspace(0.0, top, 80) if grid is None else grid
                    vals = np.array([_hold(c["curve"], key, x_key, grid) for c in mine])
                    with warnings.catch_warnings():  # before a seed's first checkpoint: all-NaN columns
                        warnings.simplefilter("ignore", RuntimeWarning)
                        q1, med, q3 = (np.nanpercentile(vals, q, axis=0) for q in (25, 50, 75))
                    (line,) = ax.plot(grid, med, label=f"{algo} ({len(mine)})")
                    ax.fill_between(grid, q1, q3, color=line.get_color(), alpha=0.15)
                if x_key == "samples":
                    ax.set_xscale("log")
                ax.set_xlabel(
                    "training wall time [s]"
                    if x_key == "wall_seconds"
                    else "samples (env steps RL / TO problems CACTO)"
                )
                ax.set_ylabel(label)
                ax.grid(alpha=0.3)
                if row == 0 and col == 0:
                    ax.legend(fontsize=7)
        fig.suptitle(f"{task}, suite {suite}: median and quartiles over seeds")
        fig.tight_layout()
        path = out_dir / f"{suite}__{task}.png"
        fig.savefig(path)
        written.append(path)
    return written


def main(results: Path = RESULTS, out: Path = LEADERBOARD, check: bool = False, plots: bool = True) -> int:
    cells = load_cells(results)
    text = leaderboard(summarize(cells))
    if check:
        current = out.read_text() if out.is_file() else ""
        if current != text:
            print(f"{out} is stale: regenerate it with `python -m benchmarks.aggregate`", file=sys.stderr)
            return 1
        print(f"{out} matches the {len(cells)} result files")
        return 0
    out.write_text(text)
    written = plot(cells) if plots and cells else []
    print(f"wrote {out} ({len(cells)} cells) and {len(written)} plots")
    return 0


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--check", action="store_true", help="fail if leaderboard.md differs from the results")
    p.add_argument("--no-plots", action="store_true")
    a = p.parse_args()
    sys.exit(main(check=a.check, plots=not a.no_plots))
