"""Exploratory multi-start TO (cacto_algo.multistart): the warm starts, the choice of the best, a real solve."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_algo import multistart, phase
from cacto_algo.config import CactoConfig
from cacto_algo.trajopt import ILQRConfig, ILQRSolution
from cacto_envs import functional


def test_random_prefix_warm_starts_hold_a_box_control_then_follow_the_base():
    b, t, m, count = 3, 10, 2, 50
    us = jnp.arange(b * t * m, dtype=jnp.float32).reshape(b, t, m) + 100.0  # outside the box: recognisable
    low, high = jnp.asarray([-1.0, -2.0]), jnp.asarray([1.0, 0.5])
    out = np.asarray(multistart.random_prefix_warm_starts(jax.random.PRNGKey(0), us, low, high, count))
    assert out.shape == (b * count, t, m)
    lengths = []
    for r in range(b * count):
        base = np.asarray(us[r // count])
        in_prefix = ~np.all(out[r] == base, axis=1)
        k = int(in_prefix.sum())
        lengths.append(k)
        assert np.all(in_prefix[:k]) and not np.any(in_prefix[k:]), "the prefix is the first k_s steps"
        np.testing.assert_array_equal(out[r, k:], base[k:])
        assert np.all(out[r, :k] == out[r, 0]), "one control held over the prefix"
        assert np.all((out[r, 0] >= low) & (out[r, 0] <= high))
    assert min(lengths) >= 1 and max(lengths) <= t // 2
    assert len(set(lengths)) > 3, "prefix lengths vary"
    with pytest.raises(ValueError, match="count"):
        multistart.random_prefix_warm_starts(jax.random.PRNGKey(0), us, low, high, 0)
    with pytest.raises(ValueError, match="finite control box"):
        multistart.random_prefix_warm_starts(jax.random.PRNGKey(0), us, low, jnp.asarray([1.0, jnp.inf]), 2)
    with pytest.raises(ValueError, match=r"\[B, T, m\]"):
        multistart.random_prefix_warm_starts(jax.random.PRNGKey(0), us[0], low, high, 2)


def _solutions(cost, success, tag, max_iter):
    n = len(cost)
    cost = jnp.asarray(cost, jnp.float32)
    return ILQRSolution(
        xs=jnp.full((n, 3, 1), tag, jnp.float32),
        us=jnp.full((n, 2, 1), tag, jnp.float32),
        cost=cost,
        value_grad=jnp.full((n, 3, 1), tag, jnp.float32),
        iterations=jnp.full((n,), tag, jnp.int32),
        converged=jnp.asarray(success),
        success=jnp.asarray(success),
        cost_history=jnp.repeat(cost[:, None], max_iter + 1, axis=1),
    )


def test_best_of_keeps_the_lowest_successful_cost_and_the_base_on_ties():
    base = _solutions([5.0, 5.0, 5.0, 5.0], [True, True, False, True], tag=0, max_iter=2)
    # explorations, 2 per problem: problem 0 improved by its 2nd; 1 only by a failed one; 2 rescued; 3 a tie
    explored = _solutions(
        [6.0, 4.0, 1.0, 7.0, 9.0, 8.0, 5.0, 5.0],
        [True, True, False, True, True, True, True, True],
        tag=1,
        max_iter=4,
    )
    explored = dataclasses.replace(explored, xs=explored.xs + jnp.arange(8.0)[:, None, None])
    chosen, improved = multistart.best_of(base, explored, 2)
    np.testing.assert_array_equal(improved, [True, False, True, False])
    np.testing.assert_allclose(chosen.cost, [4.0, 5.0, 8.0, 5.0])
    np.testing.assert_array_equal(chosen.success, [True, True, True, True])
    np.testing.assert_allclose(chosen.xs[:, 0, 0], [1.0 + 1, 0.0, 1.0 + 5, 0.0])  # rows 1 and 5 of explored
    assert chosen.cost_history.shape == (4, 5), "histories padded to the longer cap"
    with pytest.raises(ValueError, match="expected 4"):
        multistart.best_of(base, explored, 3)


@pytest.mark.slow  # 10-25 s, mostly compiling: in the slow run so that the default run fits 10 minutes
def test_exploration_finds_the_deeper_well_and_never_loses():
    """Toy1D from the middle well: the naive warm start stays there; random-prefix warm starts reach the deepest
    well (x ~ -1.81) from some start, the kept solution is never worse than the base one, and it is a real
    solution (its cost is the objective of its controls, its states their rollout)."""
    task = cacto_envs.make_task("CactoToy1D-v0")
    params = task.default_params()
    x0s = jnp.asarray([[0.0, 0.0], [0.1, 0.0], [-1.8, 0.0], [1.6, 0.0]], jnp.float32)
    cfg = ILQRConfig.for_task(task.id, warm_start="naive")
    base, _ = multistart.solve_explored(task, params, x0s, None, cfg, count=0, key=None, explore_config=cfg)
    chosen, stats = multistart.solve_explored(
        task, params, x0s, None, cfg, count=8, key=jax.random.PRNGKey(3), explore_config=cfg
    )
    assert stats["to_explored"] == 32 and 0 < stats["to_explore_improved"] <= 1
    b, c = np.asarray(base.cost), np.asarray(chosen.cost)
    assert np.all(c <= b + 1e-6)
    assert c[0] < b[0] - 0.5 and np.asarray(chosen.xs)[0, -1, 0] < -1.5, "from the middle well to the deepest"
    assert abs(c[2] - b[2]) < 1e-3, "already in the deepest well: nothing to gain"
    j = jax.vmap(lambda x0, us: functional.objective(task, params, x0, us))(x0s, chosen.us)
    np.testing.assert_allclose(np.asarray(j), c, rtol=1e-4, atol=1e-4)
    xs = jax.vmap(lambda x0, us: functional.rollout(task, params, x0, us))(x0s, chosen.us)
    np.testing.assert_allclose(np.asarray(xs), np.asarray(chosen.xs), atol=1e-4)


def test_phase_solve_explores_the_first_phase_unless_told_not_to():
    task = cacto_envs.make_task("CactoToy1D-v0")
    params = task.default_params()
    x0s = jnp.asarray([[0.0, 0.0], [1.0, 0.0]], jnp.float32)
    for first in (True, False):
        config = CactoConfig.for_task(task.id, to_explore=2, to_explore_first=first)
        ilqr = phase.ilqr_config(task, config, "naive")
        _, s0 = phase.solve(task, params, config, 0, x0s, None, ilqr, jax.random.PRNGKey(0))
        _, s1 = phase.solve(task, params, config, 1, x0s, None, ilqr, jax.random.PRNGKey(0))
        assert s1["to_explored"] == 4
        assert s0.get("to_explored") == 4 if first else s0 == {}
    with pytest.raises(ValueError, match="to_explore"):
        CactoConfig.for_task(task.id, to_explore=-1)
    with pytest.raises(ValueError, match="to_explore"):
        CactoConfig.for_task(task.id, to_explore=True)


def test_family_warm_starts_are_the_tasks_shared_families_drawn_without_replacement():
    """Each start state's explorations are distinct members of ``shared_actions`` (held constants, then the
    task's two-phase pushes), mapped to physical controls; the draws differ between start states and keys."""
    from cacto_algo.warm_start_families import constant_actions, shared_actions, two_phase_actions

    task = cacto_envs.make_task("CactoManipulator-v0")
    params = task.default_params()
    pool = shared_actions(task)
    assert pool.shape == (52 + 18, task.horizon, 3)
    np.testing.assert_array_equal(pool[:52], constant_actions(task.horizon, dim=3))
    np.testing.assert_array_equal(pool[52:], two_phase_actions(task, task.horizon))
    us = np.asarray(multistart.family_warm_starts(jax.random.PRNGKey(0), task, params, 5, 8))
    assert us.shape == (40, task.horizon, 3)
    controls = np.asarray(functional.action_to_control(task, params, jnp.asarray(pool)))
    # which pool sequence each warm start is (every one is exactly one of them)
    match = np.all(np.abs(us[:, None] - controls[None]) < 1e-4, axis=(2, 3))
    assert np.all(match.sum(axis=1) == 1)
    index = match.argmax(axis=1).reshape(5, 8)
    assert all(len(set(row)) == 8 for row in index), "without replacement per start state"
    assert len({tuple(row) for row in index}) > 1, "independent per start state"
    other = np.asarray(multistart.family_warm_starts(jax.random.PRNGKey(1), task, params, 5, 8))
    assert not np.allclose(other, us)
    # a 1-D task has its four held constants; asking for more than the pool is an error
    toy = cacto_envs.make_task("CactoToy1D-v0")
    np.testing.assert_array_equal(shared_actions(toy)[:, 0, 0], [-1.0, 1.0, -0.5, 0.5])
    with pytest.raises(ValueError, match="count"):
        multistart.family_warm_starts(jax.random.PRNGKey(0), toy, toy.default_params(), 2, 5)


def test_family_exploration_solves_and_never_loses():
    """ "families" in a real solve: the kept solutions are never worse than the base ones, and the config's kind is
    what the phase uses (an unknown kind is an error)."""
    task = cacto_envs.make_task("CactoToy1D-v0")
    params = task.default_params()
    x0s = jnp.asarray([[0.0, 0.0], [0.1, 0.0], [1.6, 0.0]], jnp.float32)
    cfg = ILQRConfig.for_task(task.id, warm_start="naive")
    base, _ = multistart.solve_explored(task, params, x0s, None, cfg, count=0, key=None, explore_config=cfg)
    config = CactoConfig.for_task(task.id, to_explore=4, to_explore_kind="families")
    chosen, stats = phase.solve(task, params, config, 0, x0s, None, cfg, jax.random.PRNGKey(0))
    assert stats["to_explored"] == 12
    assert np.all(np.asarray(chosen.cost) <= np.asarray(base.cost) + 1e-6)
    with pytest.raises(ValueError, match="kind"):
        multistart.solve_explored(task, params, x0s, None, cfg, count=1, key=None, explore_config=cfg, kind="x")
    with pytest.raises(ValueError, match="to_explore_kind"):
        CactoConfig.for_task(task.id, to_explore_kind="random")
