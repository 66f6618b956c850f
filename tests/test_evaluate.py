"""The evaluation protocol: the Hard Region grid (every navigation task), warm-start costs, scores, the reference."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.tree_util import Partial

import cacto_envs
from cacto_algo import evaluate, reference
from cacto_algo.evaluate import hard_region_grid
from cacto_envs import costs, functional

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
    np.testing.assert_allclose(
        np.asarray(jax.vmap(lambda x: task.position(x, params))(jnp.asarray(grid.x0s))), grid.points, atol=1e-3
    )
    c = params.cost
    inside = [
        not bool(costs.outside_obstacles(jnp.asarray(p), c.obstacle_centers, c.obstacle_axes))
        for p in grid.skipped_points
    ]
    reachable = task_id != "CactoManipulator-v0"
    if reachable:  # every skipped point is inside an ellipse (the manipulator may also skip unreachable ones)
        assert all(inside)
    again = hard_region_grid(task)
    np.testing.assert_array_equal(grid.x0s, again.x0s)  # the seeded heading makes it deterministic


def test_grid_rejects_non_navigation_tasks():
    with pytest.raises(ValueError, match="not a navigation task"):
        hard_region_grid(cacto_envs.make_task("CactoToy1D-v0"))


# ---- warm starts, TO costs and scores -------------------------------------------------------------------------


def test_best_basin_rate_by_hand():
    best = np.array([-100.0, -10.0, 0.0, 200.0])
    # tolerances: max(1%|best|, 0.5) = 1.0, 0.5, 0.5, 2.0
    costs = np.array([-99.1, -9.4, 0.5, 203.0])  # in, out (0.6 > 0.5), in (on the floor), out
    assert evaluate.best_basin_rate(costs, best) == pytest.approx(0.5)
    assert evaluate.best_basin_rate(best - 5.0, best) == 1.0  # below the best counts as in the basin
    assert evaluate.best_basin_rate(np.array([np.nan, -10.0, np.inf, 200.0]), best) == pytest.approx(0.5)
    with pytest.raises(ValueError):
        evaluate.best_basin_rate(costs[:3], best)


def test_gap_closed_by_hand():
    naive = np.array([10.0, 20.0])  # mean 15
    best = np.array([-10.0, 0.0])  # mean -5: the gap is 20
    assert evaluate.gap_closed(naive, naive, best) == 0.0
    assert evaluate.gap_closed(best, naive, best) == 1.0
    assert evaluate.gap_closed(np.array([0.0, 10.0]), naive, best) == pytest.approx(0.5)  # mean 5
    assert evaluate.gap_closed(np.array([20.0, 30.0]), naive, best) == pytest.approx(-0.5)  # worse than naive
    assert np.isnan(evaluate.gap_closed(naive, naive, naive))


def test_score_counts_failed_solves():
    ref = evaluate.ReferenceOptimum(
        task_id="T", points=np.zeros((3, 2)), x0s=np.zeros((3, 1)), best=np.array([-10.0, -10.0, -10.0]),
        naive=np.array([0.0, 0.0, 0.0]), rows={},
    )  # fmt: skip
    result = evaluate.WarmStartResult(
        cost=np.array([-10.0, -4.0, np.nan]), success=np.array([True, False, False]),
        warm_start_cost=np.array([1.0, 1.0, np.nan]), xs=np.zeros(0), us=np.zeros(0), iterations=np.zeros(3), seconds=0,
    )  # fmt: skip
    s = evaluate.score(result, ref)
    # the finite failure keeps its cost, the non-finite one enters the means with the naive cost
    assert s.mean_cost == pytest.approx((-10.0 - 4.0 + 0.0) / 3)
    assert s.best_basin_rate == pytest.approx(1 / 3)
    assert s.gap_closed == pytest.approx(14.0 / 30.0)
    assert s.success_rate == pytest.approx(1 / 3) and s.n == 3
    plain = evaluate.score(np.array([1.0, 2.0]), None)
    assert plain.mean_cost == 1.5 and np.isnan(plain.best_basin_rate) and plain.success_rate == 1.0


def _hand_rollout(task, params, policy, x0):
    x, us = jnp.asarray(x0), []
    for _ in range(task.horizon):
        a = jnp.clip(policy(task.observation(x, params)[None])[0], -1.0, 1.0)
        u = functional.action_to_control(task, params, a)
        us.append(u)
        x = task.dynamics(x, u, params)
    return jnp.stack(us)


def _linear_policy(gain, obs):
    return obs[:, :2] @ gain  # actions beyond [-1, 1] get clipped


def test_policy_rollout_is_the_closed_loop_rollout():
    task = cacto_envs.make_task("CactoPointMass-v0")
    params = task.default_params()
    x0s = jnp.asarray(hard_region_grid(task).x0s[:3])
    constant = lambda obs: jnp.tile(jnp.asarray([0.3, -0.7]), (obs.shape[0], 1))  # noqa: E731
    us = evaluate.policy_rollout(task, constant, x0s)
    assert us.shape == (3, task.horizon, 2)
    np.testing.assert_allclose(us, np.broadcast_to([0.6, -1.4], us.shape), rtol=1e-6)
    gain = jnp.asarray([[-0.2, 0.05], [0.1, -0.3]])
    us = evaluate.policy_rollout(task, Partial(_linear_policy, gain), x0s)
    for b in range(3):
        np.testing.assert_allclose(us[b], _hand_rollout(task, params, Partial(_linear_policy, gain), x0s[b]), atol=1e-5)
    # the first step is the feedback law of policy_controls
    first = evaluate.policy_controls(task, params, Partial(_linear_policy, gain))(x0s)
    np.testing.assert_array_equal(first, us[:, 0])
    # a host policy (numpy in, numpy out) called once per step gives the same rollout
    host = evaluate.policy_rollout(task, lambda obs: obs[:, :2] @ np.asarray(gain), x0s, host=True)
    assert isinstance(host, np.ndarray) and host.shape == us.shape
    np.testing.assert_allclose(host, us, atol=1e-5)


def test_policy_rollout_no_recompile_for_new_params(caplog):
    task = cacto_envs.make_task("CactoSingleIntegrator-v0")
    x0s = jnp.asarray(hard_region_grid(task).x0s[:4])
    gain = jnp.asarray([[-0.2, 0.05], [0.1, -0.3]])
    first = evaluate.policy_rollout(task, Partial(_linear_policy, gain), x0s)
    new_gain = 2.0 * gain
    with jax.log_compiles(), caplog.at_level("DEBUG"):
        second = evaluate.policy_rollout(task, Partial(_linear_policy, new_gain), x0s)
    assert not [r.getMessage() for r in caplog.records if "ompil" in r.getMessage()]
    assert not np.allclose(first, second)


@pytest.mark.slow
def test_warmstart_costs_zero_policy_is_naive():
    task = cacto_envs.make_task("CactoSingleIntegrator-v0")
    x0s = hard_region_grid(task).x0s[:4]
    zero = lambda obs: jnp.zeros((obs.shape[0], 2))  # noqa: E731
    result = evaluate.warmstart_costs(task, zero, x0s)
    naive = evaluate.solve_from_warm_starts(task, x0s, None)
    assert result.cost.shape == result.success.shape == result.warm_start_cost.shape == (4,)
    assert result.us.shape == (4, task.horizon, 2) and result.xs.shape == (4, task.horizon + 1, task.state_dim)
    assert result.success.dtype == bool and np.all(result.success) and result.seconds > 0
    np.testing.assert_allclose(result.cost, naive.cost, rtol=1e-6)
    np.testing.assert_allclose(result.warm_start_cost, naive.warm_start_cost, rtol=1e-6)
    assert np.all(result.cost <= result.warm_start_cost + 1e-4)  # iLQR only lowers the cost


def test_reference_warm_starts():
    task = cacto_envs.make_task("CactoPointMass-v0")
    grid = hard_region_grid(task)
    rows = evaluate.reference_warm_starts(task, grid)
    assert tuple(rows) == evaluate.REFERENCE_ROWS
    k = grid.points.shape[0]
    for us in rows.values():
        assert us.shape == (k, task.horizon, 2) and us.dtype == jnp.float32
    assert not np.any(rows["naive"])
    np.testing.assert_array_equal(rows["constant push"], np.broadcast_to([0.0, 2.0], (k, task.horizon, 2)))
    side = np.asarray(rows["side push"])
    expected_y = np.where(grid.points[:, 1] >= 0, 2.0, -2.0)  # y = 0 pushes up
    np.testing.assert_array_equal(side[:, :, 1], np.broadcast_to(expected_y[:, None], (k, task.horizon)))
    assert not np.any(side[:, :, 0])
    # the constant rows hold the committed reference's actions per point ((a_x, a_y) -> 2 (a_x, a_y) here)
    ref = evaluate.load_reference(task.id)
    for name in evaluate.CONSTANT_ROWS:
        expected = 2.0 * ref.held_actions[name][:, None, :]
        np.testing.assert_allclose(rows[name], np.broadcast_to(expected, (k, task.horizon, 2)), rtol=1e-6, atol=1e-6)
    assert len({tuple(a) for a in ref.held_actions["best constant"]}) == 1  # one action for every point
    only = evaluate.reference_warm_starts(task, grid, rows=("side push", "best constant"))
    assert tuple(only) == ("side push", "best constant")
    with pytest.raises(ValueError, match="unknown reference rows"):
        evaluate.reference_warm_starts(task, grid, rows=("sideways push",))
    with pytest.raises(ValueError, match="not a navigation task"):
        evaluate.reference_warm_starts(cacto_envs.make_task("CactoToy1D-v0"), grid)


def test_committed_constant_rows_are_costs_at_the_evaluation_budget():
    """Four points of the stored constant rows solved again with the evaluation's settings: the same costs."""
    task = cacto_envs.make_task("CactoSingleIntegrator-v0")
    ref = evaluate.load_reference(task.id)
    grid = hard_region_grid(task)
    sub = evaluate.EvalGrid(x0s=grid.x0s[:4], points=grid.points[:4], skipped_points=grid.skipped_points)
    for name, us in evaluate.reference_warm_starts(task, sub, reference=ref, rows=evaluate.CONSTANT_ROWS).items():
        result = evaluate.solve_from_warm_starts(task, sub.x0s, us)
        np.testing.assert_allclose(result.cost, ref.rows[name][:4], rtol=1e-4, atol=1e-4, err_msg=name)


