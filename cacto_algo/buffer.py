"""The replay buffer: device arrays in a ring, uniform sampling; and the TD(n) targets it stores.

A sample is one state x_k of a kept TO solution (k = 0..T) with its targets (docs/algorithm.md, "The loop", step 2):
  cost_to_go  Vbar_k = sum_{j=k}^{min(k+n, T)-1} l(x_j, u_j)  (+ l_T(x_T) when the window reaches T),
  x_boot      x_{k+n}, the bootstrap state (x_T, unused, when the window reaches T),
  done        the window reached T: the TD target is Vbar_k alone,
  value_grad  V_x at x_k from the iLQR backward pass at the solution (the Sobolev target),
  terminal    k = T: the state at the horizon end (no control is chosen there: the actor skips it).
  action      (imitation runs only; else None) the solution's control u_k as a Gymnasium action in [-1, 1]^m
              (``functional.control_to_action``), zeros at k = T: the target of the actor's imitation term.
The TD target is y = Vbar + (1 - done) V_target(x_boot).

Everything is jitted with static shapes: a TO batch of B problems always inserts B (T + 1) rows, of which the
rows of unsuccessful solves are dropped by a mask (scatter with mode="drop"), so one compilation serves every
iteration whatever the number of failures.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from cacto_envs import functional
from cacto_envs.task import Params, Task


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Batch:
    """Samples of the buffer (each field has a leading sample axis)."""

    x: jax.Array  # [S, n]
    cost_to_go: jax.Array  # [S]
    x_boot: jax.Array  # [S, n]
    done: jax.Array  # [S] bool
    value_grad: jax.Array  # [S, n]
    terminal: jax.Array  # [S] bool
    action: jax.Array | None = None  # [S, m], or None (a buffer without the imitation targets)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ReplayBuffer:
    """A ring of ``capacity`` samples. ``ptr``: the next row to write; ``size``: rows filled (<= capacity)."""

    data: Batch
    ptr: jax.Array  # int32 scalar
    size: jax.Array  # int32 scalar

    @property
    def capacity(self) -> int:
        return int(self.data.cost_to_go.shape[0])


def empty_buffer(capacity: int, state_dim: int, dtype=jnp.float32, action_dim: int | None = None) -> ReplayBuffer:
    """An empty ring; ``action_dim`` (the task's control_dim) adds the imitation targets ``Batch.action``."""
    z = lambda *s: jnp.zeros((capacity, *s), dtype)  # noqa: E731
    data = Batch(
        x=z(state_dim),
        cost_to_go=z(),
        x_boot=z(state_dim),
        done=jnp.zeros((capacity,), bool),
        value_grad=z(state_dim),
        terminal=jnp.zeros((capacity,), bool),
        action=None if action_dim is None else z(action_dim),
    )
    return ReplayBuffer(data=data, ptr=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))


def td_targets(task: Task, params: Params, xs: jax.Array, us: jax.Array, value_grad: jax.Array, n: int) -> Batch:
    """The TD(n) samples of ONE trajectory (xs [T+1, n_x], us [T, m], value_grad [T+1, n_x]): T + 1 rows.

    See the module docstring for the definitions.
    """
    horizon = us.shape[0]
    running = jax.vmap(task.running_cost, in_axes=(0, 0, None))(xs[:-1], us, params)
    costs = jnp.concatenate([running, task.terminal_cost(xs[-1], params)[None]])  # [T+1], l_T at index T
    prefix = jnp.concatenate([jnp.zeros((1,), costs.dtype), jnp.cumsum(costs)])  # prefix[k] = sum_{j<k} costs_j
    k = jnp.arange(horizon + 1)
    end = k + n
    done = end >= horizon
    # window reaching T: all of costs[k:] (terminal included); else costs[k:k+n] (running costs only)
    cost_to_go = jnp.where(done, prefix[-1] - prefix[k], prefix[jnp.minimum(end, horizon)] - prefix[k])
    x_boot = xs[jnp.minimum(end, horizon)]
    return Batch(x=xs, cost_to_go=cost_to_go, x_boot=x_boot, done=done, value_grad=value_grad, terminal=k == horizon)


def solution_actions(task: Task, params: Params, us: jax.Array) -> jax.Array:
    """The imitation targets of ONE trajectory (us [T, m]): its controls as actions clipped to [-1, 1] (the actor's
    range; the soft control walls let TO step slightly past the bounds), then a zero row: [T + 1, m]."""
    actions = jnp.clip(jax.vmap(lambda u: functional.control_to_action(task, params, u))(us), -1.0, 1.0)
    return jnp.concatenate([actions, jnp.zeros_like(actions[:1])])


@functools.partial(jax.jit, static_argnames=("task", "n"), donate_argnames=("buffer",))
def add_solutions(
    buffer: ReplayBuffer,
    task: Task,
    params: Params,
    xs: jax.Array,
    us: jax.Array,
    value_grad: jax.Array,
    keep: jax.Array,
    n: int,
) -> ReplayBuffer:
    """Insert the TD(n) samples of the kept solutions (keep [B] bool) of a TO batch (xs [B, T+1, n_x], ...).

    Rows go to the ring in order; if one insertion holds more rows than the capacity, only its last ``capacity``
    kept rows are written.
    """
    rows = jax.vmap(td_targets, in_axes=(None, None, 0, 0, 0, None))(task, params, xs, us, value_grad, n)
    if buffer.data.action is not None:
        actions = jax.vmap(solution_actions, in_axes=(None, None, 0))(task, params, us)
        rows = dataclasses.replace(rows, action=actions)
    rows = jax.tree_util.tree_map(lambda a: a.reshape((-1, *a.shape[2:])), rows)
    per = xs.shape[1]
    valid = jnp.repeat(keep, per)
    capacity = buffer.capacity
    rank = jnp.cumsum(valid) - 1  # position among the kept rows
    count = jnp.sum(valid).astype(jnp.int32)
    write = valid & (rank >= count - capacity)
    index = jnp.where(write, (buffer.ptr + rank) % capacity, capacity)  # capacity: out of range -> dropped
    data = jax.tree_util.tree_map(
        lambda old, new: old.at[index].set(new.astype(old.dtype), mode="drop"), buffer.data, rows
    )
    written = jnp.minimum(count, capacity)
    return ReplayBuffer(
        data=data,
        ptr=(buffer.ptr + count) % capacity,
        size=jnp.minimum(buffer.size + written, capacity).astype(jnp.int32),
    )


def sample(buffer: ReplayBuffer, key: jax.Array, batch_size: int) -> Batch:
    """``batch_size`` rows drawn uniformly (with replacement) from the filled part of the ring."""
    index = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buffer.size, 1))
    return jax.tree_util.tree_map(lambda a: a[index], buffer.data)


__all__ = ["Batch", "ReplayBuffer", "empty_buffer", "td_targets", "solution_actions", "add_solutions", "sample"]
