"""Registry-wide conformance of the Task hooks and the episode semantics: finite-difference gradients, the
reward/objective invariant, feasible starts, the action map, divergence and bad input."""

from __future__ import annotations

import dataclasses
import functools

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_envs import functional
from cacto_envs.task import Task
from tests.conftest import PLANNER_IDS, registry_params

TASK_IDS = cacto_envs.list_tasks()


def _central_difference(f, argnum: int, eps: float):
    """A function giving the Jacobian of f(x, u) w.r.t. argument ``argnum`` by central differences
    (all 2 d perturbations in one vmap), shape f.shape + z.shape."""

    def jac(x, u):
        args = [x, u]
        z = args[argnum]
        basis = eps * jnp.eye(z.shape[0], dtype=z.dtype)

        def shifted(dz):
            moved = list(args)
            moved[argnum] = z + dz
            return f(*moved)

        plus, minus = jax.vmap(shifted)(basis), jax.vmap(shifted)(-basis)
        return jnp.moveaxis((plus - minus) / (2 * eps), 0, -1)

    return jax.jit(jac)


def _random_point(task, params, key):
    """A start state moved off the start distribution a little, and a control inside the bounds."""
    k1, k2, k3 = jax.random.split(key, 3)
    x = task.sample_initial_state(k1, params)
    x = x + 0.1 * jax.random.normal(k2, x.shape)
    low, high = task.control_bounds(params)
    u = jax.random.uniform(k3, low.shape, minval=low, maxval=high) * 0.9
    return x, u


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS, slow=PLANNER_IDS))  # every other task, by default
def test_gradients_match_central_differences_float64(task_id):
    with jax.enable_x64(True):
        task = cacto_envs.make_task(task_id)
        params = task.default_params()
        checks = {
            "dynamics/dx": (lambda x, u: task.dynamics(x, u, params), 0),
            "dynamics/du": (lambda x, u: task.dynamics(x, u, params), 1),
            "running/dx": (lambda x, u: task.running_cost(x, u, params), 0),
            "running/du": (lambda x, u: task.running_cost(x, u, params), 1),
            "terminal/dx": (lambda x, u: task.terminal_cost(x, params), 0),
        }
        jitted = {name: jax.jit(jax.jacfwd(f, argnums=a)) for name, (f, a) in checks.items()}
        numeric_fns = {name: _central_difference(f, a, eps=1e-6) for name, (f, a) in checks.items()}
        for seed in range(3):
            x, u = _random_point(task, params, jax.random.PRNGKey(seed))
            for name in checks:
                analytic = jitted[name](x, u)
                numeric = numeric_fns[name](x, u)
                assert x.dtype == jnp.float64 and u.dtype == jnp.float64
                scale = 1.0 + float(jnp.max(jnp.abs(numeric)))
                np.testing.assert_allclose(analytic, numeric, rtol=1e-6, atol=1e-6 * scale, err_msg=f"{task_id} {name}")


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_sum_of_rewards_equals_minus_objective(task_id):
    env = gym.make(task_id)
    task, params = env.unwrapped.task, env.unwrapped.params
    for seed in range(3):
        env.reset(seed=seed)
        x0 = jnp.asarray(env.unwrapped.state)
        actions = np.random.default_rng(seed).uniform(-1.2, 1.2, size=(task.horizon, task.control_dim))
        actions = actions.astype(np.float32)
        total, infos = 0.0, []
        for a in actions:
            _, reward, terminated, _, info = env.step(a)
            total += reward
            infos.append(info)
            if terminated:
                break
        assert terminated and len(infos) <= task.horizon
        us = jax.vmap(lambda a: functional.action_to_control(task, params, a))(jnp.asarray(actions))
        with jax.enable_x64(True):  # the reference objective in float64
            p64 = task.default_params()
            J = float(functional.objective(task, p64, jnp.asarray(x0, jnp.float64), jnp.asarray(us, jnp.float64)))
        if abs(J) < 0.1 * float(np.finfo(np.float32).max):
            assert len(infos) == task.horizon and not any(i["diverged"] for i in infos)
            np.testing.assert_allclose(total, -J, rtol=1e-4, atol=1e-4)
        else:  # an unstable task driven out of float32's range: the env ends the episode as diverged, finite
            assert infos[-1]["diverged"] and np.isfinite(total), (task_id, J)


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_initial_states_are_feasible_and_finite(task_id):
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    keys = jax.random.split(jax.random.PRNGKey(0), 2000)
    x0s = jax.jit(jax.vmap(lambda k: task.sample_initial_state(k, params)))(keys)
    assert x0s.shape == (2000, task.state_dim)
    assert bool(jnp.all(jnp.isfinite(x0s)))
    assert bool(jnp.all(jax.vmap(lambda x: task.is_feasible(x, params))(x0s)))
    np.testing.assert_array_equal(x0s[:, -1], 0.0)  # t0 = 0
    assert float(jnp.std(x0s[:, :-1], axis=0).min()) > 0  # a distribution, not one point


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_action_map_is_linear_onto_bounds_and_clips(task_id):
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    low, high = task.control_bounds(params)
    m = task.control_dim
    to_u = functools.partial(functional.action_to_control, task, params)
    np.testing.assert_allclose(to_u(-jnp.ones(m)), low, rtol=1e-6)
    np.testing.assert_allclose(to_u(jnp.ones(m)), high, rtol=1e-6)
    np.testing.assert_allclose(to_u(jnp.zeros(m)), 0.5 * (low + high), atol=1e-6)
    np.testing.assert_allclose(to_u(3.0 * jnp.ones(m)), high, rtol=1e-6)
    a = jnp.linspace(-0.9, 0.9, m)
    np.testing.assert_allclose(functional.control_to_action(task, params, to_u(a)), a, atol=1e-6)


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_time_is_the_last_state_component(task_id):
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    x, u = _random_point(task, params, jax.random.PRNGKey(4))
    x_next = task.dynamics(x, u, params)
    assert x_next.shape == (task.state_dim,)
    np.testing.assert_allclose(x_next[-1] - x[-1], task.dt, rtol=1e-5)
    assert task.running_cost(x, u, params).shape == () and task.terminal_cost(x, params).shape == ()


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_bad_actions_raise_clear_errors(task_id):
    env = gym.make(task_id)
    env.reset(seed=0)
    m = env.unwrapped.task.control_dim
    with pytest.raises(ValueError, match=rf"\({m},\)"):
        env.step(np.zeros(m + 1, np.float32))
    nan_action = np.zeros(m, np.float32)
    nan_action[0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        env.step(nan_action)
    with pytest.raises(ValueError, match="x0"):
        env.reset(options={"x0": np.full(env.unwrapped.task.state_dim, np.nan)})


@dataclasses.dataclass(frozen=True)
class _Diverging(Task):
    """Any task whose dynamics return NaN from step ``after`` on (for the divergence semantics)."""

    base: Task = None
    after: int = 3
    id: str = "Diverging-v0"
    state_dim: int = 0
    control_dim: int = 0
    horizon: int = 0
    dt: float = 0.0

    @classmethod
    def wrap(cls, base: Task, after: int = 3) -> _Diverging:
        return cls(
            base=base,
            after=after,
            id="Diverging-" + base.id,
            state_dim=base.state_dim,
            control_dim=base.control_dim,
            horizon=base.horizon,
            dt=base.dt,
        )

    def default_params(self):
        return self.base.default_params()

    def dynamics(self, x, u, params):
        x_next = self.base.dynamics(x, u, params)
        return jnp.where(x[-1] >= self.after * self.dt - 1e-6, jnp.nan, x_next)

    def running_cost(self, x, u, params):
        return self.base.running_cost(x, u, params)

    def terminal_cost(self, x, params):
        return self.base.terminal_cost(x, params)

    def sample_initial_state(self, key, params):
        return self.base.sample_initial_state(key, params)

    def control_bounds(self, params):
        return self.base.control_bounds(params)

    def is_feasible(self, x, params):
        return self.base.is_feasible(x, params)

    def observation(self, x, params):
        return self.base.observation(x, params)


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_non_finite_state_terminates_with_diverged_flag(task_id):
    from cacto_envs.adapters.gymnasium import CactoEnv, CactoVectorEnv

    task = _Diverging.wrap(cacto_envs.make_task(task_id), after=3)
    env = CactoEnv(task)
    env.reset(seed=0)
    zero = np.zeros(task.control_dim, np.float32)
    for _ in range(3):
        obs, reward, terminated, _, info = env.step(zero)
        assert not terminated and not info["diverged"]
    obs, reward, terminated, _, info = env.step(zero)
    assert terminated and info["diverged"]
    assert np.all(np.isfinite(obs)) and np.isfinite(reward)
    vec = CactoVectorEnv(task, num_envs=2)
    vec.reset(seed=0)
    for _ in range(4):
        obs, reward, terminated, _, info = vec.step(np.zeros((2, task.control_dim), np.float32))
    assert terminated.all() and info["diverged"].all()
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(info["final_obs"]))


