"""Exploratory multi-start TO: solve each start state from its warm start and from random-prefix warm starts, keep
the best solution.

Why: TO from the actor's rollout converges to the basin the actor leads into. Where the actor is wrong about the
basin (a state from which a detour is cheaper than the direct way into a local minimum), its rollout keeps leading
TO into the worse minimum, and the critic learns that minimum's value and value gradient from the very solutions
it warm-started: the mistake is self-confirming. On the point mass's C-shaped pocket (x = 5..9, |y| <= 2, zero
velocity) this held for every 5-minute CACTO-BIC run; TO from random-prefix warm starts (the naive iLQR budget)
reaches the best basin at 23 of those 25 points from at least one of 8 warm starts.

A random-prefix warm start of a base warm start us [T, m]: u_k = d for k < k_s, u_k = us_k after, with d drawn
uniformly in the task's control box (``task.control_bounds``) and k_s uniform in {1, ..., ceil(T / 2)}, one (d, k_s)
per warm start. They are solved with their own iLQR settings (from a far-from-optimal warm start they need the
naive budget) as one batch; per start state the kept solution is the lowest-cost successful one among the base
solve and its explorations (the base one on ties), so exploration never makes a kept solution worse, only its
cost lower or an unsuccessful base solve successful.

The other kind of exploration, "families" (``PhaseConfig.to_explore_kind``): ``count`` warm starts per start state
drawn without replacement from the task's point-independent warm-start families
(``warm_start_families.shared_actions``: held constant actions, and accelerate-then-brake or two-phase pushes where
the task has them), mapped to physical controls. Why: a random prefix followed by the base warm start is a short
push, and where the good basin needs a committed, episode-long manoeuvre (the manipulator's half turn of the
shoulder around the obstacles) it stays near the base: measured on the manipulator's Hard Region grid, the
random-smooth family closes -37 % of the naive-to-best gap, the two-phase family 75 % (best of each per point,
``cacto_algo/data/reference_optimum.json``).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from cacto_algo.config import EXPLORE_KINDS
from cacto_algo.trajopt import ILQRConfig, ILQRSolution, solve_batch
from cacto_algo.warm_start_families import shared_actions
from cacto_envs import functional
from cacto_envs.task import Params, Task


def random_prefix_warm_starts(
    key: jax.Array, us_base: jax.Array, low: jax.Array, high: jax.Array, count: int
) -> jax.Array:
    """``count`` random-prefix warm starts of each base warm start (see the module docstring).

    Args:
      key: a JAX PRNG key.
      us_base: base warm starts [B, T, m] (physical controls).
      low, high: the control box [m] (finite).
      count: warm starts per base one (>= 1).

    Returns:
      [B * count, T, m], the ``count`` explorations of base problem b at rows b * count ... b * count + count - 1.
    """
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    us_base = jnp.asarray(us_base)
    if us_base.ndim != 3:
        raise ValueError(f"us_base must have shape [B, T, m], got {us_base.shape}")
    b, t, m = us_base.shape
    low, high = jnp.broadcast_to(low, (m,)), jnp.broadcast_to(high, (m,))
    if not bool(jnp.all(jnp.isfinite(low) & jnp.isfinite(high) & (low <= high))):
        raise ValueError("random-prefix warm starts need a finite control box (low <= high)")
    k_d, k_len = jax.random.split(key)
    d = jax.random.uniform(k_d, (b * count, 1, m), us_base.dtype, low, high)
    prefix = jax.random.randint(k_len, (b * count, 1, 1), 1, (t + 1) // 2 + 1)
    base = jnp.repeat(us_base, count, axis=0)
    return jnp.where(jnp.arange(t)[None, :, None] < prefix, d, base)


def family_warm_starts(key: jax.Array, task: Task, params: Params, batch: int, count: int) -> jax.Array:
    """``count`` warm starts for each of ``batch`` start states, drawn without replacement (independently per start
    state) from ``warm_start_families.shared_actions(task)`` and mapped to physical controls.

    Returns:
      [batch * count, T, m], start state b's at rows b * count ... b * count + count - 1.

    Raises:
      ValueError: ``count`` < 1 or more than the task has family sequences.
    """
    pool = jnp.asarray(shared_actions(task))
    if not 1 <= count <= pool.shape[0]:
        raise ValueError(f"count must be in [1, {pool.shape[0]}] (the task's family sequences), got {count}")
    # per start state, the first ``count`` of a uniformly random permutation of the pool
    picks = jnp.argsort(jax.random.uniform(key, (batch, pool.shape[0])), axis=1)[:, :count]
    actions = pool[picks.reshape(-1)]
    return functional.action_to_control(task, params, actions)


def best_of(base: ILQRSolution, explored: ILQRSolution, count: int) -> tuple[ILQRSolution, np.ndarray]:
    """Per problem, the lowest-cost successful solution among ``base`` [B] and its ``count`` explorations
    ``explored`` [B * count] (problem b's at rows b * count ...); the base one on ties or when none succeeded.

    Returns:
      (the chosen solutions [B], improved [B] bool: an exploration was chosen).
    """
    n = base.cost.shape[0]
    if explored.cost.shape[0] != n * count:
        raise ValueError(f"explored has {explored.cost.shape[0]} problems, expected {n} * {count}")
    cost = lambda s: jnp.where(s.success, s.cost, jnp.inf)  # noqa: E731
    c_exp = cost(explored).reshape(n, count)
    j = jnp.argmin(c_exp, axis=1)
    improved = c_exp[jnp.arange(n), j] < cost(base)
    rows = jnp.arange(n) * count + j

    def pick(a_base, a_exp):
        a_exp = a_exp[rows]
        mask = improved.reshape((n,) + (1,) * (a_base.ndim - 1))
        return jnp.where(mask, a_exp, a_base)

    # the two solves may have different caps: pad the shorter cost history with its last entry
    h_b, h_e = base.cost_history, explored.cost_history
    width = max(h_b.shape[1], h_e.shape[1])
    pad = lambda h: jnp.concatenate([h, jnp.repeat(h[:, -1:], width - h.shape[1], axis=1)], axis=1)  # noqa: E731
    base = dataclasses.replace(base, cost_history=pad(h_b))
    explored = dataclasses.replace(explored, cost_history=pad(h_e))
    chosen = jax.tree_util.tree_map(pick, base, explored)
    return chosen, np.asarray(improved)


def solve_explored(
    task: Task,
    params: Params,
    x0s: jax.Array,
    us_init: jax.Array | None,
    base_config: ILQRConfig,
    *,
    count: int,
    key: jax.Array,
    explore_config: ILQRConfig,
    kind: str = "random-prefix",
) -> tuple[ILQRSolution, dict]:
    """One TO batch with exploration: ``solve_batch`` from ``us_init`` (None: naive) with ``base_config``, and
    (``count`` > 0) from ``count`` exploratory warm starts of each with ``explore_config``, of ``kind``
    (``EXPLORE_KINDS``: random prefixes of the base warm start, or the task's families); the best per start.

    Returns:
      (solutions [B], stats: ``to_explored`` (exploratory solves), ``to_explore_improved`` (share of start states
      whose kept solution is an exploration's), ``to_explore_success_rate``).
    """
    if kind not in EXPLORE_KINDS:
        raise ValueError(f"kind must be one of {EXPLORE_KINDS}, got {kind!r}")
    sol = solve_batch(task, x0s, us_init, params=params, config=base_config)
    if count == 0:
        return sol, {}
    dtype = jnp.asarray(x0s).dtype
    if kind == "families":
        us_exp = family_warm_starts(key, task, params, int(jnp.asarray(x0s).shape[0]), count).astype(dtype)
    else:
        if us_init is None:
            us_init = jax.vmap(task.naive_controls, in_axes=(0, None))(jnp.asarray(x0s), params)
        low, high = task.control_bounds(params)
        us_exp = random_prefix_warm_starts(key, jnp.asarray(us_init, dtype), low, high, count)
    explored = solve_batch(
        task, jnp.repeat(jnp.asarray(x0s), count, axis=0), us_exp, params=params, config=explore_config
    )
    chosen, improved = best_of(sol, explored, count)
    stats = {
        "to_explored": int(explored.cost.shape[0]),
        "to_explore_improved": float(improved.mean()),
        "to_explore_success_rate": float(np.mean(np.asarray(explored.success))),
    }
    return chosen, stats


__all__ = ["EXPLORE_KINDS", "best_of", "family_warm_starts", "random_prefix_warm_starts", "solve_explored"]
