"""The CACTO training loop (cacto_algo/training.py) end to end on tiny configurations: what a run writes, resume
determinism, the errors a user meets, a third-party task, the presets; and one slow learning test.

The tiny runs share one config object (the update scan and the iLQR programs compile once for the module).
"""

import dataclasses
import json
import math
import shutil

import jax
import numpy as np
import pytest

import cacto_envs
from cacto_algo import checkpoint, evaluate, training, update
from cacto_algo.config import CactoConfig, ILQRConfig, NetworkConfig
from tests.conftest import THIRD_PARTY_ID

TASK_ID = "CactoPointMass-v0"
NET = NetworkConfig(critic_widths=(16, 16), actor_widths=(16, 16))
#: CACTO-BIC (the default algorithm): 2 iterations of 20 updates, both evaluated (so an interrupted run's rows
#: are the straight run's rows); N = 16 uniform start states, then N' = 4 biased ones (of 40 candidates)
CONFIG = CactoConfig.for_task(
    TASK_ID,
    "cacto-bic",
    total_updates=40,
    updates_schedule=(20,),
    batch_size=64,
    to_problems=16,
    chunk=10,
    buffer_size=4096,
    network=NET,
    eval_every=1,
)
#: the same run with its budget cut after the first iteration
CONFIG_FIRST = CONFIG.replace(total_updates=20)

WALL_CLOCK = {"to_seconds", "update_seconds", "std_seconds", "wall_seconds", "seconds"}


def _json_rows(rows):
    """Rows as JSON gives them back (NaN -> null), for comparing in-memory rows with metrics.jsonl."""

    def safe(v):
        if isinstance(v, dict):
            return {k: safe(x) for k, x in v.items()}
        if isinstance(v, float) and not math.isfinite(v):
            return None
        return v

    return [json.loads(json.dumps(safe(r))) for r in rows]


def _read_jsonl(path):
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _drop_wall_clock(rows):
    def strip(v):
        if isinstance(v, dict):
            return {k: strip(x) for k, x in v.items() if k not in WALL_CLOCK}
        return v

    return [strip(r) for r in rows]


def _assert_same_state(a, b):
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    assert ta == tb
    for i, (x, y) in enumerate(zip(la, lb)):
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype, f"leaf {i}"
        np.testing.assert_array_equal(x, y, err_msg=f"leaf {i}")


@pytest.fixture(scope="module")
def run_dirs(tmp_path_factory):
    return tmp_path_factory.mktemp("runs")


@pytest.fixture(scope="module")
def run_a(run_dirs):
    """Two iterations straight."""
    return training.train(TASK_ID, CONFIG, seed=0, run_dir=run_dirs / "a", progress=False)


@pytest.fixture(scope="module")
def run_b(run_dirs, run_a):
    """One iteration (the budget cut), then resumed with the full budget."""
    first = training.train(TASK_ID, CONFIG_FIRST, seed=0, run_dir=run_dirs / "b", progress=False)
    resumed = training.train(TASK_ID, CONFIG, seed=0, run_dir=run_dirs / "b", resume=True, progress=False)
    return first, resumed


# ---- end to end ---------------------------------------------------------------------------------------------


