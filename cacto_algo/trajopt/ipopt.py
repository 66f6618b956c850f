"""The IPOPT reference trajectory optimiser: multiple shooting through the CasADi view of a task.

Notation (as in cacto_envs.task): n = state_dim, m = control_dim, T = horizon; x0 [n];
decision variables X [T+1, n] (states) and U [T, m] (controls); f, l, l_T the task's dynamics, running and
terminal cost (generated from its JAX hooks by cacto_envs.adapters.casadi, so nothing is written twice).

  minimise_{X, U}   J = sum_{k=0}^{T-1} l(X_k, U_k) + l_T(X_T)
  subject to        X_0 = x0,   X_{k+1} = f(X_k, U_k)   (k = 0 .. T-1)
                    low <= U_k <= high                   (only with hard_bounds=True: task.control_bounds)

IPOPT (exact Hessian, MUMPS) finds a LOCAL minimum: which one depends on the warm start, as in the papers.
The NLP -- its SX graph, derivatives and IPOPT instance -- is built once per (task, params, hard_bounds,
solver options) and memoised, with x0 an NLP parameter, so a benchmark solving many start states pays the
build once. The memo only saves time: results never depend on it.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import Any

import casadi
import jax
import jax.numpy as jnp
import numpy as np

from cacto_envs import functional
from cacto_envs.adapters.casadi import casadi_functions
from cacto_envs.task import Params, Task


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class IpoptSolution:
    """What one IPOPT solve returns (a pytree; ``status`` is static).

    Attributes:
      xs: states [T+1, n] (xs[0] = x0 up to IPOPT's constraint tolerance).
      us: controls [T, m] (physical units).
      cost: the objective J at the solution.
      success: IPOPT's verdict (solved, or solved to an acceptable level).
      iterations: IPOPT iterations.
      status: IPOPT's return status, e.g. ``"Solve_Succeeded"``.
      solve_time: wall-clock seconds of the IPOPT call (the NLP build excluded).
    """

    xs: np.ndarray
    us: np.ndarray
    cost: float
    success: bool
    iterations: int
    solve_time: float
    status: str = dataclasses.field(metadata=dict(static=True))


@dataclasses.dataclass(frozen=True, eq=False)
class IpoptProblem:
    """The multiple-shooting NLP of one task, built once; :meth:`solve` it from any x0.

    Attributes:
      task: the task.
      params: the (float64) params baked into the NLP.
      hard_bounds: whether the controls are bounded by ``task.control_bounds``.
      solver: the ``casadi.nlpsol`` IPOPT Function; variables [vec X (time-major); vec U], parameter x0.
      lbx, ubx: variable bounds [n (T+1) + m T].
    """

    task: Task
    params: Params
    hard_bounds: bool
    solver: casadi.Function
    lbx: np.ndarray
    ubx: np.ndarray

    def solve(self, x0: Any, us_init: Any | None = None) -> IpoptSolution:
        """Solve from x0 [n], warm-started by us_init [T, m] (None: ``task.naive_controls``) and its rollout.

        With ``hard_bounds`` the warm start is first clipped into the bounds. Raises ValueError for a wrong
        shape, a non-finite input, or a warm start whose rollout diverges.
        """
        task = self.task
        n, m, horizon = task.state_dim, task.control_dim, task.horizon
        x0 = _checked("x0", x0, (n,))
        if us_init is None:
            with jax.enable_x64(True):
                us_init = np.asarray(task.naive_controls(jnp.asarray(x0), self.params))
        us_init = _checked("us_init", us_init, (horizon, m))
        n_x = n * (horizon + 1)
        if self.hard_bounds:
            us_init = np.clip(us_init, self.lbx[n_x:].reshape(horizon, m), self.ubx[n_x:].reshape(horizon, m))
        with jax.enable_x64(True):
            xs_init = np.asarray(_rollout(task, self.params, x0, us_init))
        if not np.all(np.isfinite(xs_init)):
            raise ValueError(f"{task.id}: the rollout of us_init diverges (non-finite states)")
        start = time.perf_counter()
        result = self.solver(
            x0=np.concatenate([xs_init.ravel(), us_init.ravel()]), p=x0, lbx=self.lbx, ubx=self.ubx, lbg=0.0, ubg=0.0
        )
        solve_time = time.perf_counter() - start
        stats = self.solver.stats()
        w = np.asarray(result["x"]).ravel()
        return IpoptSolution(
            xs=w[:n_x].reshape(horizon + 1, n),
            us=w[n_x:].reshape(horizon, m),
            cost=float(result["f"]),
            success=bool(stats["success"]),
            iterations=int(stats["iter_count"]),
            solve_time=solve_time,
            status=str(stats["return_status"]),
        )


def solve_ipopt(
    task: Task,
    x0: Any,
    us_init: Any | None = None,
    params: Params | None = None,
    *,
    hard_bounds: bool = False,
    max_iter: int = 3000,
    tol: float = 1e-10,
    print_level: int = 0,
) -> IpoptSolution:
    """Solve the task's trajectory optimisation problem from x0 with IPOPT (multiple shooting).

    Args:
      task: any task (its hooks must be CasADi-convertible, see cacto_envs.adapters.casadi).
      x0: start state [n].
      us_init: warm-start controls [T, m] in physical units; None means zero controls. The states are
        initialised with the rollout of us_init from x0.
      params: the task's params; None means ``task.default_params()``.
      hard_bounds: if True, ``task.control_bounds`` become bounds on U (the soft control wall stays in l).
      max_iter, tol, print_level: IPOPT's ``max_iter``, ``tol`` and ``print_level`` (0 is silent).

    Returns:
      An :class:`IpoptSolution`; a failed solve is reported by ``success`` / ``status``, not raised.

    Raises:
      ValueError: x0 or us_init has the wrong shape or a non-finite entry, or the warm start diverges.
    """
    problem = ipopt_problem(task, params, hard_bounds=hard_bounds, max_iter=max_iter, tol=tol, print_level=print_level)
    return problem.solve(x0, us_init)


def ipopt_problem(
    task: Task,
    params: Params | None = None,
    *,
    hard_bounds: bool = False,
    max_iter: int = 3000,
    tol: float = 1e-10,
    print_level: int = 0,
) -> IpoptProblem:
    """The (memoised) :class:`IpoptProblem` of a task; see :func:`solve_ipopt` for the arguments."""
    with jax.enable_x64(True):
        params = task.default_params() if params is None else params
    key = _ParamsKey(params)
    try:
        return _cached_problem(task, key, bool(hard_bounds), int(max_iter), float(tol), int(print_level))
    except TypeError:  # an unhashable third-party task: build without the memo
        return _build_problem(task, params, bool(hard_bounds), int(max_iter), float(tol), int(print_level))


@functools.lru_cache(maxsize=16)
def _cached_problem(task, key, hard_bounds, max_iter, tol, print_level) -> IpoptProblem:
    return _build_problem(task, key.params, hard_bounds, max_iter, tol, print_level)


def _build_problem(task, params, hard_bounds, max_iter, tol, print_level) -> IpoptProblem:
    functions = casadi_functions(task, params)
    n, m, horizon = task.state_dim, task.control_dim, task.horizon
    states = casadi.SX.sym("X", n, horizon + 1)  # column k is X_k, so vec() is time-major
    controls = casadi.SX.sym("U", m, horizon)
    start = casadi.SX.sym("x0", n)
    next_states = functions.dynamics.map(horizon)(states[:, :horizon], controls)
    running = functions.running_cost.map(horizon)(states[:, :horizon], controls)
    nlp = {
        "x": casadi.vertcat(casadi.vec(states), casadi.vec(controls)),
        "p": start,
        "f": casadi.sum2(running) + functions.terminal_cost(states[:, horizon]),
        "g": casadi.vertcat(states[:, 0] - start, casadi.vec(states[:, 1:] - next_states)),
    }
    options = {
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.print_level": print_level,
        "ipopt.max_iter": max_iter,
        "ipopt.tol": tol,
    }
    if hard_bounds:  # IPOPT relaxes bounds by 1e-8 by default; the controls must never leave them
        options["ipopt.bound_relax_factor"] = 0.0
    solver = casadi.nlpsol("ipopt", "ipopt", nlp, options)
    lbx = np.full(n * (horizon + 1) + m * horizon, -np.inf)
    ubx = np.full_like(lbx, np.inf)
    if hard_bounds:
        with jax.enable_x64(True):
            low, high = (np.broadcast_to(np.asarray(b, dtype=np.float64), (m,)) for b in task.control_bounds(params))
        lbx[n * (horizon + 1) :] = np.tile(low, horizon)
        ubx[n * (horizon + 1) :] = np.tile(high, horizon)
    return IpoptProblem(task=task, params=functions.params, hard_bounds=hard_bounds, solver=solver, lbx=lbx, ubx=ubx)


_rollout = jax.jit(functional.rollout, static_argnums=0)


def _checked(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} has non-finite entries (NaN or inf)")
    return array


class _ParamsKey:
    """A params pytree made hashable by value (tree structure, dtypes, shapes and bytes of its leaves)."""

    def __init__(self, params: Params):
        self.params = params
        leaves, treedef = jax.tree_util.tree_flatten(params)
        arrays = [np.asarray(leaf) for leaf in leaves]
        self._fingerprint = (treedef, tuple((a.dtype.str, a.shape, a.tobytes()) for a in arrays))

    def __hash__(self) -> int:
        return hash(self._fingerprint)

    def __eq__(self, other) -> bool:
        return isinstance(other, _ParamsKey) and self._fingerprint == other._fingerprint
