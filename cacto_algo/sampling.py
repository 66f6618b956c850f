"""Start states of the TO phase: uniform, or biased towards where the critic errs (CACTO-BIC).

    x0s = uniform_start_states(task, params, key, n)
    pick = biased_start_states(task, params, key, n, oversampling=10, log_variance=fn)   # pick.selected [n, nx]

Biased initial conditions (docs/algorithm.md): draw
``oversampling * n`` candidates from the task's start distribution, drop the infeasible ones
(``task.is_feasible``; the built-in samplers never return one, a third party's might), score each by the
std-critic's predicted log-variance s(x) of the critic's error, and keep the ``n`` highest. Ranking by s or by
exp(s) is the same ranking. If fewer than ``n`` candidates are feasible, more rounds of candidates are drawn
(with fresh keys) up to ``MAX_ROUNDS``. Everything is a function of the key: the same key gives the same states.

Candidates from the actor (``CactoConfig.start_source == "actor"``): ``actor_visited_states`` draws start
states from the distribution, rolls the actor out from them in closed loop over the horizon, and offers every
state the rollouts visit as a fresh TO problem from there at time 0 (``task.restart_state``: by default its time
component reset to 0; the AlienGO planner mirrors an odd phase's state to keep its stance pair), in a random order. A
visited state is a candidate only if it is finite, feasible and inside ``start_box`` (twice the start
distribution's range per coordinate): a rollout that falls or leaves the region of the task offers its states
up to there. Each rollout's own start state is always a candidate, so a round offers at least 1 in T + 1.
Uniform sampling then keeps the first ``n`` candidates (``drawn_start_states``), biased sampling the ``n``
highest-variance ones.

Start states at rest (``PhaseConfig.start_rest_fraction`` = f > 0, navigation tasks): each start state (and each
candidate of a biased draw) is, with probability f, replaced by the state at rest at the same point
(``task.rest_state_at(task.position(x))``: zero velocities, t = 0, other components such as the car's heading
drawn afresh); a replacement that is infeasible, or that ``rest_state_at`` cannot place at that point (the
manipulator's IK branch), keeps the original state (:func:`rest_mixture`). Why: the evaluation protocol starts
at rest, a set of measure zero under a start distribution that draws the velocities uniformly (docs/algorithm.md).

Only task hooks are used (``sample_initial_state``, ``is_feasible``, ``dynamics``, ``observation`` through
the actor, ``position`` and ``rest_state_at`` for the states at rest), so any registered task gets it.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from cacto_algo import networks
from cacto_algo.config import NetworkConfig
from cacto_envs import functional
from cacto_envs.task import Params, Task

#: Rounds of ``oversampling * n`` candidates drawn at most before giving up on finding ``n`` feasible ones.
MAX_ROUNDS = 20
#: ``start_box``: the box is the start distribution's range per coordinate, widened to this many times its width.
BOX_WIDTH = 2.0

#: A candidate source: (key, count) -> (states [count, nx], feasible [count] bool).
Draw = Callable[[jax.Array, int], tuple[np.ndarray, np.ndarray]]
#: ``rest_mixture``: a state at rest counts as placed at its point if ``task.position`` is within this distance.
REST_ATOL = 1e-3


@functools.lru_cache(maxsize=64)
def supports_rest(task: Task) -> bool:
    """Whether ``task`` can place a state at rest at a point (``position`` and ``rest_state_at`` implemented)."""
    if not hasattr(task, "rest_state_at") or not hasattr(task, "position"):
        return False
    try:
        x = task.sample_initial_state(jax.random.PRNGKey(0), task.default_params())
        task.rest_state_at(task.position(x, task.default_params()), jax.random.PRNGKey(1), task.default_params())
    except NotImplementedError:
        return False
    return True


@functools.partial(jax.jit, static_argnames=("task",))
def _rest_mixture(task: Task, params: Params, key: jax.Array, xs: jax.Array, fraction) -> jax.Array:
    k_pick, k_rest = jax.random.split(key)
    pick = jax.random.uniform(k_pick, (xs.shape[0],)) < fraction
    keys = jax.random.split(k_rest, xs.shape[0])

    def one(x, k, chosen):
        p = task.position(x, params)
        rest = jnp.asarray(task.rest_state_at(p, k, params), xs.dtype)
        placed = jnp.linalg.norm(task.position(rest, params) - p) <= REST_ATOL
        ok = chosen & placed & jnp.all(jnp.isfinite(rest)) & jnp.asarray(task.is_feasible(rest, params), bool)
        return jnp.where(ok, rest, x)

    return jax.vmap(one)(xs, keys, pick)


def rest_mixture(task: Task, params: Params, key: jax.Array, xs, fraction: float) -> jax.Array:
    """``xs`` [B, nx] with each state, with probability ``fraction``, replaced by the state at rest at its point
    (see the module docstring); one uniform draw and one ``rest_state_at`` key per state, from ``key``.

    Raises:
      ValueError: ``fraction`` outside [0, 1], or > 0 for a task without ``rest_state_at``.
    """
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"fraction must be in [0, 1], got {fraction!r}")
    xs = jnp.asarray(xs)
    if fraction == 0.0:
        return xs
    if not supports_rest(task):
        raise ValueError(f"{task.id} has no rest_state_at: start_rest_fraction > 0 applies to navigation tasks")
    return _rest_mixture(task, params, key, xs, jnp.asarray(fraction, xs.dtype))


def rest_draw(task: Task, params: Params, fraction: float, draw: Draw) -> Draw:
    """The candidate source ``draw`` with its candidates passed through :func:`rest_mixture` (the feasibility
    flags of the replaced ones stay true: a replacement is kept only where it is feasible)."""

    def mixed(key, count):
        k_base, k_rest = jax.random.split(key)
        xs, feasible = draw(k_base, count)
        xs = np.asarray(xs)
        finite = np.all(np.isfinite(xs), axis=-1)
        safe = np.where(finite[:, None], xs, 0.0)
        mixed_xs = np.asarray(rest_mixture(task, params, k_rest, safe, fraction))
        return np.where(finite[:, None], mixed_xs, xs), feasible

    return mixed


@dataclasses.dataclass(frozen=True)
class BiasedSample:
    """The outcome of one biased draw.

    Attributes:
      selected: [n, nx] the kept start states, highest log-variance first.
      selected_log_variance: [n] their scores s(x).
      candidates: [M, nx] every candidate drawn (M = rounds * oversampling * n).
      log_variance: [M] their scores (-inf where infeasible).
      feasible: [M] which candidates are feasible.
    """

    selected: np.ndarray
    selected_log_variance: np.ndarray
    candidates: np.ndarray
    log_variance: np.ndarray
    feasible: np.ndarray


@functools.partial(jax.jit, static_argnames=("task", "count"))
def _draw(key: jax.Array, params: Params, *, task: Task, count: int) -> tuple[jax.Array, jax.Array]:
    xs = jax.vmap(lambda k: task.sample_initial_state(k, params))(jax.random.split(key, count))
    feasible = jax.vmap(lambda x: task.is_feasible(x, params))(xs)
    return xs, jnp.asarray(feasible, bool)


def distribution_draw(task: Task, params: Params) -> Draw:
    """The start distribution (``task.sample_initial_state``, flagged by ``task.is_feasible``) as a candidate
    source."""
    return _distribution_draw(task, params)


def _distribution_draw(task: Task, params: Params) -> Draw:
    def draw(key, count):
        xs, feasible = _draw(key, params, task=task, count=count)
        return np.asarray(xs), np.asarray(feasible)

    return draw


def start_box(task: Task, params: Params, n_samples: int = 4096, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) [nx]: per state coordinate, the range of ``n_samples`` start states around its centre, widened
    ``BOX_WIDTH`` times. A coordinate constant over them (e.g. a velocity that always starts at rest) and the time
    component are unbounded (-inf, inf)."""
    xs = np.asarray(uniform_start_states(task, params, jax.random.PRNGKey(seed), n_samples), np.float64)
    low, high = xs.min(axis=0), xs.max(axis=0)
    centre, half = 0.5 * (low + high), 0.5 * BOX_WIDTH * (high - low)
    bounded = (high - low) > 1e-6
    bounded[-1] = False
    return np.where(bounded, centre - half, -np.inf), np.where(bounded, centre + half, np.inf)


