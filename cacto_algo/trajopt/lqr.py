"""The iLQR backward pass: a Gauss-Newton Riccati recursion, optionally with a box QP per step.

Notation (per problem; in code every array has its matrix axes FIRST and the batch axes last):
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
  which, unconstrained (Q_uu k = -Q_u, Q_uu K = -Q_ux), is V_x = Q_x + Q_ux^T k, V_xx = Q_xx + Q_ux^T K.
  V_x at the returned solution is the value gradient dV/dx_k (the costate at an unconstrained optimum).
  Adjoint (exact gradient of J(us) for the convergence test): p_T = l_T,x, p_k = l_x + f_x^T p_{k+1},
    dJ/du_k = l_u + f_u^T p_{k+1}.

Why no vmap and no ``@`` here: the kernels are written directly on batch-last arrays ([n, n, B]) as
broadcast-multiply-sums over the leading axes, so XLA keeps the batch as the minor (vectorized) dimension.
Under vmap, XLA's batching moved the batch axis to the front and emitted batched dots and transposes: the
same pass ran ~2x slower on CPU (and batched 5 x 5 matmuls ~20x slower than the sums).
"""

from __future__ import annotations

import dataclasses
import itertools

import jax
import jax.numpy as jnp

from cacto_algo.trajopt.derivatives import Linearization
from cacto_envs import small_linalg

# Cholesky is unrolled (elementwise over the batch) up to this many controls; above it, LAPACK.
_UNROLL_MAX_M = 8


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class BackwardPass:
    """What the backward pass returns (batch axes last).

    Attributes:
      K: feedback gains [T, m, n, B].
      k: feedforward steps [T, m, B].
      V_x: value gradients [T+1, n, B] (V_x[T] = l_T,x).
      grad: dJ/du [T, m, B], projected on the box when the controls are limited (zero where a control sits at
        a bound and the gradient pushes it outwards).
      expected_decrease: [B], -(sum_k k^T Q_u + 1/2 k^T Q_uu k), the model's predicted decrease of a full step.
    """

    K: jax.Array
    k: jax.Array
    V_x: jax.Array
    grad: jax.Array
    expected_decrease: jax.Array


# ---- small dense linear algebra on batch-last arrays ------------------------------------------------------


def mm(a: jax.Array, b: jax.Array) -> jax.Array:
    """a @ b for a [i, k, *B], b [k, j, *B]."""
    return jnp.sum(a[:, :, None] * b[None, :, :], axis=1)


def tmm(a: jax.Array, b: jax.Array) -> jax.Array:
    """a^T @ b for a [k, i, *B], b [k, j, *B]."""
    return jnp.sum(a[:, :, None] * b[:, None, :], axis=0)


def mv(a: jax.Array, v: jax.Array) -> jax.Array:
    """a @ v for a [i, k, *B], v [k, *B]."""
    return jnp.sum(a * v[None, :], axis=1)


def tmv(a: jax.Array, v: jax.Array) -> jax.Array:
    """a^T @ v for a [k, i, *B], v [k, *B]."""
    return jnp.sum(a * v[:, None], axis=0)


def dot(a: jax.Array, b: jax.Array) -> jax.Array:
    """a^T b for vectors a, b [k, *B]."""
    return jnp.sum(a * b, axis=0)


def transpose(a: jax.Array) -> jax.Array:
    """a^T for a [i, j, *B]."""
    return jnp.swapaxes(a, 0, 1)


def chol_solve(h: jax.Array, b: jax.Array, floor: float) -> jax.Array:
    """H^{-1} B for symmetric positive definite H [m, m, *B], B [m, r, *B] (Cholesky; pivots floored).

    The floor only guards a pivot lost to rounding; after eigenvalue clipping H is positive definite.
    """
    m = h.shape[0]
    if m > _UNROLL_MAX_M:
        hb, bb = jnp.moveaxis(h, (0, 1), (-2, -1)), jnp.moveaxis(b, (0, 1), (-2, -1))
        ell = jnp.linalg.cholesky(hb)
        y = jax.scipy.linalg.solve_triangular(ell, bb, lower=True)
        x = jax.scipy.linalg.solve_triangular(jnp.swapaxes(ell, -1, -2), y, lower=False)
        return jnp.moveaxis(x, (-2, -1), (0, 1))
    ell = small_linalg.cholesky_lower(h, floor)
    x = small_linalg.cholesky_solve(ell, b)
    return jnp.stack(x, axis=0)


