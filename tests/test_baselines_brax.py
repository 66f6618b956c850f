"""The Brax baselines (baselines/brax_agents.py): the hyperparameter table, argument checks, the checkpoint schedule,
and tiny real trainings (Brax compiles a lot: one PPO run in the default suite; SAC and the early stops are slow)."""

import json
import time

import numpy as np
import pytest

from baselines.api import Budget
from baselines.brax_agents import HYPERPARAMS, BraxPolicy, BraxPPO, BraxSAC, EpochSchedule
from cacto_envs.registry import list_tasks, make_task

#: tiny batch structures: E = 4 * 8 * 2 = 64 env steps per PPO training step, 4 per SAC step after a 64-step prefill
TINY_PPO = {
    "num_envs": 4,
    "batch_size": 4,
    "num_minibatches": 2,
    "unroll_length": 8,
    "num_updates_per_batch": 1,
    "policy_hidden_layer_sizes": [16, 16],
    "value_hidden_layer_sizes": [16, 16],
}
TINY_SAC = {
    "num_envs": 4,
    "batch_size": 16,
    "grad_updates_per_step": 1,
    "min_replay_size": 64,
    "max_replay_size": 2048,
    "hidden_layer_sizes": [16, 16],
}
SLEEP = 0.2


def _train(baseline, task_id, budget, run_dir, stop_at=None):
    """Train with a callback that sleeps SLEEP s (and returns True at checkpoint ``stop_at``); the calls' log."""
    log = []

    def callback(checkpoint, policy):
        log.append((checkpoint, time.perf_counter(), policy))
        time.sleep(SLEEP)
        return stop_at is not None and len(log) == stop_at

    start = time.perf_counter()
    policy = baseline.train(task_id, seed=0, budget=budget, callback=callback, run_dir=run_dir)
    return policy, log, time.perf_counter() - start


