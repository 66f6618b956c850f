"""The CactoConfig sections (cacto_algo/config.py): routing of the flat names, the flat view, replace, the nested
to_dict / from_dict, and the migration of every committed config.json written in the flat form."""

import dataclasses
import json
import subprocess
from pathlib import Path

import pytest

from cacto_algo.config import (
    FIELD_SECTIONS,
    SECTIONS,
    CactoConfig,
    NetworkConfig,
    PhaseConfig,
    RunConfig,
    UpdateConfig,
)

TASK_ID = "CactoPointMass-v0"
ROOT = Path(__file__).resolve().parents[1]


def test_every_flat_name_has_one_section():
    names = [f for cls in SECTIONS.values() for f in cls.__dataclass_fields__]
    assert len(names) == len(set(names)) == len(FIELD_SECTIONS)
    assert set(RunConfig.__dataclass_fields__) == {
        "total_updates",
        "max_minutes",
        "eval_every",
        "keep_checkpoints",
        "keep_best",
    }
    assert {"network", "batch_size", "critic_loss", "std_critic", "target_rate"} <= set(
        UpdateConfig.__dataclass_fields__
    )
    assert {"to_problems", "td_n", "buffer_size", "chunk", "start_sampling"} <= set(PhaseConfig.__dataclass_fields__)


def test_flat_view_reads_the_sections():
    config = CactoConfig.for_task(TASK_ID, batch_size=64, to_problems=16, total_updates=40)
    assert config.update.batch_size == config.batch_size == 64
    assert config.phase.to_problems == config.to_problems == 16
    assert config.run.total_updates == config.total_updates == 40
    assert config.network is config.update.network
    assert [config.problems_at(i) for i in range(2)] == [config.phase.problems_at(i) for i in range(2)] == [16, 4]
    assert config.updates_at(9) == config.phase.updates_at(9)
    flat = config.flat_dict()
    assert set(flat) == {"algo", *FIELD_SECTIONS} and flat["batch_size"] == 64
    with pytest.raises(AttributeError, match="no_such_field"):
        config.no_such_field  # noqa: B018


def test_replace_routes_each_name_and_validates():
    config = CactoConfig.for_task(TASK_ID)
    changed = config.replace(batch_size=32, total_updates=7, td_n=3, network={"critic_widths": (8,)})
    assert (changed.batch_size, changed.total_updates, changed.td_n) == (32, 7, 3)
    assert changed.network.critic_widths == (8,) and changed.network.actor_widths == config.network.actor_widths
    assert changed.phase == config.phase.__class__(**{**config.phase.__dict__, "td_n": 3})
    assert config.batch_size != 32, "replace returns a copy"
    assert config.replace(run=RunConfig(total_updates=5)).run == RunConfig(total_updates=5)
    with pytest.raises(ValueError, match="unknown CactoConfig field.*bach_size.*valid names:.*batch_size"):
        config.replace(bach_size=32)
    with pytest.raises(ValueError, match="unknown CactoConfig field"):
        CactoConfig.for_task(TASK_ID, bach_size=32)
    with pytest.raises(ValueError, match="std_critic"):  # a cross-section rule
        config.replace(std_critic=False)
    assert config.replace(std_critic=False, start_sampling="uniform").std_critic is False
    with pytest.raises(ValueError, match="phase must be a PhaseConfig"):
        CactoConfig(phase=RunConfig())


def test_sections_are_hashable_and_a_budget_change_keeps_the_update_section():
    config = CactoConfig.for_task(TASK_ID)
    budget = config.replace(total_updates=10, max_minutes=3.0, eval_every=4, keep_checkpoints=1)
    assert budget != config and hash(budget) != hash(config)
    assert budget.update == config.update and hash(budget.update) == hash(config.update)
    assert budget.phase == config.phase
    assert config.replace(batch_size=7).update != config.update


def test_nested_round_trip():
    config = CactoConfig.for_task(TASK_ID, "cacto", network={"critic_widths": (8,)}, td_n=7, max_minutes=2.5)
    doc = json.loads(json.dumps(config.to_dict()))
    assert set(doc) == {"algo", "phase", "update", "run"}
    assert doc["update"]["network"]["critic_widths"] == [8] and doc["phase"]["td_n"] == 7
    assert CactoConfig.from_dict(doc) == config
    with pytest.raises(ValueError, match="does not hold td_n"):
        CactoConfig.from_dict({**doc, "run": {**doc["run"], "td_n": 7}})
    with pytest.raises(ValueError, match="unknown config keys"):
        CactoConfig.from_dict({**doc, "extra": 1})