def test_reference_row_names():
    assert evaluate.REFERENCE_ROWS == evaluate.FIXED_ROWS + evaluate.CONSTANT_ROWS
    assert evaluate.ORACLE_ROWS == ("best constant per point",)  # picks per point knowing the results
    assert evaluate.PROVIDER_ROWS == ("naive", "constant push", "side push", "best constant")


def test_committed_reference_point_mass(tmp_path):
    task = cacto_envs.make_task("CactoPointMass-v0")
    ref = evaluate.load_reference(task.id)
    assert ref is not None, "cacto_algo/data/reference_optimum.json lacks CactoPointMass-v0"
    grid = hard_region_grid(task)
    np.testing.assert_array_equal(ref.points, grid.points)
    assert set(evaluate.REFERENCE_ROWS) <= set(ref.rows)
    assert np.all(ref.best <= ref.naive + 1e-6)
    # every row's cost is at least the best known, up to float32 solves' rounding (the constant rows, solved in
    # other batches than the search's, reach the same solutions within 1e-5 relative: IMPROVE_RTOL)
    tol = reference.IMPROVE_RTOL * np.maximum(1.0, np.abs(ref.best))
    for name, row_costs in ref.rows.items():
        assert np.all(ref.best <= row_costs + tol), name
    rows = evaluate.reference_scores(task, ref)
    assert rows["naive"].gap_closed == 0.0 and rows["naive"].n == grid.points.shape[0]
    assert rows["side push"].best_basin_rate > rows["naive"].best_basin_rate

    # absent file or task -> None; a changed grid -> a clear error
    assert evaluate.load_reference(task.id, tmp_path / "missing.json") is None
    data = json.loads(evaluate.reference_path().read_text())
    path = tmp_path / "ref.json"
    path.write_text(json.dumps({"tasks": {}}))
    assert evaluate.load_reference(task.id, path) is None
    entry = data["tasks"][task.id]
    entry["points"] = entry["points"][1:]
    entry["x0s"], entry["best"] = entry["x0s"][1:], entry["best"][1:]
    entry["rows"] = {n: {"cost": r["cost"][1:]} for n, r in entry["rows"].items()}
    path.write_text(json.dumps({"tasks": {task.id: entry}}))
    with pytest.raises(ValueError, match="stale"):
        evaluate.load_reference(task.id, path)
