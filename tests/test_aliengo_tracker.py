"""The AlienGO tracker's library (cacto_algo.aliengo.tracker*): its settings, its run directories (npz checkpoints
and the older pickles), load_policy, and (slow) a tiny training run that resumes."""

from __future__ import annotations

import dataclasses
import pickle

import jax
import numpy as np
import pytest

from cacto_algo.aliengo import tracker, tracker_runs, tracker_train
from cacto_algo.cat import core, host_ppo
from cacto_algo.cat.brax_ppo import Learner
from cacto_envs.tasks.aliengo import tracking


def _settings(**overrides) -> dict:
    cfg = tracker.ppo_config(num_envs=2, batch_size=2, num_minibatches=1, unroll_length=3, epoch_steps=1)
    return tracker.run_settings(cfg, seed=0, eval_envs=2, epoch_steps=1, eval_every=1, backend="mujoco", **overrides)


def _host_snapshot(settings: dict, env_steps: int = 12) -> host_ppo.HostSnapshot:
    """A snapshot with non-trivial arrays: fresh networks, running maxima after one update, a split key."""
    cfg = tracker.config_of(settings)
    learner = Learner(cfg, tracking.OBSERVATION_DIM, tracking.ACTION_DIM)
    training_state = learner.init(jax.random.PRNGKey(1), jax.random.PRNGKey(2))
    cat, _ = core.update(core.init(tracker.cat_spec()), np.linspace(-1.0, 1.0, 16).reshape(2, 8))
    arrays = (training_state, cat, jax.random.split(jax.random.PRNGKey(3))[0])
    # through jit, as a training step hands them over (a fresh normalizer's std_eps is a Python float before)
    return host_ppo.HostSnapshot(*jax.device_get(jax.jit(lambda a: a)(arrays)), env_steps)


def _assert_same_snapshot(a, b):
    assert type(a) is type(b) and int(a.env_steps) == int(b.env_steps)
    leaves_a, tree_a = jax.tree_util.tree_flatten(tuple(a[:3]))
    leaves_b, tree_b = jax.tree_util.tree_flatten(tuple(b[:3]))
    assert tree_a == tree_b
    for x, y in zip(leaves_a, leaves_b):
        assert np.asarray(x).dtype == np.asarray(y).dtype
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_the_settings_layout_leaves_default_options_out():
    cfg = tracker.ppo_config()
    plain = tracker.run_settings(cfg, seed=0, eval_envs=16, epoch_steps=2, eval_every=5)
    assert set(plain) == {"ppo", "seed", "eval_envs", "epoch_steps", "eval_every"}
    assert tracker.config_of(plain) == cfg and tracker.backend_of(plain) == "mjx"
    assert cfg.episode_length == tracker.plan_steps() and cfg.env_steps_per_training_step == 64 * 4 * 20
    full = tracker.run_settings(
        cfg, 0, 16, 2, 5, backend="mujoco", sigma_feet=0.1, plan_pool="pool.npz", pool_fraction=0.25, init_from="A"
    )
    assert full["backend"] == "mujoco" and full["plan_pool"] == {"file": "pool.npz", "fraction": 0.25}
    assert full["sigma_feet"] == 0.1 and full["init_from"] == "A"
    assert tracker.task_config_of(full).reward.sigma_feet == 0.1
    assert tracker.task_config_of(plain) == tracking.TrackingConfig()
    with pytest.raises(ValueError, match="backend"):
        tracker.run_settings(cfg, 0, 16, 2, 5, backend="gpu")
    options = tracker_train.TrackerOptions(minutes=1.0, sigma_feet=0.1)
    assert options.settings() == tracker.run_settings(cfg, 0, 16, 2, 5, sigma_feet=0.1)
    with pytest.raises(ValueError, match="mujoco"):
        tracker_train.TrackerOptions(minutes=1.0, plan_pool="pool.npz")
    with pytest.raises(ValueError, match="pool_fraction"):
        tracker_train.TrackerOptions(minutes=1.0, backend="mujoco", pool_fraction=0.0)
    stance = tracker.STANCE
    assert stance.stop - stance.start == 4 and tracker.FOOT_ERRORS.stop - tracker.FOOT_ERRORS.start == 8