def test_unknown_ids_list_close_ones():
    with pytest.raises(gym.error.NameNotFound, match="CactoPointMass"):
        gym.make("CactoPointMas-v0")
    with pytest.raises(gym.error.NameNotFound, match="CactoPointMass-v0"):
        cacto_envs.make_task("CactoPointMas-v0")
    with pytest.raises(ValueError, match="already registered"):
        cacto_envs.register_task(cacto_envs.PointMass)
    with pytest.warns(UserWarning, match="render_mode"), pytest.raises(ValueError, match="render_mode"):
        gym.make("CactoPointMass-v0", render_mode="ansi")


@pytest.mark.parametrize("task_id", ["CactoPointMass-v0", "CactoSingleIntegrator-v0"])
def test_cost_at_goal_with_zero_control_matches_reference(task_id):
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    x = jnp.zeros(task.state_dim).at[:2].set(params.cost.goal)
    np.testing.assert_allclose(task.running_cost(x, jnp.zeros(task.control_dim), params), -1.3135, atol=5e-4)
    np.testing.assert_allclose(task.terminal_cost(x, params), -1.3135, atol=5e-4)


def test_third_party_task_gets_every_view():
    """tests/thirdparty/pendulum.py only calls register_task; everything else must come for free."""
    from brax import envs as brax_envs

    import cacto_envs.adapters.brax  # noqa: F401
    from tests.conftest import THIRD_PARTY_ID

    assert THIRD_PARTY_ID in cacto_envs.list_tasks() and THIRD_PARTY_ID in TASK_IDS
    env = gym.make(THIRD_PARTY_ID)
    assert env.reset(seed=0)[0].shape == (3,)
    vec = gym.make_vec(THIRD_PARTY_ID, num_envs=8, vectorization_mode="vector_entry_point")
    assert vec.reset(seed=0)[0].shape == (8, 3)
    assert brax_envs.get_environment(THIRD_PARTY_ID).observation_size == 3

    # a task registered AFTER the Brax adapter was imported reaches Brax's registry too
    from tests.thirdparty.pendulum import DampedPendulum

    late = dataclasses.replace(DampedPendulum(), id="ThirdPartyPendulumLate-v0", horizon=10)
    cacto_envs.register_task(late)
    assert brax_envs.get_environment("ThirdPartyPendulumLate-v0").task.horizon == 10
    assert gym.make("ThirdPartyPendulumLate-v0").unwrapped.task == late