@functools.partial(jax.jit, static_argnames=("task",))
def _visited(task: Task, params: Params, x0s: jax.Array, us: jax.Array, key: jax.Array):
    xs = jax.vmap(lambda x0, u: functional.rollout(task, params, x0, u))(x0s, us.astype(x0s.dtype))
    xs = xs.reshape(-1, xs.shape[-1])
    xs = jax.vmap(lambda x: task.restart_state(x, params))(xs)  # every visited state, restarted at time 0
    xs = jax.random.permutation(key, xs, axis=0)
    finite = jnp.all(jnp.isfinite(xs), axis=-1)
    feasible = jax.vmap(lambda x: task.is_feasible(x, params))(jnp.where(finite[:, None], xs, 0.0))
    return xs, finite & jnp.asarray(feasible, bool)


def actor_visited_states(
    task: Task, params: Params, actor_controls: Callable[[jax.Array], jax.Array], box=None
) -> Draw:
    """The candidate source of ``start_source == "actor"`` (see the module docstring).

    Args:
      actor_controls: the actor's closed-loop rollout, start states [B, nx] -> physical controls [B, T, m]
        (``evaluate.policy_rollout`` of the JAX path; the TorchRL collector's ``policy_controls``).
      box: (low, high) [nx] the candidates must lie in; default ``start_box(task, params)``.

    Returns:
      draw(key, count): ``count`` candidates from ceil(count / (T + 1)) rollouts, and which are admissible
      (finite, ``task.is_feasible``, inside the box).
    """
    low, high = start_box(task, params) if box is None else (np.asarray(box[0]), np.asarray(box[1]))

    def draw(key, count):
        k_starts, k_order = jax.random.split(key)
        x0s = uniform_start_states(task, params, k_starts, math.ceil(count / (task.horizon + 1)))
        xs, ok = _visited(task, params, x0s, jnp.asarray(actor_controls(x0s)), k_order)
        xs, ok = np.asarray(xs)[:count], np.asarray(ok)[:count]
        with np.errstate(invalid="ignore"):
            inside = np.all((xs >= low) & (xs <= high), axis=-1)
        return xs, ok & inside

    return draw