def test_tiny_run_end_to_end(run_a):
    result = run_a
    run_dir = result.run_dir
    task = cacto_envs.make_task(TASK_ID)
    assert result.task_id == TASK_ID and result.seed == 0 and result.config == CONFIG
    assert result.progress.iteration == 2 and result.progress.updates == 40 and result.progress.to_problems == 20
    assert [r["iteration"] for r in result.metrics] == [0, 1]
    assert [r["updates"] for r in result.metrics] == [20, 40]
    assert [r["to_warm_start"] for r in result.metrics] == ["naive", "actor"]
    # CACTO-BIC: N uniform start states, then N' = N / 4 biased ones; the calibrated budgets (p99, then p50)
    assert [r["to_batch"] for r in result.metrics] == [16, 4]
    assert [r["to_start_sampling"] for r in result.metrics] == ["uniform", "biased"]
    budgets = [ILQRConfig.for_task(TASK_ID, warm_start=w).max_iter for w in ("naive", "actor")]
    assert [r["to_max_iter"] for r in result.metrics] == budgets
    biased = result.metrics[1]
    assert biased["bic_selected_log_variance"] >= biased["bic_candidates_log_variance"]
    assert (run_dir / "plots" / "bic" / "iteration_001.png").is_file()
    assert result.state.nets.std_critic is not None
    has_reference = evaluate.load_reference(TASK_ID) is not None
    kept, solved = 0, 0
    for i, row in enumerate(result.metrics):
        keys = ("critic_loss", "actor_loss", "value_error", "gradient_error", "to_mean_cost", "wall_seconds")
        for key in (*keys, "std_loss", "std_log_variance", "td_error_sq", "to_capped_rate"):
            assert isinstance(row[key], float) and math.isfinite(row[key]), (i, key, row[key])
        solved += row["to_batch"]
        assert row["to_problems"] == solved and 0 <= row["to_failed"] <= row["to_problems"]
        kept += row["to_batch"] - (row["to_failed"] - (result.metrics[i - 1]["to_failed"] if i else 0))
        assert row["buffer_size"] == min(CONFIG.buffer_size, kept * (task.horizon + 1))
        assert 0.0 <= row["to_success_rate"] <= 1.0
        ev = row["eval"]
        assert math.isfinite(ev["policy"]["mean_cost"]) and math.isfinite(ev["policy"]["policy_alone_cost"])
        assert 0.0 <= ev["policy"]["success_rate"] <= 1.0
        if has_reference:  # scored against the committed best-known costs: R and G are defined
            assert 0.0 <= ev["policy"]["best_basin_rate"] <= 1.0 and math.isfinite(ev["policy"]["gap_closed"])
    assert result.progress.to_failed == result.metrics[-1]["to_failed"]
    assert result.metrics[0]["wall_seconds"] < result.metrics[1]["wall_seconds"]

    # the last evaluation: the actor's row next to the reference rows, on the Hard Region grid
    assert {"policy", "naive"} <= set(result.final_eval)
    n_grid = evaluate.hard_region_grid(task).x0s.shape[0]
    assert result.final_eval["policy"]["n"] == n_grid == result.final_eval["naive"]["n"]
    assert result.final_eval == result.metrics[-1]["eval"]

    # what was written
    assert _read_jsonl(run_dir / "metrics.jsonl") == _json_rows(result.metrics)
    saved = json.loads((run_dir / "config.json").read_text())
    assert saved["task"] == TASK_ID and saved["seed"] == 0
    assert CactoConfig.from_dict(saved["config"]) == CONFIG
    provenance = json.loads((run_dir / "provenance.json").read_text())
    assert isinstance(provenance, dict) and provenance
    ckpts = checkpoint.list_checkpoints(run_dir / "checkpoints")
    assert [p.name for p in ckpts] == ["ckpt_000001", "ckpt_000002"]  # keep_checkpoints = 2
    manifest = checkpoint.read_manifest(ckpts[-1])
    assert manifest["progress"] == dataclasses.asdict(result.progress)
    assert manifest["extra"] == {"task": TASK_ID, "seed": 0}

    # the run directory gives the run back
    loaded = training.load_run(run_dir)
    _assert_same_state(loaded.state, result.state)
    assert loaded.progress == result.progress and loaded.config == CONFIG
    assert _json_rows(loaded.metrics) == _json_rows(result.metrics)

    # the trained actor as a policy
    obs = np.zeros((3, task.observation_dim), np.float32)
    actions = np.asarray(result.policy()(obs))
    assert actions.shape == (3, task.control_dim) and np.all(np.abs(actions) <= 1)


def test_a_budget_change_reuses_the_compiled_update_step(run_a, request):
    """Configs that differ only in their run section share the compiled update: the interrupted run's two sessions
    (CONFIG_FIRST, another total_updates, then CONFIG) compile no update step after the straight run's."""
    assert CONFIG_FIRST != CONFIG and CONFIG_FIRST.update == CONFIG.update
    compiled = (update.run_updates._cache_size(), update.run_std_updates._cache_size())
    request.getfixturevalue("run_b")
    assert (update.run_updates._cache_size(), update.run_std_updates._cache_size()) == compiled


