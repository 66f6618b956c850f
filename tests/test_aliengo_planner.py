"""CactoAlienGoPlanner-v0/-v1: the LIPM phase map against a numerical integration of the LIPM ODE, the cost
against hand-computed values, the trot's pairs, the start distribution, the moving target and obstacle.

(The registry-wide suites -- gradients, CasADi, Gymnasium/SB3/TorchRL checkers, vector/Brax views -- cover the
rest, as for every task.)"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_envs import functional
from cacto_envs.tasks.aliengo import lipm, room

V0, V1, V2 = "CactoAlienGoPlanner-v0", "CactoAlienGoPlanner-v1", "CactoAlienGoPlanner-v2"
OMEGA2 = 9.81 / 0.5


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield


def _rk4_lipm(c, cdot, p, duration, steps=4000):
    """Integrate c'' = omega^2 (c - p) with classical RK4 (numpy, float64): the reference for the exact map."""
    y = np.concatenate([c, cdot]).astype(np.float64)

    def f(y):
        return np.concatenate([y[2:], OMEGA2 * (y[:2] - p)])

    h = duration / steps
    for _ in range(steps):
        k1 = f(y)
        k2 = f(y + 0.5 * h * k1)
        k3 = f(y + 0.5 * h * k2)
        k4 = f(y + h * k3)
        y = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y[:2], y[2:]


def _state(task, params, **parts):
    """A v0/v1 state from named parts (defaults: at the target at rest, walls 5 m away, obstacle far)."""
    s = task.split(jnp.zeros(task.state_dim), params)
    defaults = dict(walls=jnp.asarray([5.0, 5.0, -5.0, -5.0]), obstacle=jnp.asarray([-3.0, 3.0]))
    defaults.update({k: jnp.asarray(v, float) for k, v in parts.items()})
    return task.join(s._replace(**defaults))


@pytest.mark.parametrize("duration", [0.25, 0.375, 0.5])
def test_phase_map_matches_numerical_integration_of_the_lipm(x64, duration):
    rng = np.random.default_rng(0)
    w = float(lipm.omega(9.81, 0.5))
    assert w == pytest.approx(4.4294, abs=1e-4)
    for _ in range(3):
        c, cdot, p = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2) * 0.3
        c_ref, v_ref = _rk4_lipm(c, cdot, p, duration)
        c_new, v_new = lipm.phase_map(jnp.asarray(c), jnp.asarray(cdot), jnp.asarray(p), duration, w)
        np.testing.assert_allclose(c_new, c_ref, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(v_new, v_ref, rtol=1e-9, atol=1e-10)


def test_dynamics_is_the_phase_map_from_the_stance_pair(x64):
    """The task's step: feet from the state's offsets (even k: FL + RR, odd k: FR + RL), CoP by alpha, duration
    by u5, the phase map integrated numerically, offsets <- u[0:4], distances and k updated."""
    task = cacto_envs.make_task(V0)
    params = task.default_params()
    c, cdot = np.array([1.0, -0.5]), np.array([0.3, 0.1])
    front_off, rear_off = np.array([0.05, -0.02]), np.array([-0.03, 0.04])
    u = np.array([0.02, 0.01, -0.04, 0.03, 0.08, -0.1])
    for k, fl in ((0.0, True), (1.0, False), (2.0, True)):
        x = _state(task, params, front_offset=front_off, rear_offset=rear_off, com=c, com_velocity=cdot, k=k)
        y = np.asarray(task.dynamics(x, jnp.asarray(u), params))
        left = 1.0 if fl else -1.0  # the front stance foot is the left one in even phases
        front = c + np.array([0.2407, 0.051 * left]) - front_off
        rear = c + np.array([-0.2407, -0.051 * left]) - rear_off
        alpha, duration = 0.5 + u[4], 0.375 + u[5]
        p = front + alpha * (rear - front)
        c_ref, v_ref = _rk4_lipm(c, cdot, p, duration)
        np.testing.assert_allclose(y[4:6], c_ref, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(y[6:8], v_ref, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(y[0:4], u[0:4])
        np.testing.assert_allclose(y[8:14], np.asarray(x[8:14]))  # obstacle and walls stay
        np.testing.assert_allclose(y[14], np.linalg.norm(c_ref - np.array([-3.0, 3.0])), rtol=1e-9)
        np.testing.assert_allclose(y[15], np.linalg.norm(c_ref), rtol=1e-9)
        assert y[16] == k + 1


def test_cost_matches_hand_computed_values(x64):
    task = cacto_envs.make_task(V0)
    params = task.default_params()
    zero = jnp.zeros(6)
    # At the target, at rest, nothing near: only the goal valley, -w_peak peak(0) scaled:
    # s(0) = -0.2, peak = log(1 + e^1) / 5 = 0.262652, l = 1e-2 * (-5000 * 0.262652).
    x = _state(task, params)
    peak0 = math.log1p(math.e) / 5.0
    np.testing.assert_allclose(task.running_cost(x, zero, params), -50.0 * peak0, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(task.terminal_cost(x, params), -50.0 * peak0, rtol=1e-9, atol=1e-9)
    # At (1, 0) at the velocity limit in x: 2 wc log 2 + wdc 0.49 + w_b (0.7/0.7)^8 - w_peak peak(1, 0).
    x = _state(task, params, com=[1.0, 0.0], com_velocity=[0.7, 0.0])
    s = math.sqrt(1.1) + math.sqrt(0.1) - 0.2 - 2 * math.sqrt(0.1)
    peak = math.log1p(math.exp(-5 * s)) / 5.0
    hand = 2 * 200 * math.log(2.0) + 10 * 0.49 + 100 * 1.0 - 5000 * peak
    np.testing.assert_allclose(task.running_cost(x, zero, params), 1e-2 * hand, rtol=1e-9)
    # The obstacle centred on the front-left corner: that corner contributes softplus_50(1), the front-right
    # one (0, -0.3) away softplus_50(1 - 0.6^4); the rear ones nothing.
    x = _state(task, params, obstacle=[0.31, 0.15])
    sp = lambda z: math.log1p(math.exp(50 * z)) / 50  # noqa: E731
    hand = -5000 * peak0 + 5000 * (sp(1.0) + sp(1 - 0.6**4))
    np.testing.assert_allclose(task.running_cost(x, zero, params), 1e-2 * hand, rtol=1e-6)
    # A wall through the front corners (x+ = 0.31, the room's mid-line y = 0): each front corner has dn = 0,
    # dt = +-0.15 with L = 5, so softplus_50(1 - (0.15 / 5)^4) each.
    x = _state(task, params, walls=[0.31, 5.0, -5.0, -5.0], com=[0.0, 0.0])
    hand_walls = 2 * 1000 * sp(1 - (0.15 / 5.0) ** 4)
    np.testing.assert_allclose(task.running_cost(x, zero, params), 1e-2 * (-5000 * peak0 + hand_walls), rtol=1e-6)
    # Controls at k = 0 with zero offsets: wp |u[0:4]|^2 + wa u4^2 + wdt u5^2, the control barrier, and the CoM
    # acceleration omega^2 (c - p), p = front + alpha (rear - front), alpha = 0.6.
    x = _state(task, params)
    u = jnp.asarray([0.05, 0.0, 0.0, 0.0, 0.1, 0.0])
    c_minus_p = -(np.array([0.2407, 0.051]) + 0.6 * np.array([-0.4814, -0.102]))
    hand = (
        -5000 * peak0
        + 500 * 0.05**2
        + 100 * 0.1**2
        + 100 * ((0.05 / 0.09) ** 8 + (0.1 / 0.09) ** 8)
        + np.sum((OMEGA2 * c_minus_p) ** 2)
    )
    np.testing.assert_allclose(task.running_cost(x, u, params), 1e-2 * hand, rtol=1e-9)


@pytest.mark.slow
def test_naive_warm_start_stands_still(x64):
    task = cacto_envs.make_task(V0)
    params = task.default_params()
    x0 = task.sample_initial_state(jax.random.PRNGKey(3), params)
    us = task.naive_controls(x0, params)
    assert us.shape == (10, 6)
    np.testing.assert_array_equal(us[:, :5], 0.0)
    np.testing.assert_allclose(us[:, 5] + 0.375, 0.0)  # zero-duration phases
    xs = functional.rollout(task, params, x0, us)
    np.testing.assert_allclose(xs[:, 4:8], np.broadcast_to(x0[4:8], (11, 4)), atol=1e-12)
    assert np.isfinite(float(functional.objective(task, params, x0, us)))


@pytest.mark.slow
def test_start_distribution_rooms_and_feasibility():
    task = cacto_envs.make_task(V0)
    params = task.default_params()
    x0s = np.asarray(
        jax.jit(jax.vmap(lambda k: task.sample_initial_state(k, params)))(jax.random.split(jax.random.PRNGKey(0), 4000))
    )
    walls = x0s[:, 10:14]
    plus, minus = walls[:, 0:2], walls[:, 2:4]
    assert (plus >= 1.0 - 1e-6).all() and (minus <= -1.0 + 1e-6).all()  # every wall >= 1 m from the target
    side = plus - minus
    assert side.min() >= 2.0 - 1e-5 and side.max() <= 10.0 + 1e-5
    assert side.min() < 2.5 and side.max() > 9.5  # the whole range occurs
    com, obstacle = x0s[:, 4:6], x0s[:, 8:10]
    assert ((com > minus) & (com < plus)).all() and ((obstacle >= minus) & (obstacle <= plus)).all()
    np.testing.assert_allclose(x0s[:, 14], np.linalg.norm(com - obstacle, axis=1), rtol=1e-5)
    np.testing.assert_allclose(x0s[:, 15], np.linalg.norm(com, axis=1), rtol=1e-5, atol=1e-5)
    assert (np.abs(x0s[:, 6]) <= 0.7).all() and (np.abs(x0s[:, 7]) <= 0.3).all()
    assert (np.abs(x0s[:, [0, 2]]) <= 0.1).all() and (np.abs(x0s[:, [1, 3]]) <= 0.05).all()
    # the trunk at the target would be clear of the obstacle (squared shapes) in every room
    target_clear = jax.vmap(lambda x: task.target_is_clear(x, params))(jnp.asarray(x0s))
    assert bool(jnp.all(target_clear))


def test_feasibility_uses_the_squared_shapes():
    walls = jnp.asarray([2.0, 2.0, -2.0, -2.0])
    obstacle = jnp.asarray([1.0, -1.0])
    assert bool(room.collision_free(jnp.zeros(2), obstacle, walls))
    # CoM (0.9, -0.5) itself is clear ((0.1/0.5)^2 + (0.5/0.5)^2 = 1.04), but its corner (1.21, -0.65) is not:
    # (0.21/0.5)^2 + (0.35/0.5)^2 = 0.666 < 1
    assert not bool(room.collision_free(jnp.asarray([0.9, -0.5]), obstacle, walls))
    # outside the room
    assert not bool(room.collision_free(jnp.asarray([2.5, 0.0]), jnp.asarray([-1.0, 1.0]), walls))
    # a corner in the x+ wall's slab: CoM x = 1.6, corner x = 1.91, dn = -0.09: (0.36)^2 + (0.15 / 2)^2 < 1
    assert not bool(room.collision_free(jnp.asarray([1.6, 0.0]), jnp.asarray([-1.0, 1.0]), walls))


def test_v1_moves_target_and_obstacle_by_velocity_times_duration(x64):
    task = cacto_envs.make_task(V1)
    params = task.default_params()
    assert task.state_dim == 23
    x0s = jax.vmap(lambda k: task.sample_initial_state(k, params))(jax.random.split(jax.random.PRNGKey(1), 500))
    assert float(jnp.abs(x0s[:, 14:16]).max()) <= 0.25  # the target starts near c*
    assert float(jnp.abs(x0s[:, 16:18]).max()) <= 0.1 and float(jnp.abs(x0s[:, 18:20]).max()) <= 0.2
    assert float(jnp.std(x0s[:, 16:20], axis=0).min()) > 0.02  # drawn at reset
    x = x0s[0]
    u = jnp.asarray([0.0, 0.0, 0.0, 0.0, 0.0, 0.1])
    y = task.dynamics(x, u, params)
    np.testing.assert_allclose(y[14:16], x[14:16] + 0.475 * x[16:18], rtol=1e-12)
    np.testing.assert_allclose(y[8:10], x[8:10] + 0.475 * x[18:20], rtol=1e-12)
    np.testing.assert_allclose(y[16:20], x[16:20])  # velocities constant
    np.testing.assert_allclose(y[21], jnp.linalg.norm(y[4:6] - y[14:16]), rtol=1e-9)
    # the same CoM motion as v0 from the same parts
    v0 = cacto_envs.make_task(V0)
    x_v0 = jnp.concatenate([x[:14], x[20:]])
    np.testing.assert_allclose(v0.dynamics(x_v0, u, params)[4:8], y[4:8], rtol=1e-12)
    # the cost follows the moving target: at the target, at rest, obstacle far -> the valley's value
    s = task.split(y, params)._replace(com=y[14:16], com_velocity=jnp.zeros(2), obstacle=jnp.asarray([-3.0, 3.0]))
    at_target = task.join(s._replace(walls=jnp.asarray([5.0, 5.0, -5.0, -5.0])))
    np.testing.assert_allclose(task.terminal_cost(at_target, params), -50.0 * math.log1p(math.e) / 5.0, rtol=1e-9)


@pytest.mark.parametrize("task_id", [V0, V1, pytest.param(V2, marks=pytest.mark.slow)])
def test_restart_state_keeps_the_stance_pair_by_mirroring(x64, task_id):
    """An odd phase's state restarted at k = 0 is its mirror image about y = c*_y: under the mirrored controls its
    rollout is the mirror of the original's, with the same stance feet (mirrored), costs and feasibility; an even
    phase's state only gets k = 0."""
    import dataclasses

    task = cacto_envs.make_task(task_id)
    params = dataclasses.replace(task.default_params(), target=jnp.asarray([0.3, 0.2]))
    line = 0.2
    keys = jax.random.split(jax.random.PRNGKey(3), 6)
    x0s = jax.vmap(lambda k: task.sample_initial_state(k, params))(keys)
    low, high = task.control_bounds(params)
    us = jax.random.uniform(jax.random.PRNGKey(4), (6, 4, task.control_dim), minval=low, maxval=high)
    flip_u = jnp.asarray([1.0, -1.0, 1.0, -1.0, 1.0, 1.0])
    # jitted once for the six starts (op by op in float64 this test took ~20 s)
    dynamics, restart = jax.jit(task.dynamics), jax.jit(task.restart_state)
    feasible, rollout = jax.jit(task.is_feasible), jax.jit(functools.partial(functional.rollout, task))
    running, terminal = jax.jit(task.running_cost), jax.jit(task.terminal_cost)
    for x0, u in zip(x0s, us):
        x1 = dynamics(x0, u[0], params)  # k = 1: FR + RL stand
        r = restart(x1, params)
        assert float(r[-1]) == 0.0 and float(lipm.pair_sign(r[-1])) == 1.0
        assert bool(feasible(r, params)) == bool(feasible(x1, params))
        xs = rollout(params, x1, u[1:])
        rs = rollout(params, r, u[1:] * flip_u)
        for j in range(3):
            a, b = task.split(xs[j], params), task.split(rs[j], params)
            assert float(a.k) == j + 1 and float(b.k) == j
            np.testing.assert_allclose(b.com, [a.com[0], 2 * line - a.com[1]], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(b.com_velocity, a.com_velocity * np.array([1, -1]), rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(b.obstacle, [a.obstacle[0], 2 * line - a.obstacle[1]], atol=1e-12)
            np.testing.assert_allclose(b.target, [a.target[0], 2 * line - a.target[1]], atol=1e-12)
            np.testing.assert_allclose(b.walls, [a.walls[0], 2 * line - a.walls[3], a.walls[2], 2 * line - a.walls[1]])
            feet_a = lipm.stance_feet(a.com, a.front_offset, a.rear_offset, a.k)
            feet_b = lipm.stance_feet(b.com, b.front_offset, b.rear_offset, b.k)
            for fa, fb in zip(feet_a, feet_b):
                np.testing.assert_allclose(fb, [fa[0], 2 * line - fa[1]], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(
                running(rs[j], u[1 + j] * flip_u, params),
                running(xs[j], u[1 + j], params),
                rtol=1e-9,
            )
        np.testing.assert_allclose(terminal(rs[-1], params), terminal(xs[-1], params), rtol=1e-9)
        x2 = dynamics(x1, u[1], params)  # k = 2: the even pair again, nothing to mirror
        np.testing.assert_allclose(restart(x2, params), x2.at[-1].set(0.0), rtol=0, atol=1e-12)  # jitted: to rounding


@pytest.mark.slow  # 28 s (v0) and 54 s (v1), mostly compiling; tests/test_ilqr.py solves v0 in the default run
@pytest.mark.parametrize("task_id", [V0, V1, V2])
def test_ilqr_and_ipopt_reach_the_same_plans(x64, task_id):
    """iLQR (float64, tight tolerances) and IPOPT (the CasADi view, exact Hessians), both from the naive warm start
    (standing still), find the same plans on a few rooms; IPOPT started at the iLQR plan cannot improve it."""
    ipopt = pytest.importorskip("cacto_algo.trajopt.ipopt")
    from cacto_algo.config import ILQRConfig
    from cacto_algo.trajopt import solve_batch

    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    keys = jax.random.split(jax.random.PRNGKey(7), 3)
    x0s = jax.vmap(lambda k: task.sample_initial_state(k, params))(keys)
    sol = solve_batch(
        task, x0s, params=params, config=ILQRConfig(max_iter=400, cost_rtol=1e-13, grad_tol=1e-9, compact=False)
    )
    assert np.all(np.asarray(sol.converged))
    for b in range(3):
        ref = ipopt.solve_ipopt(task, np.asarray(x0s[b]))
        assert ref.success, ref.status
        np.testing.assert_allclose(float(sol.cost[b]), ref.cost, rtol=1e-5)
        np.testing.assert_allclose(np.asarray(sol.us[b]), ref.us, atol=1e-3)
        polish = ipopt.solve_ipopt(task, np.asarray(x0s[b]), us_init=np.asarray(sol.us[b]))
        assert polish.cost >= float(sol.cost[b]) - 1e-8 * abs(polish.cost)


@pytest.mark.slow  # the default run is near its 10-minute budget on 2 cores
def test_outcomes_collisions_reaching_and_the_receding_walk():
    from cacto_envs.tasks.aliengo import outcomes

    task = cacto_envs.make_task(V0)
    params = task.default_params()
    x0 = _state(task, params, com=[1.0, 0.0], obstacle=[-3.0, 3.0])
    # standing still at 1 m: never reaches, never collides
    still = task.naive_controls(x0, params)
    xs = functional.rollout(task, params, x0, still)
    o = outcomes.outcome(task, params, xs[None], still[None])
    assert not o.reached[0] and not o.collided[0] and not o.success[0] and o.phases_to_target[0] == -1
    np.testing.assert_allclose(o.final_distance[0], 1.0, rtol=1e-6)
    # at the target: reached at phase 0, a success
    x_at = _state(task, params)
    xs = functional.rollout(task, params, x_at, still)
    o = outcomes.outcome(task, params, xs[None], still[None])
    assert o.success[0] and o.phases_to_target[0] == 0
    # an obstacle on the trunk: a collision from the start, so no success even at the target
    x_hit = _state(task, params, obstacle=[0.2, 0.0])
    xs = functional.rollout(task, params, x_hit, still)
    o = outcomes.outcome(task, params, xs[None], still[None])
    assert o.collided[0] and o.reached[0] and not o.success[0]
    # the CoM path inside a phase is checked, not only the phase ends: from (-1, 0) at 3.5 m/s with the CoP under
    # the CoM, c(t) = c0 + (v / w) sinh(w t) ends one phase (0.375 s) at (1.0, 0): both ends clear of the obstacle
    # at the origin, the path through it
    u = jnp.zeros(6)
    x = _state(task, params, com=[-1.0, 0.0], com_velocity=[3.5, 0.0], obstacle=[0.0, 0.0])
    y = task.dynamics(x, u, params)
    assert bool(task.is_feasible(x, params)) and bool(task.is_feasible(y, params))
    w = float(lipm.omega(9.81, 0.5))
    np.testing.assert_allclose(y[4], -1.0 + 3.5 / w * np.sinh(w * 0.375), rtol=1e-6)
    path, _ = outcomes.phase_path(task, params, x, u, samples=8)
    assert path.shape == (8, 2)
    np.testing.assert_allclose(path[-1], y[4:6], rtol=1e-6)
    collisions = outcomes.plan_collisions(task, params, jnp.stack([x, y]), u[None])
    np.testing.assert_array_equal(collisions, [False, True])
    # the walk: the controller sees the phase index mod 2; the true index keeps counting
    seen = []

    def controller(xs, j):
        seen.append(np.asarray(xs[:, -1]))
        return jnp.broadcast_to(still[0], (xs.shape[0], 6))

    xs, us = outcomes.walk(task, params, jnp.stack([x0, x_at]), controller, phases=5)
    assert xs.shape == (2, 6, 17) and us.shape == (2, 5, 6)
    np.testing.assert_array_equal(np.concatenate(seen), [0, 0, 1, 1, 0, 0, 1, 1, 0, 0])
    np.testing.assert_array_equal(xs[0, :, -1], np.arange(6))
    rooms = outcomes.evaluation_rooms(task, params, 5)
    np.testing.assert_array_equal(rooms, outcomes.evaluation_rooms(task, params, 5))  # fixed
    assert rooms.shape == (5, 17)


@pytest.mark.slow
def test_plan_drawings_and_animation(tmp_path):
    from cacto_envs import planner_render

    task = cacto_envs.make_task(V1)
    params = task.default_params()
    x0 = task.sample_initial_state(jax.random.PRNGKey(2), params)
    us = jnp.zeros((3, 6))
    xs = functional.rollout(task, params, x0, us)
    g = planner_render.plan_geometry(task, params, xs, us)
    assert g["feet"].shape == (3, 2, 2) and g["cops"].shape == (3, 2) and g["coms"].shape == (4, 2)
    np.testing.assert_allclose(g["path"][-1], xs[-1, 4:6], rtol=1e-5)
    picture = planner_render.render_plan(task, params, xs, size=(160, 160), us=us)
    assert picture.shape == (160, 160, 3) and picture.dtype == np.uint8 and picture.std() > 0
    frames = planner_render.animation_frames(task, params, xs, us, frames_per_phase=2, size=(120, 120))
    assert len(frames) == 6 and frames[0].shape == (120, 120, 3)
    path = planner_render.write_animation(tmp_path / "plan.gif", frames, fps=4)
    assert path.stat().st_size > 0
