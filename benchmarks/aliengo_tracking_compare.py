"""Learning curves of several CaT-PPO tracking runs side by side, against wall time and against env steps.

    python -m benchmarks.aliengo_tracking_compare benchmarks/results/aliengo_tracking_cpu.json \\
        benchmarks/results/aliengo_tracking_mujoco_cpu.json --out benchmarks/results/plots/aliengo_tracking_runs.png

Each input is a results JSON of ``benchmarks.aliengo_tracking`` (its ``curve``); the label is the run's backend
and non-default settings. Also prints, per run, the env steps per second of training and its last evaluation
(early rows flatter the foot error: the episodes end before the feet move).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

PANELS = (
    ("eval_foot_error", "stance-foot placement error (m, eval)"),
    ("eval_fell", "share of eval episodes that fall"),
    ("eval_episode_length", "eval episode length (control steps)"),
)


def label(report: dict) -> str:
    settings = report.get("settings", {})
    parts = [settings.get("backend", "mjx")]
    if "sigma_feet" in settings:
        parts.append(f"sigma_feet {settings['sigma_feet']:g}")
    return ", ".join(parts)


def rate(curve: list[dict]) -> float:
    """Env steps per second of training between the first and the last row (compiles and evaluations included)."""
    rows = [r for r in curve if "wall_s" in r]
    if len(rows) < 2:
        return float("nan")
    return (rows[-1]["env_steps"] - rows[0]["env_steps"]) / (rows[-1]["wall_s"] - rows[0]["wall_s"])


def plot(reports: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(PANELS), figsize=(4.2 * len(PANELS), 6.4))
    for report in reports:
        rows = [r for r in report["curve"] if "wall_s" in r]
        minutes = np.array([r["wall_s"] for r in rows]) / 60
        steps = np.array([r["env_steps"] for r in rows]) / 1e6
        for j, (key, title) in enumerate(PANELS):
            ys = np.array([r.get(key, np.nan) for r in rows], float)
            axes[0, j].plot(minutes, ys, label=label(report))
            axes[1, j].plot(steps, ys, label=label(report))
            axes[0, j].set_title(title, fontsize=9)
            axes[0, j].set_xlabel("training wall time (min, one CPU core)")
            axes[1, j].set_xlabel("env steps (M)")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", nargs="+", help="results JSONs of benchmarks.aliengo_tracking")
    parser.add_argument("--out", required=True, help="the PNG to write")
    args = parser.parse_args(argv)
    reports = [json.loads(Path(p).read_text()) for p in args.results]
    for path, report in zip(args.results, reports):
        if not report.get("curve"):
            parser.error(f"{path} has no learning curve")
    plot(reports, Path(args.out))
    for path, report in zip(args.results, reports):
        last = [r for r in report["curve"] if "eval_foot_error" in r][-1]
        print(
            f"{label(report):<28} {rate(report['curve']):7.0f} env steps/s  {report['env_steps']:>10,d} steps in "
            f"{report['wall_s'] / 60:5.1f} min  last eval: foot error {last['eval_foot_error'] * 100:.1f} cm, "
            f"fell {last['eval_fell']:.2f}, length {last['eval_episode_length']:.0f}/{last['eval_plan_length']:.0f} "
            f"({path})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