def _check_run(task_id, policy, log, elapsed, run_dir, expected_steps):
    """The checkpoint contract of baselines.api on a finished run."""
    checkpoints = [c for c, _, _ in log]
    assert [c.env_steps for c in checkpoints] == expected_steps
    assert [c.final for c in checkpoints] == [False] * (len(log) - 1) + [True]
    walls = [c.wall_seconds for c in checkpoints]
    assert all(b > a for a, b in zip(walls, walls[1:], strict=False)) and walls[0] > 0
    assert [c.updates for c in checkpoints] == sorted(c.updates for c in checkpoints) and checkpoints[0].updates > 0
    # the callback's own sleep is not training time: between two callbacks, wall time grows by less than the
    # real time minus the previous callback's sleep, and the last one is below the whole call minus all sleeps
    for (c0, t0, _), (c1, t1, _) in zip(log, log[1:], strict=False):
        assert c1.wall_seconds - c0.wall_seconds <= (t1 - t0) - SLEEP + 1e-3
    assert walls[-1] <= elapsed - SLEEP * len(log)

    task = make_task(task_id)
    obs = np.random.default_rng(0).normal(size=(7, task.observation_dim)).astype(np.float32)
    actions = policy.act(obs)
    assert actions.shape == (7, task.control_dim) and actions.dtype == np.float32
    assert np.all(np.abs(actions) <= 1.0) and np.array_equal(actions, policy.act(obs))  # deterministic
    single = policy(obs[0])
    assert single.shape == (task.control_dim,) and np.allclose(single, actions[0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(policy.jax_policy()(obs)), actions, atol=1e-6)
    assert policy.framework == "brax"
    np.testing.assert_array_equal(log[-1][2].act(obs), actions)  # the final checkpoint's policy is the one returned

    for c in checkpoints:
        saved = run_dir / f"policy_{c.env_steps}"
        assert (saved / "params.pkl").is_file() and (saved / "network.json").is_file()
    loaded = BraxPolicy.load(run_dir / f"policy_{checkpoints[-1].env_steps}", task_id)
    np.testing.assert_array_equal(loaded.act(obs), actions)
    saved_again = policy.save(run_dir / "again")
    np.testing.assert_array_equal(BraxPolicy.load(saved_again, task_id).act(obs), actions)
    with pytest.raises(ValueError):
        BraxPolicy.load(saved_again, "CactoToy1D-v0" if task_id != "CactoToy1D-v0" else "CactoPointMass-v0")


# ---- no training -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("cls", [BraxPPO, BraxSAC])
def test_hyperparameters_resolve_to_json(cls):
    baseline = cls()
    assert baseline.library == "brax" and baseline.name == f"brax-{baseline.algorithm}"
    for task_id in list_tasks():
        hp = baseline.hyperparameters(task_id)
        assert json.loads(json.dumps(hp)) == hp
        assert hp["episode_length"] == make_task(task_id).horizon
        assert set(HYPERPARAMS[baseline.algorithm]["defaults"]) | {"episode_length"} == set(hp)
    assert baseline.hyperparameters("CactoPointMass-v0")["discounting"] == 0.995
    assert cls({"learning_rate": 1e-5}).hyperparameters("CactoToy1D-v0")["learning_rate"] == 1e-5
    with pytest.raises(ValueError):
        cls({"learning_rat": 1e-5})


@pytest.mark.parametrize("cls", [BraxPPO, BraxSAC])
def test_unknown_task_and_bad_seed(cls, tmp_path):
    budget = Budget(env_steps=1000)
    with pytest.raises(ValueError, match="unknown task"):
        cls().train("NoSuchTask-v0", 0, budget)
    with pytest.raises(ValueError, match="unknown task"):
        cls().hyperparameters("NoSuchTask-v0")
    for seed in (-1, 2**32, 1.5, True, "0", None):
        with pytest.raises(ValueError, match="seed"):
            cls().train("CactoToy1D-v0", seed, budget)
    with pytest.raises(TypeError):
        cls().train("CactoToy1D-v0", 0, 1000)


def test_sac_budget_must_exceed_the_prefill():
    with pytest.raises(ValueError, match="prefill"):
        BraxSAC(TINY_SAC).train("CactoToy1D-v0", 0, Budget(env_steps=64))


def test_schedule_env_steps_rounds_up_to_the_batch_structure():
    schedule = EpochSchedule(
        Budget(env_steps=1000, checkpoints=3), offset=0, env_steps_per_step=64, wall_check_env_steps=1
    )
    # c = ceil(1000 / (3 * 64)) = 6 training steps per checkpoint, one epoch each
    assert (schedule.steps_per_epoch, schedule.epochs, schedule.num_timesteps) == (6, 3, 1152)
    assert [schedule.at_epoch_end(s, 1.0 * s) for s in (384, 768, 1152)] == [
        (True, False, False),
        (True, False, False),
        (True, True, False),
    ]
    sac = EpochSchedule(Budget(env_steps=1024, checkpoints=3), offset=64, env_steps_per_step=4, wall_check_env_steps=1)
    assert (sac.steps_per_epoch, sac.epochs, sac.num_timesteps) == (80, 3, 1024)


def test_schedule_with_a_wall_budget():
    # env steps and wall time: epochs of round(128 / 64) = 2 training steps; checkpoints at the first epoch end at
    # or past each of the budget's targets; the wall budget stops it early
    both = EpochSchedule(Budget(env_steps=1000, wall_seconds=10.0, checkpoints=2), 0, 64, 128)
    assert (both.steps_per_epoch, both.epochs, both.num_timesteps) == (2, 8, 1024)
    assert both.at_epoch_end(128, 1.0) == (False, False, False)
    assert both.at_epoch_end(512, 2.0) == (True, False, False)  # target 500
    assert both.at_epoch_end(640, 10.5) == (True, True, True)  # out of time
    # wall time alone: checkpoints at i * wall / K training seconds, the last one final and stopping
    wall = EpochSchedule(Budget(wall_seconds=9.0, checkpoints=3), 0, 64, 640)
    assert wall.steps_per_epoch == 10 and wall.num_timesteps >= 2**39
    got = [wall.at_epoch_end(640 * i, t) for i, t in enumerate((1.0, 3.5, 4.0, 8.0, 9.1), start=1)]
    assert got == [
        (False, False, False),
        (True, False, False),
        (False, False, False),
        (True, False, False),
        (True, True, True),
    ]


# ---- tiny real trainings ---------------------------------------------------------------------------------------


@pytest.mark.slow  # the default run is near its 10-minute budget on 2 cores
def test_brax_ppo_trains_with_checkpoints(tmp_path):
    task_id = "CactoPointMass-v0"
    policy, log, elapsed = _train(BraxPPO(TINY_PPO), task_id, Budget(env_steps=150, checkpoints=3), tmp_path)
    # 150 steps, 3 checkpoints, 64 env steps per training step: one training step per checkpoint, 192 steps
    _check_run(task_id, policy, log, elapsed, tmp_path, expected_steps=[64, 128, 192])
    assert [c.updates for c, _, _ in log] == [2, 4, 6]  # num_minibatches * num_updates_per_batch per step


@pytest.mark.slow
def test_brax_sac_trains_with_checkpoints(tmp_path):
    task_id = "CactoToy1D-v0"
    policy, log, elapsed = _train(BraxSAC(TINY_SAC), task_id, Budget(env_steps=1000, checkpoints=3), tmp_path)
    # prefill 64, then ceil(936 / (3 * 4)) = 78 training steps of 4 env steps per checkpoint
    _check_run(task_id, policy, log, elapsed, tmp_path, expected_steps=[376, 688, 1000])
    assert [c.updates for c, _, _ in log] == [78, 156, 234]


@pytest.mark.slow
@pytest.mark.parametrize("cls, tiny", [(BraxPPO, TINY_PPO), (BraxSAC, TINY_SAC)])
def test_wall_time_budget_stops_training(cls, tiny, tmp_path):
    # epochs of 64 env steps; the step budget is far away, so the clock stops it
    baseline = cls({**tiny, "wall_check_env_steps": 64})
    policy, log, elapsed = _train(baseline, "CactoToy1D-v0", Budget(env_steps=10**7, wall_seconds=3.0), tmp_path)
    final = log[-1][0]
    assert final.final and final.wall_seconds >= 3.0 and final.env_steps < 10**6
    assert sum(c.final for c, _, _ in log) == 1
    np.testing.assert_array_equal(policy.act(np.zeros((2, 2), np.float32)), log[-1][2].act(np.zeros((2, 2))))


@pytest.mark.slow
def test_callback_returning_true_stops_training(tmp_path):
    policy, log, _ = _train(BraxPPO(TINY_PPO), "CactoToy1D-v0", Budget(env_steps=640, checkpoints=5), tmp_path, 2)
    assert [c.env_steps for c, _, _ in log] == [128, 256] and not any(c.final for c, _, _ in log)
    np.testing.assert_array_equal(policy.act(np.ones((3, 2))), log[-1][2].act(np.ones((3, 2))))


@pytest.mark.slow
def test_jax_policy_drives_cacto_rollouts(tmp_path):
    import jax

    from cacto_algo.evaluate import policy_rollout

    policy, _, _ = _train(BraxPPO(TINY_PPO), "CactoPointMass-v0", Budget(env_steps=64, checkpoints=1), tmp_path)
    task = make_task("CactoPointMass-v0")
    x0s = jax.vmap(lambda k: task.sample_initial_state(k, task.default_params()))(
        jax.random.split(jax.random.PRNGKey(0), 3)
    )
    np.testing.assert_allclose(
        np.asarray(policy_rollout(task, policy.jax_policy(), x0s)),
        policy_rollout(task, policy, x0s, host=True),
        atol=1e-5,
    )


@pytest.mark.parametrize("cls", [BraxPPO, BraxSAC])
def test_brax_is_not_resumable(cls, tmp_path):
    """Brax's train owns its loop and state (the module docstring): a resume is refused before any training."""
    assert cls.resumable is False
    with pytest.raises(ValueError, match="cannot resume"):
        cls().train("CactoToy1D-v0", 0, Budget(env_steps=1000), run_dir=tmp_path, resume=True)
