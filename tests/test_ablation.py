"""benchmarks/ablation.py without training: every variant is a valid config of every navigation task, the summary
is the median and range over seeds, and the third party's copy is registered once and gets the derived row."""

import dataclasses

import pytest

import cacto_envs
from benchmarks import ablation
from cacto_algo import algo_defaults
from cacto_algo.config import CactoConfig


@pytest.mark.parametrize("task_id", ["CactoPointMass-v0", "CactoDubinsCar-v0"])
def test_every_variant_is_a_valid_config(task_id):
    horizon = cacto_envs.make_task(task_id).horizon
    for name, overrides in ablation.VARIANTS.items():
        overrides = dict(overrides)
        if "td_n" in overrides:
            overrides["td_n"] = min(overrides["td_n"], horizon)
        config = CactoConfig.for_task(task_id, max_minutes=5.0, **overrides)
        for key, value in overrides.items():
            assert getattr(config, key) == value, (name, key)


def test_the_guided_ablations_drop_one_option_each():
    for name, overrides in ablation.VARIANTS.items():
        if name.startswith("guided-no-") and name != "guided-no-explore-first":
            assert len(set(ablation.GUIDED) - set(overrides)) == 1, name


def test_summary_is_the_median_and_range_over_seeds():
    def cell(variant, seed, r, g, best_r=None):
        final = {"best_basin_rate": r, "gap_closed": g, "mean_cost": -r}
        best = None if best_r is None else {"best_basin_rate": best_r, "gap_closed": g, "mean_cost": -best_r}
        return {"variant": variant, "seed": seed, "final": final, "best": best}

    cells = [
        cell("a", 0, 0.5, 0.9, 0.6),
        cell("a", 1, 0.7, 0.8, 0.7),
        cell("a", 2, 0.6, 0.95, 0.9),
        cell("b", 0, 0.1, 0.2),
    ]
    out = ablation.summary(cells)
    assert out["a"]["seeds"] == [0, 1, 2] and out["b"]["seeds"] == [0]
    assert out["a"]["final_best_basin_rate"] == {"median": 0.6, "min": 0.5, "max": 0.7}
    assert out["a"]["best_best_basin_rate"] == {"median": 0.7, "min": 0.6, "max": 0.9}
    assert out["a"]["final_gap_closed"]["median"] == 0.9
    assert "best_best_basin_rate" not in out["b"]  # no best policy in that cell


def test_the_third_party_copy_is_registered_once_and_gets_the_derived_row():
    copy = ablation.third_party_copy("CactoPointMass-v0")
    again = ablation.third_party_copy("CactoPointMass-v0")
    assert copy.id == again.id == "ThirdPartyCopyOfCactoPointMass-v0" and copy.id in cacto_envs.list_tasks()
    assert dataclasses.replace(copy, id="CactoPointMass-v0") == cacto_envs.make_task("CactoPointMass-v0")
    config = CactoConfig.for_task(copy.id)
    row = algo_defaults.derived_defaults(copy.state_dim, copy.control_dim, copy.horizon)
    assert (config.to_problems, config.td_n, config.batch_size) == (row.to_problems, row.td_n, row.batch_size)


def test_stopped_cells_are_the_unfinished_run_directories_with_their_curves(tmp_path, monkeypatch):
    import json

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(ablation, "CELLS", tmp_path / "out/ablation/cells")
    runs = tmp_path / "out/ablation/runs"
    evaluation = {"policy": {"mean_cost": -1.0, "best_basin_rate": 0.25, "gap_closed": 0.5}}
    row = {"iteration": 0, "updates": 1000, "to_problems": 10, "wall_seconds": 5.0, "to_success_rate": 1.0}
    for name in ("T-v0-rest-s1-30min", "T-v0-defaults-s0-30min", "T-v0-unknown-s0-30min", "T-v0-rest-s1-15min"):
        (runs / name).mkdir(parents=True)
        (runs / name / "metrics.jsonl").write_text(json.dumps({**row, "eval": evaluation}) + "\n")
    (tmp_path / "out/ablation/cells").mkdir(parents=True)
    (tmp_path / "out/ablation/cells/T-v0-defaults-s0-30min.json").write_text("{}")  # finished: not stopped
    stopped = ablation.stopped_cells("T-v0", 30)
    assert [(c["variant"], c["seed"]) for c in stopped] == [("rest", 1)]
    assert stopped[0]["last"]["best_basin_rate"] == 0.25 and stopped[0]["updates"] == 1000 and stopped[0]["stopped"]