def test_resume_is_the_uninterrupted_run(run_a, run_b):
    first, resumed = run_b
    assert first.progress.iteration == 1 and first.progress.updates == 20 and len(first.metrics) == 1
    assert resumed.progress.iteration == 2 and resumed.progress.updates == 40
    _assert_same_state(resumed.state, run_a.state)
    a_prog, b_prog = dataclasses.asdict(run_a.progress), dataclasses.asdict(resumed.progress)
    assert a_prog.pop("wall_seconds") > 0 and b_prog.pop("wall_seconds") >= first.progress.wall_seconds
    assert a_prog == b_prog
    rows_a = _drop_wall_clock(_read_jsonl(run_a.run_dir / "metrics.jsonl"))
    rows_b = _drop_wall_clock(_read_jsonl(resumed.run_dir / "metrics.jsonl"))
    assert len(rows_a) == len(rows_b) == 2
    assert rows_a == rows_b
    assert _drop_wall_clock(_json_rows(resumed.metrics)) == rows_a


def test_resume_with_another_config_or_seed_is_refused(run_a, tmp_path):
    run_dir = tmp_path / "copy"
    shutil.copytree(run_a.run_dir, run_dir)
    before = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}
    with pytest.raises(ValueError, match="another configuration.*batch_size"):
        training.train(TASK_ID, CONFIG.replace(batch_size=32), run_dir=run_dir, resume=True, progress=False)
    with pytest.raises(ValueError, match="seed"):
        training.train(TASK_ID, CONFIG, seed=1, run_dir=run_dir, resume=True, progress=False)
    with pytest.raises(FileExistsError, match="resume"):
        training.train(TASK_ID, CONFIG, run_dir=run_dir, progress=False)
    # a refused call leaves the run directory as it was
    assert {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()} == before
    assert len(checkpoint.list_checkpoints(run_dir / "checkpoints")) == 2


def test_invalid_arguments_raise_value_error():
    with pytest.raises(ValueError, match="batch_size"):
        CactoConfig.for_task(TASK_ID, batch_size=-64)
    with pytest.raises(ValueError, match="critic_activation"):
        CactoConfig.for_task(TASK_ID, network={"critic_activation": "tanh"})
    with pytest.raises(ValueError, match="critic_activation"):
        NetworkConfig(critic_activation="sigmoid")
    with pytest.raises(ValueError, match="unknown algo"):
        CactoConfig.for_task(TASK_ID, "ddpg")
    with pytest.raises(ValueError, match="critic_loss"):
        CactoConfig().replace(critic_loss="huber")
    with pytest.raises(ValueError, match="target_rate"):
        CactoConfig().replace(target_rate=0.0)
    with pytest.raises(ValueError, match="updates_schedule"):
        CactoConfig().replace(updates_schedule=())
    with pytest.raises(ValueError, match="td_n"):
        CactoConfig().replace(td_n=0)
    with pytest.raises(ValueError, match="critic_widths"):
        NetworkConfig(critic_widths=(16, 0))
    with pytest.raises(ValueError, match="max_minutes"):
        CactoConfig().replace(max_minutes=-1.0)
    with pytest.raises(ValueError, match="reduced_fraction"):
        CactoConfig().replace(reduced_fraction=0.0)
    with pytest.raises(ValueError, match="reduced_fraction"):
        CactoConfig().replace(reduced_fraction=1.5)
    with pytest.raises(ValueError, match="start_sampling"):
        CactoConfig().replace(start_sampling="stratified")
    with pytest.raises(ValueError, match="std_critic"):
        CactoConfig().replace(start_sampling="biased", std_critic=False)
    with pytest.raises(ValueError, match="oversampling"):
        CactoConfig().replace(oversampling=0)
    with pytest.raises(ValueError, match="std_critic_lr"):
        CactoConfig().replace(std_critic_lr=0.0)
    with pytest.raises(ValueError, match="seed"):
        training.train(TASK_ID, CONFIG, seed=-1, progress=False)
    with pytest.raises(ValueError, match="run_dir"):
        training.train(TASK_ID, CONFIG, resume=True, progress=False)


