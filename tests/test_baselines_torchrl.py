"""The TorchRL baselines (baselines/torchrl_agents.py): budgets, checkpoints, callbacks, the policy and its files.

Tiny budgets (a few hundred env steps, small collector batches through the constructor's overrides) on
CactoToy1D-v0 for PPO and CactoPointMass-v0 for SAC (a 2-D action); each training run is shared by the tests that
read it."""

from __future__ import annotations

import json
import shutil
import time

import gymnasium as gym
import numpy as np
import pytest
import torch

import cacto_envs
from baselines import registry
from baselines.api import Baseline, Budget, Checkpoint, saved_progress
from baselines.torchrl_agents import HYPERPARAMS, SOURCES, TorchRLPolicy, TorchRLPPO, TorchRLSAC

TOY = "CactoToy1D-v0"
PM = "CactoPointMass-v0"
PPO_SMALL = {"num_envs": 4, "frames_per_batch": 100, "mini_batch_size": 50, "ppo_epochs": 2}
SAC_SMALL = {"num_envs": 4, "frames_per_batch": 100, "init_random_frames": 100, "batch_size": 32, "utd_ratio": 0.1}
SLEEP = 0.2


def _record(sleep: float = SLEEP, stop_at: int | None = None):
    """A callback that records (checkpoint, policy, perf_counter at entry), sleeps, and stops at call ``stop_at``."""
    calls = []

    def callback(ckpt: Checkpoint, policy):
        calls.append((ckpt, policy, time.perf_counter()))
        time.sleep(sleep)
        return stop_at is not None and len(calls) >= stop_at

    return calls, callback


def _train(baseline: Baseline, task_id: str, run_dir, budget: Budget):
    calls, callback = _record()
    t0 = time.perf_counter()
    policy = baseline.train(task_id, seed=0, budget=budget, callback=callback, run_dir=run_dir)
    return {
        "baseline": baseline,
        "task_id": task_id,
        "calls": calls,
        "policy": policy,
        "run_dir": run_dir,
        "total": time.perf_counter() - t0,
    }


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    return _train(TorchRLPPO(PPO_SMALL), TOY, tmp_path_factory.mktemp("ppo"), Budget(env_steps=300, checkpoints=3))


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory):
    return _train(TorchRLSAC(SAC_SMALL), PM, tmp_path_factory.mktemp("sac"), Budget(env_steps=300, checkpoints=3))


@pytest.fixture(params=["ppo", "sac"])
def run(request):
    return request.getfixturevalue(f"{request.param}_run")


def _obs(task_id: str, n: int, seed: int = 0) -> np.ndarray:
    task = cacto_envs.make_task(task_id)
    return np.random.default_rng(seed).normal(0.0, 2.0, (n, task.observation_dim)).astype(np.float32)


# ---- checkpoints and budget ------------------------------------------------------------------------------------


def test_checkpoints_at_the_budget_steps(run):
    ckpts = [c for c, _, _ in run["calls"]]
    assert [c.env_steps for c in ckpts] == [100, 200, 300]
    assert [c.final for c in ckpts] == [False, False, True]
    updates = [c.updates for c in ckpts]
    assert updates[-1] > 0 and updates == sorted(updates)
    walls = [c.wall_seconds for c in ckpts]
    assert all(b > a for a, b in zip(walls, walls[1:])) and walls[0] > 0


def test_wall_seconds_exclude_the_callback(run):
    calls = run["calls"]
    for (c0, _, t0), (c1, _, t1) in zip(calls, calls[1:]):
        # between two callbacks the real clock also ran the first one's sleep; the training clock must not
        assert c1.wall_seconds - c0.wall_seconds <= (t1 - t0) - SLEEP + 0.02
    assert calls[-1][0].wall_seconds <= run["total"] - SLEEP * len(calls) + 0.02