def test_results_keep_the_committed_cells_that_this_machine_did_not_run(tmp_path, monkeypatch):
    import json

    monkeypatch.chdir(tmp_path)  # no out/: a fresh checkout
    monkeypatch.setattr(ablation, "RESULTS", tmp_path)

    def cell(variant, seed, r):
        score = {"best_basin_rate": r, "gap_closed": r, "mean_cost": -r}
        return {"variant": variant, "seed": seed, "final": score, "best": score, "rows": {"naive": r}}

    committed = {"cells": [cell("a", 0, 0.1), cell("a", 1, 0.2)], "stopped": [{"variant": "b", "seed": 0}]}
    committed["stopped"].append({"variant": "a", "seed": 2})  # finishes below: leaves the stopped list
    (tmp_path / "ablation_T-v0_5min_cpu.json").write_text(json.dumps(committed))
    ablation._write_results("T-v0", 5.0, [cell("a", 1, 0.9), cell("a", 2, 0.5)])
    out = json.loads((tmp_path / "ablation_T-v0_5min_cpu.json").read_text())
    assert [(c["variant"], c["seed"], c["final"]["best_basin_rate"]) for c in out["cells"]] == [
        ("a", 0, 0.1),
        ("a", 1, 0.9),
        ("a", 2, 0.5),
    ]
    assert out["summary"]["a"]["seeds"] == [0, 1, 2] and out["summary"]["a"]["final_best_basin_rate"]["median"] == 0.5
    assert [(c["variant"], c["seed"]) for c in out["stopped"]] == [("b", 0)]


def test_a_label_keeps_its_cells_and_results_apart_from_the_unlabelled_ones(tmp_path, monkeypatch):
    import json

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(ablation, "RESULTS", tmp_path)
    assert ablation.budget_key(5.0) == "5min" and ablation.budget_key(5.0, "dec24") == "5min-dec24"
    with pytest.raises(ValueError, match="label"):
        ablation.budget_key(5.0, "a/b")
    assert ablation._cell_path("T-v0", "rest", 1, 5.0, "dec24").name == "T-v0-rest-s1-5min-dec24.json"
    runs = tmp_path / "out/ablation/runs"
    row = {"iteration": 0, "updates": 1000, "to_problems": 10, "wall_seconds": 5.0, "to_success_rate": 1.0}
    evaluation = {"policy": {"mean_cost": -1.0, "best_basin_rate": 0.25, "gap_closed": 0.5}}
    for name in ("T-v0-rest-s1-5min", "T-v0-rest-s2-5min-dec24"):
        (runs / name).mkdir(parents=True)
        (runs / name / "metrics.jsonl").write_text(json.dumps({**row, "eval": evaluation}) + "\n")
    assert [c["seed"] for c in ablation.stopped_cells("T-v0", 5.0)] == [1]
    assert [c["seed"] for c in ablation.stopped_cells("T-v0", 5.0, "dec24")] == [2]
    score = {"best_basin_rate": 0.5, "gap_closed": 0.5, "mean_cost": -0.5}
    ablation._write_results(
        "T-v0", 5.0, [{"variant": "a", "seed": 0, "final": score, "best": score, "rows": {}}], "dec24"
    )
    out = json.loads((tmp_path / "ablation_T-v0_5min-dec24_cpu.json").read_text())
    assert out["label"] == "dec24" and [c["seed"] for c in out["cells"]] == [0]
    assert [c["seed"] for c in out["stopped"]] == [2] and not (tmp_path / "ablation_T-v0_5min_cpu.json").exists()


@pytest.mark.parametrize(
    ("task_id", "variant"),
    [("CactoDubinsCar-v0", "rest-bb-uniform-explore"), ("CactoManipulator-v0", "rest-bb-uniform-explore-gw10")],
)
def test_a_measured_row_is_its_variant(task_id, variant):
    """The car's and the manipulator's rows are the variants measured for them (docs/algorithm.md): the variant's
    overrides change nothing of the task's defaults."""
    overrides = dict(ablation.VARIANTS[variant])
    overrides["td_n"] = min(overrides["td_n"], cacto_envs.make_task(task_id).horizon)
    assert CactoConfig.for_task(task_id, **overrides) == CactoConfig.for_task(task_id)
