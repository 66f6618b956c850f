"""The evaluation protocol's Hard Region grid, for every registered navigation task."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_algo.evaluate import hard_region_grid
from cacto_envs import costs

NAVIGATION_IDS = [t for t in cacto_envs.list_tasks() if cacto_envs.make_task(t).navigation]


def test_navigation_tasks_are_found():
    assert {"CactoPointMass-v0", "CactoSingleIntegrator-v0", "CactoDubinsCar-v0", "CactoManipulator-v0"} <= set(
        NAVIGATION_IDS
    )


@pytest.mark.parametrize("task_id", NAVIGATION_IDS)
def test_rest_state_at_places_the_point(task_id):
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    p = jnp.asarray([4.0, -3.0])
    x = task.rest_state_at(p, jax.random.PRNGKey(0), params)
    assert x.shape == (task.state_dim,) and float(x[-1]) == 0.0
    np.testing.assert_allclose(task.position(x, params), p, atol=1e-4)
    # at rest: a zero-control step keeps the point where it is to first order in dt
    x_next = task.dynamics(x, jnp.zeros(task.control_dim), params)
    np.testing.assert_allclose(task.position(x_next, params), p, atol=1e-3)


@pytest.mark.parametrize("task_id", NAVIGATION_IDS)
def test_hard_region_grid_is_the_protocol(task_id):
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    grid = hard_region_grid(task)
    assert grid.x0s.shape[0] + grid.n_skipped == 16 * 11
    assert np.all(np.asarray(jax.vmap(lambda x: task.is_feasible(x, params))(jnp.asarray(grid.x0s))))
    np.testing.assert_allclose(np.asarray(jax.vmap(lambda x: task.position(x, params))(jnp.asarray(grid.x0s))),
                               grid.points, atol=1e-3)
    c = params.cost
    inside = [not bool(costs.outside_obstacles(jnp.asarray(p), c.obstacle_centers, c.obstacle_axes))
              for p in grid.skipped_points]
    reachable = task_id != "CactoManipulator-v0"
    if reachable:  # every skipped point is inside an ellipse (the manipulator may also skip unreachable ones)
        assert all(inside)
    again = hard_region_grid(task)
    np.testing.assert_array_equal(grid.x0s, again.x0s)  # the seeded heading makes it deterministic


def test_grid_rejects_non_navigation_tasks():
    with pytest.raises(ValueError, match="not a navigation task"):
        hard_region_grid(cacto_envs.make_task("CactoToy1D-v0"))
