"""The AlienGO tracking envs beyond test_aliengo_tracking.py: fresh plans after Brax's auto-reset (slow: MJX
compiles) and the Gymnasium registration of CactoAlienGoTracking-v0."""

from __future__ import annotations

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.wrappers.training import wrap
from gymnasium.utils.env_checker import check_env

from cacto_envs.tasks.aliengo import tracking, tracking_env


def _plan_leaves(state, slot):
    return np.concatenate([np.ravel(np.asarray(x[slot])) for x in jax.tree.leaves(state.pipeline_state.plan)])


@pytest.mark.slow  # compiles the wrapped MJX step (about 30-60 s on one core)
def test_brax_auto_reset_draws_a_fresh_plan_every_episode():
    env = tracking_env.AlienGoTrackingBraxEnv()
    episode_length = 2  # the EpisodeWrapper ends every episode after 2 steps: 3 episodes in 6 steps
    wrapped = wrap(env, episode_length=episode_length)
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    step = jax.jit(wrapped.step)
    action = jnp.zeros((2, tracking.ACTION_DIM))
    plans = {0: [_plan_leaves(state, 0)], 1: [_plan_leaves(state, 1)]}
    observations = []
    for k in range(3 * episode_length):
        state = step(state, action)
        if (k + 1) % episode_length == 0:
            assert np.all(np.asarray(state.done) == 1.0)
            np.testing.assert_array_equal(np.asarray(state.pipeline_state.t), 0.0)  # restored to an episode start
            for slot in (0, 1):
                plans[slot].append(_plan_leaves(state, slot))
            observations.append((np.asarray(state.obs[0]), jax.tree.map(lambda x: np.asarray(x[0]), state)))
        else:
            assert np.all(np.asarray(state.done) == 0.0)
    for slot in (0, 1):  # four episodes per slot, four different plans (before the fix: the first one, four times)
        for a in range(4):
            for b in range(a):
                assert not np.allclose(plans[slot][a], plans[slot][b]), (slot, a, b)
    assert not np.allclose(plans[0][1], plans[1][1])  # and the slots' streams differ
    # the restored observation is the reset observation of the NEW plan: the Gymnasium env agrees on it
    gym_env = tracking_env.AlienGoTrackingEnv()
    for obs, slot_state in observations:
        expected, _ = gym_env.reset(seed=0, options={"plan": slot_state.pipeline_state.plan})
        np.testing.assert_allclose(obs, expected, atol=1e-5)


def test_registered_as_a_gymnasium_id_outside_the_task_table():
    import cacto_envs

    env = gymnasium.make("CactoAlienGoTracking-v0")
    assert isinstance(env.unwrapped, tracking_env.AlienGoTrackingEnv)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (tracking.OBSERVATION_DIM,)
    obs, reward, terminated, truncated, info = env.step(np.zeros(tracking.ACTION_DIM, np.float32))
    assert 0.0 <= reward <= 1.0 and not terminated and not truncated
    assert info["constraint_violations"].shape == (len(tracking.CONSTRAINTS),)
    assert "CactoAlienGoTracking-v0" not in cacto_envs.list_tasks()  # not a Task: the Task suites skip it
    env.close()


@pytest.mark.slow  # ~2 s: a render worker; the default run is near its 10-minute budget
def test_rgb_array_pictures_follow_the_robot():
    from cacto_envs import mujoco_render

    try:
        mujoco_render.gl_backend()
    except RuntimeError as err:
        pytest.skip(f"no headless OpenGL backend here: {err}")
    with pytest.raises(ValueError, match="render_mode"):
        tracking_env.AlienGoTrackingEnv(render_mode="human")
    env = gymnasium.make("CactoAlienGoTracking-v0", render_mode="rgb_array", size=(64, 48)).unwrapped
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (48, 64, 3) and first.dtype == np.uint8
    for _ in range(10):
        env.step(np.full(tracking.ACTION_DIM, 0.5, np.float32))
    assert np.any(env.render() != first)
    env.close()