def _masked(h: jax.Array, free: jax.Array) -> jax.Array:
    """H restricted to the free set: H_ij where i and j are free, the identity elsewhere."""
    m = h.shape[0]
    both = free[:, None] & free[None, :]
    eye = jnp.eye(m, dtype=h.dtype).reshape((m, m) + (1,) * (h.ndim - 2))
    return jnp.where(both, h, eye)


# The exact (enumerating) box QP is used up to this many controls (3^m active sets), projected Newton above.
_ENUMERATE_MAX_M = 3


def box_qp(h, g, lo, hi, floor: float, iters: int, step_sizes=(1.0, 0.5, 0.25, 0.1, 0.03, 0.01)):
    """min 1/2 x^T H x + g^T x  s.t.  lo <= x <= hi  (H positive definite, lo <= 0 <= hi), batched.

    For m <= 3 controls the QP is solved exactly: each coordinate is free, at its lower or at its upper bound
    (3^m active sets); the free part of each set is solved in closed form, and the best feasible point wins
    -- the optimum is one of them, so this is exact with no iterations (a projected Newton iteration can stall
    short of it when the Newton step crosses a bound). Above, projected Newton with Bertsekas' eps-active set
    and ``iters`` iterations: coordinates within eps of a bound that the gradient pushes outward are moved to
    the bound, the others take a Newton step projected on the box at several step sizes, and the best value
    is kept (never worse than the current point).

    Args:
      h [m, m, *B], g [m, *B], lo, hi [m, *B].

    Returns:
      (x [m, *B], free [m, *B] bool): the solution and its free set (the clamped controls are at a bound).
    """
    m = g.shape[0]
    value = lambda x: 0.5 * dot(x, mv(h, x)) + dot(g, x)  # noqa: E731
    if m <= _ENUMERATE_MAX_M:
        best_x, best_free, best_val = jnp.clip(jnp.zeros_like(g), lo, hi), jnp.ones_like(g, dtype=bool), None
        tol = 1e-9 * (1.0 + jnp.abs(lo) + jnp.abs(hi))
        for sets in itertools.product((0, 1, 2), repeat=m):  # 0 free, 1 at lower, 2 at upper
            code = jnp.asarray(sets).reshape((m,) + (1,) * (g.ndim - 1))
            free = jnp.broadcast_to(code == 0, g.shape)
            fixed = jnp.where(code == 1, lo, jnp.where(code == 2, hi, 0.0))
            rhs = jnp.where(free, -(g + mv(h, fixed)), 0.0)
            x = jnp.where(free, chol_solve(_masked(h, free), rhs[:, None], floor)[:, 0], fixed)
            ok = jnp.all((x >= lo - tol) & (x <= hi + tol), axis=0)
            val = jnp.where(ok, value(x), jnp.inf)
            val = jnp.where(jnp.isnan(val), jnp.inf, val)
            if best_val is None:
                best_x, best_free, best_val = x, free, val
            else:
                better = val < best_val
                best_x = jnp.where(better[None], x, best_x)
                best_free = jnp.where(better[None], free, best_free)
                best_val = jnp.where(better, val, best_val)
        return jnp.clip(best_x, lo, hi), best_free

    betas = jnp.asarray(step_sizes, h.dtype)

    def eps_active(x):
        grad = g + mv(h, x)
        eps = jnp.minimum(0.1, jnp.sqrt(dot(x - jnp.clip(x - grad, lo, hi), x - jnp.clip(x - grad, lo, hi))))
        near_lo, near_hi = x <= lo + eps[None], x >= hi - eps[None]
        return (near_lo & (grad > 0)) | (near_hi & (grad < 0)), near_lo, grad

    def body(_, x):
        active, near_lo, grad = eps_active(x)
        free = ~active
        newton = chol_solve(_masked(h, free), jnp.where(free, -grad, 0.0)[:, None], floor)[:, 0]
        direction = jnp.where(free, newton, jnp.where(near_lo, lo, hi) - x)
        best, best_val = x, value(x)
        for beta in betas:
            cand = jnp.clip(x + beta * direction, lo, hi)
            val = value(cand)
            better = val < best_val
            best, best_val = jnp.where(better[None], cand, best), jnp.where(better, val, best_val)
        return best

    x = jax.lax.fori_loop(0, iters, body, jnp.clip(jnp.zeros_like(g), lo, hi))
    grad = g + mv(h, x)
    clamped = ((x <= lo) & (grad > 0)) | ((x >= hi) & (grad < 0))
    return x, ~clamped


