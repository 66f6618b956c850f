"""Ablations of the CACTO-BIC options: named variants of a task's defaults, over seeds, on one core each.

    python -m benchmarks.ablation --task CactoDubinsCar-v0 --variants defaults guided guided-no-imitation \
        --seeds 0 1 2 --minutes 15 [--cores 1]

Each cell (task, variant, seed, minutes) is one ``cacto_algo.train`` run in a fresh subprocess (``benchmarks.cells``)
of ``CactoConfig.for_task(task, **VARIANTS[variant])`` with a wall-time budget, evaluated after every iteration;
a finished cell is stored in ``out/ablation/cells/`` and never run again, an interrupted one resumes from its
run directory (``out/ablation/runs/``; a copy of a shorter cell's run directory under a longer budget's name
continues that run to the longer budget). Per cell it keeps the evaluation curve
(``cells.eval_curve``), the held-out diagnostics of every iteration (``cacto_algo.diagnostics``, the phase's
capped / dropped solves and the share of actor warm starts that beat the naive one), and the final scores of both
the newest actor and the best one on the validation set (``cacto_algo.selection``). Writes
benchmarks/results/ablation_<task>_<minutes>min_cpu.json with every stored cell of that task and budget (the
cells already in that file kept, this machine's replacing theirs of the same variant and seed) and per
variant the median and range of the final scores over seeds, next to the task's no-learning rows. A variant is a
set of overrides of the task's defaults at the cell's commit (its ``provenance``; newer cells also store the
resolved ``config``): the point mass's "defaults" cells before commit 4c49cf9 ran its old batch of 2048, the same
config as "batch-2048" now, and the car's "defaults" cells ran its authors' row, which the car's row replaced
(with ``rest-bb-uniform-explore``'s config and 300 000 updates) at the commit that measured that variant.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

from benchmarks import cells

RESULTS = Path(__file__).parent / "results"
CELLS = Path("out/ablation/cells")

#: Monte-Carlo targets, batch 512, capped solves kept, half the start states at rest, every solution in a 2^19
#: buffer, uniform start states, no std-critic.
REST_BB_UNIFORM = {
    "batch_size": 512,
    "td_n": 1_000_000,
    "to_keep_capped": True,
    "start_rest_fraction": 0.5,
    "buffer_size": 2**19,
    "start_sampling": "uniform",
    "std_critic": False,
}
#: REST_BB_UNIFORM with 8 random-prefix explorations per start state (the best solve kept), compacted: the
#: explorations' naive budget (550) is ~3.4x their mean iterations. The car's row since it was measured.
REST_BB_UNIFORM_EXPLORE = {**REST_BB_UNIFORM, "to_explore": 8, "to_compaction": True}

#: The "guided" options together (docs/algorithm.md, "The actor's imitation term"): imitation of the TO solutions,
#: capped solves kept, the naive fallback, exploratory warm starts, Monte-Carlo targets, small batches and short
#: phases.
GUIDED = {
    "actor_imitation_weight": 10.0,
    "to_keep_capped": True,
    "to_warm_start_fallback": True,
    "to_explore": 4,
    "td_n": 1_000_000,
    "batch_size": 512,
    "updates_schedule": (1000, 2000),
}
#: Named variants: flat CactoConfig overrides of the task's defaults ("td_n" 1e6 means n >= T for any task).
VARIANTS: dict[str, dict] = {
    "defaults": {},
    "guided": GUIDED,
    # single options on top of the task's defaults
    "imitation": {"actor_imitation_weight": 10.0},
    "imitation-1": {"actor_imitation_weight": 1.0},
    "keep-capped": {"to_keep_capped": True},
    "batch-512": {"batch_size": 512},
    "batch-2048": {"batch_size": 2048},
    "batch-512-mc": {"batch_size": 512, "td_n": 1_000_000},
    "batch-512-uniform": {"batch_size": 512, "start_sampling": "uniform"},
    "batch-512-mc-capped": {"batch_size": 512, "td_n": 1_000_000, "to_keep_capped": True},
    "batch-512-mc-capped-rest": {
        "batch_size": 512,
        "td_n": 1_000_000,
        "to_keep_capped": True,
        "start_rest_fraction": 0.5,
    },
    "rest-big-buffer": {
        "batch_size": 512,
        "td_n": 1_000_000,
        "to_keep_capped": True,
        "start_rest_fraction": 0.5,
        "buffer_size": 2**19,
    },
    "rest-bb-uniform": REST_BB_UNIFORM,
    # rest-bb-uniform, each start state also solved from 8 random-prefix warm starts (the best kept): on the car's
    # grid, best-of-8 from the naive base alone reaches R 0.67 / G 0.975 (docs/algorithm.md, "Exploratory warm starts")
    "rest-bb-uniform-explore": REST_BB_UNIFORM_EXPLORE,
    # the same, its updates bounded by the 60 minutes alone (the car spends its 200 000 in 43-44): continues a
    # rest-bb-uniform-explore run directory copied to its name
    "rest-bb-uniform-explore-long": {**REST_BB_UNIFORM_EXPLORE, "total_updates": 1_000_000},
    # rest-bb-uniform-explore with the explorations drawn from the task's held constants and two-phase pushes
    # (multistart: "families") instead of random prefixes: the manipulator's random prefixes stay near the naive
    # basin (its random-smooth family closes -37 % of the naive-to-best gap, its two-phase family 75 %)
    "rest-bb-uniform-families": {**REST_BB_UNIFORM_EXPLORE, "to_explore_kind": "families"},
    # rest-bb-uniform-explore with the Sobolev loss's gradient weight 10 (the row's 1e3 fits the value gradients
    # and leaves the values: on the manipulator its critic stays no better than a constant on fresh solutions,
    # critic_fresh_rel 0.8; the AlienGO planner's measurement: value RMSE 30.9 at 1e3, 5.7 at 10)
    "rest-bb-uniform-explore-gw10": {**REST_BB_UNIFORM_EXPLORE, "gradient_weight": 10.0},
    # a task's row with the gradient weight 10 (the manipulator's and the AlienGO planners'; the rest: 1e3)
    "gw10": {"gradient_weight": 10.0},
    # the manipulator's authors' row (TD(50), batch 1024, 2^17, biased start states, the std-critic, no exploration)
    # with the gradient weight 10 alone: which of the car's options the manipulator needs
    "authors-gw10": {
        "gradient_weight": 10.0,
        "td_n": 50,
        "batch_size": 1024,
        "buffer_size": 2**17,
        "to_explore": 0,
        "to_compaction": False,
        "to_keep_capped": False,
        "start_rest_fraction": 0.0,
        "start_sampling": "biased",
        "std_critic": True,
    },
    # the point mass's row with 8 explorations in the later phases (the first, naive phase alone: 8 more solves of
    # each of its 300 problems would take most of a 5-minute run); no compaction (its compile per batch size)
    "explore-later": {"to_explore": 8, "to_explore_first": False},
    "rest-bb-slow-actor": {
        "batch_size": 512,
        "td_n": 1_000_000,
        "to_keep_capped": True,
        "start_rest_fraction": 0.5,
        "buffer_size": 2**19,
        "actor_lr": 2e-4,
    },
    "short-phases": {
        "batch_size": 512,
        "td_n": 1_000_000,
        "to_keep_capped": True,
        "updates_schedule": (1000, 3000),
        "eval_every": 2,
    },
    "big-buffer": {"batch_size": 512, "td_n": 1_000_000, "to_keep_capped": True, "buffer_size": 2**19},
    "rest-imitation": {
        "batch_size": 512,
        "td_n": 1_000_000,
        "to_keep_capped": True,
        "start_rest_fraction": 0.5,
        "actor_imitation_weight": 1.0,
    },
    "rest-wide": {
        "batch_size": 512,
        "td_n": 1_000_000,
        "to_keep_capped": True,
        "start_rest_fraction": 0.5,
        "reduced_fraction": 1.0,
        "updates_schedule": (1000, 4000, 5000),
    },
    "batch-512-mc-rest": {"batch_size": 512, "td_n": 1_000_000, "start_rest_fraction": 0.5},
    "rest": {"start_rest_fraction": 0.5},
    "imitation-batch-512": {"actor_imitation_weight": 10.0, "batch_size": 512},
    "no-best": {"keep_best": False},
    "guided-no-explore-first": {**GUIDED, "to_explore_first": False},
    **{
        f"guided-no-{k}": {kk: vv for kk, vv in GUIDED.items() if kk != v}
        for k, v in {
            "imitation": "actor_imitation_weight",
            "capped": "to_keep_capped",
            "fallback": "to_warm_start_fallback",
            "explore": "to_explore",
            "mc": "td_n",
            "small-batch": "batch_size",
            "short-phases": "updates_schedule",
        }.items()
    },
}

#: Variants that stand for a task without a row (a third party's copy of the task, which trains and is evaluated as
#: the task itself): the row derived from its dimensions and horizon (``algo_defaults.derived_defaults``, what such a
#: copy gets now) and the fixed mid-sized row it got before (``algo_defaults.GENERIC``).
ROW_VARIANTS = ("derived-row", "generic-row")

DIAGNOSTICS = (
    "to_success_rate",
    "to_capped_rate",
    "to_actor_beats_naive",
    "to_actor_warm_cost",
    "to_naive_warm_cost",
    "to_explore_improved",
    "critic_fresh_rel",
    "critic_fresh_rmse_x0",
    "actor_fresh_gap",
    "actor_imitation",
    "validation_cost",
    "best_iteration",
)


def budget_key(minutes: float, label: str | None = None) -> str:
    """The name of a budget in file names: "5min", or "5min-<label>" for a labelled set of cells (``--label``: the
    cells of one session's machine, compared with each other only, apart from the unlabelled ones)."""
    if label is not None and not re.fullmatch(r"[A-Za-z0-9.]+", label):
        raise ValueError(f"a label is letters, digits and dots, got {label!r}")
    return f"{minutes:g}min" + (f"-{label}" if label else "")


def _cell_path(task_id: str, variant: str, seed: int, minutes: float, label: str | None = None) -> Path:
    return CELLS / f"{task_id}-{variant}-s{seed}-{budget_key(minutes, label)}.json"


def third_party_copy(task_id: str):
    """A third party's copy of a built-in task: the same class and fields under the id ``ThirdPartyCopyOf<id>``,
    registered (once) as a user would: no row in the table, no calibrated iLQR budget, no reference optimum."""
    import dataclasses

    import cacto_envs

    copy = dataclasses.replace(cacto_envs.make_task(task_id), id=f"ThirdPartyCopyOf{task_id}")
    if copy.id not in cacto_envs.list_tasks():
        cacto_envs.register_task(copy)
    return copy


def run_cell(task_id: str, variant: str, seed: int, minutes: float, label: str | None = None) -> dict:
    """One training run of a variant, with its curve, diagnostics and final scores (newest and best actor)."""
    import dataclasses

    from cacto_algo import algo_defaults, training
    from cacto_algo.config import CactoConfig
    from cacto_algo.provenance import provenance

    task = training._resolve_task(task_id)
    params = task.default_params()
    trained = task_id
    if variant in ROW_VARIANTS:  # train the third party's copy with the row it gets, score it as the task itself
        copy = third_party_copy(task_id)
        trained = copy.id
        row = {} if variant == "derived-row" else algo_defaults.row_fields(algo_defaults.GENERIC)
        config = CactoConfig.for_task(copy.id, task=copy, max_minutes=minutes, **row)
        overrides = row or algo_defaults.row_fields(algo_defaults.task_defaults(copy.id, copy))
    else:
        overrides = dict(VARIANTS[variant])
        if "td_n" in overrides:
            overrides["td_n"] = min(overrides["td_n"], task.horizon)
        config = CactoConfig.for_task(task_id, max_minutes=minutes, **overrides)
    run_dir = Path("out/ablation/runs") / f"{task_id}-{variant}-s{seed}-{budget_key(minutes, label)}"
    # an interrupted cell (or a longer budget's copy of a shorter cell's run directory) resumes where it stopped
    result = training.train(trained, config, seed=seed, run_dir=run_dir, resume=True, progress=False)
    evalset = training.evaluation_set(task, params)
    best = None
    if result.best is not None:
        rows, _ = training.evaluate_actor(task, params, config, result.policy("best"), evalset)
        best = {"iteration": result.best.iteration, "validation_cost": result.best.validation_cost, **rows["policy"]}
    curve = cells.eval_curve(result.metrics)
    if trained != task_id and curve:  # the copy had no reference: score its last actor as the task itself
        rows, _ = training.evaluate_actor(task, params, config, result.policy("last"), evalset)
        curve[-1] = {**curve[-1], **{k: rows["policy"][k] for k in ("mean_cost", "best_basin_rate", "gap_closed")}}
    diag = [{"iteration": m["iteration"], **{k: m.get(k) for k in DIAGNOSTICS}} for m in result.metrics]
    rows = {k: dataclasses.asdict(v) for k, v in evalset.rows.items()}
    return {
        "task": task_id,
        "variant": variant,
        "seed": seed,
        "minutes": minutes,
        "overrides": {k: list(v) if isinstance(v, tuple) else v for k, v in overrides.items()},
        "config": config.to_dict(),  # the resolved config (a variant's defaults are those of its commit)
        "curve": curve,
        "diagnostics": diag,
        "final": curve[-1] if curve else None,
        "best": best,
        "rows": {k: {s: v.get(s) for s in ("mean_cost", "best_basin_rate", "gap_closed")} for k, v in rows.items()},
        "updates": result.progress.updates,
        "iterations": result.progress.iteration,
        "provenance": provenance(),
    }


def stopped_cells(task_id: str, minutes: float, label: str | None = None) -> list[dict]:
    """The cells of ``task_id`` and budget ``minutes`` whose run directory exists but which never finished (stopped
    by hand once their curve had shown enough, or still running): per cell its variant, seed, the resolved
    config and every iteration's evaluation and diagnostics so far, read from the run directory's metrics.jsonl.
    They are reported apart from the finished cells (``"stopped"`` in the results file) and never summarized with
    them: their budgets were not spent. Continue one with the same ``--variants/--seeds/--minutes`` command."""
    out = []
    budget = budget_key(minutes, label)
    for run_dir in sorted(Path("out/ablation/runs").glob(f"{task_id}-*-s*-{budget}")):
        stem = run_dir.name[len(task_id) + 1 : -len(f"-{budget}")]
        variant, _, seed = stem.rpartition("-s")
        if variant not in VARIANTS and variant not in ROW_VARIANTS:
            continue
        if _cell_path(task_id, variant, int(seed), minutes, label).exists() or not (run_dir / "metrics.jsonl").exists():
            continue
        metrics = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line]
        config = json.loads((run_dir / "config.json").read_text()) if (run_dir / "config.json").exists() else None
        curve = cells.eval_curve(metrics)
        out.append(
            {
                "task": task_id,
                "variant": variant,
                "seed": int(seed),
                "minutes": minutes,
                "stopped": True,
                "config": config,
                "curve": curve,
                "diagnostics": [{"iteration": m["iteration"], **{k: m.get(k) for k in DIAGNOSTICS}} for m in metrics],
                "last": curve[-1] if curve else None,
                "updates": metrics[-1]["updates"] if metrics else 0,
            }
        )
    return out


