"""Batch-level rollouts and the batch-friendly line search of iLQR (batch axis LAST).

Notation: xs [T+1, n, B], us [T, m, B], K [T, m, n, B], k [T, m, B]; alphas [A] the step sizes.
  Candidate a of problem b: u_k = ubar_k + alpha_a k_k + K_k (x_k - xbar_k), clipped to the box when the
  controls are limited, x_{k+1} = f(x_k, u_k); its cost J_a accumulates inside the same scan.
  The best candidate of each problem (lowest finite J) is rolled out once more to return its trajectory,
  and the cost is that of the returned trajectory (so cost and trajectory always agree bit-for-bit).

Each unbatched task hook is vmapped over the trailing axes, so a scan step moves contiguous [n, A, B] slices.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from cacto_envs.task import Params, Task


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Rollout:
    """A batch of trajectories with their costs: xs [T+1, n, B], us [T, m, B], cost [B]."""

    xs: jax.Array
    us: jax.Array
    cost: jax.Array


def over_last(fn, *batched: bool):
    """vmap ``fn`` over the LAST axis of the arguments flagged True (others shared); outputs batch-last."""
    return jax.vmap(fn, in_axes=tuple(-1 if b else None for b in batched), out_axes=-1)


def rollout(task: Task, params: Params, x0: jax.Array, us: jax.Array) -> Rollout:
    """Open-loop rollout of us [T, m, B] from x0 [n, B], with its cost."""

    def step(x, u):
        return task.dynamics(x, u, params), task.running_cost(x, u, params)

    step_b = over_last(step, True, True)

    def body(carry, u):
        x, cost = carry
        x_next, l = step_b(x, u)
        return (x_next, cost + l), x_next

    zero = jnp.zeros(x0.shape[-1:], x0.dtype)
    (x_t, cost), xs = jax.lax.scan(body, (x0, zero), us)
    cost = cost + over_last(lambda x: task.terminal_cost(x, params), True)(x_t)
    return Rollout(xs=jnp.concatenate([x0[None], xs], axis=0), us=us, cost=cost)


def _model_step(task: Task, params: Params):
    """(x [n, *B], u [m, *B]) -> (x_next, l(x, u)) with every trailing axis a batch axis."""

    def step(x, u):
        return task.dynamics(x, u, params), task.running_cost(x, u, params)

    def batched(x, u):
        lead_x, lead_u, batch = x.shape[:1], u.shape[:1], x.shape[1:]
        x2, u2 = x.reshape(lead_x + (-1,)), u.reshape(lead_u + (-1,))
        x_next, l = over_last(step, True, True)(x2, u2)
        return x_next.reshape(x_next.shape[:1] + batch), l.reshape(batch)

    return batched


def _control(ubar, alpha_k, big_k, dx, bounds):
    """u = ubar + alpha k + K dx on batch-last arrays (the feedback written out, no vmap: see lqr.py)."""
    u = ubar + alpha_k + jnp.sum(big_k * dx[None], axis=1)
    if bounds is not None:
        u = jnp.clip(u, bounds[0], bounds[1])
    return u


def line_search(
    task: Task,
    params: Params,
    ref: Rollout,
    big_k: jax.Array,
    k: jax.Array,
    alphas: tuple[float, ...],
    bounds: tuple[jax.Array, jax.Array] | None,
    unroll: int = 1,
) -> Rollout:
    """Try every step size at once, keep the best per problem (its cost is +inf if none is finite).

    Args:
      ref: the current trajectories (xbar, ubar) and costs.
      big_k, k: the gains of the backward pass.
      alphas: the step sizes (static).
      bounds: (u_min [m], u_max [m]) for control-limited iLQR, else None.
    """
    xs, us = ref.xs, ref.us
    dtype = xs.dtype
    alpha_arr = jnp.asarray(alphas, dtype)
    n_a, n_b = len(alphas), xs.shape[-1]
    model = _model_step(task, params)
    terminal = over_last(lambda x: task.terminal_cost(x, params), True)
    col = lambda b, extra: None if b is None else tuple(v.reshape(v.shape + (1,) * extra) for v in b)  # noqa: E731

    # the candidates: arrays [.., A, B]
    bounds_c = col(bounds, 2)

    def cand_body(carry, inp):
        x, cost = carry
        xbar, ubar, kk, kvec = inp
        dx = x - xbar[:, None, :]
        u = _control(ubar[:, None, :], alpha_arr[None, :, None] * kvec[:, None, :], kk[:, :, None, :], dx, bounds_c)
        x_next, l = model(x, u)
        return (x_next, cost + l), None

    x0 = jnp.broadcast_to(xs[0][:, None, :], (xs.shape[1], n_a, n_b))
    zero = jnp.zeros((n_a, n_b), dtype)
    (x_t, costs), _ = jax.lax.scan(cand_body, (x0, zero), (xs[:-1], us, big_k, k), unroll=unroll)
    costs = costs + terminal(x_t.reshape(x_t.shape[0], -1)).reshape(n_a, n_b)  # [A, B]
    costs = jnp.where(jnp.isfinite(costs), costs, jnp.inf)
    best_alpha = alpha_arr[jnp.argmin(costs, axis=0)]  # [B]

    # the winner, rolled out again (one trajectory per problem) so that xs, us and cost agree exactly
    bounds_w = col(bounds, 1)

    def win_body(carry, inp):
        x, cost = carry
        xbar, ubar, kk, kvec = inp
        u = _control(ubar, best_alpha[None, :] * kvec, kk, x - xbar, bounds_w)
        x_next, l = model(x, u)
        return (x_next, cost + l), (x_next, u)

    (x_t, cost), (xs_new, us_new) = jax.lax.scan(
        win_body, (xs[0], jnp.zeros((n_b,), dtype)), (xs[:-1], us, big_k, k), unroll=unroll
    )
    cost = cost + terminal(x_t)
    finite = jnp.isfinite(cost) & jnp.all(jnp.isfinite(xs_new), axis=(0, 1)) & jnp.isfinite(jnp.min(costs, axis=0))
    cost = jnp.where(finite, cost, jnp.inf)
    return Rollout(xs=jnp.concatenate([xs[:1], xs_new], axis=0), us=us_new, cost=cost)
