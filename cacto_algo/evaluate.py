"""The evaluation protocol of the CACTO papers: the Hard Region grid, warm-start costs and the per-point scores.

Both papers score a warm-start provider on the same start states: the points x in {0, 1, ..., 15},
y in {-5, -4, ..., 5} of the Hard Region (176 points), at rest, t = 0; for the manipulator the grid is in
end-effector space and mapped to joints by inverse kinematics, for the car the heading is drawn from a fixed
seed. Infeasible points are skipped and counted, never scored with a placeholder value.

For each feasible point i a provider (a policy rolled out in closed loop, ``policy_rollout``, or a fixed control
sequence) gives a warm start; iLQR solves the TO problem from it and J_i is the cost it reaches. The scores (``score``):
  mean cost    mean_i J_i over the feasible grid (the papers' metric);
  R            best-basin rate: the share of points with J_i <= J_best,i + max(1% |J_best,i|, 0.5), where
               J_best,i is the best cost known at point i (``ReferenceOptimum``, from the search of
               ``cacto_algo.reference``, run per task by ``python -m benchmarks.reference_optimum``);
  G            gap closed: (mean J_naive - mean J) / (mean J_naive - mean J_best), 0 for the naive (zero)
               warm start, 1 for the best known costs at every point.
The scores themselves (pure numpy) live in ``cacto_algo.scores``, re-exported here.
The mean cost saturates early on the point masses (the constant and side pushes of ``reference_warm_starts``
already reach G ~ 0.85-0.99), so R is the score that tells a good provider from a lucky one.

The reference rows (``REFERENCE_ROWS``) are warm starts that need no learning: the fixed rows (naive, constant
push, side push: ``reference_actions``) and, where the task's reference optimum holds them, the constant rows of
the search's held constant actions (32 in 2-D, 52 for the manipulator), "best constant" (the one with the lowest
mean TO cost over the grid) and "best constant per point" (per point the lowest TO cost over them). A task has a
subset of them (``task_rows``): the pushes are 2-D action-space rows of the point masses and the car, so the
manipulator (3 joint torques) has naive and the constant rows only. The last one is an ORACLE (``ORACLE_ROWS``):
it picks per point with knowledge of the TO results, so it is an upper bound of constant warm starts, not a
provider, and never a row to beat (``PROVIDER_ROWS``).

Usage in a training loop::

    reference = load_reference(task.id)                      # once
    grid = hard_region_grid(task)                            # once
    result = warmstart_costs(task, Partial(actor_apply, actor_params), grid.x0s)
    scores = score(result, reference)                        # Scores(mean_cost, best_basin_rate, ...)
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.tree_util import Partial

from cacto_algo.config import ILQRConfig
from cacto_algo.scores import (  # noqa: F401  (re-exported: evaluate.score etc. are the protocol's public names)
    BASIN_ATOL,
    BASIN_RTOL,
    ReferenceOptimum,
    Scores,
    best_basin_rate,
    gap_closed,
    score,
)
from cacto_algo.trajopt import solve_batch
from cacto_envs import functional
from cacto_envs.task import Params, Task

HARD_REGION_X = tuple(float(v) for v in range(0, 16))
HARD_REGION_Y = tuple(float(v) for v in range(-5, 6))


@dataclasses.dataclass(frozen=True)
class EvalGrid:
    """The feasible start states of the protocol and what was skipped.

    Attributes:
      x0s: feasible start states [K, n].
      points: their grid points [K, 2] (the position the cost looks at).
      skipped_points: the grid points that were infeasible [S, 2] (inside an obstacle, or unreachable).
    """

    x0s: np.ndarray
    points: np.ndarray
    skipped_points: np.ndarray

    @property
    def n_skipped(self) -> int:
        return int(self.skipped_points.shape[0])


def has_hard_region_grid(task: Task) -> bool:
    """Whether the protocol evaluates ``task`` on the Hard Region grid: a navigation task with ``rest_state_at``
    (the point masses, the car, the manipulator in end-effector space; the others are evaluated on
    :func:`sampled_start_states`)."""
    return bool(getattr(task, "navigation", False) and hasattr(task, "rest_state_at"))


def sampled_start_states(task: Task, params: Params, count: int, seed: int) -> np.ndarray:
    """``count`` start states [count, n] from ``task.sample_initial_state``, one key each split from ``seed``: the
    evaluation set (seed 0) and the validation set (seed 1) of a task without a grid."""
    keys = jax.random.split(jax.random.PRNGKey(seed), count)
    return np.asarray(jax.vmap(lambda k: task.sample_initial_state(k, params))(keys))


def hard_region_grid(
    task: Task, params: Params | None = None, seed: int = 0, atol: float = 1e-3, offset: float = 0.0
) -> EvalGrid:
    """The Hard Region start states of a navigation task (``task.rest_state_at`` places each point).

    Args:
      task: a navigation task (point masses, car, manipulator).
      params: its parameters (default ``task.default_params()``).
      seed: the seed of the components the grid does not fix (the car's heading).
      atol: a state counts only if ``task.position`` is within this distance of its grid point (the
        manipulator's IK cannot reach every point).
      offset: added to both coordinates of every point (0: the protocol's grid; the training loop's validation
        set, ``cacto_algo.selection``, is the grid shifted by 0.5, which the evaluation never visits).

    Returns:
      An EvalGrid; x0s are the feasible points, in x-major order.
    """
    if not getattr(task, "navigation", False) or not hasattr(task, "rest_state_at"):
        raise ValueError(f"{task.id} is not a navigation task: the Hard Region grid does not apply")
    params = task.default_params() if params is None else params
    xs, ys = np.meshgrid(np.asarray(HARD_REGION_X), np.asarray(HARD_REGION_Y), indexing="ij")
    points = np.stack([xs.ravel(), ys.ravel()], axis=1) + offset
    keys = jax.random.split(jax.random.PRNGKey(seed), points.shape[0])
    states = jax.vmap(lambda p, k: task.rest_state_at(p, k, params))(jnp.asarray(points), keys)
    placed = jax.vmap(lambda x: task.position(x, params))(states)
    reached = np.linalg.norm(np.asarray(placed) - points, axis=1) <= atol
    feasible = np.asarray(jax.vmap(lambda x: task.is_feasible(x, params))(states)) & reached
    return EvalGrid(x0s=np.asarray(states)[feasible], points=points[feasible], skipped_points=points[~feasible])


# ---- the closed-loop rollout of a policy, and the TO costs it leads to ----------------------------------------

Policy = Callable[[jax.Array], jax.Array]  # a batch of observations [B, obs_dim] -> actions [B, m] in [-1, 1]


def default_config(task: Task, **overrides) -> ILQRConfig:
    """The iLQR settings of every evaluation row: the calibrated NAIVE budget (the p99 of the iterations to
    converge from zero controls), whatever the provider. A learned warm start usually needs far fewer
    iterations, but giving every provider the same generous cap compares the basins they reach, not how fast
    they get there. ``overrides``: speed-only fields such as ``compact``."""
    return ILQRConfig.for_task(task.id, warm_start="naive", **overrides)


def _to_controls(task: Task, params: Params, actions: jax.Array, dtype) -> jax.Array:
    """Actions [B, m] -> physical controls [B, m] in ``dtype``: clipped to the action space [-1, 1], then mapped."""
    actions = jnp.clip(jnp.asarray(actions, dtype), -1.0, 1.0)
    return jax.vmap(lambda a: functional.action_to_control(task, params, a))(actions).astype(dtype)


def _observe(task: Task, params: Params, xs: jax.Array) -> jax.Array:
    return jax.vmap(task.observation, in_axes=(0, None))(xs, params)


def _step(task: Task, params: Params, xs: jax.Array, us: jax.Array) -> jax.Array:
    # non-finite states are carried on (no clamping): iLQR marks those problems failed
    return jax.vmap(task.dynamics, in_axes=(0, 0, None))(xs, us, params)


def policy_controls(task: Task, params: Params, policy: Policy) -> Callable[[jax.Array], jax.Array]:
    """The policy as a feedback law in physical units: one step of :func:`policy_rollout`.

    Args:
      task: any cacto task.
      params: its parameters (closed over, as ``policy``: each call of this function compiles once).
      policy: a JAX policy, observations [B, obs_dim] -> actions [B, m] (jittable).

    Returns:
      A jitted function, states [B, n] -> physical controls [B, m]:
      u = functional.action_to_control(clip(policy(task.observation(x)), -1, 1)), in the states' dtype.
    """
    return jax.jit(lambda xs: _to_controls(task, params, policy(_observe(task, params, xs)), xs.dtype))


@functools.partial(jax.jit, static_argnames=("task",))
def _rollout_scan(task: Task, policy: Partial, params: Params, x0s: jax.Array) -> jax.Array:
    def body(xs, _):
        us = _to_controls(task, params, policy(_observe(task, params, xs)), xs.dtype)
        return _step(task, params, xs, us), us

    _, us = jax.lax.scan(body, x0s, None, length=task.horizon)
    return jnp.swapaxes(us, 0, 1)


_host_observe = jax.jit(_observe, static_argnames=("task",))


@functools.partial(jax.jit, static_argnames=("task",))
def _host_advance(task: Task, params: Params, xs: jax.Array, actions: jax.Array) -> tuple[jax.Array, jax.Array]:
    us = _to_controls(task, params, actions, xs.dtype)
    return _step(task, params, xs, us), us


def _floating(x0s) -> jax.Array:
    x0s = jnp.asarray(x0s)
    return x0s if jnp.issubdtype(x0s.dtype, jnp.floating) else x0s.astype(jnp.float32)


def policy_rollout(task: Task, policy, x0s, params: Params | None = None, *, host: bool = False):
    """The closed-loop rollout of a policy from each start state: the warm starts it gives TO.

    obs_k = task.observation(x_k), a_k = clip(policy(obs_k), -1, 1) (the Gymnasium action space),
    u_k = functional.action_to_control(a_k), x_{k+1} = task.dynamics(x_k, u_k), k = 0..T-1.

    Args:
      task: any cacto task (static under jit).
      policy: maps a batch of observations [B, obs_dim] to actions [B, m]. A JAX policy (``host=False``) is
        rolled out in one jitted scan: pass a ``jax.tree_util.Partial`` (e.g. ``Partial(actor_apply,
        actor_params)``), whose function is static and whose arguments are traced leaves, so calling again with
        new parameters of the same shapes reuses the compiled rollout; any other jittable callable is wrapped
        in ``Partial(policy)`` (compiled once per distinct callable). A host policy (``host=True``, e.g. a
        ``baselines.api.Policy``) takes and returns numpy arrays and is called once per step (T calls of a
        [B, obs_dim] float32 batch).
      x0s: start states [B, n]; on the JAX path their dtype is the working precision (integers become
        float32); the host path works in float32.
      params: task params (default ``task.default_params()``).
      host: whether ``policy`` is a host callable rather than a JAX one.

    Returns:
      The physical controls [B, T, m]: a jax.Array on the JAX path, a numpy array on the host path. A rollout
      that diverges is carried on (non-finite controls and states): iLQR then marks that problem failed.
    """
    params = task.default_params() if params is None else params
    if not host:
        policy = policy if isinstance(policy, Partial) else Partial(policy)
        return _rollout_scan(task, policy, params, _floating(x0s))
    xs, controls = jnp.asarray(x0s, jnp.float32), []
    for _ in range(task.horizon):
        obs = np.asarray(_host_observe(task, params, xs), np.float32)
        actions = np.asarray(policy(obs), np.float32).reshape(obs.shape[0], task.control_dim)
        xs, us = _host_advance(task, params, xs, jnp.asarray(actions))
        controls.append(np.asarray(us))
    return np.stack(controls, axis=1)


@functools.partial(jax.jit, static_argnames=("task",))
def _objectives(task: Task, params: Params, x0s: jax.Array, us: jax.Array) -> jax.Array:
    return jax.vmap(lambda x0, u: functional.objective(task, params, x0, u))(x0s, us)


@dataclasses.dataclass(frozen=True)
class WarmStartResult:
    """TO solved from one warm start per start state (host numpy arrays, K problems).

    Attributes:
      cost: [K], the TO cost J_i iLQR reached from that warm start (as returned: a failed solve keeps it,
        finite or not; ``score`` says how it enters the means).
      success: [K], iLQR's success flag (finite and stopped on its own criterion within the budget).
      warm_start_cost: [K], the cost of the warm start itself, J(x0, us_init): the provider alone, without TO.
      xs: [K, T+1, n], the states of the TO solutions.
      us: [K, T, m], their controls.
      iterations: [K], the iLQR iterations each problem ran.
      seconds: wall time of the whole call (warm-start rollout, solve, compilation included).
    """

    cost: np.ndarray
    success: np.ndarray
    warm_start_cost: np.ndarray
    xs: np.ndarray
    us: np.ndarray
    iterations: np.ndarray
    seconds: float


def solve_from_warm_starts(
    task: Task,
    x0s,
    us_init=None,
    params: Params | None = None,
    config: ILQRConfig | None = None,
) -> WarmStartResult:
    """iLQR from given warm starts (``solve_batch``), with the warm starts' own costs.

    Args:
      task: any cacto task.
      x0s: start states [K, n] (their dtype is the working precision; float32 in the protocol).
      us_init: warm starts [K, T, m] in physical units; None is the naive warm start (``task.naive_controls``).
      params: task params (default ``task.default_params()``).
      config: iLQR settings; default :func:`default_config` (the naive p99 budget, the same for every row).
    """
    start = time.perf_counter()
    params = task.default_params() if params is None else params
    config = default_config(task) if config is None else config
    x0s = _floating(x0s)
    shape_u = (x0s.shape[0], task.horizon, task.control_dim)
    if us_init is None:
        us_init = jax.vmap(lambda x0: task.naive_controls(x0, params))(x0s)
    us_init = jnp.asarray(us_init, x0s.dtype)
    if us_init.shape != shape_u:
        raise ValueError(f"us_init must have shape {list(shape_u)}, got {list(us_init.shape)}")
    warm_cost = np.asarray(_objectives(task, params, x0s, us_init))
    sol = solve_batch(task, x0s, us_init, params=params, config=config)
    return WarmStartResult(
        cost=np.asarray(sol.cost),
        success=np.asarray(sol.success),
        warm_start_cost=warm_cost,
        xs=np.asarray(sol.xs),
        us=np.asarray(sol.us),
        iterations=np.asarray(sol.iterations),
        seconds=time.perf_counter() - start,
    )


def warmstart_costs(
    task: Task,
    policy: Policy,
    x0s,
    params: Params | None = None,
    config: ILQRConfig | None = None,
    *,
    host: bool = False,
) -> WarmStartResult:
    """The protocol's measurement of a policy: rollout -> warm start -> iLQR -> the TO cost per start state.

    Args:
      task: any cacto task.
      policy: a JAX policy, or a host one with ``host=True``; see :func:`policy_rollout` (pass a JAX policy as a
        ``Partial`` to avoid recompiling the rollout).
      x0s: start states [K, n], e.g. ``hard_region_grid(task).x0s``.
      params: task params (default ``task.default_params()``).
      config: iLQR settings; default :func:`default_config`.
      host: whether ``policy`` is a host callable (numpy in, numpy out).
    """
    start = time.perf_counter()
    us_init = policy_rollout(task, policy, x0s, params, host=host)
    result = solve_from_warm_starts(task, x0s, us_init, params, config)
    return dataclasses.replace(result, seconds=time.perf_counter() - start)


# ---- the reference rows: warm starts that need no learning --------------------------------------------------

#: The reference rows fixed by a rule (``reference_actions``): they apply to any grid, with no search. "naive" applies
#: to every task; the pushes to the navigation tasks with 2-D actions only (``task_rows``).
FIXED_ROWS = ("naive", "constant push", "side push")
#: The reference rows picked from the reference search's held constant actions (in 2-D 16 directions x magnitudes
#: 1, 0.5; in 3-D the 26 directions of {-1, 0, 1}^3 x the same magnitudes,
#: ``cacto_algo.warm_start_families.constant_actions``; ``cacto_algo.reference.constant_rows``), solved at the rows'
#: budget and stored in the reference optimum: present only where the task's entry holds them.
#:   best constant            the one constant action whose TO cost, averaged over the grid, is lowest (a provider);
#:   best constant per point  per point the lowest TO cost over the constants: an ORACLE (below).
CONSTANT_ROWS = ("best constant", "best constant per point")
#: The rows every provider is compared with (``reference_scores``), in this order (those a task has).
REFERENCE_ROWS = FIXED_ROWS + CONSTANT_ROWS
#: The reference rows that are no warm-start providers: they pick per point with knowledge of the TO results, so
#: they are upper bounds (here: of constant warm starts), shown next to the rows but never a row to beat.
ORACLE_ROWS = ("best constant per point",)
#: The reference rows that are providers: a warm start a user could run without the results (rows to beat).
PROVIDER_ROWS = tuple(name for name in REFERENCE_ROWS if name not in ORACLE_ROWS)
#: The fixed rows of every task: zero controls are a warm start of any task.
UNIVERSAL_ROWS = ("naive",)


def fixed_rows(task: Task) -> tuple[str, ...]:
    """The fixed rows (``FIXED_ROWS``) ``task`` has: all three for a navigation task with 2-D actions (the pushes are
    2-D action-space rows), "naive" alone for any other task (e.g. the manipulator's 3 joint torques)."""
    return FIXED_ROWS if getattr(task, "navigation", False) and task.control_dim == 2 else UNIVERSAL_ROWS


def task_rows(task: Task) -> tuple[str, ...]:
    """The reference rows ``task`` can have, in ``REFERENCE_ROWS`` order: its :func:`fixed_rows`, and on the Hard
    Region grid the constant rows (``CONSTANT_ROWS``: present where its reference optimum holds them)."""
    return fixed_rows(task) + (CONSTANT_ROWS if has_hard_region_grid(task) else ())


def _missing_rows(task: Task, rows) -> None:
    """Raise the ValueError of rows that are unknown, or that ``task`` does not have (:func:`task_rows`)."""
    unknown = set(rows or ()) - set(REFERENCE_ROWS)
    if unknown:
        raise ValueError(f"unknown reference rows {sorted(unknown)}; choose from {REFERENCE_ROWS}")
    lacking = [name for name in REFERENCE_ROWS if name in set(rows or ()) - set(task_rows(task))]
    if lacking:
        raise ValueError(
            f"{task.id} has no reference row {lacking}: its rows are {task_rows(task)} (the pushes are 2-D "
            f"action-space rows of the navigation tasks with 2 actions)"
        )


def reference_actions(task: Task, points, rows: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """The fixed reference rows (``FIXED_ROWS``) as Gymnasium actions held for the whole episode, [K, T, m] each.

      naive          a = 0 (physical zero controls for the symmetric bounds of the navigation tasks);
      constant push  a = (0, +1);
      side push      a = (0, sign p_y), with p_y >= 0 counted as +1 (the points on the axis y = 0 push up):
                     go around the obstacles on the side one starts on.
    On the point masses the second action component is the y acceleration / velocity, so the pushes send the
    point up (or to its own side); on the car it is the jerk, so they mean "speed up along the initial heading"
    (forwards, or backwards below the axis). They are defined in a 2-D action space, so only the navigation tasks
    with 2-D controls have them (:func:`fixed_rows`); the manipulator's fixed row is "naive" alone.

    Args:
      task: a navigation task.
      points: the grid points [K, 2].
      rows: the fixed rows wanted (default all the task has, :func:`fixed_rows`).

    Raises:
      ValueError: the task is not a navigation task; a wanted row is unknown, not a fixed row, or one the task
        lacks (a push of a task without 2-D controls).
    """
    if not getattr(task, "navigation", False):
        raise ValueError(f"{task.id} is not a navigation task: the push reference rows do not apply")
    rows = fixed_rows(task) if rows is None else tuple(rows)
    not_fixed = set(rows) - set(FIXED_ROWS)
    if not_fixed:
        raise ValueError(f"{sorted(not_fixed)} are not fixed rows ({FIXED_ROWS})")
    _missing_rows(task, rows)
    points = np.asarray(points)
    k, t, m = points.shape[0], task.horizon, task.control_dim
    out = {"naive": np.zeros((k, t, m), np.float32)}
    if m == 2:
        side = np.where(points[:, 1] >= 0.0, 1.0, -1.0)
        hold = lambda a: np.broadcast_to(np.asarray(a, np.float32)[:, None, :], (k, t, 2)).copy()  # noqa: E731
        out["constant push"] = hold(np.tile([0.0, 1.0], (k, 1)))
        out["side push"] = hold(np.stack([np.zeros(k), side], axis=1))
    return {name: out[name] for name in FIXED_ROWS if name in rows}


def reference_warm_starts(
    task: Task,
    grid: EvalGrid,
    params: Params | None = None,
    reference: ReferenceOptimum | None = None,
    *,
    rows: tuple[str, ...] | None = None,
) -> dict[str, jax.Array]:
    """The reference rows' warm starts on a grid, as physical controls [K, T, m].

    The fixed rows follow :func:`reference_actions` ("naive" is exactly zero controls, the ``us_init=None`` of
    ``solve_batch``); the constant rows (``CONSTANT_ROWS``) hold, at each grid point, the action the reference
    optimum stores for that row and point (``ReferenceOptimum.held_actions``). A task has the rows of
    :func:`task_rows` (the manipulator: naive and the constant rows).

    Args:
      task: a navigation task.
      grid: the start states; a constant row needs each of its points among the reference's.
      params: task params (default ``task.default_params()``).
      reference: where the constant rows' actions come from (default ``load_reference(task.id)``, read only
        when a constant row is wanted).
      rows: the rows wanted, in ``REFERENCE_ROWS`` order; default every row the task has: its fixed rows, and
        the constant rows the reference holds.

    Raises:
      ValueError: the task is not a navigation task; a named row is unknown, one the task lacks (a push of the
        manipulator: :func:`task_rows`), or its reference lacks it; a grid point is not in the reference (a
        constant row).
    """
    params = task.default_params() if params is None else params
    _missing_rows(task, rows)
    wanted_fixed = fixed_rows(task) if rows is None else tuple(n for n in rows if n in FIXED_ROWS)
    fixed = reference_actions(task, grid.points, wanted_fixed)  # the task checks
    held = {}
    if rows is None or set(rows) & set(CONSTANT_ROWS):
        reference = load_reference(task.id) if reference is None else reference
        held = {} if reference is None else _held_on_grid(reference, grid, rows, task.horizon)
        missing = set(rows or ()) & set(CONSTANT_ROWS) - set(held)
        if missing:
            raise ValueError(f"the reference optimum of {task.id} has no {sorted(missing)} row: see reference.py")
    actions = {**fixed, **held}
    names = [name for name in REFERENCE_ROWS if name in actions and (rows is None or name in rows)]
    dtype = np.asarray(grid.x0s).dtype if np.issubdtype(np.asarray(grid.x0s).dtype, np.floating) else np.float32
    to_control = jax.jit(jax.vmap(jax.vmap(lambda a: functional.action_to_control(task, params, a))))
    out = {}
    for name in names:
        out[name] = to_control(jnp.asarray(actions[name], dtype)).astype(dtype)
    if "naive" in out:
        out["naive"] = jnp.zeros_like(out["naive"])
    return out


def _held_on_grid(reference: ReferenceOptimum, grid: EvalGrid, rows, horizon: int) -> dict[str, np.ndarray]:
    """The reference's held actions of the wanted constant rows at the grid's points, as [K, T, m] actions."""
    wanted = [name for name in CONSTANT_ROWS if name in reference.held_actions and (rows is None or name in rows)]
    if not wanted:
        return {}
    index = {tuple(p): i for i, p in enumerate(np.asarray(reference.points, float).tolist())}
    at = [index.get(tuple(p)) for p in np.asarray(grid.points, float).tolist()]
    if any(i is None for i in at):
        raise ValueError(f"grid points not in the reference optimum of {reference.task_id}: no constant rows there")
    out = {}
    for name in wanted:
        a = np.asarray(reference.held_actions[name], np.float32)[np.asarray(at, int)]  # [K, m]
        out[name] = np.broadcast_to(a[:, None, :], (a.shape[0], horizon, a.shape[1])).copy()
    return out


# ---- the committed reference optimum ------------------------------------------------------------------------


def reference_path() -> Path:
    """cacto_algo/data/reference_optimum.json (package data: the installed CLI scores R and G with it), written by
    ``cacto_algo.reference.merge_task`` (``python -m benchmarks.reference_optimum``)."""
    return Path(__file__).resolve().parent / "data" / "reference_optimum.json"


def load_reference(task_id: str, path: Path | str | None = None) -> ReferenceOptimum | None:
    """The reference optimum of a task, or None when the file or the task is absent.

    An entry written before the constant rows (``CONSTANT_ROWS``) existed loads as it is: its reference simply has
    no such rows (``rows`` and ``held_actions`` lack them), and nothing shows them.

    Args:
      task_id: a registered navigation task id.
      path: the JSON file (default :func:`reference_path`).

    Raises:
      ValueError: the stored grid differs from the task's current ``hard_region_grid`` (points or start
        states): the reference is stale and must be regenerated.
    """
    path = reference_path() if path is None else Path(path)
    if not path.is_file():
        return None
    entry = json.loads(path.read_text()).get("tasks", {}).get(task_id)
    if entry is None:
        return None
    ref = ReferenceOptimum(
        task_id=task_id,
        points=np.asarray(entry["points"], float),
        x0s=np.asarray(entry["x0s"], np.float32),
        best=np.asarray(entry["best"], float),
        naive=np.asarray(entry["rows"]["naive"]["cost"], float),
        rows={name: np.asarray(row["cost"], float) for name, row in entry["rows"].items()},
        best_family=tuple(entry.get("best_family", ())),
        held_actions=_held_actions(entry),
    )
    import cacto_envs

    grid = hard_region_grid(cacto_envs.make_task(task_id))
    same_points = grid.points.shape == ref.points.shape and np.array_equal(grid.points, ref.points)
    if not same_points or not np.allclose(grid.x0s, ref.x0s, atol=1e-5):
        raise ValueError(
            f"the reference optimum of {task_id} in {path} is stale: its grid ({ref.points.shape[0]} points) is not "
            f"the current hard_region_grid ({grid.points.shape[0]} points); regenerate it with "
            f"`python -m benchmarks.reference_optimum --tasks {task_id}`"
        )
    return ref


def _held_actions(entry: dict) -> dict[str, np.ndarray]:
    """The held Gymnasium actions [K, m] of the stored rows that record them ("actions" per point, or one
    "action" for every point: the constant rows)."""
    k = len(entry["points"])
    out = {}
    for name, row in entry["rows"].items():
        if "actions" in row:
            out[name] = np.asarray(row["actions"], np.float32).reshape(k, -1)
        elif "action" in row:
            action = np.asarray(row["action"], np.float32)
            out[name] = np.broadcast_to(action, (k, action.shape[-1])).copy()
    return out


_ROW_SCORES: dict[str, dict[str, Scores]] = {}


def reference_scores(task: Task, reference: ReferenceOptimum | None = None) -> dict[str, Scores]:
    """The Scores of the reference rows: ``REFERENCE_ROWS`` in that order, those the task has.

    With a reference (given, or the committed one of ``load_reference``) the stored costs of each row it holds
    are scored, no solve: the fixed rows, and the constant rows where its entry has them ("best constant per
    point" is an oracle, ``ORACLE_ROWS``); with none the task's fixed rows (:func:`fixed_rows`) are solved on the
    grid (:func:`default_config`) and scored with R = G = NaN (the constant rows need the search). The rows do
    not change during training: the default case is computed once per task id.
    """
    if reference is not None:
        return {name: score(reference.rows[name], reference) for name in REFERENCE_ROWS if name in reference.rows}
    if task.id not in _ROW_SCORES:
        loaded = load_reference(task.id)
        if loaded is not None:
            rows = reference_scores(task, loaded)
        else:
            grid = hard_region_grid(task)
            rows = {
                name: score(solve_from_warm_starts(task, grid.x0s, us), None)
                for name, us in reference_warm_starts(task, grid, rows=fixed_rows(task)).items()
            }
        _ROW_SCORES[task.id] = rows
    return dict(_ROW_SCORES[task.id])


def evaluate_provider(
    task: Task,
    provider: Policy | np.ndarray | jax.Array | None,
    reference: ReferenceOptimum | None = None,
    config: ILQRConfig | None = None,
) -> dict[str, Scores]:
    """The rows a training loop logs: the reference rows (cached per task) and the provider's ("policy").

    Args:
      task: a navigation task (default params).
      provider: a JAX policy (see :func:`policy_rollout`), warm starts [K, T, m] on the grid, or None (naive).
      reference: default ``load_reference(task.id)``.
      config: iLQR settings of the provider's solve (default :func:`default_config`, as the rows).
    """
    reference = load_reference(task.id) if reference is None else reference
    grid = hard_region_grid(task)
    if provider is None or isinstance(provider, (np.ndarray, jax.Array)):
        result = solve_from_warm_starts(task, grid.x0s, provider, config=config)
    else:
        result = warmstart_costs(task, provider, grid.x0s, config=config)
    rows = reference_scores(task, reference)
    rows["policy"] = score(result, reference)
    return rows
