"""The small kernels of iLQR against numpy: eigenvalue clipping, Cholesky solves, the box QP, the sparsity probe.

References: numpy.linalg.eigh / solve, and a brute-force box QP that tries every active set.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_algo.trajopt import derivatives, eigclip, ilqr, lqr


def _symmetric(rng, d, batch):
    a = rng.normal(size=(batch, d, d))
    return a + np.swapaxes(a, 1, 2)


def _clip_ref(a, eps):
    lam, v = np.linalg.eigh(a)
    return (v * np.maximum(lam, eps)[..., None, :]) @ np.swapaxes(v, -1, -2)


@pytest.mark.parametrize("d", [1, 2, 3, 5, 7])
def test_eigenvalue_clip_matches_numpy(d):
    rng = np.random.default_rng(d)
    a = _symmetric(rng, d, 64)
    with jax.enable_x64(True):
        out = eigclip.clip_eigenvalues(jnp.asarray(np.moveaxis(a, 0, -1)), 0.3, axis=0)  # batch-last layout
    np.testing.assert_allclose(np.moveaxis(np.asarray(out), -1, 0), _clip_ref(a, 0.3), atol=1e-9)


def test_eigenvalue_clip_leaves_well_conditioned_matrices_untouched():
    rng = np.random.default_rng(0)
    b = rng.normal(size=(32, 4, 4))
    a = b @ np.swapaxes(b, 1, 2) + 2.0 * np.eye(4)  # eigenvalues >= 2
    with jax.enable_x64(True):
        out = eigclip.clip_eigenvalues(jnp.asarray(np.moveaxis(a, 0, -1)), 1e-3, axis=0)
    np.testing.assert_array_equal(np.moveaxis(np.asarray(out), -1, 0), 0.5 * (a + np.swapaxes(a, 1, 2)))


def test_eigenvalue_clip_float32_accuracy():
    rng = np.random.default_rng(1)
    a = _symmetric(rng, 5, 256).astype(np.float32)
    out = eigclip.clip_eigenvalues(jnp.asarray(np.moveaxis(a, 0, -1)), 0.1, axis=0)
    ref = _clip_ref(a.astype(np.float64), 0.1)
    np.testing.assert_allclose(np.moveaxis(np.asarray(out), -1, 0), ref, atol=2e-5 * np.abs(ref).max())


@pytest.mark.parametrize("m", [1, 2, 3, 9])
def test_cholesky_solve_matches_numpy(m):
    rng = np.random.default_rng(m)
    c = rng.normal(size=(8, m, m))
    h = c @ np.swapaxes(c, 1, 2) + 0.5 * np.eye(m)
    b = rng.normal(size=(8, m, 3))
    with jax.enable_x64(True):
        x = lqr.chol_solve(jnp.asarray(np.moveaxis(h, 0, -1)), jnp.asarray(np.moveaxis(b, 0, -1)), 1e-12)
    np.testing.assert_allclose(np.moveaxis(np.asarray(x), -1, 0), np.linalg.solve(h, b), rtol=1e-9, atol=1e-10)


def _box_qp_brute(h, g, lo, hi):
    """Exact box QP: for every assignment of each coordinate to {free, lower, upper}, solve and keep the best
    feasible point."""
    m = g.shape[0]
    best, best_val = None, np.inf
    for state in itertools.product((0, 1, 2), repeat=m):
        x = np.zeros(m)
        fixed = np.array([s != 0 for s in state])
        x[fixed] = np.where(np.array(state)[fixed] == 1, lo[fixed], hi[fixed])
        free = ~fixed
        if free.any():
            rhs = -(g[free] + h[np.ix_(free, fixed)] @ x[fixed])
            x[free] = np.linalg.solve(h[np.ix_(free, free)], rhs)
        if np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12):
            val = 0.5 * x @ h @ x + g @ x
            if val < best_val:
                best, best_val = x, val
    return best


@pytest.mark.parametrize("m", [1, 2, 3, 4])
def test_box_qp_matches_brute_force(m):
    rng = np.random.default_rng(10 + m)
    n_cases = 40
    c = rng.normal(size=(n_cases, m, m))
    h = c @ np.swapaxes(c, 1, 2) + 0.2 * np.eye(m)
    g = 3.0 * rng.normal(size=(n_cases, m))
    lo = -rng.uniform(0.1, 1.0, size=(n_cases, m))
    hi = rng.uniform(0.1, 1.0, size=(n_cases, m))
    last = lambda a: jnp.asarray(np.moveaxis(a, 0, -1))  # noqa: E731
    with jax.enable_x64(True):
        x, free = lqr.box_qp(last(h), last(g), last(lo), last(hi), 1e-12, iters=30)
    x, free = np.moveaxis(np.asarray(x), -1, 0), np.moveaxis(np.asarray(free), -1, 0)
    for i in range(n_cases):
        ref = _box_qp_brute(h[i], g[i], lo[i], hi[i])
        np.testing.assert_allclose(x[i], ref, atol=1e-8)
        at_bound = np.isclose(ref, lo[i]) | np.isclose(ref, hi[i])
        assert np.all(free[i] | at_bound)  # only controls at a bound are clamped


def test_cost_structure_finds_what_the_point_mass_cost_reads():
    task = cacto_envs.make_task("CactoPointMass-v0")
    s = derivatives.cost_structure(task)
    assert s.x_used == (0, 1) and s.u_used == (0, 1) and s.xT_used == (0, 1)  # position and controls only
    assert derivatives.CostStructure.dense(task).x_used == tuple(range(task.state_dim))


def test_the_dense_check_sees_every_problem_of_a_batch_in_chunks():
    """``ilqr._leak`` (the dense re-check of the sparsity probe) in chunks of ilqr.LEAK_CHUNK problems, the last
    one padded: zero under the true structure; under a structure that lacks y (which the cost reads) it is caught,
    and it grows with the y-gradient of the one problem moved far in y in the padded chunk."""
    task = cacto_envs.make_task("CactoPointMass-v0")  # the probe's program is the structure test's
    params = task.default_params()
    true = derivatives.cost_structure(task, params)
    missing_y = derivatives.CostStructure(x_used=(0,), u_used=true.u_used, xT_used=(0,))
    n_b = ilqr.LEAK_CHUNK + 8  # two chunks, the second one padded
    xs = np.zeros((task.horizon + 1, task.state_dim, n_b), np.float32)
    xs[:, 0, :] = 14.0  # far from the goal and the obstacles
    us = np.zeros((task.horizon, task.control_dim, n_b), np.float32)
    place = lambda a: a  # noqa: E731  (one device)
    caught = ilqr._leak(task, missing_y, params, xs, us, place)
    assert ilqr._leak(task, true, params, xs, us, place) == 0.0 and caught > 0.0
    xs[:, 1, n_b - 3] = 10.0
    assert ilqr._leak(task, true, params, xs, us, place) == 0.0
    assert ilqr._leak(task, missing_y, params, xs, us, place) > 2 * caught


@pytest.mark.slow  # 10-25 s, mostly compiling: in the slow run so that the default run fits 10 minutes
def test_sparse_linearization_equals_dense_hessians():
    """The compact blocks, expanded, are the dense autodiff Hessians (jax.hessian) clipped."""
    task = cacto_envs.make_task("CactoPointMass-v0", horizon=7)
    params = task.default_params()
    with jax.enable_x64(True):
        p64 = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float64), params)
        rng = np.random.default_rng(0)
        xs = jnp.asarray(rng.normal(size=(8, 5, 3)) * 4.0)
        us = jnp.asarray(rng.normal(size=(7, 2, 3)))
        structure = derivatives.cost_structure(task)
        lin = jax.jit(lambda xs, us, s: derivatives.linearize(task, p64, xs, us, 1e-3, s), static_argnums=2)
        sparse, dense = lin(xs, us, structure), lin(xs, us, None)
        fields = ("lx", "lu", "lxx", "luu", "lux")
        expand = jax.jit(lambda lin: jax.vmap(lin.step_terms)(*(getattr(lin, f) for f in fields)))
        for a, b in zip(expand(sparse), expand(dense)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-10, atol=1e-12)
        running_hessian = jax.hessian(lambda x, u: task.running_cost(x, u, p64), argnums=(0, 1))
        hess = jax.jit(jax.vmap(running_hessian, in_axes=(-1, -1)))
        (hxx, _), (_, huu) = hess(xs[0], us[0])
        np.testing.assert_allclose(
            np.moveaxis(np.asarray(dense.luu[0]), -1, 0), _clip_ref(np.asarray(huu), 1e-3), atol=1e-10
        )
        np.testing.assert_allclose(
            np.moveaxis(np.asarray(dense.lxx[0]), -1, 0), _clip_ref(np.asarray(hxx), 1e-3), atol=1e-10
        )