def test_run_dir_holds_each_checkpoint_and_the_hyperparameters(run):
    run_dir = run["run_dir"]
    for ckpt, policy, _ in run["calls"]:
        saved = run_dir / f"policy_{ckpt.env_steps}"
        assert (saved / "policy.json").is_file() and (saved / "policy.pt").is_file()
        obs = _obs(run["task_id"], 6)
        np.testing.assert_array_equal(TorchRLPolicy.load(saved, run["task_id"]).act(obs), policy.act(obs))
    written = json.loads((run_dir / "hyperparameters.json").read_text())
    table = run["baseline"].hyperparameters(run["task_id"])
    assert set(written) == set(table) and written["frames_per_batch"] == 100
    # only SAC's replay storage is cut to what a 300-step run can fill
    assert {k for k in table if written[k] != table[k]} <= {"buffer_size"}


def test_checkpoint_policies_are_snapshots(run):
    first, last = run["calls"][0][1], run["calls"][-1][1]
    obs = _obs(run["task_id"], 16)
    # the first checkpoint's policy did not move with later training, and training did move the weights
    np.testing.assert_array_equal(
        first.act(obs), TorchRLPolicy.load(run["run_dir"] / "policy_100", run["task_id"]).act(obs)
    )
    assert not np.array_equal(first.act(obs), last.act(obs))
    np.testing.assert_array_equal(run["policy"].act(obs), last.act(obs))


def test_callback_returning_true_stops_training():
    for baseline, task_id, hp in ((TorchRLPPO(PPO_SMALL), TOY, PPO_SMALL), (TorchRLSAC(SAC_SMALL), PM, SAC_SMALL)):
        calls, callback = _record(sleep=0.0, stop_at=1)
        policy = baseline.train(task_id, 1, Budget(env_steps=100_000, checkpoints=1000), callback=callback)
        assert len(calls) == 1 and calls[0][0].env_steps == hp["frames_per_batch"] and not calls[0][0].final
        assert policy is calls[0][1]


class _Killed(Exception):
    """The process dying (simulated: raised from the callback, so nothing after it runs)."""


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_a_killed_run_resumes_to_the_same_checkpoints_from_the_saved_weights(algo, request, tmp_path):
    """Killed during the 2nd checkpoint's callback; resumed it calls back at the uninterrupted run's remaining
    checkpoints with its counters; resumed without updates (PPO: learning rate 0; SAC: a longer random phase; the
    saved optimizers keep SAC's rates) its policies have the saved checkpoint's weights."""
    full = request.getfixturevalue(f"{algo}_run")
    cls, hp = {"ppo": (TorchRLPPO, PPO_SMALL), "sac": (TorchRLSAC, SAC_SMALL)}[algo]
    task_id, budget = full["task_id"], Budget(env_steps=300, checkpoints=3)
    before = []

    def killed(ckpt, policy):
        if before:
            raise _Killed
        before.append(ckpt)

    with pytest.raises(_Killed):
        cls(hp).train(task_id, 0, budget, callback=killed, run_dir=tmp_path / "a")
    saved = saved_progress(tmp_path / "a")
    assert (saved.env_steps, saved.checkpoints_passed, saved.final) == (100, 1, False)
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    after = []
    cls(hp).train(task_id, 0, budget, callback=lambda c, p: after.append(c), run_dir=tmp_path / "a", resume=True)
    assert [(c.env_steps, c.updates, c.final) for c in before + after] == [
        (c.env_steps, c.updates, c.final) for c, _, _ in full["calls"]
    ]
    assert after[0].wall_seconds > saved.wall_seconds
    assert saved_progress(tmp_path / "a").final and len(list((tmp_path / "a").glob("state_*"))) == 1

    frozen, policies = cls({**hp, **({"lr": 0.0} if algo == "ppo" else {"init_random_frames": 300})}), []
    frozen.train(task_id, 0, budget, callback=lambda c, p: policies.append(p), run_dir=tmp_path / "b", resume=True)
    trained = TorchRLPolicy.load(tmp_path / "b" / "policy_100", task_id)._module.state_dict()
    for policy in policies[:1] if algo == "sac" else policies:  # SAC's update after the last batch is not frozen
        resumed = policy._module.state_dict()
        assert all(torch.equal(resumed[k], trained[k]) for k in trained)


