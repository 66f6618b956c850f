"""Batched iLQR for any cacto task: masked per-problem stopping, value gradients, optional control limits.

Notation (the TO problem of every task, see cacto_envs.functional):
  J(x0, us) = sum_{k<T} l(x_k, u_k) + l_T(x_T),   x_{k+1} = f(x_k, u_k);  xs [T+1, n], us [T, m].
  One iteration: linearize along (xs, us) and clip the cost Hessians (derivatives.py) -> Gauss-Newton backward
  pass (lqr.py) -> line search over all step sizes at once (rollout.py).

Batch layout: inside the solver every array carries the batch axis LAST (xs [T+1, n, B]); the public API is
batch-first. See lqr.py for why.

Per-problem stopping (ILQRConfig): at each iteration a problem that is still running
  * stops (converged) if its gradient is small -- its trajectory is unchanged, so V_x is the fresh one;
  * takes the best line-search candidate if it lowers the cost; if the decrease was small it is marked
    "finishing" and stops (converged) at the next iteration, after one more backward pass has given the value
    gradient AT the returned trajectory;
  * stops (converged: a stall) if no candidate lowers the cost.
The loop runs iterations 0..max_iter; the last one takes no step, it only refreshes V_x of the problems still
running, which end unconverged (they hit the cap). Stopped problems are masked (they no longer change).

Compaction (the speed-up that masking alone cannot give: a masked problem still costs its share of every
vectorized kernel): every ``compact_every`` iterations the Python driver counts the running problems; when
they fit a bucket at most 1/``compact_factor`` of the current one (buckets are 2^k and 1.5 * 2^k), it moves
them to a smaller batch and goes on there. A problem's arithmetic is the same in any bucket, so compaction
changes the speed, not the answer (up to the last-bit rounding of differently vectorized kernels). On the
point mass (batch 1000, mean 50 iterations, cap 177) it cut the wall time 2.8x (11.5 s -> 4.2 s, measured).

Sparsity: the costs are differentiated only with respect to the coordinates they read (derivatives.py); a
dense check at the returned solutions catches a wrong probe, and the batch is then re-solved densely.

Failures: a non-finite start or initial cost marks a problem failed at once; a non-finite candidate is never
accepted; nothing mixes problems except the "any still running" reduction, so one NaN problem fails alone.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from cacto_algo.config import ILQRConfig
from cacto_algo.trajopt import derivatives, lqr, sharding
from cacto_algo.trajopt.rollout import Rollout, line_search, rollout
from cacto_envs.task import Params, Task

_log = logging.getLogger(__name__)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ILQRSolution:
    """The result of an iLQR solve (a pytree; batched solves add a leading batch axis to every field).

    Attributes:
      xs: states [T+1, n] of the returned trajectory.
      us: controls [T, m].
      cost: J(x0, us).
      value_grad: [T+1, n], V_x at every step k = 0..T from the backward pass at the returned solution
        (value_grad[T] is the gradient of the terminal cost).
      iterations: the line-search iterations this problem ran (a stalled last one included): the cap a
        problem needs to stop on its own.
      converged: stopped on its own criterion before the cap.
      success: finite, cost below ``config.cost_bound`` and (if ``config.require_convergence``) converged.
      cost_history: [max_iter + 1], the cost before the first and after each iteration (held once stopped).
    """

    xs: jax.Array
    us: jax.Array
    cost: jax.Array
    value_grad: jax.Array
    iterations: jax.Array
    converged: jax.Array
    success: jax.Array
    cost_history: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LoopState:
    """The solver state of a bucket of problems (batch axis last); the iteration counter ``it`` is shared."""

    xs: jax.Array  # [T+1, n, B]
    us: jax.Array  # [T, m, B]
    cost: jax.Array  # [B]
    value_grad: jax.Array  # [T+1, n, B], V_x at (xs, us) once the problem has stopped
    done: jax.Array  # [B] stopped (converged, failed or capped)
    converged: jax.Array  # [B]
    finishing: jax.Array  # [B] stepped with a small decrease: stop after the next backward pass
    failed: jax.Array  # [B] non-finite start
    iterations: jax.Array  # [B] int32
    history: jax.Array  # [rows, B], rows = _history_rows(max_iter) >= max_iter + 1 (the rest stays NaN)
    it: jax.Array  # scalar int32, the next iteration's index
    max_iter: jax.Array  # scalar int32, the cap (traced: budgets that share a history size share a compilation)


def _bounds(task: Task, params: Params, config: ILQRConfig, dtype):
    if not config.control_limited:
        return None
    low, high = task.control_bounds(params)
    return jnp.asarray(low, dtype), jnp.asarray(high, dtype)


def _mask(mask: jax.Array, new: jax.Array, old: jax.Array) -> jax.Array:
    """Per-problem select on arrays whose LAST axis is the batch."""
    return jnp.where(mask.reshape((1,) * (new.ndim - 1) + (-1,)), new, old)


#: The iteration caps share a compilation within each of these history sizes (cap + 1 <= rows): the naive and
#: the actor budget of a task (e.g. 177 and 42 iterations) compile once, not twice.
_HISTORY_ROWS = (256, 1024, 4096)


def _history_rows(max_iter: int) -> int:
    """The rows of the compiled cost history for a cap of ``max_iter`` iterations (>= max_iter + 1)."""
    need = max_iter + 1
    return next((r for r in _HISTORY_ROWS if r >= need), -(-need // _HISTORY_ROWS[-1]) * _HISTORY_ROWS[-1])


@functools.partial(jax.jit, static_argnames=("task", "config"))
def _init(
    task: Task, config: ILQRConfig, params: Params, x0s: jax.Array, us0: jax.Array, max_iter: jax.Array
) -> LoopState:
    """The state before iteration 0 (batch-last inputs x0s [n, B], us0 [T, m, B]); ``config.max_iter + 1`` is
    the history's rows (``_kernel_config``), ``max_iter`` the real cap."""
    bounds = _bounds(task, params, config, x0s.dtype)
    if bounds is not None:
        us0 = jnp.clip(us0, bounds[0][None, :, None], bounds[1][None, :, None])
    r = rollout(task, params, x0s, us0)
    failed = ~(jnp.isfinite(r.cost) & jnp.all(jnp.isfinite(r.xs), axis=(0, 1)))
    n_b = x0s.shape[-1]
    false = jnp.zeros((n_b,), bool)
    return LoopState(
        xs=r.xs,
        us=r.us,
        cost=r.cost,
        value_grad=jnp.full(r.xs.shape, jnp.nan, x0s.dtype),
        done=failed,
        converged=false,
        finishing=false,
        failed=failed,
        iterations=jnp.zeros((n_b,), jnp.int32),
        history=jnp.full((config.max_iter + 1, n_b), jnp.nan, x0s.dtype).at[0].set(r.cost),
        it=jnp.zeros((), jnp.int32),
        max_iter=jnp.asarray(max_iter, jnp.int32),
    )