# ---- presets ------------------------------------------------------------------------------------------------


def test_presets_and_per_task_table():
    sl = CactoConfig.for_task(TASK_ID, "cacto-sl")
    plain = CactoConfig.for_task(TASK_ID, "cacto")
    assert (sl.algo, sl.network.critic_activation, sl.critic_loss) == ("cacto-sl", "siren", "sobolev")
    assert (plain.algo, plain.network.critic_activation, plain.critic_loss) == ("cacto", "relu", "value")
    for cfg in (sl, plain):  # the point-mass row of the authors' code, but TD(T = 200) and batch 512 (a CPU's)
        assert (cfg.to_problems, cfg.total_updates, cfg.td_n, cfg.batch_size, cfg.buffer_size) == (
            300,
            30_000,
            200,
            512,
            2**17,
        )
        assert (cfg.actor_lr, cfg.critic_lr, cfg.actor_weight_decay, cfg.critic_weight_decay) == (
            1e-3,
            5e-4,
            1e-3,
            1e-1,
        )
        assert cfg.network.critic_widths == (64, 64, 128, 128) and cfg.network.actor_widths == (256, 256)
        assert cfg.network.actor_leaky_slope == 0.3 and (cfg.network.siren_omega0, cfg.network.siren_c) == (1.0, 6.0)
        assert cfg.updates_schedule == (1000, 4000, 7000, 10000, 13000, 15000) and cfg.target_rate == 1e-3
        assert cfg.gradient_weight == 1e3
    assert [sl.updates_at(i) for i in range(8)] == [1000, 4000, 7000, 10000, 13000, 15000, 15000, 15000]
    # CACTO-BIC (the default): CACTO-SL's critic, the std-critic, N' = N / 4 biased of 10 N' candidates
    bic = CactoConfig.for_task(TASK_ID)
    assert bic == CactoConfig.for_task(TASK_ID, "cacto-bic") and bic.algo == "cacto-bic"
    assert (bic.network.critic_activation, bic.critic_loss, bic.std_critic) == ("siren", "sobolev", True)
    assert (bic.start_sampling, bic.oversampling, bic.reduced_fraction) == ("biased", 10, 0.25)
    assert (bic.std_critic_lr, bic.std_critic_weight_decay) == (1e-3, 1e-1)
    assert [bic.problems_at(i) for i in range(3)] == [300, 75, 75]
    assert bic.total_updates == sl.total_updates and bic.updates_schedule == sl.updates_schedule
    for cfg in (sl, plain):  # full uniform batches, no std-critic
        assert (cfg.std_critic, cfg.start_sampling, cfg.problems_at(1)) == (False, "uniform", 300)
    assert CactoConfig.for_task("CactoSingleIntegrator-v0").td_n == 25
    car = CactoConfig.for_task("CactoDubinsCar-v0")
    assert (car.to_problems, car.total_updates, car.buffer_size, car.actor_weight_decay) == (500, 300_000, 2**19, 1e-2)
    # the car's row replaces the presets' start sampling and std-critic, and adds exploration (docs/algorithm.md)
    assert (car.start_sampling, car.std_critic, car.reduced_fraction, car.to_explore) == ("uniform", False, 0.25, 8)
    assert (car.td_n, car.batch_size, car.start_rest_fraction, car.to_keep_capped) == (200, 512, 0.5, True)
    arm = CactoConfig.for_task("CactoManipulator-v0")  # the car's row with the gradient weight 10
    assert (arm.to_problems, arm.total_updates, arm.td_n, arm.batch_size, arm.gradient_weight) == (
        550,
        330_000,
        100,
        512,
        10.0,
    )
    assert (arm.start_sampling, arm.std_critic, arm.to_explore, arm.to_keep_capped) == ("uniform", False, 8, True)
    # a registered task missing from the table gets the row derived from its dimensions and horizon (the third
    # party's pendulum: n 3, m 1, T 60): N = 50 (n + m), 100 N updates, Monte-Carlo TD(T), the first phase in the
    # buffer; an id that is not registered gets the generic row
    derived = CactoConfig.for_task(THIRD_PARTY_ID)
    assert (derived.to_problems, derived.total_updates, derived.td_n) == (200, 20_000, 60)
    assert (derived.batch_size, derived.buffer_size) == (512, 2**15)
    assert derived == CactoConfig.for_task("Unregistered-v0", task=cacto_envs.make_task(THIRD_PARTY_ID))
    generic = CactoConfig.for_task("Unregistered-v0")
    assert (generic.to_problems, generic.total_updates, generic.td_n) == (200, 20_000, 25)
    # a network dict override merges with the preset; overrides win over the table
    merged = CactoConfig.for_task(TASK_ID, "cacto", network={"critic_widths": (8,)}, td_n=7)
    assert merged.network.critic_activation == "relu" and merged.network.critic_widths == (8,) and merged.td_n == 7
    assert CactoConfig.from_dict(json.loads(json.dumps(merged.to_dict()))) == merged
    hash(merged)  # a static jit argument


