"""Registry-wide conformance of the env views: every registered task (ours and the third-party one) gets the
Gymnasium, SB3 and TorchRL checkers, determinism, pickling, the vector env and the Brax env for free."""

from __future__ import annotations

import functools
import pickle
import re
import warnings

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_envs import functional
from tests.conftest import registry_params

TASK_IDS = cacto_envs.list_tasks()

# The only warnings a checker may raise on our envs. Unbounded observations are deliberate (states such as
# positions and velocities have no hard bounds); anything else is a defect.
ALLOWED_WARNINGS = [
    r"A Box observation space minimum value is -infinity",
    r"A Box observation space maximum value is infinity",
    # CactoAlienGoPlanner-v0, -v1 and -v2 are three tasks (v1 adds the moving target and obstacle, v2 the detour
    # distance), so Gymnasium's hint that v0 or v1 "is out of date" is expected.
    r"The environment CactoAlienGoPlanner-v[01] is out of date",
]


def _allowed(message: str) -> bool:
    return any(re.search(pattern, message) for pattern in ALLOWED_WARNINGS)


def _random_actions(env_or_task, n_steps: int, seed: int) -> np.ndarray:
    m = env_or_task.control_dim if hasattr(env_or_task, "control_dim") else env_or_task.action_space.shape[0]
    # slightly beyond [-1, 1] on purpose: the env must clip
    return np.random.default_rng(seed).uniform(-1.1, 1.1, size=(n_steps, m)).astype(np.float32)


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_gymnasium_check_env_with_allow_listed_warnings_only(task_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(task_id, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    unexpected = [str(w.message) for w in caught if not _allowed(str(w.message))]
    assert not unexpected, unexpected


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_stable_baselines3_check_env(task_id):
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make(task_id).unwrapped, warn=True)
    unexpected = [str(w.message) for w in caught if not _allowed(str(w.message))]
    assert not unexpected, unexpected


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_torchrl_check_env_specs(task_id):
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    check_env_specs(GymEnv(task_id), seed=0)


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_types_and_spaces(task_id):
    env = gym.make(task_id)
    task = env.unwrapped.task
    assert env.unwrapped.params is not None and isinstance(task, cacto_envs.Task)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (task.control_dim,), np.float32)
    obs, info = env.reset(seed=1)
    assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs.dtype == np.float32
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert info["diverged"] is False


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_episode_terminates_exactly_at_the_horizon(task_id):
    env = gym.make(task_id)
    horizon = env.unwrapped.task.horizon
    env.reset(seed=0)
    flags = [env.step(np.zeros(env.action_space.shape, np.float32))[2] for _ in range(horizon)]
    assert not any(flags[:-1]) and flags[-1]
    assert np.isclose(env.unwrapped.state[-1], horizon * env.unwrapped.task.dt, rtol=1e-5)


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_seeded_determinism_50_steps_exact(task_id):
    actions = _random_actions(gym.make(task_id), 50, seed=7)
    runs = []
    for _ in range(2):
        env = gym.make(task_id)
        obs, _ = env.reset(seed=123)
        trace = [obs]
        for a in actions:
            obs, reward, terminated, *_ = env.step(a)
            trace.append(np.append(obs, reward))
            if terminated:
                obs, _ = env.reset()
                trace.append(obs)
        runs.append(np.concatenate(trace))
    np.testing.assert_array_equal(runs[0], runs[1])
    other, _ = gym.make(task_id).reset(seed=124)
    assert not np.array_equal(other, runs[0][: other.size])


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_pickle_round_trip_continues_identically(task_id):
    env = gym.make(task_id)
    env.reset(seed=3)
    actions = _random_actions(env, 20, seed=3)
    for a in actions[:10]:
        env.step(a)
    clone = pickle.loads(pickle.dumps(env))
    for a in actions[10:]:
        expected = env.step(a)
        got = clone.step(a)
        np.testing.assert_array_equal(expected[0], got[0])
        assert expected[1:4] == got[1:4]
    vec = gym.make_vec(task_id, num_envs=2, vectorization_mode="vector_entry_point")
    vec.reset(seed=0)
    vclone = pickle.loads(pickle.dumps(vec))
    a = actions[:2]
    np.testing.assert_array_equal(vec.step(a)[0], vclone.step(a)[0])


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_render_rgb_array(task_id):
    env = gym.make(task_id, render_mode="rgb_array")
    env.reset(seed=0)
    for a in _random_actions(env, 5, seed=0):
        env.step(a)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0  # not a blank picture


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_vector_env_equals_single_envs_step_for_step(task_id):
    n, seed = 3, 11
    # a short horizon: the episode end and the autoreset are what this checks, not the length (each step here
    # costs n + 1 host round trips)
    horizon = min(cacto_envs.make_task(task_id).horizon, 12)
    vec = gym.make_vec(task_id, num_envs=n, vectorization_mode="vector_entry_point", horizon=horizon)
    assert vec.metadata["autoreset_mode"] == vec.unwrapped.autoreset_mode == gym.vector.AutoresetMode.SAME_STEP
    singles = [gym.make(task_id, horizon=horizon) for _ in range(n)]
    assert vec.unwrapped.task.horizon == singles[0].unwrapped.task.horizon == horizon
    n_steps = horizon + 5  # crosses one autoreset
    actions = _random_actions(vec.unwrapped.task, n_steps * n, seed=5).reshape(n_steps, n, -1)
    v_obs, _ = vec.reset(seed=seed)
    s_obs = np.stack([env.reset(seed=seed + i)[0] for i, env in enumerate(singles)])
    np.testing.assert_array_equal(v_obs, s_obs)
    for k in range(n_steps):
        v_obs, v_rew, v_term, v_trunc, v_info = vec.step(actions[k])
        for i, env in enumerate(singles):
            obs, rew, term, trunc, info = env.step(actions[k, i])
            # flags exactly; values up to float32 rounding (XLA fuses the batched kernel differently)
            assert v_term[i] == term and v_trunc[i] == trunc
            np.testing.assert_allclose(v_rew[i], rew, rtol=1e-5, atol=1e-6)
            if term:
                np.testing.assert_allclose(v_info["final_obs"][i], obs, rtol=1e-5, atol=1e-5)
                assert v_info["_final_obs"][i]
                obs, _ = env.reset()
            np.testing.assert_allclose(v_obs[i], obs, rtol=1e-5, atol=1e-5)


