"""iLQR against IPOPT (the CasADi reference): the same local optima, unconstrained and with box controls.

IPOPT solves the multiple-shooting NLP with exact Hessians (tol 1e-10); it shares nothing with iLQR but the
task's JAX hooks (translated to CasADi). Start states are fixed ones whose zero-warm-start solves land in the
same basin for both methods (which basin each method reaches from arbitrary starts is measured by the
benchmark, not asserted here).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_algo.config import ILQRConfig
from cacto_algo.trajopt import solve_batch

ipopt = pytest.importorskip("cacto_algo.trajopt.ipopt")

HORIZON = 100
STARTS = np.array(
    [
        [9.0, 4.0, -1.0, 0.5, 0.0],
        [5.0, -10.0, 3.0, 4.0, 0.0],
        [-12.0, 8.0, 5.0, -5.0, 0.0],
    ]
)
TIGHT = dict(max_iter=500, cost_rtol=1e-13, grad_tol=1e-9, compact=False)


@pytest.fixture(scope="module")
def task():
    return cacto_envs.make_task("CactoPointMass-v0", horizon=HORIZON)


@pytest.fixture(scope="module", params=[False, True], ids=["unconstrained", "box"])
def pair(request, task):
    """(control_limited, iLQR batch solution, IPOPT solutions) from the zero warm start, float64."""
    limited = request.param
    with jax.enable_x64(True):
        sol = solve_batch(task, jnp.asarray(STARTS), config=ILQRConfig(control_limited=limited, **TIGHT))
    refs = [ipopt.solve_ipopt(task, x0, hard_bounds=limited) for x0 in STARTS]
    return limited, sol, refs


def test_same_local_optimum_as_ipopt(pair):
    _, sol, refs = pair
    assert all(r.success for r in refs), [r.status for r in refs]
    assert np.all(np.asarray(sol.converged))
    costs = np.array([r.cost for r in refs])
    np.testing.assert_allclose(np.asarray(sol.cost), costs, rtol=1e-4)
    for b, r in enumerate(refs):
        np.testing.assert_allclose(np.asarray(sol.us[b]), r.us, atol=1e-3)


def test_ipopt_cannot_improve_the_ilqr_solution(pair, task):
    """Local optimality: IPOPT warm-started AT the iLQR solution stays there."""
    limited, sol, _ = pair
    for b in range(len(STARTS)):
        r = ipopt.solve_ipopt(task, STARTS[b], us_init=np.asarray(sol.us[b]), hard_bounds=limited)
        assert r.cost >= float(sol.cost[b]) - 1e-8 * abs(r.cost)


def test_box_ilqr_respects_the_bounds_and_uses_them(pair, task):
    limited, sol, _ = pair
    low, high = (np.asarray(b) for b in task.control_bounds(task.default_params()))
    us = np.asarray(sol.us)
    if limited:
        assert np.all(us >= low) and np.all(us <= high)
        assert np.any(np.isclose(us, high) | np.isclose(us, low))  # the bounds are active here
    else:
        assert np.any((us > high) | (us < low))  # the soft wall alone lets the controls pass the bounds


@pytest.mark.slow  # 14 s; test_box_ilqr_respects_the_bounds_and_uses_them checks the box in the default run
def test_box_ilqr_never_leaves_the_box_float32(task):
    """Random starts, float32, every iterate clipped: the returned controls are inside the box, exactly."""
    params = task.default_params()
    keys = jax.random.split(jax.random.key(3), 16)
    x0s = jax.vmap(task.sample_initial_state, in_axes=(0, None))(keys, params)
    sol = solve_batch(task, x0s, config=ILQRConfig(max_iter=60, control_limited=True, compact=False))
    low, high = (np.asarray(b, np.float32) for b in task.control_bounds(params))
    us = np.asarray(sol.us)
    assert np.all(us >= low) and np.all(us <= high)
    history = np.asarray(sol.cost_history)
    assert np.all(np.diff(history, axis=1) <= 0.0)