# ---- a third-party task -------------------------------------------------------------------------------------


def test_third_party_task_trains_and_is_evaluated_on_sampled_states(monkeypatch):
    # 16 evaluation states instead of 64: the evaluation then reuses the TO phase's compiled batch (speed only)
    monkeypatch.setattr(training, "GENERIC_EVAL_STATES", 16)
    config = CactoConfig.for_task(
        THIRD_PARTY_ID,
        total_updates=20,
        updates_schedule=(20,),
        batch_size=64,
        to_problems=16,
        chunk=10,
        buffer_size=4096,
        network=NET,
    )
    task = cacto_envs.make_task(THIRD_PARTY_ID)
    params = task.default_params()
    result = training.train(THIRD_PARTY_ID, config, seed=3, progress=False)
    assert result.run_dir is None and result.progress.updates == 20 and len(result.metrics) == 1
    row = result.metrics[0]
    for key in ("critic_loss", "actor_loss", "value_error", "gradient_error", "to_mean_cost"):
        assert math.isfinite(row[key]), key
    assert row["buffer_size"] == (16 - row["to_failed"]) * (task.horizon + 1)
    # no Hard Region grid: the fixed sample of start states, scored without a reference (R, G undefined)
    evalset = training.evaluation_set(task, params)
    assert evalset.kind == "sampled start states" and evalset.reference is None
    keys = jax.random.split(jax.random.PRNGKey(0), 16)
    expected = np.stack([np.asarray(task.sample_initial_state(k, params)) for k in keys])
    np.testing.assert_allclose(evalset.x0s, expected, rtol=1e-6)
    assert set(result.final_eval) == {"policy", "naive"}
    assert result.final_eval["policy"]["n"] == 16 == result.final_eval["naive"]["n"]
    assert math.isfinite(result.final_eval["policy"]["mean_cost"])
    assert math.isnan(result.final_eval["policy"]["best_basin_rate"])
    np.testing.assert_allclose(result.final_eval["naive"]["mean_cost"], evalset.rows["naive"].mean_cost)


# ---- learning (slow) ----------------------------------------------------------------------------------------


@pytest.mark.slow
def test_cacto_sl_beats_the_naive_warm_start_on_the_point_mass():
    """The main job's budget: the default CACTO-SL point-mass run, stopped after 9 minutes."""
    config = CactoConfig.for_task(TASK_ID, "cacto-sl", max_minutes=9)
    result = training.train(TASK_ID, config, seed=0, progress=False)
    policy, naive = result.final_eval["policy"], result.final_eval["naive"]
    assert policy["mean_cost"] < naive["mean_cost"], (policy, naive)
    if evaluate.load_reference(TASK_ID) is None:
        pytest.fail("no committed reference optimum (cacto_algo/data/reference_optimum.json): R is undefined")
    assert policy["best_basin_rate"] > naive["best_basin_rate"], (policy, naive)
