"""Task-specific checks of CactoDubinsCar-v0, CactoManipulator-v0 and CactoReacher-v0.

References are independent of the code under test: a fine RK4 integration of the car's continuous ODE, forward
kinematics for the IK, the power balance dE/dt = qd . (tau - D qd) of a mechanical system for the arm dynamics.
The registry-wide contract (gym / SB3 / TorchRL checkers, FD gradients, ...) is in tests/test_conformance*.py.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_envs import functional
from cacto_envs.tasks import planar_arm
from cacto_envs.tasks.manipulator import manipulator_ik
from cacto_envs.tasks.reacher import reacher_eval_states


@pytest.fixture(scope="module")
def x64():
    with jax.enable_x64(True):
        yield


def _sample(task, params, n: int, seed: int = 0):
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    return jax.jit(jax.vmap(task.sample_initial_state, in_axes=(0, None)))(keys, params)


# ---- Dubins car ------------------------------------------------------------------------------------------


def test_car_observation_has_cos_sin_heading():
    task = cacto_envs.make_task("CactoDubinsCar-v0")
    params = task.default_params()
    x = jnp.asarray([1.0, -2.0, 2.5, 3.0, -0.5, 0.35])
    obs = np.asarray(task.observation(x, params))
    assert task.observation_dim == 7
    np.testing.assert_allclose(obs, [1.0, -2.0, np.cos(2.5), np.sin(2.5), 3.0, -0.5, 0.35], rtol=1e-6)
    # a full turn of the heading is invisible to the policy
    np.testing.assert_allclose(task.observation(x.at[2].add(2 * np.pi), params), obs, atol=1e-5)
    env = gym.make("CactoDubinsCar-v0")
    first, _ = env.reset(seed=0)
    assert env.observation_space.shape == (7,) and first.shape == (7,)
    np.testing.assert_allclose(first[2] ** 2 + first[3] ** 2, 1.0, rtol=1e-5)


def _car_ode(s, omega, jerk):
    """The continuous car: (x, y, theta, v, a)' = (v cos theta, v sin theta, omega, a, jerk)."""
    x, y, theta, v, a = s
    return np.array([v * np.cos(theta), v * np.sin(theta), omega, a, jerk])


def _rk4(s, omega, jerk, duration, substeps=2000):
    h = duration / substeps
    for _ in range(substeps):
        k1 = _car_ode(s, omega, jerk)
        k2 = _car_ode(s + h / 2 * k1, omega, jerk)
        k3 = _car_ode(s + h / 2 * k2, omega, jerk)
        k4 = _car_ode(s + h * k3, omega, jerk)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


