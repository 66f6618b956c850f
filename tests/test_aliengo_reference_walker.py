"""The reference walkers' pieces that need no solver: the walk that skips settled rooms, the failure classes and
the benchmark's walker syntax."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from benchmarks.aliengo_reference_walker import parse_walker
from cacto_algo.aliengo.controllers import MPCController
from cacto_algo.aliengo.walks import until_done
from cacto_envs.tasks.aliengo import outcomes

TASK = "CactoAlienGoPlanner-v2"


def _room(task, params, com, target=(0.0, 0.0), obstacle=(3.0, 3.0), walls=(5.0, 5.0, -5.0, -5.0)):
    s = task.split(task.sample_initial_state(jax.random.PRNGKey(0), params), params)
    zero = jnp.zeros(2)
    parts = s._replace(
        com=jnp.asarray(com),
        com_velocity=zero,
        target=jnp.asarray(target),
        target_velocity=zero,
        obstacle=jnp.asarray(obstacle),
        obstacle_velocity=zero,
        walls=jnp.asarray(walls),
    )
    return task.join(parts)


def test_until_done_calls_the_controller_on_live_rooms_only_padded_to_a_power_of_two():
    task = cacto_envs.make_task(TASK)
    params = task.default_params()
    rooms = jnp.stack(
        [
            _room(task, params, (0.05, 0.0)),  # at the target: settled
            _room(task, params, (-2.0, 0.0)),  # live
            _room(task, params, (3.0, 3.0)),  # inside the obstacle: settled
            _room(task, params, (2.0, -1.0)),  # live
            _room(task, params, (-1.0, 2.0)),  # live
        ]
    )
    seen = []

    def controller(xs):
        seen.append(np.asarray(xs))
        return jnp.full((xs.shape[0], task.control_dim), 0.01)

    us = until_done(task, params, controller)(rooms)
    assert len(seen) == 1 and seen[0].shape[0] == 4  # 3 live rooms padded to 4
    np.testing.assert_allclose(seen[0][:3], np.asarray(rooms)[[1, 3, 4]])
    np.testing.assert_allclose(seen[0][3], np.asarray(rooms)[1])
    naive = np.asarray(task.naive_controls(rooms[0], params)[0])
    for b in (0, 2):  # settled rooms get the naive first control
        np.testing.assert_allclose(us[b], naive)
    np.testing.assert_allclose(us[[1, 3, 4]], 0.01)
    # nothing live: the controller is not called
    seen.clear()
    until_done(task, params, controller)(rooms[jnp.asarray([0, 2])])
    assert not seen


def test_classify_names_each_ending():
    task = cacto_envs.make_task(TASK)
    params = task.default_params()
    line = lambda a, b, n: np.linspace(a, b, n)  # noqa: E731
    starts = [(-3.0, 0.0), (-3.0, 0.0), (-3.0, 0.0), (-3.0, 0.0)]
    ends = [(0.0, 0.0), (-1.0, 0.0), (-2.0, 0.0), (3.0, 3.0)]  # reached; approaching; stopped; into the obstacle
    base = _room(task, params, (0.0, 0.0))
    at = jax.jit(jax.vmap(lambda c: task.join(task.split(base, params)._replace(com=c))))
    walks = []
    for start, end in zip(starts, ends):
        path = line(np.asarray(start), np.asarray(end), 21)
        if end == (-2.0, 0.0):  # got to -2 early and stayed
            path = np.concatenate([line(np.asarray(start), np.asarray(end), 6), np.repeat([end], 15, axis=0)])
        walks.append(np.asarray(at(jnp.asarray(path, base.dtype))))
    xs = np.stack(walks)
    us = np.zeros((4, 20, task.control_dim))
    scores = outcomes.outcome(task, params, xs, us)
    classes = outcomes.classify(task, params, xs, us, scores)
    assert classes == ["success", "timed out", "stopped short", "collided"]
    # a corridor the obstacle closes: impassable whatever the walk did
    corridor = np.asarray(_room(task, params, (0.0, -3.2), obstacle=(0.0, -1.8), walls=(1.0, 1.0, -1.0, -4.0)))
    blocked = np.repeat(corridor[None, None], 21, axis=1)
    scores = outcomes.outcome(task, params, blocked, us[:1])
    assert outcomes.classify(task, params, blocked, us[:1], scores) == ["impassable"]


@pytest.mark.parametrize("text", ["naive", "a=10", "a=x,1", "=10,1", "a=0,1", "a=10,-1"])
def test_parse_walker_rejects_bad_specs(text):
    with pytest.raises(ValueError):
        parse_walker(text)


def test_parse_walker_and_mpc_explore_validation():
    assert parse_walker("naive MPC=10,0") == ("naive MPC", (10, 0))
    assert parse_walker("a=b=20,4") == ("a=b", (20, 4))
    task = cacto_envs.make_task(TASK)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="explore"):
            MPCController(task, task.default_params(), explore=bad)


@pytest.mark.slow  # compiles the planner's iLQR twice (~1 min)
def test_mpc_with_explorations_never_plans_worse_than_naive_mpc():
    task = cacto_envs.make_task(TASK)
    params = task.default_params()
    xs = outcomes.evaluation_rooms(task, params, 3, seed=5)
    naive = MPCController(task, params).solve(jnp.asarray(xs))
    explored = MPCController(task, params, explore=2, seed=1).solve(jnp.asarray(xs))
    cost = lambda s: np.where(np.asarray(s.success), np.asarray(s.cost), np.inf)  # noqa: E731
    assert np.all(cost(explored) <= cost(naive) + 1e-6 * np.abs(cost(naive)))


def test_a_walk_that_holds_settled_rooms_keeps_them_where_they_settled():
    task = cacto_envs.make_task(TASK)
    params = task.default_params()
    rooms = jnp.stack([_room(task, params, (0.05, 0.0)), _room(task, params, (-2.0, 0.0))])
    low, high = task.control_bounds(params)
    push = lambda xs, j: jnp.broadcast_to(0.5 * high, (xs.shape[0], task.control_dim))  # noqa: E731
    xs, us = outcomes.walk(task, params, rooms, push, 3, hold_settled=True)
    np.testing.assert_array_equal(xs[0], np.repeat(np.asarray(rooms[:1]), 4, axis=0))  # at the target: held
    np.testing.assert_allclose(us[0], np.repeat(np.asarray(task.naive_controls(rooms[0], params)[:1]), 3, axis=0))
    assert not np.allclose(xs[1, -1], rooms[1])  # the live one walked
    free, _ = outcomes.walk(task, params, rooms, push, 3)
    np.testing.assert_allclose(free[1], xs[1])  # as without holding
    assert not np.allclose(free[0, -1], rooms[0])


def test_at_rest_zeroes_the_velocity_and_the_offsets_only():
    task = cacto_envs.make_task(TASK)
    params = task.default_params()
    x0s = outcomes.evaluation_rooms(task, params, 4, seed=3)
    rest = outcomes.at_rest(task, params, x0s)
    assert rest.shape == x0s.shape
    for x, r in zip(x0s, rest):
        s, sr = task.split(jnp.asarray(x), params), task.split(jnp.asarray(r), params)
        assert np.abs(np.asarray(s.com_velocity)).max() > 0  # the draws move: something to zero
        for name in ("com_velocity", "front_offset", "rear_offset"):
            np.testing.assert_array_equal(getattr(sr, name), 0.0, err_msg=name)
        for name in ("com", "obstacle", "obstacle_velocity", "walls", "target", "target_velocity", "k"):
            np.testing.assert_array_equal(getattr(sr, name), getattr(s, name), err_msg=name)
