"""The local model of a batch of trajectories: dynamics Jacobians, cost gradients, clipped cost Hessians.

Notation (per problem; the batch axis B is LAST in every array here):
  x [n], u [m]; f(x, u) the dynamics, l(x, u) the running cost, l_T(x) the terminal cost.
  fx [T, n, n, B] = df/dx,  fu [T, n, m, B] = df/du        (first order only: Gauss-Newton)
  lx [T, n, B], lu [T, m, B]; lxx [T, n, n, B], luu [T, m, m, B], lux [T, m, n, B]   (exact, by autodiff)
  lTx [n, B], lTxx [n, n, B]
  lxx, luu, lTxx are replaced by their eigenvalue clips at eps (eigclip.py); lux is kept.

Sparsity (a pure speed-up, on by default): control costs usually look at a few coordinates only -- the
navigation cost reads p = x[:2] and u, never velocities or t. With S_x, S_u the coordinates the running cost
depends on (found once per task by ``cost_structure``, probing the cost's gradient and Hessian at random
points in float64), the cost is differentiated as a function of those coordinates alone: |S_x| + |S_u|
forward-mode tangents through one reverse pass instead of n + m, and the other rows of the gradient and
Hessian are exactly zero. A zero row/column of a symmetric matrix is an eigenvector of eigenvalue 0, so
clip_eps(lxx) is the clip of the S_x block with eps on the other diagonal entries: only the small block is
eigen-decomposed. ``dense_leak`` re-checks the pattern with dense derivatives at the returned solution and the
solver re-solves densely if it finds a nonzero entry outside (see ilqr.py).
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
    """The local (Gauss-Newton) model of a batch of trajectories, with the cost terms kept COMPACT.

    fx [T, n, n, B] and fu [T, n, m, B] are dense. The cost terms hold only the used coordinates of
    ``structure`` (lx [T, |S_x|, B], lxx [T, |S_x|, |S_x|, B] already clipped, lux [T, |S_u|, |S_x|, B], ...);
    :meth:`step_terms` / :meth:`terminal_terms` expand them to the full matrices of the module notation, the
    unused diagonal entries at eps. The backward pass expands them inside its scan, so the mostly-zero
    [n, n] matrices are never written to memory.
    """

    fx: jax.Array
    fu: jax.Array
    lx: jax.Array
    lu: jax.Array
    lxx: jax.Array
    luu: jax.Array
    lux: jax.Array
    lTx: jax.Array
    lTxx: jax.Array
    structure: CostStructure = dataclasses.field(metadata=dict(static=True))
    eps: float = dataclasses.field(metadata=dict(static=True))

    @property
    def dims(self) -> tuple[int, int]:
        return self.fu.shape[1], self.fu.shape[2]

    def step_terms(self, lx, lu, lxx, luu, lux):
        """Dense (lx [n], lu [m], lxx [n, n], luu [m, m], lux [m, n]) (+ batch axes) of one step's blocks."""
        n, m = self.dims
        s, like = self.structure, lx[0] if lx.shape[0] else lu[0]
        return (
            _embed_vector(lx, s.x_used, n, 0, like),
            _embed_vector(lu, s.u_used, m, 0, like),
            _embed_matrix(lxx, s.x_used, s.x_used, n, n, 0, like, diag=self.eps),
            _embed_matrix(luu, s.u_used, s.u_used, m, m, 0, like, diag=self.eps),
            _embed_matrix(lux, s.u_used, s.x_used, m, n, 0, like),
        )

    def terminal_terms(self):
        """Dense (lTx [n, B], lTxx [n, n, B])."""
        n, _ = self.dims
        s, like = self.structure, self.fx[0, 0, 0]
        return (
            _embed_vector(self.lTx, s.xT_used, n, 0, like),
            _embed_matrix(self.lTxx, s.xT_used, s.xT_used, n, n, 0, like, diag=self.eps),
        )


