"""The AlienGO's model-based tracker: the stance-force QP (constraints, the commanded wrench), the swing curves, the
torque-to-action bridge, and short episodes in MuJoCo."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from cacto_algo.aliengo.tracker import FOOT_ERRORS
from cacto_envs.tasks.aliengo import model_tracker, robot, srb_mpc, swing, tracking, tracking_env, trot_plan

MODEL = robot.load_model()
BODY = srb_mpc.RigidBody.of(MODEL)
#: Four feet on the floor around the CoM (world), FR, FL, RR, RL, the CoM 0.3 m above the floor.
FEET = np.array([[0.24, -0.134, 0.0], [0.24, 0.134, 0.0], [-0.24, -0.134, 0.0], [-0.24, 0.134, 0.0]])
COM = np.array([0.0, 0.0, 0.3])


def test_the_rigid_body_is_the_mjcfs():
    assert BODY.mass == pytest.approx(20.638, abs=1e-3)
    assert BODY.friction == pytest.approx(0.6)
    np.testing.assert_allclose(BODY.inertia, BODY.inertia.T)
    assert np.all(np.linalg.eigvalsh(BODY.inertia) > 0)
    # the whole-body CoM at the home pose: 5 mm behind the trunk origin and 17 mm below it (trot_plan's note)
    np.testing.assert_allclose(BODY.com_offset, [-0.005, 0.0, -0.017], atol=2.5e-3)


def _solve(stance, acceleration, horizon=1):
    """The QP's forces [N, 4, 3] when the reference is the state that the net force m (a - g) reaches, split
    equally over the stance feet: so the optimum has exactly that net force and its moment."""
    mpc = srb_mpc.ForceMPC(BODY, srb_mpc.MPCConfig(horizon=horizon, force_weight=1e-7))
    x0 = np.concatenate([np.zeros(3), COM, np.zeros(6)])
    stance = np.asarray(stance, float)
    net = BODY.mass * (np.asarray(acceleration, float) + [0.0, 0.0, srb_mpc.GRAVITY])
    wanted = stance[:, None] * net / stance.sum()
    levers = FEET - COM
    a, b, c = srb_mpc.discrete_dynamics(BODY, 0.0, levers, mpc.config.dt)
    x_ref, x = [], x0
    for _ in range(horizon):
        x = a @ x + b @ wanted.reshape(-1) + c
        x_ref.append(x)
    forces = mpc.solve(x0, np.array(x_ref), np.tile(levers, (horizon, 1, 1)), np.tile(stance, (horizon, 1)), 0.0)
    return mpc, forces, wanted, levers


@pytest.mark.parametrize(
    "stance, acceleration",
    [((1, 1, 1, 1), (0.0, 0.0, 0.0)), ((1, 1, 1, 1), (0.5, 1.0, 0.0)), ((0, 1, 1, 0), (0.0, 0.0, 0.0))],
)
def test_the_qps_forces_give_the_commanded_wrench_within_friction(stance, acceleration):
    mpc, forces, wanted, levers = _solve(stance, acceleration)
    f = forces[0]
    assert mpc.last_status == "solved"
    # the net force and moment, to OSQP's tolerance (1e-4): within 1% of the weight, 0.5 N m
    np.testing.assert_allclose(f.sum(axis=0), wanted.sum(axis=0), atol=0.01 * BODY.mass * srb_mpc.GRAVITY)
    np.testing.assert_allclose(np.cross(levers, f).sum(axis=0), np.cross(levers, wanted).sum(axis=0), atol=0.5)
    standing = np.asarray(stance) > 0
    np.testing.assert_array_equal(f[~standing], 0.0)  # no force on a swing foot
    assert np.all(f[standing, 2] >= mpc.config.f_min - 1e-3) and np.all(f[standing, 2] <= mpc.config.f_max + 1e-3)
    # MuJoCo's pyramid (condim 3): |f_x| + |f_y| <= mu f_z
    assert np.all(np.abs(f[:, 0]) + np.abs(f[:, 1]) <= mpc.mu * f[:, 2] + 1e-3)


def test_standing_on_four_symmetric_feet_shares_the_weight():
    _, forces, _, _ = _solve((1, 1, 1, 1), (0.0, 0.0, 0.0), horizon=5)
    np.testing.assert_allclose(forces[:, :, 2], BODY.mass * srb_mpc.GRAVITY / 4, rtol=0.05)


def test_friction_bounds_a_push_the_feet_cannot_give():
    _, forces, wanted, _ = _solve((1, 1, 1, 1), (9.0, 0.0, 0.0))  # 9 m/s^2 forward needs mu 0.92 > 0.54
    f = forces[0]
    assert f[:, 0].sum() < wanted[:, 0].sum() - 10.0
    assert np.all(np.abs(f[:, 0]) + np.abs(f[:, 1]) <= 0.9 * 0.6 * f[:, 2] + 1e-3)


def test_a_swing_curve_joins_its_ends_smoothly_over_its_foothold():
    start, end = np.array([0.1, -0.1, 0.03]), np.array([0.3, -0.05, 0.02])
    curve = swing.SwingCurve(start, end, duration=0.4, height=0.08, xy_fraction=0.8)
    p0, v0 = curve.position_velocity(0.0)
    p1, v1 = curve.position_velocity(0.4)
    np.testing.assert_allclose(p0, start, atol=1e-12)
    np.testing.assert_allclose(p1, end, atol=1e-12)
    np.testing.assert_allclose(v0, 0.0, atol=1e-12)
    np.testing.assert_allclose(v1, 0.0, atol=1e-12)
    apex, _ = curve.position_velocity(0.2)
    assert apex[2] == pytest.approx(0.5 * (start[2] + end[2]) + 0.08)
    above, _ = curve.position_velocity(0.8 * 0.4)
    np.testing.assert_allclose(above[:2], end[:2], atol=1e-12)  # above the foothold, then straight down
    # the velocity is the position's derivative
    tau, h = 0.13, 1e-6
    _, v = curve.position_velocity(tau)
    numeric = (curve.position_velocity(tau + h)[0] - curve.position_velocity(tau - h)[0]) / (2 * h)
    np.testing.assert_allclose(v, numeric, atol=1e-5)
    with pytest.raises(ValueError, match="duration"):
        swing.SwingCurve(start, end, duration=0.0)


def _standing_plan(seconds=1.0):
    feet = trot_plan.home_feet(jnp.zeros(2))
    return trot_plan.TrotPlan(
        durations=jnp.full(1, seconds),
        base=jnp.zeros((2, 2)),
        base_velocity=jnp.zeros((2, 2)),
        feet=jnp.stack([feet, feet]),
        stance=jnp.ones((1, 4)),
        base_height=jnp.asarray(0.32),
        cop=jnp.zeros((1, 2)),
        lipm_phase=jnp.zeros(1),
        omega=jnp.zeros(()),
    )


@pytest.fixture(scope="module")
def env():
    return tracking_env.AlienGoTrackingEnv()


def test_the_bridge_inverts_the_envs_pd_law(env):
    env.reset(seed=0, options={"plan": _standing_plan()})
    tracker = model_tracker.ModelTracker(env=env)
    tau = np.linspace(-8.0, 8.0, 12)
    action = tracker.action_for(tau)
    targets = np.asarray(tracking.joint_targets(action, env.config), float)
    pd = robot.pd_torques(env.model, env.data.qpos, env.data.qvel, targets, env.config.kp, env.config.kd)
    np.testing.assert_allclose(pd, tau, atol=1e-3)  # at rest: the hold's torque is tau


def test_an_unbound_tracker_says_so():
    with pytest.raises(RuntimeError, match="bind"):
        model_tracker.ModelTracker()(np.zeros(tracking.OBSERVATION_DIM))


def test_it_stands_on_a_standing_plan(env):
    obs, _ = env.reset(seed=0, options={"plan": _standing_plan(0.5)})
    tracker = model_tracker.ModelTracker(env=env)
    for _ in range(24):
        obs, _, terminated, _, info = env.step(tracker(obs))
        assert not (info["trunk_or_thigh_contact"] or info["upside_down"] or info["diverged"])
        if terminated:
            break
    assert env.data.qpos[2] == pytest.approx(0.32, abs=0.02)
    assert np.linalg.norm(env.data.qpos[:2]) < 0.01


@pytest.mark.slow  # ~10 s: two random plans walked to their end
def test_it_trots_random_plans_to_their_end_without_falling(env):
    tracker = model_tracker.ModelTracker(env=env)
    errors = []
    for seed in (20_000, 20_001):
        obs, _ = env.reset(seed=seed)
        contact = np.ones(4, bool)
        while True:
            obs, _, terminated, truncated, info = env.step(tracker(obs))
            now = np.asarray(tracking.readings_from_mujoco(env.ids, env.data).foot_contact, bool)
            errors.extend(np.linalg.norm(obs[FOOT_ERRORS].reshape(4, 2), axis=-1)[now & ~contact])
            contact = now
            assert not (info["trunk_or_thigh_contact"] or info["upside_down"] or info["diverged"])
            if terminated or truncated:
                break
        assert env.t >= float(np.sum(env.plan.durations)) - 1e-6  # the plan's end, not a fall
    assert len(errors) > 20 and np.median(errors) < 0.05