# 4096 environments of every task in the slow run; of the point mass in the default run (4-8 s a task, compiling)
@pytest.mark.parametrize("task_id", registry_params(TASK_IDS, slow=[t for t in TASK_IDS if t != "CactoPointMass-v0"]))
def test_make_vec_large_batch(task_id):
    vec = gym.make_vec(task_id, num_envs=4096, vectorization_mode="vector_entry_point")
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (4096, vec.unwrapped.task.observation_dim) and obs.dtype == np.float32
    obs, rew, term, trunc, _ = vec.step(np.zeros(vec.action_space.shape, np.float32))
    assert rew.shape == (4096,) and term.dtype == bool and np.all(np.isfinite(obs))


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_brax_env_under_jit(task_id):
    from brax import envs as brax_envs

    import cacto_envs.adapters.brax  # noqa: F401  (registers every task with Brax)

    env = brax_envs.get_environment(task_id)
    task = env.task
    assert env.observation_size == task.observation_dim and env.action_size == task.control_dim
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    actions = jnp.asarray(_random_actions(task, 20, seed=1))

    def body(state, action):
        state = env.step(state, action)
        return state, state.reward

    state, rewards = jax.jit(lambda s, a: jax.lax.scan(body, s, a))(state, actions)
    assert state.obs.shape == (task.observation_dim,) and state.obs.dtype == jnp.float32
    assert bool(jnp.all(jnp.isfinite(state.obs))) and bool(jnp.all(jnp.isfinite(rewards)))
    # the Brax view gives the same rewards as the Gymnasium view from the same start state
    gym_env = gym.make(task_id)
    gym_env.reset(options={"x0": np.asarray(env.reset(jax.random.PRNGKey(0)).pipeline_state.x)})
    gym_rewards = [gym_env.step(np.asarray(a))[1] for a in actions]
    np.testing.assert_allclose(np.asarray(rewards), gym_rewards, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_torchrl_brax_wrapper(task_id):
    from torchrl.envs.libs.brax import BraxWrapper
    from torchrl.envs.utils import check_env_specs

    from cacto_envs.adapters.brax import CactoBraxEnv

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="No device is set for env BraxWrapper")
        check_env_specs(BraxWrapper(CactoBraxEnv(task_id), batch_size=[2]), seed=0)


def test_vector_env_rejects_bad_input():
    vec = gym.make_vec("CactoPointMass-v0", num_envs=4, vectorization_mode="vector_entry_point")
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        vec.step(np.zeros((4, 3), np.float32))
    bad = np.zeros((4, 2), np.float32)
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        vec.step(bad)
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec("CactoPointMass-v0", num_envs=0, vectorization_mode="vector_entry_point")


def test_functional_reset_step_is_vmappable_and_pure():
    task = cacto_envs.make_task("CactoPointMass-v0")
    params = task.default_params()
    keys = jax.random.split(jax.random.PRNGKey(0), 8)
    reset = jax.vmap(functools.partial(functional.reset, task), in_axes=(None, 0))
    states, obs = reset(params, keys)
    assert obs.shape == (8, 5)
    again, obs2 = reset(params, keys)
    np.testing.assert_array_equal(obs, obs2)