def summary(cells_done: list[dict]) -> dict:
    """Per variant: the median, min and max over seeds of the final and the best actor's R, G and mean cost."""
    out = {}
    for variant in dict.fromkeys(c["variant"] for c in cells_done):
        group = [c for c in cells_done if c["variant"] == variant]
        row = {"seeds": [c["seed"] for c in group]}
        for which in ("final", "best"):
            for score in ("best_basin_rate", "gap_closed", "mean_cost"):
                vals = [c[which][score] for c in group if c.get(which)]
                if vals:
                    row[f"{which}_{score}"] = {"median": float(np.median(vals)), "min": min(vals), "max": max(vals)}
        out[variant] = row
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="CactoDubinsCar-v0")
    parser.add_argument(
        "--variants", nargs="+", default=["defaults", "guided"], choices=sorted(VARIANTS) + list(ROW_VARIANTS)
    )
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--minutes", type=float, default=15.0)
    parser.add_argument("--cores", type=int, nargs="+", default=None, help="pin each cell to these cores")
    parser.add_argument(
        "--import",
        dest="imports",
        nargs="*",
        default=[],
        help="modules to import first (a third party's tasks register themselves), e.g. tests.thirdparty.pendulum",
    )
    parser.add_argument(
        "--stopped",
        action="store_true",
        help="only rewrite the results file, with the stopped cells' curves so far (run no cell)",
    )
    parser.add_argument(
        "--label",
        default=None,
        help="a set of cells apart from the unlabelled ones (letters, digits, dots): its own cells, run directories "
        "and results file ablation_<task>_<minutes>min-<label>_cpu.json, e.g. one session's baseline and variants "
        "measured side by side on the same machine",
    )
    parser.add_argument("--cell", nargs=3, metavar=("TASK", "VARIANT", "SEED"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    import importlib

    for module in args.imports:
        importlib.import_module(module)
    if args.cell:  # the subprocess of one cell
        task_id, variant, seed = args.cell[0], args.cell[1], int(args.cell[2])
        cells.write_json(
            _cell_path(task_id, variant, seed, args.minutes, args.label),
            run_cell(task_id, variant, seed, args.minutes, args.label),
        )
        return 0
    budget = budget_key(args.minutes, args.label)
    done = []
    for seed in args.seeds if not args.stopped else ():
        for variant in args.variants:
            path = _cell_path(args.task, variant, seed, args.minutes, args.label)
            argv_cell = ["--cell", args.task, variant, str(seed), "--minutes", str(args.minutes)]
            if args.label:
                argv_cell += ["--label", args.label]
            if args.imports:
                argv_cell += ["--import", *args.imports]
            cell = cells.run_isolated(path, "benchmarks.ablation", argv_cell, tuple(args.cores) if args.cores else None)
            f, b = cell["final"] or {}, cell["best"] or {}
            print(
                f"{variant} s{seed}: final R {f.get('best_basin_rate')} G {f.get('gap_closed')}; best (it "
                f"{b.get('iteration')}) R {b.get('best_basin_rate')} G {b.get('gap_closed')}",
                file=sys.stderr,
            )
            # every stored cell of this task and budget (parallel invocations on other cores add theirs)
            done = [json.loads(p.read_text()) for p in sorted(CELLS.glob(f"{args.task}-*-{budget}.json"))]
            _write_results(args.task, args.minutes, done, args.label)
    if args.stopped:
        done = [json.loads(p.read_text()) for p in sorted(CELLS.glob(f"{args.task}-*-{budget}.json"))]
        _write_results(args.task, args.minutes, done, args.label)
    print(json.dumps(summary(done), indent=1))
    return 0


def merge_cells(previous: list[dict], new: list[dict]) -> list[dict]:
    """``previous`` and ``new`` as one list, one cell per (variant, seed): a new cell replaces the previous one of
    its variant and seed; sorted by variant, then seed."""
    merged = {(c["variant"], c["seed"]): c for c in previous}
    merged.update({(c["variant"], c["seed"]): c for c in new})
    return [merged[k] for k in sorted(merged)]


def _write_results(task_id: str, minutes: float, done: list[dict], label: str | None = None) -> None:
    """benchmarks/results/ablation_<task>_<minutes>min[-<label>]_cpu.json: the finished cells, their summary, the task's
    rows, and the stopped cells (:func:`stopped_cells`).

    The cells already in the file (the committed ones, run in other sessions whose ``out/`` is gone) are kept,
    those of this machine's ``out/`` replacing theirs of the same variant and seed (:func:`merge_cells`); a stopped
    cell of the file is kept unless that variant and seed has finished or is stopped here too."""
    path = RESULTS / f"ablation_{task_id}_{budget_key(minutes, label)}_cpu.json"
    previous = json.loads(path.read_text()) if path.exists() else {}
    done = merge_cells(previous.get("cells") or [], done)
    finished = {(c["variant"], c["seed"]) for c in done}
    stopped = merge_cells(previous.get("stopped") or [], stopped_cells(task_id, minutes, label))
    stopped = [c for c in stopped if (c["variant"], c["seed"]) not in finished]
    out = {
        "benchmark": "ablation",
        "task": task_id,
        "minutes": minutes,
        "label": label,
        "summary": summary(done),
        "rows": done[0]["rows"] if done else None,
        "cells": done,
        "stopped": stopped,
    }
    cells.write_json(path, out)


if __name__ == "__main__":
    raise SystemExit(main())
