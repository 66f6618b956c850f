"""Brax's own trainers accept the Brax view of a cacto task (a short run, not a learning-quality test)."""

import jax
import numpy as np
import pytest
from brax import envs as brax_envs

import cacto_envs.adapters.brax  # noqa: F401  (registers the tasks with Brax)


def test_brax_ppo_trains_on_point_mass():
    from brax.training.agents.ppo import train as ppo

    env = brax_envs.get_environment("CactoPointMass-v0")
    make_policy, params, metrics = ppo.train(
        environment=env,
        num_timesteps=2048,
        episode_length=200,
        num_envs=8,
        batch_size=8,
        num_minibatches=2,
        unroll_length=16,
        num_updates_per_batch=1,
        num_evals=2,
        seed=0,
    )
    assert np.isfinite(metrics["eval/episode_reward"])
    policy = make_policy(params, deterministic=True)
    state = env.reset(jax.random.PRNGKey(1))
    action, _ = policy(state.obs, jax.random.PRNGKey(2))
    assert action.shape == (2,) and bool(np.all(np.abs(np.asarray(action)) <= 1.0))


@pytest.mark.slow
def test_brax_sac_trains_on_single_integrator():
    from brax.training.agents.sac import train as sac

    env = brax_envs.get_environment("CactoSingleIntegrator-v0")
    make_policy, params, metrics = sac.train(
        environment=env,
        num_timesteps=1024,
        episode_length=100,
        num_envs=4,
        batch_size=32,
        min_replay_size=64,
        max_replay_size=4096,
        grad_updates_per_step=1,
        num_evals=2,
        seed=0,
    )
    assert np.isfinite(metrics["eval/episode_reward"])