def _flat_files():
    """The committed config.json files (``git ls-files``; without git, those under benchmarks/results)."""
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return sorted(ROOT.glob("benchmarks/results/**/config.json"))
    return [ROOT / p for p in out.splitlines() if p.endswith("config.json")]


def test_every_committed_flat_config_json_loads_to_the_same_values():
    files = _flat_files()
    assert files, "the snapshots' config.json files are committed"
    for path in files:
        saved = json.loads(path.read_text())["config"]
        if "phase" in saved:  # the nested form (newer runs): checked by its round trip below
            saved = CactoConfig.from_dict(saved).flat_dict() | {"network": saved["update"]["network"]}
        config = CactoConfig.from_dict(saved)
        flat = config.flat_dict()
        for name, value in saved.items():
            if name == "network":
                assert config.network == NetworkConfig(
                    **{k: tuple(v) if isinstance(v, list) else v for k, v in value.items()}
                ), path
            else:
                assert flat[name] == (tuple(value) if isinstance(value, list) else value), (path, name)
        assert CactoConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config


def test_the_flat_form_of_a_config_reads_as_the_nested_form():
    config = CactoConfig.for_task(TASK_ID, to_problems=16, max_minutes=1.0)
    flat = {k: (v.__dict__ if isinstance(v, NetworkConfig) else v) for k, v in config.flat_dict().items()}
    assert CactoConfig.from_dict(json.loads(json.dumps(flat))) == config
    # a flat file without the fields added since: their defaults
    old = dict(flat)
    del old["to_explore"], old["keep_checkpoints"]
    loaded = CactoConfig.from_dict(json.loads(json.dumps(old)))
    assert loaded.to_explore == PhaseConfig().to_explore and loaded.keep_checkpoints == RunConfig().keep_checkpoints


def test_derived_defaults_follow_the_rules_and_check_their_inputs():
    from cacto_algo import algo_defaults

    pm = algo_defaults.derived_defaults(5, 2, 200)  # a point mass's dimensions and horizon
    assert (pm.to_problems, pm.total_updates, pm.td_n, pm.batch_size, pm.buffer_size) == (350, 35_000, 200, 512, 2**17)
    assert algo_defaults.derived_defaults(40, 20, 10).to_problems == 1000  # clipped above
    assert algo_defaults.derived_defaults(1, 1, 5).to_problems == 100  # and below
    assert algo_defaults.derived_defaults(1, 1, 5).buffer_size == 2**15
    assert algo_defaults.derived_defaults(30, 10, 999).buffer_size == 2**18
    for bad in ((0, 1, 5), (1, 1.5, 5), (1, 1, True)):
        with pytest.raises(ValueError, match="positive int"):
            algo_defaults.derived_defaults(*bad)


def test_a_row_replaces_a_preset_field_only_where_it_names_one(monkeypatch):
    from cacto_algo import algo_defaults

    plain = algo_defaults.TaskDefaults(300, 30_000, 200, 512, 2**17)
    assert not {"start_sampling", "std_critic"} & set(algo_defaults.row_fields(plain))
    named = dataclasses.replace(plain, start_sampling="uniform", std_critic=False, to_explore=3, to_keep_capped=True)
    assert algo_defaults.row_fields(named)["start_sampling"] == "uniform"
    monkeypatch.setitem(algo_defaults.TASK_DEFAULTS, "CactoPointMass-v0", plain)
    bic = CactoConfig.for_task("CactoPointMass-v0", "cacto-bic")
    assert (bic.start_sampling, bic.std_critic, bic.to_explore, bic.to_keep_capped) == ("biased", True, 0, False)
    monkeypatch.setitem(algo_defaults.TASK_DEFAULTS, "CactoPointMass-v0", named)
    for algo in ("cacto", "cacto-sl", "cacto-bic"):  # the row wins over every preset, the user over the row
        config = CactoConfig.for_task("CactoPointMass-v0", algo)
        assert (config.start_sampling, config.std_critic, config.to_explore, config.to_keep_capped) == (
            "uniform",
            False,
            3,
            True,
        )
    user = CactoConfig.for_task("CactoPointMass-v0", start_sampling="biased", std_critic=True)
    assert (user.start_sampling, user.std_critic) == ("biased", True)
    assert CactoConfig.for_task("CactoPointMass-v0").reduced_fraction == 0.25  # the preset's other fields stay
