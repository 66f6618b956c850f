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

Only task hooks are used (``sample_initial_state``, ``is_feasible``, ``dynamics``, ``observation`` through
the actor), so any registered task gets it.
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
    "start_box",
    "actor_visited_states",
    "drawn_start_states",
    "uniform_start_states",
    "select_highest",
    "biased_start_states",
    "std_critic_scores",
]
