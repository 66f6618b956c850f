"""Eigenvalue clipping of small symmetric matrices, batched: the iLQR Hessian regularization.

Notation: for symmetric A = V diag(lambda) V^T,
  clip_eps(A) = V diag(max(lambda, eps)) V^T = A + V diag(max(eps - lambda, 0)) V^T.
The second form is what we compute: it returns A bit-for-bit when every eigenvalue is already >= eps.

The decomposition is a cyclic Jacobi method written on a d x d grid of batch arrays (every operation is
elementwise over the batch, so thousands of 2 x 2 .. 6 x 6 matrices vectorize; LAPACK's one-call-per-matrix
eigh was 2-10x slower on CPU for these sizes). Larger matrices go to ``jnp.linalg.eigh``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

Grid = dict  # {(i, j): batch array}, a symmetric matrix as entries

# Jacobi (elementwise) up to this size, LAPACK above.
JACOBI_MAX_DIM = 6


def _sweeps(d: int, dtype) -> int:
    """Cyclic-Jacobi sweeps that reach working precision for d x d (convergence is quadratic)."""
    if d <= 1:
        return 0
    if d == 2:
        return 1  # one rotation diagonalizes a 2 x 2 matrix exactly
    return 6 if jnp.finfo(dtype).bits > 32 else 5


def clip_grid(a: Grid, d: int, eps: float) -> Grid:
    """clip_eps of the symmetric matrix given by its entries a[(i, j)], i <= j (each a batch array).

    Returns all d * d entries.
    """
    orig = {(i, j): a[(i, j)] for i in range(d) for j in range(i, d)}
    if d == 1:
        return {(0, 0): jnp.maximum(orig[(0, 0)], eps)}
    keys = sorted(orig)
    first = orig[(0, 0)]
    zero, one = jnp.zeros_like(first), jnp.ones_like(first)
    tiny = jnp.finfo(first.dtype).tiny

    def sweep(_, carry):
        # one cyclic sweep, unrolled; several sweeps run as a loop so the program stays small to compile
        m = dict(zip(keys, carry[0]))
        v = [list(row) for row in carry[1]]
        get = lambda i, j: m[(i, j)] if i <= j else m[(j, i)]  # noqa: E731

        def put(i, j, val):
            m[(i, j) if i <= j else (j, i)] = val

        for p in range(d - 1):
            for q in range(p + 1, d):
                apq, app, aqq = get(p, q), get(p, p), get(q, q)
                # t = tan(phi) of the smaller rotation zeroing a_pq: sgn(theta) / (|theta| + sqrt(theta^2 + 1))
                nonzero = jnp.abs(apq) > tiny
                theta = (aqq - app) / jnp.where(nonzero, 2.0 * apq, 1.0)
                t = jnp.where(theta >= 0.0, 1.0, -1.0) / (jnp.abs(theta) + jnp.sqrt(theta * theta + 1.0))
                t = jnp.where(nonzero, t, 0.0)
                c = 1.0 / jnp.sqrt(t * t + 1.0)
                s = t * c
                for k in range(d):
                    if k not in (p, q):
                        akp, akq = get(k, p), get(k, q)
                        put(k, p, c * akp - s * akq)
                        put(k, q, s * akp + c * akq)
                put(p, p, app - t * apq)
                put(q, q, aqq + t * apq)
                put(p, q, zero)
                for k in range(d):
                    vkp, vkq = v[k][p], v[k][q]
                    v[k][p] = c * vkp - s * vkq
                    v[k][q] = s * vkp + c * vkq
        return tuple(m[k] for k in keys), tuple(tuple(row) for row in v)

    carry = (tuple(orig[k] for k in keys), tuple(tuple(one if i == j else zero for j in range(d)) for i in range(d)))
    n_sweeps = _sweeps(d, first.dtype)
    carry = sweep(0, carry) if n_sweeps == 1 else jax.lax.fori_loop(0, n_sweeps, sweep, carry)
    lam = dict(zip(keys, carry[0]))
    v = carry[1]
    lift = [jnp.maximum(eps - lam[(i, i)], 0.0) for i in range(d)]
    out = {}
    for i in range(d):
        for j in range(i, d):
            corr = sum(v[i][k] * lift[k] * v[j][k] for k in range(d))
            out[(i, j)] = out[(j, i)] = orig[(i, j)] + corr
    return out


def _entry(a: jax.Array, axis: int, i: int, j: int) -> jax.Array:
    return a[(slice(None),) * axis + (i, j)]


def stack_grid(grid: Grid, d: int, axis: int) -> jax.Array:
    """The d x d grid as an array whose matrix axes are ``axis``, ``axis + 1``."""
    rows = [jnp.stack([grid[(i, j)] for j in range(d)], axis=axis) for i in range(d)]
    return jnp.stack(rows, axis=axis)


def clip_eigenvalues_lapack(a: jax.Array, eps: float, axis: int = 0) -> jax.Array:
    """clip_eps(A) by ``jnp.linalg.eigh`` (matrix axes ``axis``, ``axis + 1``)."""
    am = jnp.moveaxis(a, (axis, axis + 1), (-2, -1))
    lam, v = jnp.linalg.eigh(am)
    corr = (v * jnp.maximum(eps - lam, 0.0)[..., None, :]) @ jnp.swapaxes(v, -1, -2)
    out = am + corr
    out = 0.5 * (out + jnp.swapaxes(out, -1, -2))
    return jnp.moveaxis(out, (-2, -1), (axis, axis + 1))


def clip_eigenvalues(a: jax.Array, eps: float, axis: int = 0) -> jax.Array:
    """clip_eps(A) for symmetric matrices whose two matrix axes are ``axis``, ``axis + 1`` (others: batch).

    Vectorizes best when the batch axes are the trailing ones (batch-last layout).
    """
    d = a.shape[axis]
    if d == 0:
        return a
    if d > JACOBI_MAX_DIM:
        return clip_eigenvalues_lapack(a, eps, axis)
    grid = {(i, j): _entry(a, axis, i, j) for i in range(d) for j in range(i, d)}
    return stack_grid(clip_grid(grid, d, eps), d, axis)