@dataclasses.dataclass(frozen=True)
class CostStructure:
    """The coordinates the costs depend on (static, hashable).

    Attributes:
      x_used, u_used: state / control indices the running cost reads.
      xT_used: state indices the terminal cost reads.
    """

    x_used: tuple[int, ...]
    u_used: tuple[int, ...]
    xT_used: tuple[int, ...]

    def used_fraction(self, task: Task) -> float:
        """The share of the n + m state and control coordinates that the running cost reads."""
        return (len(self.x_used) + len(self.u_used)) / (task.state_dim + task.control_dim)

    @classmethod
    def dense(cls, task: Task) -> CostStructure:
        n, m = task.state_dim, task.control_dim
        return cls(tuple(range(n)), tuple(range(m)), tuple(range(n)))


def cost_structure(task: Task, params: Params | None = None, n_probes: int = 64, seed: int = 0) -> CostStructure:
    """The coordinates with a nonzero cost gradient or Hessian row at any probe point (float64, outside jit).

    Probe points: start states of ``task.sample_initial_state``, perturbed by normals of scale 1 and 10 in
    every coordinate, and half as many again perturbed by 0.1, with controls uniform in 1.5 times the control
    bounds. Cached per (task, params object).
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


def _nonzero_rows(*arrays) -> tuple[int, ...]:
    """Indices i with a nonzero entry (NaN counts) in row i of any array [probes, d, ...]."""
    hit = None
    for a in arrays:
        a = np.asarray(a)
        row = np.any((a != 0) | np.isnan(a), axis=tuple(k for k in range(a.ndim) if k != 1))
        hit = row if hit is None else hit | row
    return tuple(int(i) for i in np.nonzero(hit)[0])


@functools.lru_cache(maxsize=64)
def _probe(task: Task, params_ref: _ByIdentity, n_probes: int, seed: int) -> CostStructure:
    with jax.enable_x64(True):
        params = jax.tree_util.tree_map(
            lambda a: jnp.asarray(np.asarray(a), jnp.float64) if np.issubdtype(np.asarray(a).dtype, np.floating) else a,
            params_ref.value,
        )
        derivs = _probe_derivatives(task, params, jax.random.key(seed), n_probes)
        gx, gu, hxx, hux, huu, gT, hT = (np.asarray(a) for a in derivs)
    return CostStructure(
        x_used=_nonzero_rows(gx[..., None], hxx, np.swapaxes(hux, 1, 2)),
        u_used=_nonzero_rows(gu[..., None], huu, hux),
        xT_used=_nonzero_rows(gT[..., None], hT),
    )


@functools.partial(jax.jit, static_argnums=(0, 3))
def _probe_derivatives(task: Task, params: Params, key: jax.Array, n_probes: int):
    """Dense cost gradients and Hessians at the probe points (one compiled call, not op by op)."""
    n = task.state_dim
    k_x, k_noise, k_u = jax.random.split(key, 3)
    x0 = jax.vmap(task.sample_initial_state, in_axes=(0, None))(jax.random.split(k_x, n_probes), params)
    scale = jnp.where(jnp.arange(n_probes) % 2 == 0, 1.0, 10.0)[:, None]
    xs = jnp.asarray(x0, jnp.float64) + scale * jax.random.normal(k_noise, (n_probes, n), jnp.float64)
    # and half as many start states moved by only 0.1: the large moves put a state's parts (the AlienGO
    # planner's CoM and obstacle) so far apart that a sharp cost term (softplus_50 of the obstacle shape)
    # underflows to an exact zero at every probe, and the structure then misses the obstacle's coordinates
    k_near, k_near_noise = jax.random.split(jax.random.fold_in(k_x, 1))
    n_near = max(1, n_probes // 2)
    near = jax.vmap(task.sample_initial_state, in_axes=(0, None))(jax.random.split(k_near, n_near), params)
    near = jnp.asarray(near, jnp.float64) + 0.1 * jax.random.normal(k_near_noise, (n_near, n), jnp.float64)
    xs = jnp.concatenate([xs, near])
    low, high = (jnp.asarray(b, jnp.float64) for b in task.control_bounds(params))
    mid, half = 0.5 * (low + high), 0.75 * (high - low)
    us = jax.random.uniform(k_u, (n_probes, task.control_dim), jnp.float64, mid - half, mid + half)
    us = jnp.concatenate(
        [
            us,
            jax.random.uniform(
                jax.random.fold_in(k_u, 1), (n_near, task.control_dim), jnp.float64, mid - half, mid + half
            ),
        ]
    )
    run = lambda x, u: task.running_cost(x, u, params)  # noqa: E731
    term = lambda x: task.terminal_cost(x, params)  # noqa: E731
    gx, gu = jax.vmap(jax.grad(run, argnums=(0, 1)))(xs, us)
    (hxx, _), (hux, huu) = jax.vmap(jax.hessian(run, argnums=(0, 1)))(xs, us)
    gT = jax.vmap(jax.grad(term))(xs)
    hT = jax.vmap(jax.hessian(term))(xs)
    return gx, gu, hxx, hux, huu, gT, hT


# ---- per-problem kernels (unbatched) --------------------------------------------------------------------


def _sub_derivatives(fn, args: tuple[jax.Array, ...], used: tuple[tuple[int, ...], ...]):
    """Gradient and Hessian of fn(*args) with respect to the ``used`` coordinates of each argument only.

    Returns:
      (grads, hess): grads[a] has shape [|used[a]|]; hess[a][b] has shape [|used[a]|, |used[b]|].
    """

    def substitute(arg, u, part):
        # static scalar slices and one stack (no gather/scatter: those broke the batch-minor layout)
        if tuple(u) == tuple(range(arg.shape[0])):
            return part
        pos = {i: p for p, i in enumerate(u)}
        return jnp.stack([part[pos[i]] if i in pos else arg[i] for i in range(arg.shape[0])])

    def sub(*parts):
        return fn(*[substitute(arg, u, p) for arg, u, p in zip(args, used, parts)])

    argnums = tuple(range(len(args)))
    grad = jax.grad(sub, argnums=argnums)
    parts = tuple(
        arg if tuple(u) == tuple(range(arg.shape[0])) else jnp.stack([arg[i] for i in u]) for arg, u in zip(args, used)
    )
    hess, grads = jax.jacfwd(lambda *p: (grad(*p), grad(*p)), argnums=argnums, has_aux=True)(*parts)
    return grads, hess


def step_derivatives(task: Task, params: Params, x, u, structure: CostStructure):
    """At one step: fx, fu, and the used-coordinate blocks (gx, gu, hxx, huu, hux) of the running cost."""
    fx, fu = jax.jacfwd(task.dynamics, argnums=(0, 1))(x, u, params)
    (gx, gu), ((hxx, _), (hux, huu)) = _sub_derivatives(
        lambda x, u: task.running_cost(x, u, params), (x, u), (structure.x_used, structure.u_used)
    )
    return fx, fu, gx, gu, hxx, huu, hux


def terminal_derivatives(task: Task, params: Params, x, structure: CostStructure):
    """At x_T: the used-coordinate gradient and Hessian blocks of the terminal cost."""
    (g,), ((h,),) = _sub_derivatives(lambda x: task.terminal_cost(x, params), (x,), (structure.xT_used,))
    return g, h


# ---- batch level -----------------------------------------------------------------------------------------


def _embed_vector(g: jax.Array, used: tuple[int, ...], d: int, axis: int, like) -> jax.Array:
    """The length-d vector (at ``axis``) with g's entries at ``used`` and zeros elsewhere."""
    if used == tuple(range(d)):
        return g
    pos = {i: p for p, i in enumerate(used)}
    zero = jnp.zeros_like(like)
    return jnp.stack([jnp.take(g, pos[i], axis=axis) if i in pos else zero for i in range(d)], axis=axis)


