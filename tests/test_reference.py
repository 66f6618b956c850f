"""The reference-optimum search's pure pieces: the warm-start families, the best-solution bookkeeping, the
neighbour rounds' problems and the atomic merge into the JSON file (no iLQR solve: the search itself takes hours
and is checked against the committed reference in test_evaluate)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import cacto_envs
from cacto_algo import evaluate, reference, run
from cacto_algo.warm_start_families import (
    car_heading_actions,
    constant_actions,
    family_actions,
    joint_targets,
    manipulator_via_actions,
    pd_tracking_controls,
    random_smooth_actions,
    two_phase_actions,
    unit_directions,
    via_point_paths,
)

MANIPULATOR = "CactoManipulator-v0"


def _in_unit_box(a: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0 + 1e-6))


def _grid(points, headings) -> evaluate.EvalGrid:
    points = np.asarray(points, float)
    x0s = np.zeros((points.shape[0], 6), np.float32)
    x0s[:, :2], x0s[:, 2] = points, headings
    return evaluate.EvalGrid(x0s=x0s, points=points, skipped_points=np.zeros((0, 2)))


def test_constant_actions_are_held_directions_times_magnitudes():
    a = constant_actions(50)
    assert a.shape == (32, 50, 2) and a.dtype == np.float32 and _in_unit_box(a)
    assert np.array_equal(a, np.broadcast_to(a[:, :1], a.shape))  # held over the episode
    norms = np.linalg.norm(a[:, 0], axis=1)
    np.testing.assert_allclose(norms, [1.0] * 16 + [0.5] * 16, atol=1e-6)
    np.testing.assert_allclose(a[0, 0], [1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(a[4, 0], [0.0, 1.0], atol=1e-6)  # counter-clockwise from +x
    assert constant_actions(10, n_directions=4, magnitudes=(1.0,)).shape == (4, 10, 2)


def test_two_phase_actions_switch_once_per_sequence():
    point_mass, car = cacto_envs.make_task("CactoPointMass-v0"), cacto_envs.make_task("CactoDubinsCar-v0")
    for task, count, first in ((point_mass, 12, (0.0, 1.0)), (car, 24, (1.0, 0.5))):
        a = two_phase_actions(task, 100)
        assert a.shape == (count, 100, 2) and a.dtype == np.float32 and _in_unit_box(a)
        changes = np.sum(np.any(np.diff(a, axis=1) != 0, axis=2), axis=1)
        assert np.all(changes == 1)
        np.testing.assert_allclose(a[0, 0], first)
    switch_at = np.argmax(np.any(np.diff(two_phase_actions(point_mass, 100), axis=1) != 0, axis=2), axis=1) + 1
    assert set(switch_at) == {20, 35, 50}


def test_random_smooth_actions_are_seeded_bounded_and_smooth():
    a = random_smooth_actions(np.random.default_rng(0), 3, 5, 80)
    assert a.shape == (3, 5, 80, 2) and a.dtype == np.float32 and _in_unit_box(a)
    assert np.array_equal(a, random_smooth_actions(np.random.default_rng(0), 3, 5, 80))
    assert not np.array_equal(a, random_smooth_actions(np.random.default_rng(1), 3, 5, 80))
    # 3 cosine modes over the episode: a step changes an action by at most sum_j |c_j| pi j / T, a few 0.1
    assert np.max(np.abs(np.diff(a, axis=2))) < 0.5
    assert np.mean(np.abs(a) < 1.0) > 0.3  # not a clipped bang-bang


def test_car_heading_actions_turn_to_the_compass_headings():
    task = cacto_envs.make_task("CactoDubinsCar-v0")
    params = task.default_params()
    rate = float(params.u_max[0]) * task.dt
    headings = np.array([0.0, 1.0, -2.5])
    a = car_heading_actions(task, params, _grid([[3, 0], [4, 0], [5, 0]], headings).x0s)
    assert a.shape == (3, 24, task.horizon, 2) and a.dtype == np.float32 and _in_unit_box(a)
    same_angle = lambda a, b: abs(np.exp(1j * a) - np.exp(1j * b)) < 1e-5  # noqa: E731
    for i, theta0 in enumerate(headings):
        for n, first in ((30, 0), (50, 12)):
            for j in range(8):  # the plain drives: turn to psi_j, then jerk +1 for n steps, -1 for n steps
                seq = a[i, first + j]
                assert same_angle(theta0 + rate * seq[:, 0].sum(), 2 * np.pi * j / 8)
                assert np.sum(seq[:, 1] == 1.0) == n and np.sum(seq[:, 1] == -1.0) == n
            for j in range(8, 12):  # up or down first, then a turn to 180 deg
                assert same_angle(theta0 + rate * a[i, first + j, :, 0].sum(), np.pi)


def test_family_actions_names_and_counts():
    grid = _grid([[3, -1], [3, 0], [4, 0], [5, 1]], [0.0, 0.5, -0.5, 3.0])
    for task_id, names, counts in (
        ("CactoPointMass-v0", ["constant", "two-phase", "random smooth"], [32, 12, 3]),
        ("CactoDubinsCar-v0", ["constant", "two-phase", "heading", "random smooth"], [32, 24, 24, 3]),
    ):
        task = cacto_envs.make_task(task_id)
        families = family_actions(task, task.default_params(), grid, np.random.default_rng(0), 3)
        assert list(families) == names
        for name, count in zip(names, counts, strict=True):
            assert families[name].shape == (4, count, task.horizon, 2), name
            assert _in_unit_box(families[name]), name


def test_two_dimensional_families_are_unchanged():
    """The point masses' and the car's families (their committed reference entries come from them) are what they
    were before the families took any action dimension: the same shapes, and the same draws from the generator."""
    grid = _grid([[3, -1], [3, 0], [4, 0], [5, 1]], [0.0, 0.5, -0.5, 3.0])
    for task_id, shapes in (
        ("CactoPointMass-v0", {"constant": 32, "two-phase": 12, "random smooth": 16}),
        ("CactoSingleIntegrator-v0", {"constant": 32, "two-phase": 12, "random smooth": 16}),
        ("CactoDubinsCar-v0", {"constant": 32, "two-phase": 24, "heading": 24, "random smooth": 16}),
    ):
        task = cacto_envs.make_task(task_id)
        families = family_actions(task, task.default_params(), grid, np.random.default_rng(0), 16)
        assert {n: a.shape for n, a in families.items()} == {n: (4, f, task.horizon, 2) for n, f in shapes.items()}
        assert all(a.dtype == np.float32 for a in families.values())
        # the random smooth family consumes the generator as the 2-D-only code did: coefficients, then phases
        rng = np.random.default_rng(0)
        c, phi = rng.normal(0.0, 0.6, size=(4, 16, 2, 4)), rng.uniform(0.0, 2 * np.pi, size=(4, 16, 2, 3))
        t = np.arange(task.horizon) / task.horizon
        a = c[..., :1] + np.sum(c[..., 1:, None] * np.cos(np.pi * np.arange(1, 4)[:, None] * t + phi[..., None]), -2)
        expected = np.clip(np.moveaxis(a, -2, -1), -1.0, 1.0).astype(np.float32)
        np.testing.assert_array_equal(families["random smooth"], expected)
    angles = 2 * np.pi * np.arange(16) / 16
    np.testing.assert_array_equal(unit_directions(2), np.stack([np.cos(angles), np.sin(angles)], axis=1))


def _manipulator_grid(n: int = 3) -> tuple:
    task = cacto_envs.make_task(MANIPULATOR)
    params = task.default_params()
    grid = evaluate.hard_region_grid(task, params)
    pick = np.linspace(0, grid.points.shape[0] - 1, n).astype(int)
    return task, params, evaluate.EvalGrid(grid.x0s[pick], grid.points[pick], grid.skipped_points)


def test_constant_actions_in_three_dimensions():
    a = constant_actions(20, dim=3)
    assert a.shape == (52, 20, 3) and a.dtype == np.float32 and _in_unit_box(a)
    assert np.array_equal(a, np.broadcast_to(a[:, :1], a.shape))
    np.testing.assert_allclose(np.linalg.norm(a[:, 0], axis=1), [1.0] * 26 + [0.5] * 26, atol=1e-6)
    dirs = unit_directions(3)
    assert len({tuple(np.round(d, 6)) for d in dirs}) == 26
    for e in np.eye(3):  # every joint alone, both signs
        assert any(np.allclose(d, e) for d in dirs) and any(np.allclose(d, -e) for d in dirs)
    assert unit_directions(4).shape == (80, 4)
    with pytest.raises(ValueError, match="directions"):
        constant_actions(20, n_directions=16, dim=3)


def test_manipulator_two_phase_accelerates_then_brakes():
    a = two_phase_actions(cacto_envs.make_task(MANIPULATOR), 100)
    assert a.shape == (18, 100, 3) and a.dtype == np.float32 and _in_unit_box(a)
    np.testing.assert_allclose(a.sum(axis=1), 0.0, atol=1e-5)  # -a for as long as +a: no net impulse
    assert np.all(np.abs(a[:, 0, 0]) == 1.0)  # the shoulder leads
    n_first = np.sum(np.all(a == a[:, :1], axis=2), axis=1)
    assert set(n_first) == {25, 40, 50}
    assert np.all(a[n_first < 50, -1] == 0.0)  # then zero (the 50% ones brake to the end)


def test_manipulator_families_names_shapes_and_bounds():
    task, params, grid = _manipulator_grid()
    families = family_actions(task, params, grid, np.random.default_rng(0), 2)
    assert list(families) == ["constant", "two-phase", "via point", "random smooth"]
    for name, count in zip(families, [52, 18, 12, 2], strict=True):
        assert families[name].shape == (3, count, task.horizon, 3) and families[name].dtype == np.float32, name
        assert _in_unit_box(families[name]), name
    via = families["via point"]
    assert np.mean(np.abs(via) > 0.99) > 0.05  # the bound binds: the arm is slow against 200 N m
    assert len({v.tobytes() for v in via.reshape(-1, task.horizon * 3)}) == 3 * 12  # per start, 12 distinct ones


def test_via_point_paths_start_at_the_start_and_end_at_the_goal():
    task, params, grid = _manipulator_grid()
    paths = via_point_paths(task, params, grid.x0s)
    assert paths.shape == (3, 12, task.horizon + 1, 2)
    np.testing.assert_allclose(paths[:, :, 0], np.broadcast_to(grid.points[:, None], (3, 12, 2)), atol=1e-4)
    np.testing.assert_allclose(paths[:, :, -1], np.broadcast_to(params.cost.goal, (3, 12, 2)), atol=1e-4)
    base = np.asarray(params.arm.base)
    side = np.sign(paths[:, :, task.horizon // 2, 1] - base[1])  # half way round: above, or below the base
    assert np.all(side[:, :6] > 0) and np.all(side[:, 6:] < 0)
    q = joint_targets(task, params, paths, grid.x0s)
    np.testing.assert_allclose(q[:, :, 0], np.broadcast_to(grid.x0s[:, None, :3], (3, 12, 3)), atol=1e-4)
    assert np.max(np.abs(np.diff(q, axis=2))) < 0.5  # unwrapped: no 2 pi jumps along a path


def test_pd_tracking_reaches_its_targets_without_obstacles_in_the_way():
    """The via-point family's tracking law on a slow path (an end-effector line by IK, 4 m in 3 s, then held):
    the arm ends at the target, at rest, within the torque bounds (the obstacles only enter the cost, not the
    rollout)."""
    task, params, grid = _manipulator_grid(2)
    t = task.horizon
    p0 = grid.points
    target = p0 + np.array([-2.0, 3.0])
    s = np.clip(np.arange(t + 1) / (0.6 * t), 0.0, 1.0)[None, :, None]
    s = s * s * (3 - 2 * s)
    paths = (p0[:, None] + s * (target - p0)[:, None])[:, None]  # [K, 1, T + 1, 2]
    q_ref = joint_targets(task, params, paths, grid.x0s)[:, 0]
    us, xs = pd_tracking_controls(task, params, grid.x0s, q_ref)
    assert us.shape == (2, t, 3) and xs.shape == (2, t + 1, task.state_dim)
    assert np.all(np.abs(us) <= float(params.u_max[0]) + 1e-3)
    np.testing.assert_allclose(xs[:, -1, :3], q_ref[:, -1], atol=0.02)
    assert np.max(np.abs(xs[:, -1, 3:6])) < 0.05
    import jax

    tip = np.asarray(jax.vmap(lambda x: task.position(x, params))(xs[:, -1]))
    np.testing.assert_allclose(tip, target, atol=0.2)
    with pytest.raises(ValueError, match="q_ref must have shape"):
        pd_tracking_controls(task, params, grid.x0s, q_ref[:, :-1])
    # the family itself: the same law on the via-point paths, as actions in [-1, 1]
    assert _in_unit_box(manipulator_via_actions(task, params, grid.x0s))


def test_rows_a_task_lacks_raise():
    task, params, grid = _manipulator_grid()
    assert evaluate.fixed_rows(task) == ("naive",)
    assert evaluate.task_rows(task) == ("naive", *evaluate.CONSTANT_ROWS)
    assert evaluate.fixed_rows(cacto_envs.make_task("CactoDubinsCar-v0")) == evaluate.FIXED_ROWS
    fixed = evaluate.reference_actions(task, grid.points)
    assert list(fixed) == ["naive"] and fixed["naive"].shape == (3, task.horizon, 3) and not np.any(fixed["naive"])
    for row in ("constant push", "side push"):
        with pytest.raises(ValueError, match="has no reference row"):
            evaluate.reference_warm_starts(task, grid, params, rows=(row,))
        with pytest.raises(ValueError, match="has no reference row"):
            evaluate.reference_actions(task, grid.points, rows=("naive", row))
    with pytest.raises(ValueError, match="unknown reference rows"):
        evaluate.reference_warm_starts(task, grid, params, rows=("sideways push",))
    naive = evaluate.reference_warm_starts(task, grid, params, rows=("naive",))
    assert list(naive) == ["naive"] and naive["naive"].shape == (3, task.horizon, 3)


def _result(cost, us, success) -> evaluate.WarmStartResult:
    cost = np.asarray(cost, float)
    return evaluate.WarmStartResult(
        cost=cost, success=np.asarray(success, bool), warm_start_cost=cost, xs=np.zeros((0,)),
        us=np.asarray(us, np.float32), iterations=np.zeros(cost.shape, int), seconds=0.0,
    )  # fmt: skip


def test_best_keeps_the_lowest_offer_and_reports_real_improvements():
    best = reference.Best(3, 4, 2)
    us = np.arange(4 * 4 * 2, dtype=np.float32).reshape(4, 4, 2)
    improved = best.offer(np.array([0, 0, 1, 2]), _result([5.0, 3.0, np.nan, 7.0], us, [1, 0, 1, 1]), "a")
    assert improved.tolist() == [True, False, True]
    np.testing.assert_array_equal(best.cost, [3.0, np.inf, 7.0])  # a NaN cost is never kept
    np.testing.assert_array_equal(best.us[0], us[1])
    assert best.family.tolist() == ["a", "none", "a"] and best.converged.tolist() == [False, False, True]
    # lower by less than IMPROVE_RTOL (relative, floor 1): kept, but not worth propagating
    tiny = 3.0 - 0.5 * reference.IMPROVE_RTOL * 3.0
    improved = best.offer(np.array([0, 2]), _result([tiny, 8.0], us[:2], [1, 1]), "b")
    assert improved.tolist() == [False, False, False]
    assert best.cost[0] == tiny and best.family.tolist() == ["b", "none", "a"] and best.converged[0]


def test_neighbour_pairs_of_a_grid_with_a_hole():
    points = np.array([[x, y] for x in (0, 1, 2) for y in (-1, 0, 1) if (x, y) != (2, 1)], float)  # 8 points
    centre = 4  # (1, 0)
    changed, converged = np.zeros(8, bool), np.ones(8, bool)
    assert reference.neighbour_pairs(points, changed, converged) == []
    changed[centre] = True
    pairs = reference.neighbour_pairs(points, changed, converged)
    assert pairs == [(i, centre) for i in range(8) if i != centre]  # every other point touches (1, 0)
    converged[centre] = False  # a best that stopped at the cap goes on from itself, after the neighbours
    assert reference.neighbour_pairs(points, changed, converged) == [*pairs, (centre, centre)]
    changed[:] = False
    changed[0] = True  # the corner (0, -1): its neighbours (0, 0), (1, -1), (1, 0)
    assert reference.neighbour_pairs(points, changed, np.ones(8, bool)) == [(1, 0), (3, 0), (4, 0)]


def test_merge_task_keeps_other_tasks_and_writes_atomically(tmp_path, monkeypatch):
    path = tmp_path / "data" / "reference.json"
    assert reference.merge_task("CactoPointMass-v0", {"best": [1.0]}, path) == path  # creates the directory
    path.write_text(json.dumps({"benchmark": "old", "tasks": {"Zeta-v0": {"best": [2.0]}, "Alpha-v0": {"x": 1}}}))
    reference.merge_task("CactoPointMass-v0", {"best": [3.0, float("nan")]}, path)
    data = json.loads(path.read_text())
    assert data["benchmark"] == "reference_optimum" and data["description"].startswith("The reference optimum")
    assert list(data["tasks"]) == ["Alpha-v0", "CactoPointMass-v0", "Zeta-v0"]  # others kept, sorted by id
    assert data["tasks"]["Zeta-v0"] == {"best": [2.0]} and data["tasks"]["Alpha-v0"] == {"x": 1}
    entry = data["tasks"]["CactoPointMass-v0"]
    assert entry["best"] == [3.0, None] and "provenance" in entry  # plain JSON (run.json_safe)
    assert sorted(p.name for p in path.parent.iterdir()) == ["reference.json"]  # no temporary file left
    # a write that fails before the rename leaves the old file whole, and no temporary file
    before = path.read_text()

    def fail(*args):
        raise OSError("disk full")

    monkeypatch.setattr(run.os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        reference.merge_task("Alpha-v0", {"x": 2}, path)
    assert path.read_text() == before and sorted(p.name for p in path.parent.iterdir()) == ["reference.json"]


# ---- the rows of the held constant actions ---------------------------------------------------------------------


def _tiny_reference(best, naive) -> evaluate.ReferenceOptimum:
    k = len(best)
    return evaluate.ReferenceOptimum(
        task_id="Tiny-v0", points=np.stack([np.arange(k), np.zeros(k)], 1).astype(float),
        x0s=np.zeros((k, 3), np.float32), best=np.asarray(best, float), naive=np.asarray(naive, float),
        rows={"naive": np.asarray(naive, float)},
    )  # fmt: skip


def test_constant_rows_of_a_hand_made_case():
    # 3 points, 3 held actions; action 2 is the best at point 1 but fails (NaN) at point 2
    costs = np.array([[4.0, 1.0, 3.0], [5.0, 6.0, -2.0], [0.0, 2.0, np.nan]])
    success = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 0]], bool)
    actions = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]], np.float32)
    best, naive = [1.0, -2.0, 0.0], [10.0, 10.0, 10.0]
    out = reference.constant_rows(costs, success, actions, _tiny_reference(best, naive), max_iter=7)
    # the means over the grid, a failed (NaN) cost counted as that point's naive cost: 3, 3, (3 - 2 + 10) / 3
    np.testing.assert_allclose(out["constant_rows"]["mean_cost"], [3.0, 3.0, 11.0 / 3.0])
    one = out["rows"]["best constant"]
    assert one["constant_index"] == 0 and one["action"] == [1.0, 0.0]  # the argmin of the means (first on a tie)
    assert one["cost"] == [4.0, 5.0, 0.0] and one["success"] == [True, True, True] and not one["oracle"]
    assert one["mean_cost"] == pytest.approx(3.0) and one["max_iter"] == 7
    assert one["best_basin_rate"] == pytest.approx(1 / 3)  # only point 2 (0 <= 0 + 0.5)
    assert one["gap_closed"] == pytest.approx((10.0 - 3.0) / (10.0 - (-1.0 / 3.0)))
    per = out["rows"]["best constant per point"]
    assert per["constant_index"] == [1, 2, 0] and per["oracle"]  # the per-point minimum, never the NaN
    assert per["cost"] == [1.0, -2.0, 0.0] and per["success"] == [True, True, True]
    assert per["actions"] == [[0.0, 1.0], [-1.0, 0.0], [1.0, 0.0]]
    assert per["best_basin_rate"] == 1.0 and per["gap_closed"] == pytest.approx(1.0)
    assert np.all(np.asarray(per["cost"]) <= np.asarray(one["cost"]))
    assert out["constant_rows"]["actions"] == actions.tolist() and out["constant_rows"]["max_iter"] == 7
    np.testing.assert_allclose(out["constant_rows"]["success_rate"], [1.0, 2 / 3, 2 / 3])
    # a point where no action has a finite cost: action 0, scored with the naive cost
    costs[2] = np.nan
    per = reference.constant_rows(costs, success, actions, _tiny_reference(best, naive), 7)["rows"]
    assert per["best constant per point"]["constant_index"][2] == 0
    with pytest.raises(ValueError, match="do not fit"):
        reference.constant_rows(costs[:, :2], success, actions, _tiny_reference(best, naive), 7)


def _entry_without_constant_rows(task_id: str) -> dict:
    entry = json.loads(evaluate.reference_path().read_text())["tasks"][task_id]
    entry["rows"] = {n: r for n, r in entry["rows"].items() if n not in evaluate.CONSTANT_ROWS}
    entry.pop("constant_rows", None)
    return entry


def test_update_constant_rows_merges_into_the_searched_entry(tmp_path, monkeypatch):
    task_id = "CactoPointMass-v0"
    path = tmp_path / "reference.json"
    old = _entry_without_constant_rows(task_id)
    path.write_text(json.dumps({"benchmark": "reference_optimum", "tasks": {task_id: old, "Other-v0": {"x": 1}}}))
    # an entry of before the constant rows loads, without them
    ref = evaluate.load_reference(task_id, path)
    assert tuple(ref.rows) == evaluate.FIXED_ROWS and ref.held_actions == {}
    task = cacto_envs.make_task(task_id)
    assert tuple(evaluate.reference_scores(task, ref)) == evaluate.FIXED_ROWS
    grid = evaluate.hard_region_grid(task)
    assert tuple(evaluate.reference_warm_starts(task, grid, reference=ref)) == evaluate.FIXED_ROWS
    with pytest.raises(ValueError, match="no \\['best constant'\\] row"):
        evaluate.reference_warm_starts(task, grid, reference=ref, rows=("best constant",))

    # the solve replaced by a hand-made one: K points, F = 2 actions
    k = len(old["points"])
    costs = np.stack([np.asarray(old["best"]) + 1.0, np.asarray(old["best"]) + np.arange(k) % 2 * 2.0], axis=1)
    actions = np.array([[1.0, 0.0], [0.0, -0.5]], np.float32)

    def fake(tid, refer):
        assert tid == task_id and refer.best.shape == (k,)
        out = reference.constant_rows(costs, np.ones((k, 2), bool), actions, refer, 177)
        out["constant_rows"].update(source="test", problems=2 * k, beats_best=0, seconds=0.0)
        return out

    monkeypatch.setattr(reference, "held_constant_rows", fake)
    out = reference.update_constant_rows(task_id, path)
    data = json.loads(path.read_text())
    assert data["tasks"]["Other-v0"] == {"x": 1}
    entry = data["tasks"][task_id]
    assert entry["provenance"] == old["provenance"] and entry["best"] == old["best"]  # the search is kept
    assert list(entry["rows"]) == [*evaluate.FIXED_ROWS, *evaluate.CONSTANT_ROWS]
    assert entry["rows"]["best constant"] == json.loads(json.dumps(out["rows"]["best constant"]))
    assert entry["constant_rows"]["source"] == "test" and "provenance" in entry["constant_rows"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["reference.json"]  # written atomically, nothing left
    # ... and they load as rows, with the held actions their warm starts are rebuilt from
    ref = evaluate.load_reference(task_id, path)
    assert tuple(evaluate.reference_scores(task, ref)) == evaluate.REFERENCE_ROWS
    best_j = int(np.argmin(costs.mean(axis=0)))
    np.testing.assert_array_equal(ref.held_actions["best constant"], np.broadcast_to(actions[best_j], (k, 2)))
    np.testing.assert_array_equal(ref.held_actions["best constant per point"], actions[np.argmin(costs, axis=1)])
    rows = evaluate.reference_warm_starts(task, grid, reference=ref)
    assert tuple(rows) == evaluate.REFERENCE_ROWS
    u_max = np.asarray(rows["constant push"])[0, 0, 1]  # (0, 1) -> (0, u_max): the point mass maps linearly
    expected = u_max * actions[np.argmin(costs, axis=1)]
    np.testing.assert_allclose(
        rows["best constant per point"], np.broadcast_to(expected[:, None], (k, task.horizon, 2))
    )
    sub = evaluate.EvalGrid(x0s=grid.x0s[5:9], points=grid.points[5:9], skipped_points=grid.skipped_points)
    np.testing.assert_allclose(evaluate.reference_warm_starts(task, sub, reference=ref)["best constant per point"],
                               rows["best constant per point"][5:9])  # fmt: skip
    off = _shifted(sub, 100.0)
    with pytest.raises(ValueError, match="not in the reference"):
        evaluate.reference_warm_starts(task, off, reference=ref)
    # no searched entry: a clear error
    with pytest.raises(ValueError, match="no entry"):
        reference.update_constant_rows("CactoSingleIntegrator-v0", path)


def _shifted(grid: evaluate.EvalGrid, shift: float) -> evaluate.EvalGrid:
    return evaluate.EvalGrid(x0s=grid.x0s, points=grid.points + shift, skipped_points=grid.skipped_points)


#: the tasks whose committed reference optimum holds the constant rows
CONSTANT_ROW_TASKS = ("CactoPointMass-v0", "CactoSingleIntegrator-v0", "CactoDubinsCar-v0", MANIPULATOR)


@pytest.mark.parametrize("task_id", CONSTANT_ROW_TASKS)
def test_committed_constant_rows_are_consistent(task_id):
    entry = json.loads(evaluate.reference_path().read_text())["tasks"][task_id]
    rows, held = entry["rows"], entry["constant_rows"]
    one, per = rows["best constant"], rows["best constant per point"]
    budget = entry["config"]["rows_max_iter"]
    assert one["max_iter"] == per["max_iter"] == held["max_iter"] == budget == rows["naive"]["max_iter"]
    assert not one["oracle"] and per["oracle"]
    m = cacto_envs.make_task(task_id).control_dim
    assert len(held["actions"]) == len(held["mean_cost"]) == {2: 32, 3: 52}[m]
    np.testing.assert_allclose(held["actions"], constant_actions(1, dim=m)[:, 0], atol=1e-7)
    # the best constant: the action of the lowest mean; the per-point oracle: pointwise at most any constant
    assert one["mean_cost"] == pytest.approx(min(held["mean_cost"]), abs=1e-9)
    assert held["actions"][one["constant_index"]] == one["action"]
    one_cost, per_cost, best = (np.asarray(c, float) for c in (one["cost"], per["cost"], entry["best"]))
    assert np.all(per_cost <= one_cost) and per["mean_cost"] <= one["mean_cost"]
    # the constants were among the search's warm starts: the best is below every constant's cost up to float32
    # iLQR's batch-to-batch differences (reference.held_constant_rows), far inside R's basin tolerance
    assert np.all(best <= per_cost + np.maximum(1e-3 * np.abs(best), 0.01))
    margin = reference.IMPROVE_RTOL * np.maximum(1.0, np.abs(best))
    # (solved again by --rows-only: it counts the points below the best; the search's own constant family, the
    # manipulator's: the best was offered those very solves, so none is below it)
    assert held.get("beats_best", 0) == int(np.sum(per_cost < best - margin))
    assert [held["actions"][j] for j in per["constant_index"]] == per["actions"]
    assert per["best_basin_rate"] >= one["best_basin_rate"] and per["gap_closed"] >= one["gap_closed"]
    ref = evaluate.load_reference(task_id)
    scores = evaluate.reference_scores(cacto_envs.make_task(task_id), ref)
    assert tuple(scores) == evaluate.task_rows(cacto_envs.make_task(task_id))
    assert scores["best constant"].mean_cost == pytest.approx(one["mean_cost"])
    if entry["config"]["search_max_iter"] == budget:
        # (the car, the manipulator) the search solved the constants at the rows' budget already: its score of each
        # held action agrees with the rows' solves up to float32 iLQR's batch-to-batch differences (a few points of
        # 112 ending elsewhere: up to 0.5 in the mean), and it picks the same best constant
        searched = {tuple(c["action"]): c["mean_cost"] for c in entry["constant_actions"]}
        means = [searched[tuple(round(v, 4) + 0.0 for v in action)] for action in held["actions"]]
        np.testing.assert_allclose(held["mean_cost"], means, atol=1.0)
        assert int(np.argmin(means)) == one["constant_index"]


@pytest.mark.slow  # ~20-40 s of iLQR compiles: the search's stages on 3 grid points
def test_search_task_of_a_tiny_grid_records_the_constant_rows(monkeypatch):
    task_id = "CactoSingleIntegrator-v0"
    full = evaluate.hard_region_grid
    tiny = lambda task, params=None: (lambda g: evaluate.EvalGrid(g.x0s[:3], g.points[:3], g.skipped_points))(  # noqa: E731
        full(task, params)
    )
    monkeypatch.setattr(evaluate, "hard_region_grid", tiny)
    monkeypatch.setattr(reference, "family_actions", lambda *a, **k: {"constant": family_actions(*a, **k)["constant"]})
    monkeypatch.setattr(reference, "NEIGHBOUR_ROUNDS", 0)
    entry = reference.search_task(task_id)
    rows, held = entry["rows"], entry["constant_rows"]
    assert list(rows) == list(evaluate.REFERENCE_ROWS)
    assert held["source"] == "solved again at the rows' budget"  # the search cap is 4x the rows' here
    assert entry["problems"]["constant rows"] == 3 * 32 and held["max_iter"] == entry["config"]["rows_max_iter"]
    one, per = np.asarray(rows["best constant"]["cost"]), np.asarray(rows["best constant per point"]["cost"])
    assert np.all(per <= one) and np.all(np.asarray(entry["best"]) <= per)  # offered to the best as well
    assert rows["best constant"]["mean_cost"] == pytest.approx(min(held["mean_cost"]))


def test_committed_manipulator_entry_is_consistent():
    """The manipulator's committed reference optimum: every feasible grid point has a finite best at most its naive
    cost, its rows are the ones it can have (naive and the constant rows: no pushes in 3-D) and all are scored, and
    the evaluation set of the training loop scores R and G against it on the Hard Region grid."""
    from cacto_algo import training

    task = cacto_envs.make_task(MANIPULATOR)
    entry = json.loads(evaluate.reference_path().read_text())["tasks"][MANIPULATOR]
    ref = evaluate.load_reference(MANIPULATOR)  # the stored grid is the current one (else: stale)
    assert ref is not None and tuple(ref.rows) == evaluate.task_rows(task) == ("naive", *evaluate.CONSTANT_ROWS)
    k = ref.points.shape[0]
    assert k + entry["skipped"] == 16 * 11 and np.all(np.isfinite(ref.best))
    assert np.all(ref.best <= ref.naive + reference.IMPROVE_RTOL * np.maximum(1.0, np.abs(ref.naive)))
    assert set(entry["best_family"]) <= {"naive", "constant", "two-phase", "via point", "random smooth", "neighbours"}
    assert list(entry["family_scores"]) == ["constant", "two-phase", "via point", "random smooth"]
    for name, row in entry["rows"].items():
        assert len(row["cost"]) == k and row["max_iter"] == entry["config"]["rows_max_iter"], name
        for field in ("mean_cost", "best_basin_rate", "gap_closed", "success_rate"):
            assert np.isfinite(row[field]), (name, field)
    assert entry["rows"]["naive"]["gap_closed"] == 0.0
    assert 0 <= entry["search_capped"] <= entry["problems_total"]
    assert {n: a.shape for n, a in ref.held_actions.items()} == {n: (k, 3) for n in evaluate.CONSTANT_ROWS}
    grid = evaluate.hard_region_grid(task)
    rows = evaluate.reference_warm_starts(task, grid, reference=ref)
    assert tuple(rows) == evaluate.task_rows(task)
    assert all(us.shape == (k, task.horizon, 3) for us in rows.values())
    evalset = training.evaluation_set(task, task.default_params())
    assert evalset.kind == "hard region grid" and evalset.reference is not None
    assert tuple(evalset.rows) == evaluate.task_rows(task)
    assert np.isfinite(evalset.rows["best constant"].best_basin_rate)
    assert np.isfinite(evalset.rows["best constant"].gap_closed)