def test_a_checkpoint_holds_the_snapshot_exactly_and_load_policy_reads_it(tmp_path):
    settings = _settings()
    snapshot = _host_snapshot(settings)
    curve = [{"env_steps": 0, "epoch": 0, "eval_reward": 0.25}]
    path = tracker_runs.save(tmp_path, snapshot, settings, curve, elapsed_s=3.5, epochs=2)
    assert path.name == "ckpt_000002" and tracker_runs.has_checkpoint(tmp_path)
    saved = tracker_runs.read(tmp_path)
    _assert_same_snapshot(saved.snapshot, snapshot)
    assert saved.settings == settings and saved.curve == curve and saved.epochs == 2 and saved.elapsed_s == 3.5
    assert saved.snapshot.cat.spec == tracker.cat_spec()

    policy = tracker_runs.load_policy(tmp_path)
    assert policy.env_steps == 12
    obs = np.random.default_rng(0).normal(size=tracking.OBSERVATION_DIM).astype(np.float32)
    ts = snapshot.training_state
    make = tracker.make_policy_fn(tracker.config_of(settings))
    expected, _ = make((ts.normalizer_params, ts.params.policy), deterministic=True)(obs, jax.random.PRNGKey(5))
    action = policy(obs)
    assert action.shape == (tracking.ACTION_DIM,)
    np.testing.assert_allclose(action, np.asarray(expected), rtol=1e-5, atol=1e-6)

    # a later epoch is the newest; the start point resumes from it, and refuses other settings
    tracker_runs.save(tmp_path, _host_snapshot(settings, env_steps=18), settings, curve, elapsed_s=5.0, epochs=3)
    options = tracker_train.TrackerOptions(
        minutes=1.0, backend="mujoco", num_envs=2, batch_size=2, num_minibatches=1, unroll_length=3, epoch_steps=1
    )
    options = dataclasses.replace(options, eval_envs=2, eval_every=1)
    assert options.settings() == settings
    point = tracker_train.start_point(tmp_path, options, resume=True, log=lambda line: None)
    assert point.resumed and point.epochs == 3 and point.snapshot.env_steps == 18 and point.elapsed_s == 5.0
    assert tracker_train.start_point(tmp_path, options, resume=False, log=lambda line: None).snapshot is None
    with pytest.raises(ValueError, match="other settings"):
        tracker_train.start_point(tmp_path, dataclasses.replace(options, seed=1), resume=True, log=lambda line: None)
    with pytest.raises(FileNotFoundError, match="no tracker checkpoint"):
        tracker_runs.read(tmp_path / "nothing")


def test_a_run_of_the_older_pickle_layout_still_loads(tmp_path):
    settings = _settings()
    snapshot = _host_snapshot(settings)
    payload = {"snapshot": snapshot, "curve": [], "elapsed_s": 1.0, "epochs": 1, "settings": settings}
    # the classes as such a file names them: the learner lived in baselines.cat then (protocol 0 names them as text)
    legacy = pickle.dumps(payload, protocol=0).replace(b"cacto_algo.cat", b"baselines.cat")
    assert b"baselines.cat.host_ppo" in legacy
    (tmp_path / tracker_runs.LEGACY_CHECKPOINT).write_bytes(legacy)
    saved = tracker_runs.read(tmp_path)
    _assert_same_snapshot(saved.snapshot, snapshot)
    assert saved.settings == settings and saved.epochs == 1
    assert tracker_runs.load_policy(tmp_path / tracker_runs.LEGACY_CHECKPOINT).env_steps == 12


@pytest.mark.slow  # ~40 s: two one-epoch trainings on the MuJoCo vector env and their evaluations
def test_a_tiny_training_run_checkpoints_and_resumes(tmp_path):
    options = tracker_train.TrackerOptions(
        minutes=0.0,
        backend="mujoco",
        num_envs=2,
        batch_size=2,
        num_minibatches=1,
        unroll_length=3,
        epoch_steps=1,
        eval_every=1,
        eval_envs=2,
    )
    rows = []
    first = tracker_train.train(tmp_path, options, on_eval=rows.append, log=lambda line: None)
    assert first.epochs == 1 and first.result.env_steps == 6
    assert [r["env_steps"] for r in first.curve] == [0, 6] and rows == first.curve[1:]
    saved = tracker_runs.read(tmp_path)
    assert saved.curve == first.curve and saved.epochs == 1 and saved.snapshot.env_steps == 6
    np.testing.assert_array_equal(
        np.asarray(jax.tree.leaves(saved.snapshot.training_state.params.policy)[0]),
        np.asarray(jax.tree.leaves(first.result.params[1])[0]),
    )
    more = tracker_train.train(tmp_path, options, resume=True, log=lambda line: None)
    assert more.epochs == 2 and more.result.env_steps == 12 and [r["env_steps"] for r in more.curve] == [0, 6, 12]
    assert tracker_runs.load_policy(tmp_path).env_steps == 12