def _rounds(key: jax.Array, count: int, n: int, draw: Draw, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Rounds of ``count`` candidates until ``n`` are feasible (at most ``MAX_ROUNDS``), concatenated."""
    xs_rounds, feasible_rounds = [], []
    for round_key in jax.random.split(key, MAX_ROUNDS):
        xs, feasible = draw(round_key, count)
        xs_rounds.append(np.asarray(xs))
        feasible_rounds.append(np.asarray(feasible, bool))
        if sum(int(f.sum()) for f in feasible_rounds) >= n:
            return np.concatenate(xs_rounds), np.concatenate(feasible_rounds)
    raise ValueError(
        f"{what}: fewer than {n} feasible start states in {MAX_ROUNDS * count} candidates "
        "(does sample_initial_state agree with is_feasible?)"
    )


def drawn_start_states(task: Task, key: jax.Array, n: int, draw: Draw) -> np.ndarray:
    """The first ``n`` feasible candidates of ``draw`` (rounds of n), [n, nx]: uniform sampling from a source."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    candidates, feasible = _rounds(key, n, n, draw, task.id)
    return candidates[feasible][:n]


def uniform_start_states(task: Task, params: Params, key: jax.Array, n: int) -> jax.Array:
    """n start states from the task's start distribution, [n, nx] (one key per state, split from ``key``)."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    return jax.vmap(lambda k: task.sample_initial_state(k, params))(jax.random.split(key, n))


def select_highest(candidates: np.ndarray, scores: np.ndarray, feasible: np.ndarray, n: int) -> np.ndarray:
    """Indices of the ``n`` feasible candidates with the highest scores, highest first (ties: the earlier one).

    Raises:
      ValueError: fewer than n feasible candidates, or a feasible candidate's score is not finite.
    """
    scores, feasible = np.asarray(scores, np.float64), np.asarray(feasible, bool)
    if scores.shape != feasible.shape or scores.shape != (len(candidates),):
        raise ValueError(f"scores {scores.shape} and feasible {feasible.shape} must be [{len(candidates)}]")
    if int(feasible.sum()) < n:
        raise ValueError(f"only {int(feasible.sum())} feasible candidates for {n} start states")
    if not np.all(np.isfinite(scores[feasible])):
        raise FloatingPointError("the std-critic predicted a non-finite log-variance for a feasible candidate")
    ranked = np.where(feasible, scores, -np.inf)
    return np.argsort(-ranked, kind="stable")[:n]


def biased_start_states(
    task: Task,
    params: Params,
    key: jax.Array,
    n: int,
    oversampling: int,
    log_variance: Callable[[jax.Array], jax.Array],
    draw: Draw | None = None,
) -> BiasedSample:
    """The ``n`` highest-variance of ``oversampling * n`` feasible candidates (see the module docstring).

    Args:
      task, params: the task.
      key: the draw's key.
      n: start states to keep.
      oversampling: candidates drawn per kept state (>= 1).
      log_variance: batched scores, states [M, nx] -> s [M] (e.g. :func:`std_critic_scores`).
      draw: the candidate source (default: the start distribution; :func:`actor_visited_states`).

    Raises:
      ValueError: bad n / oversampling, or no n feasible candidates in ``MAX_ROUNDS`` rounds.
    """
    if n < 1 or oversampling < 1:
        raise ValueError(f"n and oversampling must be >= 1, got {n} and {oversampling}")
    draw = _distribution_draw(task, params) if draw is None else draw
    candidates, feasible = _rounds(key, oversampling * n, n, draw, task.id)
    scores = np.asarray(log_variance(jnp.asarray(candidates)), np.float64).reshape(-1)
    scores = np.where(feasible, scores, -np.inf)
    chosen = select_highest(candidates, scores, feasible, n)
    return BiasedSample(
        selected=candidates[chosen],
        selected_log_variance=scores[chosen],
        candidates=candidates,
        log_variance=scores,
        feasible=feasible,
    )


@functools.partial(jax.jit, static_argnames=("net", "task"))
def _std_scores(std_layers, normalizer, params, xs, *, net: NetworkConfig, task: Task) -> jax.Array:
    return jax.vmap(lambda x: networks.state_value(net, std_layers, normalizer, task, params, x))(xs)


def std_critic_scores(net: NetworkConfig, nets, task: Task, params: Params) -> Callable[[jax.Array], jax.Array]:
    """The std-critic of ``nets`` (an ``update.Networks``) as batched scores: states [M, nx] -> s(x) [M]."""
    if nets.std_critic is None:
        raise ValueError("these networks have no std-critic (config.std_critic is False)")
    return lambda xs: _std_scores(nets.std_critic, nets.normalizer, params, xs, net=net, task=task)


__all__ = [
    "BiasedSample",
    "MAX_ROUNDS",
    "BOX_WIDTH",
    "Draw",
    "REST_ATOL",
    "supports_rest",
    "rest_mixture",
    "rest_draw",
    "distribution_draw",
    "start_box",
    "actor_visited_states",
    "drawn_start_states",
    "uniform_start_states",
    "select_highest",
    "biased_start_states",
    "std_critic_scores",
]
