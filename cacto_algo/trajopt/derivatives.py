"""The local model of a batch of trajectories: dynamics Jacobians, cost gradients, clipped cost Hessians.

Notation (per problem; the batch axis B is LAST in every array here):
  x [n], u [m], z = (x, u) [n+m]; f(x, u) the dynamics, l(x, u) the running cost, l_T(x) the terminal cost.
  fx [T, n, n, B] = df/dx,  fu [T, n, m, B] = df/du        (first order only: Gauss-Newton)
  lx [T, n, B], lu [T, m, B]; lxx [T, n, n, B], luu [T, m, m, B], lux [T, m, n, B]   (exact, by autodiff)
  lTx [n, B], lTxx [n, n, B]
  lxx, luu, lTxx are replaced by their eigenvalue clips at eps (eigclip.py); lux is kept.

Sparsity (a pure speed-up): the Hessian of a control cost is usually zero outside a few rows -- the
navigation cost looks at p = x[:2] and u, never at velocities or t. Let A be the set of z-indices whose row
of the Hessian H = d2l/dz2 can be nonzero (found once per task by ``hessian_structure``, probing H at random
points in float64). Then only the columns H[:, A] are computed (|A| forward-mode tangents through the reverse
gradient instead of n+m), and, because a zero row/column of a symmetric matrix is an eigenvector of eigenvalue
0, clip_eps(H) is clip_eps(H[A, A]) on the block and eps on the other diagonal entries: only the block is
eigen-decomposed. The computed columns also give the entries H[not A, A]; if any is nonzero the pattern was
wrong, ``structure_ok`` comes back False and the solver re-solves with the dense path (``structure=None``).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from cacto_algo.trajopt import eigclip
from cacto_envs.task import Params, Task


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Linearization:
    """The local (Gauss-Newton) model of a batch of trajectories; shapes in the module notation."""

    fx: jax.Array
    fu: jax.Array
    lx: jax.Array
    lu: jax.Array
    lxx: jax.Array
    luu: jax.Array
    lux: jax.Array
    lTx: jax.Array
    lTxx: jax.Array


@dataclasses.dataclass(frozen=True)
class HessianStructure:
    """Where the cost Hessians can be nonzero (static, hashable).

    Attributes:
      z_active: indices into z = (x, u) whose row of d2l/dz2 may be nonzero (running cost).
      xT_active: indices into x whose row of d2l_T/dx2 may be nonzero (terminal cost).
    """

    z_active: tuple[int, ...]
    xT_active: tuple[int, ...]

    @classmethod
    def dense(cls, task: Task) -> "HessianStructure":
        n, m = task.state_dim, task.control_dim
        return cls(z_active=tuple(range(n + m)), xT_active=tuple(range(n)))


def hessian_structure(task: Task, params: Params | None = None, n_probes: int = 16, seed: int = 0) -> HessianStructure:
    """Probe the cost Hessians at random points (float64, outside jit) and return where they are nonzero.

    Probe points: start states of ``task.sample_initial_state`` with every component perturbed by a standard
    normal, controls uniform in the control bounds. The result is cached per (task, params object).
    """
    params = task.default_params() if params is None else params
    return _probe(task, _ByIdentity(params), n_probes, seed)


class _ByIdentity:
    """Hashable-by-identity wrapper for a params pytree (for the probe cache)."""

    def __init__(self, value):
        self.value = value

    def __hash__(self):
        return id(self.value)

    def __eq__(self, other):
        return isinstance(other, _ByIdentity) and other.value is self.value


@functools.lru_cache(maxsize=64)
def _probe(task: Task, params_ref: _ByIdentity, n_probes: int, seed: int) -> HessianStructure:
    n, m = task.state_dim, task.control_dim
    with jax.enable_x64(True):
        params = jax.tree_util.tree_map(
            lambda a: jnp.asarray(np.asarray(a), jnp.float64) if np.issubdtype(np.asarray(a).dtype, np.floating) else a,
            params_ref.value,
        )
        k_x, k_noise, k_u = jax.random.split(jax.random.key(seed), 3)
        x0 = jax.vmap(task.sample_initial_state, in_axes=(0, None))(jax.random.split(k_x, n_probes), params)
        xs = jnp.asarray(x0, jnp.float64) + jax.random.normal(k_noise, (n_probes, n), jnp.float64)
        low, high = task.control_bounds(params)
        us = jax.random.uniform(k_u, (n_probes, m), jnp.float64, jnp.asarray(low), jnp.asarray(high))
        run = lambda z: task.running_cost(z[:n], z[n:], params)  # noqa: E731
        term = lambda x: task.terminal_cost(x, params)  # noqa: E731
        h_run = jax.vmap(jax.hessian(run))(jnp.concatenate([xs, us], axis=1))
        h_term = jax.vmap(jax.hessian(term))(xs)
    used = lambda h: tuple(int(i) for i in np.nonzero(np.any(np.asarray(h) != 0, axis=(0, 1)))[0])  # noqa: E731
    return HessianStructure(z_active=used(h_run), xT_active=used(h_term))


# ---- per-problem kernels (unbatched) --------------------------------------------------------------------


def _grad_and_columns(fn, z: jax.Array, active: tuple[int, ...]):
    """(grad [d], H[:, active] [d, a]) of a scalar fn at z: |active| tangents through one reverse pass."""
    grad = jax.grad(fn)
    if not active:
        return grad(z), jnp.zeros((z.shape[0], 0), z.dtype)
    pos = {i: p for p, i in enumerate(active)}

    def grad_at(za):
        full = jnp.stack([za[pos[i]] if i in pos else z[i] for i in range(z.shape[0])])
        g = grad(full)
        return g, g

    cols, g = jax.jacfwd(grad_at, has_aux=True)(z[jnp.asarray(active)])
    return g, cols


def step_derivatives(task: Task, params: Params, x, u, z_active: tuple[int, ...]):
    """At one step: fx [n,n], fu [n,m], the cost gradient g [n+m] and Hessian columns H[:, A] [n+m, |A|]."""
    n = task.state_dim
    fx, fu = jax.jacfwd(task.dynamics, argnums=(0, 1))(x, u, params)
    g, cols = _grad_and_columns(lambda z: task.running_cost(z[:n], z[n:], params), jnp.concatenate([x, u]), z_active)
    return fx, fu, g, cols


def terminal_derivatives(task: Task, params: Params, x, x_active: tuple[int, ...]):
    """At x_T: the terminal-cost gradient [n] and Hessian columns [n, |A_T|]."""
    return _grad_and_columns(lambda y: task.terminal_cost(y, params), x, x_active)


# ---- batch level -----------------------------------------------------------------------------------------


def _block(cols: jax.Array, active: tuple[int, ...], rows: range, columns: range, axis: int, like) -> jax.Array:
    """The block H[rows, columns] from the columns H[:, active] (zero outside active x active).

    ``cols`` has its matrix axes (row, active column) at ``axis``, ``axis + 1``; the result likewise.
    """
    pos = {i: p for p, i in enumerate(active)}
    zero = jnp.zeros_like(like)
    out = [
        jnp.stack(
            [cols[(slice(None),) * axis + (i, pos[j])] if i in pos and j in pos else zero for j in columns],
            axis=axis,
        )
        for i in rows
    ]
    return jnp.stack(out, axis=axis)


def _clipped(cols: jax.Array, active: tuple[int, ...], offset: int, d: int, eps: float, axis: int, like):
    """clip_eps of the d x d diagonal block starting at ``offset`` of the Hessian, as an array."""
    block = tuple(i - offset for i in active if offset <= i < offset + d)
    zero = jnp.zeros_like(like)
    grid = {(i, j): (zero + eps if i == j else zero) for i in range(d) for j in range(d)}
    if block:
        pos = {i: p for p, i in enumerate(active)}
        sub = {
            (p, q): cols[(slice(None),) * axis + (block[p] + offset, pos[block[q] + offset])]
            for p in range(len(block))
            for q in range(p, len(block))
        }
        clipped = eigclip.clip_grid(sub, len(block), eps)
        for p, i in enumerate(block):
            for q, j in enumerate(block):
                grid[(i, j)] = clipped[(p, q)]
    return eigclip.stack_grid(grid, d, axis)


def _outside_ok(cols: jax.Array, active: tuple[int, ...], d: int, axis: int) -> jax.Array:
    """True when every computed entry H[i, A] with i outside A is zero (NaNs ignored)."""
    outside = [i for i in range(d) if i not in active]
    if not outside or not active:
        return jnp.asarray(True)
    rows = jnp.take(cols, jnp.asarray(outside), axis=axis)
    return ~jnp.any(jnp.abs(rows) > 0.0)


def linearize(
    task: Task, params: Params, xs: jax.Array, us: jax.Array, eps: float, structure: HessianStructure | None = None
) -> tuple[Linearization, jax.Array]:
    """The clipped local model along a batch of trajectories xs [T+1, n, B], us [T, m, B].

    Args:
      structure: the Hessian sparsity pattern (``hessian_structure``); None computes dense Hessians.

    Returns:
      (lin, structure_ok): ``structure_ok`` is a scalar, False if the pattern missed a nonzero entry
      (then ``lin`` is unreliable and the caller must redo the work with ``structure=None``).
    """
    n, m = task.state_dim, task.control_dim
    structure = HessianStructure.dense(task) if structure is None else structure
    za, xa = structure.z_active, structure.xT_active
    over_batch = lambda fn, *b: jax.vmap(fn, in_axes=tuple(-1 if i else None for i in b), out_axes=-1)  # noqa: E731
    step = functools.partial(step_derivatives, task, params, z_active=za)
    step = jax.vmap(over_batch(step, True, True), in_axes=(0, 0))
    fx, fu, g, cols = step(xs[:-1], us)  # cols [T, n+m, |A|, B]
    term = functools.partial(terminal_derivatives, task, params, x_active=xa)
    gT, colsT = over_batch(term, True)(xs[-1])  # colsT [n, |A_T|, B]
    like, likeT = g[:, 0], gT[0]
    lin = Linearization(
        fx=fx,
        fu=fu,
        lx=g[:, :n],
        lu=g[:, n:],
        lxx=_clipped(cols, za, 0, n, eps, 1, like),
        luu=_clipped(cols, za, n, m, eps, 1, like),
        lux=_block(cols, za, range(n, n + m), range(n), 1, like),
        lTx=gT,
        lTxx=_clipped(colsT, xa, 0, n, eps, 0, likeT),
    )
    ok = _outside_ok(cols, za, n + m, axis=1) & _outside_ok(colsT, xa, n, axis=0)
    return lin, ok