def test_wall_budget_checkpoints_in_time_and_ends_with_final():
    calls, callback = _record()
    t0 = time.perf_counter()
    TorchRLPPO(PPO_SMALL).train(TOY, 0, Budget(wall_seconds=1.0, checkpoints=2), callback=callback)
    total = time.perf_counter() - t0
    ckpts = [c for c, _, _ in calls]
    assert 1 <= len(ckpts) <= 2 and ckpts[-1].final and not any(c.final for c in ckpts[:-1])
    assert ckpts[-1].wall_seconds >= 1.0
    assert ckpts[-1].wall_seconds <= total - SLEEP * len(ckpts) + 0.02  # the sleeps are not training time
    if len(ckpts) == 2:
        assert 0.5 <= ckpts[0].wall_seconds < ckpts[1].wall_seconds


def test_wall_budget_stops_before_the_step_budget():
    calls, callback = _record(sleep=0.0)
    TorchRLSAC(SAC_SMALL).train(TOY, 0, Budget(env_steps=10**7, wall_seconds=0.5, checkpoints=4), callback=callback)
    last = calls[-1][0]
    assert last.final and last.wall_seconds >= 0.5 and last.env_steps < 10**7
    assert all(not c.final for c, _, _ in calls[:-1])


def test_a_budget_smaller_than_one_batch_cuts_the_batch(tmp_path):
    calls, callback = _record(sleep=0.0)
    # num_envs 4 (default 8) reuses the vector env the other PPO runs compiled
    TorchRLPPO({"ppo_epochs": 1, "num_envs": 4}).train(
        TOY, 0, Budget(env_steps=40, checkpoints=2), callback=callback, run_dir=tmp_path
    )
    assert [(c.env_steps, c.final) for c, _, _ in calls] == [(40, True)]  # one batch passes both marks
    written = json.loads((tmp_path / "hyperparameters.json").read_text())
    assert written["frames_per_batch"] == 40 and written["mini_batch_size"] == 40


def test_same_seed_same_policy_and_the_global_rng_is_left_alone():
    budget = Budget(env_steps=100, checkpoints=1)
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    a = TorchRLPPO(PPO_SMALL).train(TOY, 5, budget)
    assert torch.equal(torch.rand(3), expected)
    b = TorchRLPPO(PPO_SMALL).train(TOY, 5, budget)
    c = TorchRLPPO(PPO_SMALL).train(TOY, 6, budget)
    obs = _obs(TOY, 8)
    np.testing.assert_array_equal(a.act(obs), b.act(obs))
    assert not np.array_equal(a.act(obs), c.act(obs))


# ---- the policy ------------------------------------------------------------------------------------------------


def test_policy_actions_have_the_action_shape_and_bounds(run):
    policy, task_id = run["policy"], run["task_id"]
    m = cacto_envs.make_task(task_id).control_dim
    assert policy.framework == "torchrl"
    obs = _obs(task_id, 5)
    actions = policy.act(obs)
    assert actions.shape == (5, m) and actions.dtype == np.float32
    assert np.all(np.abs(actions) <= 1.0)
    np.testing.assert_array_equal(policy.act(obs), actions)  # deterministic
    single = policy(obs[0])
    assert single.shape == (m,)
    np.testing.assert_allclose(single, actions[0], rtol=1e-6, atol=1e-7)
    extreme = np.concatenate([obs * 1e4, -obs * 1e4])
    assert np.all(np.abs(policy.act(extreme)) <= 1.0)
    assert policy.act(obs[:0]).shape == (0, m)


def test_policy_rejects_bad_observations(ppo_run):
    policy = ppo_run["policy"]
    with pytest.raises(ValueError, match=r"\[B, 2\]"):
        policy.act(np.zeros((3, 5), np.float32))
    with pytest.raises(ValueError, match="NaN"):
        policy.act(np.full((1, 2), np.nan, np.float32))


