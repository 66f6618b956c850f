"""Unrolled Cholesky factorization and solve of small symmetric positive definite matrices, entry by entry.

A matrix is given as its entries ``a[i][j]`` (a nested list, or an array indexed on its two leading axes), each
entry a scalar or an array of batch values; every operation is elementwise on those entries, so thousands of
2 x 2 .. 6 x 6 systems vectorize (XLA's CPU LU/Cholesky custom calls run one small matrix at a time, and were
2-10x slower here). The entries of ``b`` in :func:`cholesky_solve` may carry more leading axes than the factor's
(e.g. a factor entry [*B] against a right-hand side row [r, *B]): broadcasting aligns the trailing batch axes.

Used by the planar arms' forward dynamics (``tasks.planar_arm``) and iLQR's backward pass
(``cacto_algo.trajopt.lqr.chol_solve``).
"""

from __future__ import annotations

import jax.numpy as jnp


def cholesky_lower(a, floor: float | None = None) -> list[list]:
    """The lower Cholesky factor L (a = L L^T) of the n x n SPD matrix with entries ``a[i][j]`` (only i >= j are
    read), as nested lists ``L[i][j]`` (None above the diagonal).

    Args:
      a: the entries; n is ``len(a)``.
      floor: when given, each pivot is floored at it before its square root (guards a pivot lost to rounding);
        None takes the square root as is (a non-positive pivot then gives NaN).
    """
    n = len(a)
    ell = [[None] * n for _ in range(n)]
    for j in range(n):
        piv = a[j][j] - sum(ell[j][k] * ell[j][k] for k in range(j))
        ell[j][j] = jnp.sqrt(piv if floor is None else jnp.maximum(piv, floor))
        for i in range(j + 1, n):
            ell[i][j] = (a[i][j] - sum(ell[i][k] * ell[j][k] for k in range(j))) / ell[j][j]
    return ell


def cholesky_solve(ell: list[list], b) -> list:
    """x with L L^T x = b, for the factor of :func:`cholesky_lower` and the rows ``b[i]``; returns the rows x[i]."""
    n = len(ell)
    y = [None] * n
    for i in range(n):
        y[i] = (b[i] - sum(ell[i][k] * y[k] for k in range(i))) / ell[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(ell[k][i] * x[k] for k in range(i + 1, n))) / ell[i][i]
    return x
