"""CactoAlienGoPlanner-v2: the detour distance around a disc (hand values, finite differences, an independent
shortest-path search) and v2's cost against v1's."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_envs.tasks.aliengo import planner_v2, room

V1, V2 = "CactoAlienGoPlanner-v1", "CactoAlienGoPlanner-v2"


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield


def _shortest_path_around_disc(a, b, center, radius, rim_points=2000):
    """An independent reference: the shortest a-b path outside the disc by search over rim points.

    The straight segment when it clears the disc; otherwise min over rim points p visible from a and q visible
    from b of |a - p| + (the shorter rim arc p-q) + |q - b| (a shortest path around a convex obstacle is
    tangent-arc-tangent, so the search over the rim contains it)."""
    a, b, center = (np.asarray(v, float) for v in (a, b, center))

    def clears(p, q):
        d = q - p
        t = np.clip(np.dot(center - p, d) / max(np.dot(d, d), 1e-300), 0.0, 1.0)
        return np.linalg.norm(p + t * d - center) >= radius * (1.0 - 1e-9)

    if clears(a, b):
        return float(np.linalg.norm(a - b))
    angles = np.linspace(0.0, 2.0 * np.pi, rim_points, endpoint=False)
    rim = center + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    outside = center + (1.0 + 1e-7) * (rim - center)
    seen_a = np.array([clears(a, p) for p in outside])
    seen_b = np.array([clears(p, b) for p in outside])
    to_a = np.linalg.norm(rim - a, axis=1)
    to_b = np.linalg.norm(rim - b, axis=1)
    best = np.inf
    for i in np.flatnonzero(seen_a):
        j = np.flatnonzero(seen_b)
        arc = radius * np.abs(np.angle(np.exp(1j * (angles[j] - angles[i]))))
        best = min(best, float(np.min(to_a[i] + arc + to_b[j])))
    return best


def test_detour_distance_hand_values(x64):
    center = jnp.zeros(2)
    # the segment clears the disc: the straight distance
    np.testing.assert_allclose(room.detour_distance(jnp.array([-2.0, 1.5]), jnp.array([2.0, 1.5]), center, 1.0), 4.0)
    # straight through the centre: two tangents of sqrt(2^2 - 1) and the arc between the tangent points
    # (angle pi - 2 acos(1/2) = pi/3)
    a, b = jnp.array([-2.0, 0.0]), jnp.array([2.0, 0.0])
    np.testing.assert_allclose(room.detour_distance(a, b, center, 1.0), 2.0 * math.sqrt(3.0) + math.pi / 3.0)
    # symmetric in a and b, invariant under translation
    shift = jnp.array([3.0, -1.0])
    np.testing.assert_allclose(
        room.detour_distance(b + shift, a + shift, center + shift, 1.0), room.detour_distance(a, b, center, 1.0)
    )


def test_detour_distance_matches_a_shortest_path_search(x64):
    rng = np.random.default_rng(0)
    center = np.array([0.3, -0.2])
    checked = 0
    for _ in range(40):
        a, b = rng.uniform(-3.0, 3.0, 2), rng.uniform(-3.0, 3.0, 2)
        if min(np.linalg.norm(a - center), np.linalg.norm(b - center)) < 1.3:
            continue  # the rim rounding (under 1 mm from 0.2 m outside the disc) is not the search's
        got = float(room.detour_distance(jnp.asarray(a), jnp.asarray(b), jnp.asarray(center), 1.0))
        assert got == pytest.approx(_shortest_path_around_disc(a, b, center, 1.0), abs=1e-4)
        checked += 1
    assert checked >= 20


def test_detour_distance_gradient_matches_finite_differences_and_stays_finite(x64):
    rng = np.random.default_rng(1)
    center = jnp.array([0.0, 0.5])
    f = jax.jit(lambda a, b: room.detour_distance(a, b, center, 1.0))
    grad = jax.jit(jax.grad(f, argnums=(0, 1)))
    h = 1e-6
    for _ in range(30):
        a, b = jnp.asarray(rng.uniform(-3, 3, 2)), jnp.asarray(rng.uniform(-3, 3, 2))
        ga, gb = grad(a, b)
        for g, which in ((ga, 0), (gb, 1)):
            fd = []
            for e in np.eye(2):
                plus = (a + h * e, b) if which == 0 else (a, b + h * e)
                minus = (a - h * e, b) if which == 0 else (a, b - h * e)
                fd.append((f(*plus) - f(*minus)) / (2 * h))
            np.testing.assert_allclose(g, fd, atol=1e-6)
    # inside the disc (a tracker may cut into the margin) and at its centre: finite values and derivatives
    for a in (jnp.array([0.2, 0.6]), center):
        value, g = f(a, jnp.array([2.5, 0.5])), grad(a, jnp.array([2.5, 0.5]))[0]
        assert np.isfinite(float(value)) and np.all(np.isfinite(np.asarray(g)))


def test_v2_cost_is_v1s_except_where_the_obstacle_blocks_the_way(x64):
    v1, v2 = cacto_envs.make_task(V1), cacto_envs.make_task(V2)
    params = v2.default_params()
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    x = v2.sample_initial_state(keys[0], params)
    u = jnp.zeros(6)
    s = v2.split(x, params)
    walls = jnp.asarray([5.0, 5.0, -5.0, -5.0])
    target = jnp.asarray([0.0, 0.0])
    # obstacle off the path: the same cost
    clear = v2.join(
        s._replace(com=jnp.asarray([-3.0, 0.0]), obstacle=jnp.asarray([-1.5, 2.5]), walls=walls, target=target)
    )
    np.testing.assert_allclose(v2.running_cost(clear, u, params), v1.running_cost(clear, u, params), rtol=1e-12)
    # obstacle in the middle of the straight path: the distance term of the wrapped length, by hand (both points
    # 2 m from the centre, where the rim rounding is below 1e-12 m)
    blocked = v2.join(
        s._replace(com=jnp.asarray([-4.0, 0.0]), obstacle=jnp.asarray([-2.0, 0.0]), walls=walls, target=target)
    )
    tangent = math.sqrt(2.0**2 - 1.0)
    wrapped = 2.0 * tangent + 1.0 * (math.pi - 2.0 * math.acos(1.0 / 2.0))
    w_com, scale = 200.0, 1e-2
    expected_gap = scale * 2.0 * w_com * (math.log1p(wrapped**2) - math.log1p(4.0**2))
    gap = v2.running_cost(blocked, u, params) - v1.running_cost(blocked, u, params)
    # (to 1e-6: the three points are collinear, where the angle's smoothing, sqrt(cross^2 + 1e-12), shortens the
    # arc by 2.5e-7 m)
    np.testing.assert_allclose(gap, expected_gap, rtol=1e-6)
    terminal_gap = v2.terminal_cost(blocked, params) - v1.terminal_cost(blocked, params)
    np.testing.assert_allclose(terminal_gap, expected_gap, rtol=1e-6)


def test_v2_detour_radius_clears_the_trunk():
    assert planner_v2.keep_out_radius() == pytest.approx(0.5 + math.hypot(0.31, 0.15), abs=1e-3)
    assert planner_v2.DETOUR_RADIUS > planner_v2.keep_out_radius()
    assert cacto_envs.make_task(V2).detour_radius == planner_v2.DETOUR_RADIUS


def test_passable_sees_a_corridor_blocked_by_the_obstacle():
    from cacto_envs.tasks.aliengo import outcomes

    task = cacto_envs.make_task(V2)
    params = task.default_params()
    s = task.split(task.sample_initial_state(jax.random.PRNGKey(0), params), params)

    def room_with(walls, obstacle):
        parts = s._replace(com=jnp.asarray([0.0, -3.2]), target=jnp.zeros(2), walls=jnp.asarray(walls))
        return task.join(parts._replace(obstacle=jnp.asarray(obstacle)))

    # a 2 m wide corridor (free CoM |x| < 0.44 between the walls' slabs and the trunk's half-length): the obstacle in
    # it leaves no gap the trunk fits through; the same obstacle in a wide room, or away from the corridor, does
    assert not outcomes.passable(task, params, room_with([1.0, 1.0, -1.0, -4.0], [0.0, -1.8]))
    assert outcomes.passable(task, params, room_with([5.0, 5.0, -5.0, -4.0], [0.0, -1.8]))
    assert outcomes.passable(task, params, room_with([1.0, 1.0, -1.0, -4.0], [3.0, 3.0]))


def test_v2_holds_its_target_where_the_trunk_can_reach_it(x64):
    v1, v2 = cacto_envs.make_task(V1), cacto_envs.make_task(V2)
    params = v2.default_params()
    s = v2.split(v2.sample_initial_state(jax.random.PRNGKey(1), params), params)
    walls = jnp.asarray([1.2, 3.0, -2.0, -1.5])
    x = v2.join(
        s._replace(
            walls=walls,
            com=jnp.asarray([-1.0, -0.5]),
            target=jnp.asarray([0.2, 0.1]),
            target_velocity=jnp.asarray([0.1, -0.05]),
        )
    )
    u = jnp.zeros(6).at[5].set(0.125)  # 0.5 s phases
    y1, y2 = x, x
    for _ in range(30):  # 15 s: v1's target walks 1.5 m in x, into the x+ wall
        y1, y2 = v1.dynamics(y1, u, params), v2.dynamics(y2, u, params)
    t1, t2 = v1.split(y1, params).target, v2.split(y2, params).target
    np.testing.assert_allclose(t1, [0.2 + 1.5, 0.1 - 0.75], atol=1e-9)
    low, high = planner_v2.reachable_box(walls, planner_v2.TARGET_MARGIN)
    # x held 0.05 m inside the box (the wall's slab 0.25 m, the trunk's half-length 0.31 m); y moves on as in v1
    np.testing.assert_allclose(t2, [1.2 - 0.25 - 0.31 - 0.05, 0.1 - 0.75], atol=1e-9)
    np.testing.assert_allclose(high[0], 1.2 - 0.61, atol=1e-12)
    np.testing.assert_allclose(low[1], -1.5 + 0.25 + 0.15 + 0.05, atol=1e-12)
    # the distance feature follows the held target
    np.testing.assert_allclose(y2[21], jnp.linalg.norm(y2[4:6] - t2), rtol=1e-9)
    # and a trunk at the held target clears the walls
    assert bool(room.collision_free(t2, jnp.asarray([-1.5, 2.5]), walls))
