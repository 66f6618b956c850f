"""The iLQR backward pass: a Gauss-Newton Riccati recursion, optionally with a box QP per step.

Notation (per problem, unbatched; the solver vmaps these kernels with the batch axis LAST):
  V_x [n], V_xx [n, n]: the quadratic model of the cost-to-go at step k+1, seen from step k.
  Q_x  = l_x  + f_x^T V_x            Q_u  = l_u  + f_u^T V_x
  Q_xx = l_xx + f_x^T V_xx f_x       Q_uu = l_uu + f_u^T V_xx f_u       Q_ux = l_ux + f_u^T V_xx f_x
  (Gauss-Newton: the second derivatives of f are dropped.)
  Unconstrained step: k = -Q_uu^{-1} Q_u, K = -Q_uu^{-1} Q_ux.
  Box step (Tassa, Mansard, Todorov 2014): k = argmin_{lo <= k <= hi} 1/2 k^T Q_uu k + Q_u^T k with
    lo = u_min - u, hi = u_max - u, by projected Newton; K = -Q_uu,ff^{-1} Q_ux,f on the free controls and
    0 on the clamped ones (a clamped control does not react to state deviations).
  Cost-to-go update (valid for both):
    V_x  = Q_x  + K^T Q_uu k + K^T Q_u  + Q_ux^T k
    V_xx = Q_xx + K^T Q_uu K + K^T Q_ux + Q_ux^T K       (then symmetrized)
  V_x at the returned solution is the value gradient dV/dx_k (the costate at an unconstrained optimum).
  Adjoint (exact gradient of J(us) for the convergence test): p_T = l_T,x, p_k = l_x + f_x^T p_{k+1},
    dJ/du_k = l_u + f_u^T p_{k+1}.

Products are written as broadcast-multiply-sum rather than ``@``: under vmap with a trailing batch axis they
stay elementwise over the batch (XLA's CPU batched matmul is slow for 5 x 5 blocks).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from cacto_algo.trajopt.derivatives import Linearization

# Cholesky is unrolled (elementwise over the batch) up to this many controls; above it, LAPACK.
_UNROLL_MAX_M = 8


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class BackwardPass:
    """What the backward pass returns for one problem.

    Attributes:
      K: feedback gains [T, m, n].
      k: feedforward steps [T, m].
      V_x: value gradients [T+1, n] (V_x[T] = l_T,x).
      grad: dJ/du [T, m], projected on the box when the controls are limited (zero where a control sits at a
        bound and the gradient pushes it outwards).
      expected_decrease: -(sum_k k^T Q_u + 1/2 k^T Q_uu k), the model's predicted decrease of a full step.
    """

    K: jax.Array
    k: jax.Array
    V_x: jax.Array
    grad: jax.Array
    expected_decrease: jax.Array


# ---- small dense linear algebra, elementwise-friendly ----------------------------------------------------


def mm(a: jax.Array, b: jax.Array) -> jax.Array:
    """a @ b for a [i, k], b [k, j]."""
    return jnp.sum(a[:, :, None] * b[None, :, :], axis=1)


def tmm(a: jax.Array, b: jax.Array) -> jax.Array:
    """a^T @ b for a [k, i], b [k, j]."""
    return jnp.sum(a[:, :, None] * b[:, None, :], axis=0)


def mv(a: jax.Array, v: jax.Array) -> jax.Array:
    """a @ v for a [i, k], v [k]."""
    return jnp.sum(a * v[None, :], axis=1)


def tmv(a: jax.Array, v: jax.Array) -> jax.Array:
    """a^T @ v for a [k, i], v [k]."""
    return jnp.sum(a * v[:, None], axis=0)


def chol_solve(h: jax.Array, b: jax.Array, floor: float) -> jax.Array:
    """H^{-1} B for symmetric positive definite H [m, m], B [m, r] (Cholesky; pivots floored at ``floor``).

    The floor only guards against a pivot lost to rounding; after eigenvalue clipping H is positive definite.
    """
    m = h.shape[0]
    if m > _UNROLL_MAX_M:
        ell = jnp.linalg.cholesky(h)
        y = jax.scipy.linalg.solve_triangular(ell, b, lower=True)
        return jax.scipy.linalg.solve_triangular(ell.T, y, lower=False)
    ell = [[None] * m for _ in range(m)]
    for j in range(m):
        piv = h[j, j] - sum(ell[j][k] * ell[j][k] for k in range(j))
        ell[j][j] = jnp.sqrt(jnp.maximum(piv, floor))
        for i in range(j + 1, m):
            ell[i][j] = (h[i, j] - sum(ell[i][k] * ell[j][k] for k in range(j))) / ell[j][j]
    y = [None] * m
    for i in range(m):
        y[i] = (b[i] - sum(ell[i][k] * y[k] for k in range(i))) / ell[i][i]
    x = [None] * m
    for i in reversed(range(m)):
        x[i] = (y[i] - sum(ell[k][i] * x[k] for k in range(i + 1, m))) / ell[i][i]
    return jnp.stack(x, axis=0)


def _masked(h: jax.Array, free: jax.Array) -> jax.Array:
    """H restricted to the free set: H_ij where i and j are free, the identity elsewhere."""
    both = free[:, None] & free[None, :]
    return jnp.where(both, h, jnp.eye(h.shape[0], dtype=h.dtype))


def box_qp(h, g, lo, hi, floor: float, iters: int, step_sizes=(1.0, 0.5, 0.25, 0.125, 0.0625)):
    """Projected Newton for min 1/2 x^T H x + g^T x s.t. lo <= x <= hi (H positive definite; lo <= 0 <= hi).

    A fixed number of iterations (batch-friendly): at each, the clamped set is the controls at a bound whose
    gradient points outwards; a Newton step on the free ones is projected on the box at several step sizes
    and the best value is kept (never worse than the current point).

    Returns:
      (x [m], free [m] bool): the solution and the free set at it.
    """
    value = lambda x: 0.5 * jnp.dot(x, mv(h, x)) + jnp.dot(g, x)  # noqa: E731
    betas = jnp.asarray(step_sizes, h.dtype)

    def clamped_set(x):
        grad = g + mv(h, x)
        return ((x <= lo) & (grad > 0)) | ((x >= hi) & (grad < 0)), grad

    def body(_, x):
        clamped, grad = clamped_set(x)
        free = ~clamped
        dx = chol_solve(_masked(h, free), jnp.where(free, -grad, 0.0)[:, None], floor)[:, 0]
        cands = jnp.clip(x[None, :] + betas[:, None] * dx[None, :], lo, hi)
        vals = jax.vmap(value)(cands)
        best = jnp.argmin(vals)
        return jnp.where(vals[best] < value(x), cands[best], x)

    x = jax.lax.fori_loop(0, iters, body, jnp.clip(jnp.zeros_like(g), lo, hi))
    clamped, _ = clamped_set(x)
    return x, ~clamped


def backward_pass(
    lin: Linearization,
    us: jax.Array,
    floor: float,
    bounds: tuple[jax.Array, jax.Array] | None = None,
    box_qp_iters: int = 6,
    unroll: int = 1,
) -> BackwardPass:
    """The Riccati recursion of the module notation along a BATCH of trajectories (batch axis last).

    Args:
      lin: the local models (cost Hessians already clipped): per-step arrays [T, ..., B], terminal [..., B].
      us: the current controls [T, m, B] (used for the box and the projected gradient).
      floor: the Cholesky pivot floor (the Hessian clip level).
      bounds: (u_min [m], u_max [m]) shared by the batch, for control-limited iLQR; None for unconstrained.
      box_qp_iters: projected-Newton iterations per step (box only).
      unroll: scan unroll.

    Returns:
      A BackwardPass whose fields carry the batch axis last (expected_decrease [B]).
    """

    def step(carry, inp):
        v_x, v_xx, p = carry
        fx, fu, lx, lu, lxx, luu, lux, u = inp
        q_x = lx + tmv(fx, v_x)
        q_u = lu + tmv(fu, v_x)
        vfx = mm(v_xx, fx)
        q_xx = lxx + tmm(fx, vfx)
        q_uu = luu + tmm(fu, mm(v_xx, fu))
        q_ux = lux + tmm(fu, vfx)
        q_uu = 0.5 * (q_uu + q_uu.T)
        grad = lu + tmv(fu, p)
        if bounds is None:
            sol = -chol_solve(q_uu, jnp.concatenate([q_u[:, None], q_ux], axis=1), floor)
            k, big_k = sol[:, 0], sol[:, 1:]
        else:
            lo, hi = bounds[0] - u, bounds[1] - u
            k, free = box_qp(q_uu, q_u, lo, hi, floor, box_qp_iters)
            big_k = -chol_solve(_masked(q_uu, free), jnp.where(free[:, None], q_ux, 0.0), floor)
            at_lo, at_hi = u <= bounds[0], u >= bounds[1]
            grad = jnp.where((at_lo & (grad > 0)) | (at_hi & (grad < 0)), 0.0, grad)
        quu_k = mv(q_uu, k)
        v_x_new = q_x + tmv(big_k, quu_k) + tmv(big_k, q_u) + tmv(q_ux, k)
        v_xx_new = q_xx + tmm(big_k, mm(q_uu, big_k)) + tmm(big_k, q_ux) + tmm(q_ux, big_k)
        v_xx_new = 0.5 * (v_xx_new + v_xx_new.T)
        p_new = lx + tmv(fx, p)
        decrease = -(jnp.dot(k, q_u) + 0.5 * jnp.dot(k, quu_k))
        return (v_x_new, v_xx_new, p_new), (big_k, k, v_x_new, grad, decrease)

    # the scan runs over time at the batch level; each step is the unbatched kernel vmapped over the
    # trailing batch axis, so the carried V_x [n, B], V_xx [n, n, B] keep the batch innermost
    batched_step = jax.vmap(step, in_axes=-1, out_axes=-1)
    init = (lin.lTx, lin.lTxx, lin.lTx)
    xs_in = (lin.fx, lin.fu, lin.lx, lin.lu, lin.lxx, lin.luu, lin.lux, us)
    _, (big_k, k, v_x, grad, decrease) = jax.lax.scan(batched_step, init, xs_in, reverse=True, unroll=unroll)
    v_x = jnp.concatenate([v_x, lin.lTx[None]], axis=0)
    return BackwardPass(K=big_k, k=k, V_x=v_x, grad=grad, expected_decrease=jnp.sum(decrease, axis=0))
