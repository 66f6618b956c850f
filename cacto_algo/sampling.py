"""Start states of the TO phase: uniform, or biased towards where the critic errs (CACTO-BIC).

    x0s = uniform_start_states(task, params, key, n)
    pick = biased_start_states(task, params, key, n, oversampling=10, log_variance=fn)   # pick.selected [n, nx]

Biased initial conditions (reference/algorithm.md, "Std-critic and biased initial conditions"): draw
``oversampling * n`` candidates from the task's start distribution, drop the infeasible ones
(``task.is_feasible``; the built-in samplers never return one, a third party's might), score each by the
std-critic's predicted log-variance s(x) of the critic's error, and keep the ``n`` highest. Ranking by s or by
exp(s) is the same ranking. If fewer than ``n`` candidates are feasible, more rounds of candidates are drawn
(with fresh keys) up to ``MAX_ROUNDS``. Everything is a function of the key: the same key gives the same states.

Only task hooks are used (``sample_initial_state``, ``is_feasible``), so any registered task gets it.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from cacto_algo import networks
from cacto_algo.config import NetworkConfig
from cacto_envs.task import Params, Task

#: Rounds of ``oversampling * n`` candidates drawn at most before giving up on finding ``n`` feasible ones.
MAX_ROUNDS = 20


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
) -> BiasedSample:
    """The ``n`` highest-variance of ``oversampling * n`` feasible candidates (see the module docstring).

    Args:
      task, params: the task.
      key: the draw's key.
      n: start states to keep.
      oversampling: candidates drawn per kept state (>= 1).
      log_variance: batched scores, states [M, nx] -> s [M] (e.g. :func:`std_critic_scores`).

    Raises:
      ValueError: bad n / oversampling, or no n feasible candidates in ``MAX_ROUNDS`` rounds.
    """
    if n < 1 or oversampling < 1:
        raise ValueError(f"n and oversampling must be >= 1, got {n} and {oversampling}")
    xs_rounds, feasible_rounds = [], []
    for round_key in jax.random.split(key, MAX_ROUNDS):
        xs, feasible = _draw(round_key, params, task=task, count=oversampling * n)
        xs_rounds.append(np.asarray(xs))
        feasible_rounds.append(np.asarray(feasible))
        if sum(int(f.sum()) for f in feasible_rounds) >= n:
            break
    else:
        raise ValueError(
            f"{task.id}: fewer than {n} feasible start states in {MAX_ROUNDS * oversampling * n} candidates "
            "(does sample_initial_state agree with is_feasible?)"
        )
    candidates, feasible = np.concatenate(xs_rounds), np.concatenate(feasible_rounds)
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
    "uniform_start_states",
    "select_highest",
    "biased_start_states",
    "std_critic_scores",
]
