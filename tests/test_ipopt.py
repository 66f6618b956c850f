"""The IPOPT reference TO: local minima on Toy1D, and solutions consistent with the JAX episode semantics.

References are independent of IPOPT: the wells of the Toy1D landscape (its polynomial, found here with
numpy's root finder), and cacto_envs.functional's rollout and objective for the point mass.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

import cacto_envs
from cacto_algo.trajopt.ipopt import IpoptSolution, ipopt_problem, solve_ipopt
from cacto_envs import functional
from cacto_envs.tasks.toy1d import TOY1D_ROOTS

POINT_MASS_HORIZON = 60  # shortened (the full 200 steps take ~0.1-0.3 s per solve, fine but not needed here)


def _toy1d_wells() -> np.ndarray:
    """The local minima of P(x) = prod (x - r_i) in [-2.1, 1.9], from the roots of P'."""
    poly = np.poly(TOY1D_ROOTS)
    critical = np.roots(np.polyder(poly))
    critical = np.sort(critical[np.isreal(critical)].real)
    return critical[np.polyval(np.polyder(poly, 2), critical) > 0]


@pytest.fixture(scope="module")
def toy1d_sweep():
    """x0 grid [-2, 2], final x and optimal cost V(x0) of IPOPT from a zero warm start."""
    task = cacto_envs.make_task("CactoToy1D-v0")
    x0s = np.linspace(-2.0, 2.0, 41)
    solutions = [solve_ipopt(task, np.array([x, 0.0])) for x in x0s]
    return x0s, solutions


def test_toy1d_wells_are_where_the_task_says():
    np.testing.assert_allclose(_toy1d_wells(), [-1.81, 0.01, 1.63], atol=0.01)


def test_toy1d_zero_warm_start_ends_in_several_local_minima(toy1d_sweep):
    _, solutions = toy1d_sweep
    assert all(s.success for s in solutions), [s.status for s in solutions if not s.success]
    wells = _toy1d_wells()
    final = np.array([s.xs[-1, 0] for s in solutions])
    nearest = np.argmin(np.abs(final[:, None] - wells[None, :]), axis=1)
    assert np.all(np.abs(final - wells[nearest]) < 0.05), final  # every solve ends in a well
    assert len(set(nearest.tolist())) >= 2, nearest


def test_toy1d_value_jumps_where_basins_meet(toy1d_sweep):
    _, solutions = toy1d_sweep
    wells = _toy1d_wells()
    final = np.array([s.xs[-1, 0] for s in solutions])
    basin = np.argmin(np.abs(final[:, None] - wells[None, :]), axis=1)
    values = np.array([s.cost for s in solutions])
    steps = np.abs(np.diff(values))
    across = basin[1:] != basin[:-1]
    assert across.any() and (~across).any()
    assert steps[across].min() > 10.0 * steps[~across].max(), (steps[across], steps[~across].max())


@pytest.fixture(scope="module")
def point_mass():
    task = cacto_envs.make_task("CactoPointMass-v0", horizon=POINT_MASS_HORIZON)
    with jax.enable_x64(True):
        params = task.default_params()
    return task, params, np.array([8.0, -2.0, 1.0, 2.0, 0.0])


def test_point_mass_solution_satisfies_dynamics_and_objective(point_mass):
    task, params, x0 = point_mass
    solution = solve_ipopt(task, x0)
    assert isinstance(solution, IpoptSolution)
    assert solution.success, solution.status
    assert solution.xs.shape == (task.horizon + 1, task.state_dim)
    assert solution.us.shape == (task.horizon, task.control_dim)
    assert solution.iterations > 0 and solution.solve_time > 0.0
    with jax.enable_x64(True):
        xs = np.asarray(functional.rollout(task, params, x0, solution.us))
        cost = float(functional.objective(task, params, x0, solution.us))
    np.testing.assert_allclose(solution.xs, xs, atol=1e-7)
    np.testing.assert_allclose(solution.cost, cost, rtol=1e-9, atol=1e-9)


def test_point_mass_hard_bounds_hold(point_mass):
    task, params, x0 = point_mass
    low, high = (np.asarray(b) for b in task.control_bounds(params))
    soft = solve_ipopt(task, x0)
    assert np.any(soft.us > high) or np.any(soft.us < low)  # the bounds matter for this start
    hard = solve_ipopt(task, x0, us_init=np.full((task.horizon, task.control_dim), 5.0), hard_bounds=True)
    assert hard.success, hard.status
    assert np.all(hard.us >= low) and np.all(hard.us <= high)
    assert hard.cost >= soft.cost - 1e-6  # a bounded problem cannot do better (same basin here)


def test_problem_is_built_once_and_reused(point_mass):
    task, params, x0 = point_mass
    assert ipopt_problem(task) is ipopt_problem(task, params)
    assert ipopt_problem(task, hard_bounds=True) is not ipopt_problem(task)
    other = solve_ipopt(task, x0 + np.array([1.0, 1.0, 0.0, 0.0, 0.0]))
    again = solve_ipopt(task, x0)
    np.testing.assert_allclose(again.xs[0], x0, atol=1e-9)
    np.testing.assert_allclose(other.xs[0, :2], x0[:2] + 1.0, atol=1e-9)


@pytest.mark.parametrize(
    "x0, us_init, message",
    [
        (np.zeros(4), None, r"x0 must have shape \(5,\)"),
        (np.array([1.0, np.nan, 0.0, 0.0, 0.0]), None, "x0 has non-finite"),
        (np.zeros(5), np.zeros((3, 2)), r"us_init must have shape \(60, 2\)"),
        (np.zeros(5), np.full((60, 2), np.inf), "us_init has non-finite"),
    ],
)
def test_bad_inputs_are_clear_errors(point_mass, x0, us_init, message):
    task, _, _ = point_mass
    with pytest.raises(ValueError, match=message):
        solve_ipopt(task, x0, us_init)