def test_save_load_gives_identical_actions(run, tmp_path):
    policy, task_id = run["policy"], run["task_id"]
    path = policy.save(tmp_path / "p")
    assert sorted(p.name for p in path.iterdir()) == ["policy.json", "policy.pt"]
    meta = json.loads((path / "policy.json").read_text())
    assert meta["framework"] == "torchrl" and meta["task_id"] == task_id
    loaded = type(policy).load(path, task_id)
    obs = _obs(task_id, 32, seed=3)
    np.testing.assert_array_equal(loaded.act(obs), policy.act(obs))
    other = TOY if task_id != TOY else PM
    with pytest.raises(ValueError, match="not for"):
        TorchRLPolicy.load(path, other)


# ---- the table, the registry, errors ---------------------------------------------------------------------------


@pytest.mark.parametrize("cls", [TorchRLPPO, TorchRLSAC])
def test_hyperparameters_are_json_and_complete(cls):
    baseline = cls()
    table = HYPERPARAMS[baseline.algorithm]
    assert set(SOURCES[baseline.algorithm]) == set(table["defaults"])  # every default says where it comes from
    for task_id in cacto_envs.list_tasks():
        hp = baseline.hyperparameters(task_id)
        assert json.loads(json.dumps(hp)) == hp
        assert hp["num_envs"] >= 1 and "gamma" in hp
        horizon = cacto_envs.make_task(task_id).horizon
        if task_id in table["tasks"]:
            assert hp["gamma"] == pytest.approx(1 - 1 / horizon)  # the documented rule
        else:  # a task without a row (e.g. the third-party one) gets the TorchRL example's defaults
            assert hp == table["defaults"]
    hp = baseline.hyperparameters(PM)
    sizes = ("policy_hidden", "value_hidden") if baseline.algorithm == "ppo" else ("hidden_sizes",)
    assert all(hp[k] for k in sizes)
    assert cls({"num_envs": 2}).hyperparameters(PM)["num_envs"] == 2
    hp["num_envs"] = -1  # a copy: the table is untouched
    assert baseline.hyperparameters(PM)["num_envs"] == table["defaults"]["num_envs"]
    with pytest.raises(ValueError, match="unknown"):
        cls({"no_such_knob": 1})


def test_registry_names():
    for name, cls, algorithm in (("torchrl-ppo", TorchRLPPO, "ppo"), ("torchrl-sac", TorchRLSAC, "sac")):
        baseline = registry.get(name)
        assert type(baseline) is cls and baseline.name == name
        assert baseline.library == "torchrl" and baseline.algorithm == algorithm


@pytest.mark.parametrize("cls", [TorchRLPPO, TorchRLSAC])
def test_clear_errors(cls):
    baseline = cls()
    with pytest.raises(gym.error.NameNotFound, match="CactoToy1D-v0"):
        baseline.hyperparameters("CactoToy1D-v9")
    budget = Budget(env_steps=10)
    with pytest.raises(gym.error.NameNotFound):
        baseline.train("NoSuchTask-v0", 0, budget)
    for seed in (-1, 1.5, "0", True, None):
        with pytest.raises(ValueError, match="seed"):
            baseline.train(TOY, seed, budget)
    with pytest.raises(TypeError, match="Budget"):
        baseline.train(TOY, 0, {"env_steps": 10})


# ---- learning (slow) -------------------------------------------------------------------------------------------


def _mean_return(policy, task_id: str, n: int = 64) -> float:
    env = gym.make_vec(task_id, num_envs=n, vectorization_mode="vector_entry_point")
    obs, _ = env.reset(seed=12345)
    total = np.zeros(n)
    for _ in range(env.unwrapped.task.horizon):
        obs, reward, _, _, _ = env.step(policy.act(obs))
        total += reward
    return float(total.mean())


@pytest.mark.slow
def test_sac_improves_the_mean_return_on_toy1d():
    returns = []
    TorchRLSAC({"init_random_frames": 2000}).train(
        TOY, 0, Budget(env_steps=6000, checkpoints=6), callback=lambda c, p: returns.append(_mean_return(p, TOY))
    )
    # the first checkpoint (1000 random-action steps, no update yet) is the untrained actor; the last comes 5000
    # gradient updates later (about a minute on one core)
    assert returns[-1] > returns[0] + 3.0, returns