def _iteration(task: Task, config: ILQRConfig, structure, params: Params, s: LoopState) -> LoopState:
    """One masked iteration of the whole bucket (see the module docstring)."""
    lin = derivatives.linearize(task, params, s.xs, s.us, config.hessian_eps, structure)
    bounds = _bounds(task, params, config, s.xs.dtype)
    bw = lqr.backward_pass(lin, s.us, config.hessian_eps, bounds, config.box_qp_iters, config.unroll)
    cand = line_search(task, params, Rollout(s.xs, s.us, s.cost), bw.K, bw.k, config.step_sizes, bounds, config.unroll)

    running = ~s.done
    grad_small = jnp.max(jnp.abs(bw.grad), axis=(0, 1)) <= config.grad_tol
    tries = running & ~s.finishing & ~grad_small & (s.it < s.max_iter)
    improved = cand.cost < s.cost
    take = tries & improved
    small = (s.cost - cand.cost) <= config.cost_rtol * jnp.maximum(1.0, jnp.abs(s.cost))
    converged_now = running & (s.finishing | grad_small | (tries & ~improved))
    stop = converged_now | (running & ~tries)  # the last iteration stops everyone still running
    cost = jnp.where(take, cand.cost, s.cost)
    row = jnp.minimum(s.it + 1, s.max_iter)  # the last iteration (it = max_iter) takes no step: nothing to write
    old_row = jax.lax.dynamic_index_in_dim(s.history, row, 0, keepdims=False)
    history = jax.lax.dynamic_update_index_in_dim(s.history, jnp.where(s.it < s.max_iter, cost, old_row), row, 0)
    return LoopState(
        xs=_mask(take, cand.xs, s.xs),
        us=_mask(take, cand.us, s.us),
        cost=cost,
        value_grad=_mask(running, bw.V_x, s.value_grad),  # at (xs, us) before this iteration's step
        done=s.done | stop,
        converged=s.converged | converged_now,
        finishing=s.finishing | (take & small),
        failed=s.failed,
        iterations=s.iterations + tries.astype(jnp.int32),
        history=history,
        it=s.it + 1,
        max_iter=s.max_iter,
    )