def backward_pass(
    lin: Linearization,
    us: jax.Array,
    floor: float,
    bounds: tuple[jax.Array, jax.Array] | None = None,
    box_qp_iters: int = 6,
    unroll: int = 1,
) -> BackwardPass:
    """The Riccati recursion of the module notation along a batch of trajectories (batch axis last).

    Args:
      lin: the local models (cost Hessians already clipped, compact cost terms: see Linearization).
      us: the current controls [T, m, B] (used for the box and the projected gradient).
      floor: the Cholesky pivot floor (the Hessian clip level).
      bounds: (u_min [m], u_max [m]) shared by the batch, for control-limited iLQR; None for unconstrained.
      box_qp_iters: projected-Newton iterations per step (box only).
      unroll: scan unroll.
    """
    if bounds is not None:
        bounds = tuple(b.reshape(b.shape + (1,) * (us.ndim - 2)) for b in bounds)

    def step(carry, inp):
        v_x, v_xx, p = carry
        fx, fu, lx, lu, lxx, luu, lux, u = inp
        lx, lu, lxx, luu, lux = lin.step_terms(lx, lu, lxx, luu, lux)  # compact -> dense, fused in the step
        q_x = lx + tmv(fx, v_x)
        q_u = lu + tmv(fu, v_x)
        vfx = mm(v_xx, fx)
        q_xx = lxx + tmm(fx, vfx)
        q_uu = luu + tmm(fu, mm(v_xx, fu))
        q_ux = lux + tmm(fu, vfx)
        q_uu = 0.5 * (q_uu + transpose(q_uu))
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
        if bounds is None:
            # k, K solve Q_uu [k K] = -[Q_u Q_ux], so the general update below reduces to these two terms
            v_x_new = q_x + tmv(q_ux, k)
            v_xx_new = q_xx + tmm(q_ux, big_k)
        else:
            v_x_new = q_x + tmv(big_k, quu_k) + tmv(big_k, q_u) + tmv(q_ux, k)
            v_xx_new = q_xx + tmm(big_k, mm(q_uu, big_k)) + tmm(big_k, q_ux) + tmm(q_ux, big_k)
        v_xx_new = 0.5 * (v_xx_new + transpose(v_xx_new))
        p_new = lx + tmv(fx, p)
        decrease = -(dot(k, q_u) + 0.5 * dot(k, quu_k))
        return (v_x_new, v_xx_new, p_new), (big_k, k, v_x_new, grad, decrease)

    l_tx, l_txx = lin.terminal_terms()
    init = (l_tx, l_txx, l_tx)
    xs_in = (lin.fx, lin.fu, lin.lx, lin.lu, lin.lxx, lin.luu, lin.lux, us)
    _, (big_k, k, v_x, grad, decrease) = jax.lax.scan(step, init, xs_in, reverse=True, unroll=unroll)
    v_x = jnp.concatenate([v_x, l_tx[None]], axis=0)
    return BackwardPass(K=big_k, k=k, V_x=v_x, grad=grad, expected_decrease=jnp.sum(decrease, axis=0))