def _embed_matrix(h, rows_used, cols_used, n_rows, n_cols, axis, like, diag=None) -> jax.Array:
    """The n_rows x n_cols matrix (axes ``axis``, ``axis+1``) with h on used x used, ``diag`` or 0 elsewhere."""
    if rows_used == tuple(range(n_rows)) and cols_used == tuple(range(n_cols)):
        return h
    pr = {i: p for p, i in enumerate(rows_used)}
    pc = {j: q for q, j in enumerate(cols_used)}
    zero = jnp.zeros_like(like)
    entry = lambda a, b: h[(slice(None),) * axis + (a, b)]  # noqa: E731
    rows = []
    for i in range(n_rows):
        row = []
        for j in range(n_cols):
            if i in pr and j in pc:
                row.append(entry(pr[i], pc[j]))
            else:
                row.append(zero + diag if (diag is not None and i == j) else zero)
        rows.append(jnp.stack(row, axis=axis))
    return jnp.stack(rows, axis=axis)


def _clip(h: jax.Array, eps: float, axis: int) -> jax.Array:
    """clip_eps of the (compact, used x used) block h."""
    k = h.shape[axis]
    if k == 0:
        return h
    if k > eigclip.JACOBI_MAX_DIM:
        return eigclip.clip_eigenvalues_lapack(h, eps, axis)
    grid = {(i, j): h[(slice(None),) * axis + (i, j)] for i in range(k) for j in range(i, k)}
    return eigclip.stack_grid(eigclip.clip_grid(grid, k, eps), k, axis)