#: The sparse path pays only when the costs skip enough coordinates: above this share of the n + m coordinates
#: used, the dense derivatives are taken. Measured on CactoAlienGoPlanner-v0 (its cost reads 21 of 23),
#: 512 problems x 40 iterations: sparse 207 s to compile and 6.3 s to run, dense 86 s and 4.1 s. Every other
#: built-in task reads 50-80% and stays sparse.
SPARSE_MAX_USED = 0.85


@functools.partial(jax.jit, static_argnames=("task", "config", "structure"), donate_argnames=("state",))
def _run(task: Task, config: ILQRConfig, structure, params: Params, state: LoopState, it_stop: jax.Array) -> LoopState:
    """Iterate the bucket until every problem stopped, or iteration ``it_stop`` (traced: no recompile)."""

    def cond(s: LoopState):
        return (s.it < it_stop) & (s.it <= s.max_iter) & jnp.any(~s.done)

    return jax.lax.while_loop(cond, functools.partial(_iteration, task, config, structure, params), state)


# ---- the driver: compaction, sharding, the public API ------------------------------------------------------


def _bucket(n_active: int, n_devices: int, min_bucket: int) -> int:
    """The bucket for n_active running problems: the smallest size 2^k or 1.5 * 2^k (per device, at least
    ``min_bucket`` in all) that holds them. Few distinct sizes, so each is compiled once."""
    per_device = max(1, -(-n_active // n_devices), -(-min_bucket // n_devices))
    size = 1 << (per_device - 1).bit_length()  # the power of two >= per_device
    if size >= 4 and 3 * size // 4 >= per_device:
        size = 3 * size // 4
    return n_devices * size


def _to_host(state: LoopState) -> dict:
    return {f.name: np.asarray(getattr(state, f.name)) for f in dataclasses.fields(LoopState)}


def _from_host(fields: dict, place) -> LoopState:
    return LoopState(**{name: place(jnp.asarray(value)) for name, value in fields.items()})


def _take(fields: dict, cols: np.ndarray) -> dict:
    """The problems ``cols`` (batch-last columns) of a host state; shared scalars are kept."""
    return {k: (v if v.ndim == 0 else v[..., cols]) for k, v in fields.items()}


def _kernel_config(config: ILQRConfig) -> ILQRConfig:
    """``config`` with the fields the compiled loop never reads set to fixed values, so that configs
    differing only in those (the success rule, the compaction schedule) share one compilation; ``max_iter`` becomes
    the history's rows - 1 (the real cap is traced, ``LoopState.max_iter``)."""
    return dataclasses.replace(
        config,
        max_iter=_history_rows(config.max_iter) - 1,
        cost_bound=float("inf"),
        require_convergence=True,
        compact=True,
        compact_every=1,
        compact_factor=1.5,
        min_bucket=1,
    )


def _solve_last(task, config, structure, params, x0s, us0, place) -> dict:
    """Run the batch-last problems to the end; returns the final state of every problem, on the host."""
    kernel = _kernel_config(config)
    state = _init(task, kernel, params, x0s, us0, jnp.asarray(config.max_iter, jnp.int32))
    n_b = x0s.shape[-1]
    slots = np.arange(n_b)  # slot -> problem index (-1: padding)
    final = None  # host arrays of every problem, filled as problems leave their bucket
    n_dev = sharding.device_count()
    check = config.compact_every if config.compact else config.max_iter + 1
    start = time.perf_counter()
    while True:
        it = int(state.it)
        state = _run(task, kernel, structure, params, state, jnp.asarray(min(it + check, config.max_iter + 1)))
        done = np.asarray(state.done)
        n_active = int(np.sum(~done))
        it = int(state.it)
        _log.debug("it %d: %d of %d running, %.3f s", it, n_active, slots.size, time.perf_counter() - start)
        if n_active == 0 or it > config.max_iter:
            break
        new_size = _bucket(n_active, n_dev, config.min_bucket)
        if not config.compact or new_size * config.compact_factor > slots.size:
            continue
        host = _to_host(state)
        final = _store(final, host, slots)
        active = np.nonzero(~done)[0]
        cols = np.concatenate([active, np.full(new_size - active.size, np.nonzero(done)[0][0])])
        sub = _take(host, cols)
        sub["done"][active.size :] = True  # padding slots: copies of a stopped problem, masked
        slots = np.concatenate([slots[active], np.full(new_size - active.size, -1)])
        state = _from_host(sub, place)
    return _store(final, _to_host(state), slots)


def _store(final: dict | None, host: dict, slots: np.ndarray) -> dict:
    """Write the problems of a bucket (slots -> problem index) into the all-problem host arrays."""
    real = slots >= 0
    if final is None:
        n = int(slots.max()) + 1
        final = {k: (v.copy() if v.ndim == 0 else np.zeros(v.shape[:-1] + (n,), v.dtype)) for k, v in host.items()}
    for k, v in host.items():
        if v.ndim == 0:
            final[k] = v
        else:
            final[k][..., slots[real]] = v[..., real]
    return final


def _concrete_params(task: Task, params: Params) -> Params:
    """Params usable for the structure probe (the defaults when the given ones are tracers)."""
    if any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(params)):
        return task.default_params()
    return params


def solve_batch(
    task: Task,
    x0s: jax.Array,
    us_init: jax.Array | None = None,
    params: Params | None = None,
    config: ILQRConfig | None = None,
) -> ILQRSolution:
    """Solve a batch of TO problems of one task with iLQR (they iterate together, each stops on its own).

    Args:
      task: any cacto task.
      x0s: start states [B, n]; their dtype is the working precision (float32, or float64 under x64).
      us_init: warm starts [B, T, m] in physical units; None is the naive warm start (``task.naive_controls``,
        zero controls unless the task says otherwise).
      params: the task params shared by the batch; None means ``task.default_params()``.
      config: solver settings; None means ``ILQRConfig.for_task(task.id)`` (the calibrated budget).

    Returns:
      An ILQRSolution with a leading batch axis B (host-backed jax arrays). With several local devices the
      batch is sharded over all of them (padded to a multiple of the device count; the padding is dropped).
      A batch of 2 to ``config.min_bucket`` - 1 problems is padded to ``min_bucket`` with copies of its last
      problem (dropped too), so that every small batch runs one compiled program; a copy iterates exactly as its
      original, so the shared iteration count is that of the unpadded batch and every real problem's result too
      (up to the last-bit rounding of differently vectorized kernels). A single problem is solved alone: padded
      to 16 it ran 2x (point mass) to 4x (step planner) slower once compiled, which a solve per control step
      (receding horizon) would pay every time.
    """
    params = task.default_params() if params is None else params
    config = ILQRConfig.for_task(task.id) if config is None else config
    x0s = jnp.asarray(x0s)
    if not jnp.issubdtype(x0s.dtype, jnp.floating):
        x0s = x0s.astype(jnp.float32)
    if x0s.ndim != 2 or x0s.shape[1] != task.state_dim:
        raise ValueError(f"x0s must have shape [B, {task.state_dim}], got {x0s.shape}")
    dtype, n_batch = x0s.dtype, x0s.shape[0]
    shape_u = (n_batch, task.horizon, task.control_dim)
    if us_init is None:
        us_init = jax.vmap(lambda x0: task.naive_controls(x0, params))(x0s)
    us_init = jnp.asarray(us_init, dtype)
    if us_init.shape != shape_u:
        raise ValueError(f"us_init must have shape {list(shape_u)}, got {list(us_init.shape)}")
    params = jax.tree_util.tree_map(
        lambda a: jnp.asarray(a, dtype) if jnp.issubdtype(jnp.result_type(a), jnp.floating) else a, params
    )
    structure = None
    if config.exploit_sparsity:
        structure = derivatives.cost_structure(task, _concrete_params(task, params))
        if structure.used_fraction(task) > SPARSE_MAX_USED:
            structure = None
    if 1 < n_batch < config.min_bucket:  # one compiled program for every small batch (the copies are dropped below)
        pad = config.min_bucket - n_batch
        x0s = jnp.concatenate([x0s, jnp.repeat(x0s[-1:], pad, axis=0)])
        us_init = jnp.concatenate([us_init, jnp.repeat(us_init[-1:], pad, axis=0)])
    x_last, u_last, place = sharding.to_batch_last(x0s, us_init)
    host = _solve_last(task, config, structure, params, x_last, u_last, place)
    if structure is not None:
        leak = _leak(task, structure, params, host["xs"], host["us"], place)
        if leak > 0:
            warnings.warn(
                f"{task.id}: the costs depend on coordinates the sparsity probe missed (entry {leak:.3g}); "
                "re-solving with dense derivatives",
                RuntimeWarning,
                stacklevel=2,
            )
            host = _solve_last(task, config, None, params, x_last, u_last, place)
    return _solution(host, config, n_batch)


#: The dense check of the sparsity probe runs on chunks of this many problems (per device): one compiled program
#: per task whatever the batch size (on the point mass each batch size compiled for ~5 s, measured).
LEAK_CHUNK = 32


def _leak(task, structure, params, xs: np.ndarray, us: np.ndarray, place) -> float:
    """``derivatives.dense_leak`` of the host trajectories xs [T+1, n, B], us [T, m, B] (every problem's
    gradients and Hessians), in chunks of LEAK_CHUNK problems per device, the last one padded with copies."""
    n_b, chunk = xs.shape[-1], LEAK_CHUNK * sharding.device_count()
    worst = jnp.zeros(())
    for start in range(0, n_b, chunk):  # dispatched asynchronously: one sync with the host, at the end
        cols = np.minimum(np.arange(start, start + chunk), n_b - 1)
        part = place(jnp.asarray(xs[..., cols])), place(jnp.asarray(us[..., cols]))
        worst = jnp.maximum(worst, _dense_leak(task, structure, params, *part))
    return float(worst)


@functools.partial(jax.jit, static_argnames=("task", "structure"))
def _dense_leak(task, structure, params, xs, us):
    return derivatives.dense_leak(task, params, xs, us, structure, max_hessians=xs.shape[-1])


def _solution(host: dict, config: ILQRConfig, n_batch: int) -> ILQRSolution:
    """The batch-first ILQRSolution of the final host state (padding dropped)."""
    first = lambda a: np.moveaxis(a, -1, 0)[:n_batch]  # noqa: E731
    xs, us, cost, vx = first(host["xs"]), first(host["us"]), host["cost"][:n_batch], first(host["value_grad"])
    history = first(host["history"])[:, : config.max_iter + 1]
    # rows after the bucket stopped were never written: hold the final cost there
    hold = np.isnan(history) & (np.arange(history.shape[1])[None, :] > 0)
    history = np.where(hold, cost[:, None], history)
    failed = host["failed"][:n_batch]
    converged = host["converged"][:n_batch] & ~failed
    finite = np.isfinite(cost) & np.all(np.isfinite(xs), axis=(1, 2)) & np.all(np.isfinite(vx), axis=(1, 2))
    success = finite & (cost < config.cost_bound)
    if config.require_convergence:
        success = success & converged
    return ILQRSolution(
        xs=jnp.asarray(xs),
        us=jnp.asarray(us),
        cost=jnp.asarray(cost),
        value_grad=jnp.asarray(vx),
        iterations=jnp.asarray(host["iterations"][:n_batch]),
        converged=jnp.asarray(converged),
        success=jnp.asarray(success),
        cost_history=jnp.asarray(history),
    )


def solve(
    task: Task,
    x0: jax.Array,
    us_init: jax.Array | None = None,
    params: Params | None = None,
    config: ILQRConfig | None = None,
) -> ILQRSolution:
    """Solve one TO problem with iLQR: ``solve_batch`` on a batch of one (see there)."""
    x0 = jnp.asarray(x0)
    us = None if us_init is None else jnp.asarray(us_init)[None]
    sol = solve_batch(task, x0[None], us, params, config)
    return jax.tree_util.tree_map(lambda a: a[0], sol)


__all__ = ["ILQRSolution", "LoopState", "solve", "solve_batch"]
