"""Brax CaT-PPO's checkpoint hook (train's resume= / snapshot_fn=, used by cacto_algo.aliengo.tracker_train): a run
stopped after one epoch, pickled on the host (or written as a cacto_algo.checkpoint, npz, and loaded into
``snapshot_template``) and resumed, ends where an uninterrupted run ends, bit for bit."""

from __future__ import annotations

import pickle

import jax
import numpy as np
import pytest

from cacto_algo import checkpoint
from cacto_algo.cat.brax_ppo import CaTPPOConfig, CaTPPOSnapshot, snapshot_template, train
from cacto_algo.cat.core import CaTSpec
from cacto_envs.adapters.brax import CactoBraxEnv
from tests.test_cat import BraxActionViolations

SPEC = CaTSpec.create({"action_soft": "soft", "action_hard": "hard"})


_ActionViolations = BraxActionViolations  # test_cat's: [|a| - 0.5, |a| - 0.95], reward + 1


@pytest.mark.slow  # three epoch compiles on CactoToy1D (~20 s)
def test_stop_pickle_resume_equals_an_uninterrupted_run(tmp_path):
    config = CaTPPOConfig(
        num_timesteps=3 * 64,
        episode_length=20,
        num_envs=4,
        batch_size=4,
        num_minibatches=2,
        unroll_length=8,
        num_updates_per_batch=1,
        num_evals=4,  # 3 epochs of 64 env steps
        policy_hidden_layer_sizes=(16, 16),
        value_hidden_layer_sizes=(16, 16),
    )
    env = _ActionViolations(CactoBraxEnv("CactoToy1D-v0"))
    full = train(env, SPEC, config, seed=3)
    assert full.env_steps == 192

    saved = []

    def stop_after_one(snapshot, metrics):
        host = CaTPPOSnapshot(*jax.device_get(tuple(snapshot[:3])), int(snapshot.env_steps))
        saved.append(pickle.dumps(host))
        checkpoint.save(
            tmp_path, tuple(host[:3]), checkpoint.Progress(iteration=1), extra={"env_steps": host.env_steps}
        )
        return True

    first = train(env, SPEC, config, seed=3, snapshot_fn=stop_after_one)
    assert first.env_steps == 64 and len(saved) == 1
    steps = []
    resumed = train(env, SPEC, config, seed=3, resume=pickle.loads(saved[0]), progress_fn=lambda s, m: steps.append(s))
    assert steps == [64, 128, 192] and resumed.env_steps == 192
    for a, b in zip(jax.tree.leaves(full.params), jax.tree.leaves(resumed.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for a, b in zip(jax.tree.leaves(full.env_state), jax.tree.leaves(resumed.env_state)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the same from the npz checkpoint, loaded into the template of the run's structure
    template = snapshot_template(env, SPEC, config)
    arrays, progress, extra, _ = checkpoint.load_latest(tmp_path, tuple(template[:3]))
    from_npz = train(env, SPEC, config, seed=3, resume=CaTPPOSnapshot(*arrays, extra["env_steps"]))
    assert progress.iteration == 1 and from_npz.env_steps == 192
    for a, b in zip(
        jax.tree.leaves((full.params, full.env_state)), jax.tree.leaves((from_npz.params, from_npz.env_state))
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # and stopping did change something: the one-epoch run's parameters differ from the full run's
    assert any(
        not np.array_equal(np.asarray(a), np.asarray(b))
        for a, b in zip(jax.tree.leaves(full.params), jax.tree.leaves(first.params))
    )