def linearize(
    task: Task, params: Params, xs: jax.Array, us: jax.Array, eps: float, structure: CostStructure | None = None
) -> Linearization:
    """The clipped local model along a batch of trajectories xs [T+1, n, B], us [T, m, B].

    Args:
      structure: the coordinates the costs read (``cost_structure``); None differentiates densely.
    """
    s = CostStructure.dense(task) if structure is None else structure
    over_batch = lambda fn: jax.vmap(fn, in_axes=(-1, -1), out_axes=-1)  # noqa: E731
    step = functools.partial(step_derivatives, task, params, structure=s)
    fx, fu, gx, gu, hxx, huu, hux = jax.vmap(over_batch(step))(xs[:-1], us)
    term = functools.partial(terminal_derivatives, task, params, structure=s)
    gT, hT = jax.vmap(term, in_axes=-1, out_axes=-1)(xs[-1])
    return Linearization(
        fx=fx,
        fu=fu,
        lx=gx,
        lu=gu,
        lxx=_clip(hxx, eps, 1),
        luu=_clip(huu, eps, 1),
        lux=hux,
        lTx=gT,
        lTxx=_clip(hT, eps, 0),
        structure=s,
        eps=float(eps),
    )


def dense_leak(
    task: Task, params: Params, xs: jax.Array, us: jax.Array, structure: CostStructure, max_hessians: int = 32
) -> jax.Array:
    """The largest |entry| of the dense cost derivatives outside ``structure`` along a batch of trajectories.

    The gradients are checked on every problem; the Hessians (the expensive part) on the first
    ``max_hessians``. Zero means the sparse derivatives were exact there (NaN entries are ignored).
    """
    n, m = task.state_dim, task.control_dim
    out_x = np.asarray([i not in structure.x_used for i in range(n)])
    out_u = np.asarray([i not in structure.u_used for i in range(m)])
    out_t = np.asarray([i not in structure.xT_used for i in range(n)])
    worst = lambda a, mask: jnp.max(jnp.where(mask & ~jnp.isnan(a), jnp.abs(a), 0.0), initial=0.0)  # noqa: E731
    over = lambda fn: jax.vmap(jax.vmap(fn, in_axes=(-1, -1), out_axes=-1))  # noqa: E731
    run = lambda x, u: task.running_cost(x, u, params)  # noqa: E731
    term = lambda x: task.terminal_cost(x, params)  # noqa: E731
    gx, gu = over(jax.grad(run, argnums=(0, 1)))(xs[:-1], us)
    gT = jax.vmap(jax.grad(term), in_axes=-1, out_axes=-1)(xs[-1])
    leak = jnp.maximum(worst(gx, out_x[None, :, None]), worst(gu, out_u[None, :, None]))
    leak = jnp.maximum(leak, worst(gT, out_t[:, None]))
    xs_h, us_h = xs[..., :max_hessians], us[..., :max_hessians]
    (hxx, _), (hux, huu) = over(jax.hessian(run, argnums=(0, 1)))(xs_h[:-1], us_h)
    hT = jax.vmap(jax.hessian(term), in_axes=-1, out_axes=-1)(xs_h[-1])
    pair = lambda a, b: a[:, None] | b[None, :]  # noqa: E731
    leak = jnp.maximum(leak, worst(hxx, pair(out_x, out_x)[None, :, :, None]))
    leak = jnp.maximum(leak, worst(huu, pair(out_u, out_u)[None, :, :, None]))
    leak = jnp.maximum(leak, worst(hux, pair(out_u, out_x)[None, :, :, None]))
    return jnp.maximum(leak, worst(hT, pair(out_t, out_t)[:, :, None]))
