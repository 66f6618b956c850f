"""Plan pools of the step planner's walks (plan_pool) and the tracking vector env drawing from one."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_envs.tasks.aliengo import outcomes, plan_pool, trot_plan
from cacto_envs.tasks.aliengo.tracking_vector import AlienGoTrackingVectorEnv

N_PHASES = trot_plan.RandomPlanConfig().n_phases


@pytest.fixture(scope="module")
def planner():
    task = cacto_envs.make_task("CactoAlienGoPlanner-v1")
    params = task.default_params()
    x0s = outcomes.evaluation_rooms(task, params, 6)
    return task, params, jnp.asarray(x0s)


def _controller(task, params, falling_rows=()):
    """Each phase the naive warm start's first control (stand still: the LIPM stays at rest), except in the rows
    ``falling_rows``, whose next footholds are shifted 3 cm every phase: without feedback the LIPM runs away."""
    low, high = task.control_bounds(params)

    def controller(xs, j):
        u = jax.vmap(task.naive_controls, in_axes=(0, None))(xs, params)[:, 0]
        shifted = jnp.clip(u.at[:, 0].add(0.03).at[:, 2].add(0.03), low, high)
        falling = jnp.isin(jnp.arange(xs.shape[0]), jnp.asarray(falling_rows, int))
        return jnp.where(falling[:, None], shifted, u)

    return controller


def test_at_rest_keeps_the_room_and_zeroes_the_velocity(planner):
    task, params, x0s = planner
    x = plan_pool.at_rest(task, params, x0s[0])
    s, s0 = task.split(x, params), task.split(x0s[0], params)
    np.testing.assert_allclose(s.com, s0.com)
    np.testing.assert_array_equal(s.com_velocity, 0.0)
    for name in ("obstacle", "walls", "target", "target_velocity", "obstacle_velocity"):
        np.testing.assert_allclose(getattr(s, name), getattr(s0, name), err_msg=name)
    assert float(s.k) == 0.0


@pytest.mark.slow  # 10-25 s, mostly compiling: in the slow run so that the default run fits 10 minutes
def test_planner_plans_start_at_the_origin_at_home_and_follow_the_walk(planner, tmp_path):
    task, params, x0s = planner
    controller = _controller(task, params)
    pool, kept = plan_pool.planner_plans(task, params, controller, x0s, N_PHASES)
    assert kept.shape == (6,) and kept.all()
    assert plan_pool.size(pool) == 6 and pool.durations.shape == (6, N_PHASES)
    np.testing.assert_allclose(np.asarray(pool.base[:, 0]), 0.0, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(pool.base_velocity[:, 0]), 0.0)
    home = np.asarray(trot_plan.home_feet(jnp.zeros(2)))
    np.testing.assert_allclose(np.asarray(pool.feet[:, 0]), np.broadcast_to(home, (6, 4, 2)), atol=1e-5)
    # the same walk, by hand: the plan is from_planner_rollout of it, moved by minus its start CoM
    starts = jnp.stack([plan_pool.at_rest(task, params, x) for x in x0s])
    xs, us = outcomes.walk(task, params, starts, controller, N_PHASES)
    one = trot_plan.from_planner_rollout(task, jnp.asarray(xs[2]), jnp.asarray(us[2]), params)
    com0 = np.asarray(task.split(starts[2], params).com)
    np.testing.assert_allclose(np.asarray(pool.base[2]), np.asarray(one.base) - com0, atol=1e-5)
    np.testing.assert_allclose(np.asarray(pool.feet[2]), np.asarray(one.feet) - com0, atol=1e-5)
    np.testing.assert_allclose(np.asarray(pool.durations[2]), np.asarray(one.durations))
    # round trip
    path = tmp_path / "pool.npz"
    plan_pool.save(path, pool)
    back = plan_pool.load(path)
    for a, b in zip(jax.tree.leaves(pool), jax.tree.leaves(back)):
        np.testing.assert_array_equal(np.asarray(a), b)
    np.savez(tmp_path / "bad.npz", **{k: np.asarray(getattr(pool, k))[0] for k in pool.__dataclass_fields__})
    with pytest.raises(ValueError, match="not a plan pool"):
        plan_pool.load(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="x0s"):
        plan_pool.planner_plans(task, params, controller, x0s[0], N_PHASES)


@pytest.mark.slow  # the default run is near its 10-minute budget on 2 cores
def test_falling_walks_are_dropped(planner):
    task, params, x0s = planner
    controller = _controller(task, params, falling_rows=(1, 4))
    pool, kept = plan_pool.planner_plans(task, params, controller, x0s, N_PHASES)
    starts = jnp.stack([plan_pool.at_rest(task, params, x) for x in x0s])
    xs, us = outcomes.walk(task, params, starts, controller, N_PHASES)
    fell = np.asarray(outcomes.outcome(task, params, jnp.asarray(xs), jnp.asarray(us)).fell)
    np.testing.assert_array_equal(fell, [False, True, False, False, True, False])
    np.testing.assert_array_equal(kept, ~fell)
    assert plan_pool.size(pool) == 4


@pytest.mark.slow  # the default run is near its 10-minute budget on 2 cores
def test_the_vector_env_draws_its_plans_from_the_pool(planner):
    task, params, x0s = planner
    pool, _ = plan_pool.planner_plans(task, params, _controller(task, params), x0s, N_PHASES)
    vec = AlienGoTrackingVectorEnv(4, plan_pool=pool, pool_fraction=1.0)
    vec.reset(seed=0)
    durations = np.asarray(pool.durations, np.float32)
    for i in range(4):
        assert any(np.array_equal(vec.plans.durations[i], d) for d in durations), "a pool plan"
    mixed = AlienGoTrackingVectorEnv(8, plan_pool=pool, pool_fraction=0.5)
    mixed.reset(seed=1)
    from_pool = [any(np.array_equal(mixed.plans.durations[i], d) for d in durations) for i in range(8)]
    assert 0 < sum(from_pool) < 8, "some from the pool, some random"
    with pytest.raises(ValueError, match="needs a plan_pool"):
        AlienGoTrackingVectorEnv(2, pool_fraction=0.5)
    with pytest.raises(ValueError, match="pool_fraction"):
        AlienGoTrackingVectorEnv(2, plan_pool=pool, pool_fraction=1.5)
    short = jax.tree.map(lambda a: a[:, :3] if a.ndim >= 2 and a.shape[1] in (N_PHASES, N_PHASES + 1) else a, pool)
    with pytest.raises(ValueError, match="plan_pool must hold"):
        AlienGoTrackingVectorEnv(2, plan_pool=short)
