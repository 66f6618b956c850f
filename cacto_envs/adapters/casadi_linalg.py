"""Linear-algebra rules of the JAX -> CasADi interpreter: what ``jnp.linalg.solve`` / ``inv`` / ``cholesky``
and ``jax.scipy.linalg.solve_triangular`` lower to.

``jnp.linalg.solve(A, b)`` lowers to ``lu`` (partial pivoting, a data-dependent permutation) followed by a
``custom_linear_solve`` whose ``matvec`` jaxpr is b -> A b. A pivot order cannot be chosen on symbols, so:
  * ``custom_linear_solve`` rebuilds the matrix of ``matvec`` column by column (it is linear: column j is
    matvec(e_j)) and solves with ``casadi.solve`` (structural permutation + QR, no data-dependent pivoting);
    the LU factors are then unused, and CasADi drops unused expressions from the Function.
  * ``lu`` on its own (e.g. ``jnp.linalg.det``) is an LU factorisation WITHOUT pivoting: identity permutation,
    valid whenever every leading principal minor is non-zero (e.g. mass matrices, which are SPD).
Notation: A [..., m, m] (leading batch dims), b [..., m, k]; symbolic values are object arrays of SX scalars.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import casadi
import numpy as np

from cacto_envs.adapters.casadi_ops import is_zero, object_array, symbolic, total


def _lu(eqn, invals):
    a = symbolic(invals[0]).copy()
    *batch, m, n = a.shape
    for idx in np.ndindex(*batch):
        f = a[idx]  # a view: factorised in place, L (unit diagonal) below, U on and above the diagonal
        for k in range(min(m, n)):
            for i in range(k + 1, m):
                f[i, k] = f[i, k] / f[k, k]
                for j in range(k + 1, n):
                    f[i, j] = f[i, j] - f[i, k] * f[k, j]
    pivots_dtype, perm_dtype = (np.dtype(v.aval.dtype) for v in eqn.outvars[1:])
    pivots = np.broadcast_to(np.arange(min(m, n), dtype=pivots_dtype), (*batch, min(m, n))).copy()
    permutation = np.broadcast_to(np.arange(m, dtype=perm_dtype), (*batch, m)).copy()
    return [a, pivots, permutation]


def _solve_lower_left(a: np.ndarray, b: np.ndarray, lower: bool, unit_diagonal: bool) -> np.ndarray:
    """x with a x = b, a [m, m] triangular (only that triangle is read), b [m, k]."""
    m, k = b.shape
    x = np.empty((m, k), dtype=object)
    for i in range(m) if lower else range(m - 1, -1, -1):
        known = range(i) if lower else range(i + 1, m)
        for c in range(k):
            s = b[i, c] - total([a[i, j] * x[j, c] for j in known if not is_zero(a[i, j])])
            x[i, c] = s if unit_diagonal else s / a[i, i]
    return x


def _triangular_solve(eqn, invals):
    p = eqn.params
    a, b = symbolic(invals[0]), symbolic(invals[1])
    lower = bool(p["lower"]) != bool(p["transpose_a"])  # op(a) is lower triangular
    out = np.empty(b.shape, dtype=object)
    for idx in np.ndindex(*b.shape[:-2]):
        op_a = a[idx].T if p["transpose_a"] else a[idx]
        if p["left_side"]:  # op(a) x = b
            out[idx] = _solve_lower_left(op_a, b[idx], lower, p["unit_diagonal"])
        else:  # x op(a) = b  <=>  op(a)^T x^T = b^T
            out[idx] = _solve_lower_left(op_a.T, b[idx].T, not lower, p["unit_diagonal"]).T
    return out


def _cholesky(eqn, invals):
    a = symbolic(invals[0])
    out = np.empty(a.shape, dtype=object)
    m = a.shape[-1]
    for idx in np.ndindex(*a.shape[:-2]):
        s, f = a[idx], out[idx]
        for j in range(m):  # lower factor from the lower triangle of a
            f[j, j] = casadi.sqrt(s[j, j] - total([f[j, k] ** 2 for k in range(j)]))
            for i in range(j + 1, m):
                f[i, j] = (s[i, j] - total([f[i, k] * f[j, k] for k in range(j)])) / f[j, j]
            for i in range(j):
                f[i, j] = casadi.SX(0.0)
    return out


def custom_linear_solve(eqn, invals, evaluate: Callable) -> list:
    """x solving matvec(x) = b; ``evaluate(jaxpr, consts, args)`` interprets a jaxpr (see the module docstring)."""
    lengths, jaxprs = eqn.params["const_lengths"], eqn.params["jaxprs"]
    matvec_consts = invals[: lengths.matvec]
    b = invals[sum(lengths) :]
    shapes = [np.shape(v) for v in b]
    sizes = [int(math.prod(s)) for s in shapes]
    n = sum(sizes)
    columns = []
    for j in range(n):
        unit = np.zeros(n)
        unit[j] = 1.0
        leaves = [leaf.reshape(s) for leaf, s in zip(np.split(unit, np.cumsum(sizes)[:-1]), shapes)]
        out = evaluate(jaxprs.matvec.jaxpr, jaxprs.matvec.consts, [*matvec_consts, *leaves])
        columns.append([e for o in out for e in np.asarray(o).reshape(-1)])
    rhs = np.concatenate([symbolic(v).reshape(-1) for v in b])
    if not any(isinstance(e, casadi.SX) for column in columns for e in column):
        inverse = np.linalg.inv(np.asarray(columns, dtype=float).T)  # a constant matrix
        x = [total([float(w) * r for w, r in zip(row, rhs) if w != 0.0]) for row in inverse]
    else:
        matrix = casadi.SX(n, n)  # sparse: only structurally non-zero entries are set
        for j, column in enumerate(columns):
            for i, e in enumerate(column):
                if not (is_zero(e) or (not isinstance(e, casadi.SX) and e == 0)):
                    matrix[i, j] = e
        solution = casadi.solve(matrix, casadi.vertcat(*rhs))
        x = [solution[i] for i in range(n)]
    pieces = np.split(object_array(x, (n,)), np.cumsum(sizes)[:-1])
    return [piece.reshape(s) for piece, s in zip(pieces, shapes)]


RULES: dict[str, Callable] = {
    "lu": _lu,
    "triangular_solve": _triangular_solve,
    "cholesky": _cholesky,
}