def test_car_step_is_exact_for_constant_acceleration(x64):
    """With omega = 0 and j = 0 (a constant, heading fixed over the step) one step equals the integrated ODE."""
    task = cacto_envs.make_task("CactoDubinsCar-v0")
    params = task.default_params()
    rng = np.random.default_rng(0)
    for _ in range(5):
        s0 = np.concatenate(
            [rng.uniform(-10, 10, 2), rng.uniform(-np.pi, np.pi, 1), rng.uniform(-10, 10, 1), rng.uniform(-3, 3, 1)]
        )
        x1 = np.asarray(task.dynamics(jnp.asarray(np.append(s0, 1.0)), jnp.zeros(2), params))
        np.testing.assert_allclose(x1[:5], _rk4(s0, 0.0, 0.0, task.dt), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(x1[5], 1.0 + task.dt)
        # turning and jerk: heading and acceleration integrate exactly, v' = v + dt a (reference/tasks.md)
        x1 = np.asarray(task.dynamics(jnp.asarray(np.append(s0, 0.0)), jnp.asarray([1.5, -0.7]), params))
        exact = _rk4(s0, 1.5, -0.7, task.dt)
        np.testing.assert_allclose(x1[[2, 4]], exact[[2, 4]], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(x1[3], s0[3] + task.dt * s0[4], rtol=1e-12)
        # the step moves along the heading at its start: the turn rate acts from the next step on
        x_straight = np.asarray(task.dynamics(jnp.asarray(np.append(s0, 0.0)), jnp.asarray([0.0, -0.7]), params))
        np.testing.assert_array_equal(x1[:2], x_straight[:2])


def test_car_start_distribution():
    task = cacto_envs.make_task("CactoDubinsCar-v0")
    params = task.default_params()
    xs = np.asarray(_sample(task, params, 512))
    assert np.all(jax.vmap(task.is_feasible, in_axes=(0, None))(xs, params))
    assert np.all(np.abs(xs[:, :2]) <= 15) and np.all(np.abs(xs[:, 2]) <= np.pi)
    assert np.all(np.abs(xs[:, 3]) <= 10) and np.all(np.abs(xs[:, 4]) <= 3) and np.all(xs[:, 5] == 0)
    below = np.mean(np.sin(xs[:, 2]) < 0)  # the decision: theta on the whole circle, not sin(theta) >= 0
    assert 0.4 < below < 0.6, below
    np.testing.assert_array_equal(task.position(xs[0], params), xs[0, :2])


# ---- manipulator -----------------------------------------------------------------------------------------


def _hard_region_grid() -> np.ndarray:
    gx, gy = np.meshgrid(np.arange(0.0, 16.0), np.arange(-5.0, 6.0), indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


@pytest.mark.parametrize("lengths", [(10.0, 10.0, 10.0), (8.0, 12.0, 9.0)])
def test_manipulator_ik_round_trip(x64, lengths):
    """Forward kinematics of IK(p) is p on the Hard-Region grid (176 points), also for unequal links."""
    task = cacto_envs.make_task("CactoManipulator-v0")
    params = task.default_params()
    params = dataclasses.replace(params, arm=dataclasses.replace(params.arm, lengths=jnp.asarray(lengths)))
    points = _hard_region_grid()
    q = np.asarray(manipulator_ik(task, params, points))
    assert q.shape == (176, 3)
    tips = np.asarray(jax.vmap(lambda qi: planar_arm.end_effector(params.arm, qi))(q))
    np.testing.assert_allclose(tips, points, atol=1e-9)
    # the documented branch: equal non-negative bends, q1 wrapped to [-pi, pi)
    np.testing.assert_allclose(q[:, 1], q[:, 2])
    assert np.all(q[:, 1] >= 0) and np.all(q[:, 1] <= np.pi) and np.all(np.abs(q[:, 0]) <= np.pi)
    xs = np.concatenate([q, np.zeros((176, 4))], axis=1)
    np.testing.assert_allclose(jax.vmap(task.position, in_axes=(0, None))(xs, params), points, atol=1e-9)


def test_manipulator_ik_out_of_reach_is_the_nearest_reach(x64):
    task = cacto_envs.make_task("CactoManipulator-v0")
    params = task.default_params()
    q = manipulator_ik(task, params, jnp.asarray([[40.0, 0.0]]))  # 47 m from the base, reach 30 m
    tip = planar_arm.end_effector(params.arm, q[0])
    np.testing.assert_allclose(tip, [23.0, 0.0], atol=1e-6)


def test_manipulator_start_states_are_feasible():
    task = cacto_envs.make_task("CactoManipulator-v0")
    params = task.default_params()
    xs = np.asarray(_sample(task, params, 256))
    ee = np.asarray(jax.vmap(task.position, in_axes=(0, None))(xs, params))
    c = params.cost
    inside = ((ee[:, None, :] - np.asarray(c.obstacle_centers)) / (0.5 * np.asarray(c.obstacle_axes))) ** 2
    assert np.all(inside.sum(-1) > 1.0)
    assert np.all(np.abs(xs[:, :3]) <= np.pi) and np.all(np.abs(xs[:, 3:6]) <= np.pi / 4) and np.all(xs[:, 6] == 0)


def test_manipulator_cost_at_goal():
    """End-effector on the goal (-20, 0), at rest, no torque: l = -w_p peak(goal) = -5 * 0.2627."""
    task = cacto_envs.make_task("CactoManipulator-v0")
    params = task.default_params()
    q = manipulator_ik(task, params, jnp.asarray([[-20.0, 0.0]]))[0]
    x = jnp.concatenate([q, jnp.zeros(4)])
    np.testing.assert_allclose(task.running_cost(x, jnp.zeros(3), params), -5 * 0.2627, atol=5e-4)
    np.testing.assert_allclose(task.terminal_cost(x, params), -5 * 0.2627, atol=5e-4)


@pytest.mark.parametrize("task_id", ["CactoManipulator-v0", "CactoReacher-v0"])
def test_arm_power_balance(x64, task_id):
    """dE/dt = qd . (tau - damping qd): the Coriolis terms do no work. One Euler step of the task's dynamics
    changes the kinetic energy by dt dE/dt + O(dt^2), so the mismatch shrinks ~10x when dt does (float64, tiny dt:
    the Reacher's Coriolis power is ~1e-3 against an O(dt) term of ~600 dt)."""
    base = cacto_envs.make_task(task_id)
    params = base.default_params()
    arm = params.arm
    n = arm.lengths.shape[0]
    rng = np.random.default_rng(1)
    q, qd = rng.uniform(-np.pi, np.pi, n), rng.uniform(-2.0, 2.0, n)
    x = jnp.asarray(np.concatenate([q, qd, np.zeros(base.state_dim - 2 * n)]))
    for tau in (np.zeros(n), rng.uniform(-1.0, 1.0, n) * base.torque_max):
        power = float(qd @ (tau - np.asarray(arm.damping) * qd))
        energy0 = float(planar_arm.kinetic_energy(arm, x[:n], x[n : 2 * n]))
        mismatch = []
        for dt in (1e-5, 1e-6):
            x1 = dataclasses.replace(base, dt=dt).dynamics(x, jnp.asarray(tau), params)
            rate = (float(planar_arm.kinetic_energy(arm, x1[:n], x1[n : 2 * n])) - energy0) / dt
            mismatch.append(abs(rate - power))
        scale = abs(power) + energy0  # the zero-torque manipulator has power 0: compare with E instead
        assert mismatch[1] < 1e-2 * scale, (mismatch, scale)
        assert mismatch[1] < 0.2 * mismatch[0], mismatch


def test_manipulator_energy_conserved_without_torque(x64):
    """Zero torque, no damping: over a few small steps the kinetic energy drifts only at O(dt) per unit time."""
    task = dataclasses.replace(cacto_envs.make_task("CactoManipulator-v0"), dt=1e-4)
    params = task.default_params()
    x = jnp.asarray([0.4, -1.1, 2.0, 0.7, -0.5, 0.9, 0.0])
    xs = functional.rollout(task, params, x, jnp.zeros((20, 3)))
    energies = np.asarray(jax.vmap(lambda s: planar_arm.kinetic_energy(params.arm, s[:3], s[3:6]))(xs))
    assert np.max(np.abs(energies - energies[0])) < 1e-4 * energies[0]


# ---- Reacher ---------------------------------------------------------------------------------------------


def test_reacher_target_constant_within_an_episode():
    task = cacto_envs.make_task("CactoReacher-v0")
    params = task.default_params()
    x0 = task.sample_initial_state(jax.random.PRNGKey(3), params)
    us = jax.random.uniform(jax.random.PRNGKey(4), (task.horizon, 2), minval=-25.0, maxval=25.0)
    xs = np.asarray(jax.jit(functional.rollout, static_argnums=0)(task, params, x0, us))
    assert np.ptp(xs[:, 2:4]) > 1.0  # the arm did move
    np.testing.assert_array_equal(xs[:, 4:6], np.broadcast_to(xs[0, 4:6], xs[:, 4:6].shape))
    tips = np.asarray(jax.vmap(lambda s: planar_arm.end_effector(params.arm, s[:2]))(xs))
    np.testing.assert_allclose(xs[:, 6:8], tips - xs[:, 4:6], atol=1e-5)
    np.testing.assert_allclose(xs[:, 8], np.arange(task.horizon + 1) * task.dt, atol=1e-4)
    # the Gymnasium view: the target never moves between steps
    env = gym.make("CactoReacher-v0")
    obs, _ = env.reset(seed=5)
    for _ in range(10):
        nxt, *_ = env.step(env.action_space.sample())
        np.testing.assert_array_equal(nxt[4:6], obs[4:6])


def test_reacher_start_distribution_and_cost():
    task = cacto_envs.make_task("CactoReacher-v0")
    params = task.default_params()
    assert not task.navigation
    xs = np.asarray(_sample(task, params, 512))
    radius = np.linalg.norm(xs[:, 4:6], axis=1)
    assert np.all(radius <= 0.2) and radius.max() > 0.18 and np.all(np.abs(xs[:, 2:4]) <= np.pi / 4)
    x, u = jnp.asarray(xs[0]), jnp.asarray([3.0, -4.0])
    dist2 = np.sum(xs[0, 6:8] ** 2)
    np.testing.assert_allclose(task.running_cost(x, u, params), dist2 + 25.0 / 15.0, rtol=1e-5)
    np.testing.assert_allclose(task.terminal_cost(x, params), dist2, rtol=1e-5)


def test_reacher_eval_states_fixed_and_seeded():
    task = cacto_envs.make_task("CactoReacher-v0")
    params = task.default_params()
    a = np.asarray(reacher_eval_states(task, params, 32))
    np.testing.assert_array_equal(a, reacher_eval_states(task, params, 32))
    np.testing.assert_array_equal(a[:8], reacher_eval_states(task, params, 8))  # a prefix of a larger set
    assert a.shape == (32, 9) and np.all(a[:, 8] == 0)
    assert np.unique(a[:, 4]).size == 32  # distinct targets
    assert not np.allclose(a, reacher_eval_states(task, params, 32, seed=1))
