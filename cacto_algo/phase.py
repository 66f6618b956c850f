"""The TO phase of a CACTO iteration, the same for every training backend: start states, warm starts, one solve.

TO phase i (docs/algorithm.md, "The loop", step 1), :func:`to_phase`:
  1. start states (:func:`start_states`): N = ``config.to_problems`` from ``task.sample_initial_state`` in phase 0,
     then N' = ``config.problems_at(i)``, uniform or biased by the std-critic (``sampling``), among candidates
     from the start distribution or (``start_source="actor"``) the states the actor's rollouts visit;
  2. warm starts (:func:`warm_starts`): phase 0 the naive warm start (``task.naive_controls``), later phases the
     actor's closed-loop rollout (with ``to_warm_start_fallback``, the naive one where it is better);
  3. one batched iLQR solve (:func:`solve`) with the budget of that warm start (:func:`ilqr_config`), with
     ``to_explore`` random-prefix explorations per start state (``multistart``).
The result is a :class:`Phase`; its successful solutions are the phase's targets (``buffer``), its
:meth:`Phase.metrics` the TO fields of the iteration's metrics row.

A backend supplies its actor and std-critic as two callables, so the phase is the same whatever computes them:
``rollout`` (start states [B, n] -> physical controls [B, T, m], the actor's closed-loop rollout) and
``log_variance`` (states [M, n] -> the std-critic's s(x) [M]).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from cacto_algo import multistart, sampling
from cacto_algo.config import CactoConfig, ILQRConfig
from cacto_algo.trajopt import ILQRSolution
from cacto_envs import functional
from cacto_envs.task import Params, Task

Rollout = Callable[[jax.Array], jax.Array]
LogVariance = Callable[[jax.Array], jax.Array]


@dataclasses.dataclass(frozen=True)
class Phase:
    """What one TO phase gives the rest of the iteration.

    Attributes:
      iteration: the phase's iteration (0-based).
      solution: the solutions [N_i] (with exploration, the best per start state).
      keep: the success mask [N_i] (numpy bool): the solutions whose samples are the phase's targets.
      key: the run's key after the phase (the next phase splits it).
      warm_start: "naive" or "actor", the phase's warm start.
      ilqr: the iLQR settings of the solve (``ilqr.max_iter`` is the phase's budget).
      pick: the biased draw (``sampling.BiasedSample``: candidates, log-variances, selection), or None.
      actor_share: the share of the actor's warm starts kept (:func:`warm_starts`); None in a naive phase.
      warm_stats: the actor's warm starts against the naive ones (:func:`warm_starts`): the share whose objective
        is lower (``to_actor_beats_naive``) and the median objective of each (``to_actor_warm_cost``,
        ``to_naive_warm_cost``); {} in a naive phase.
      explore: the exploration statistics of ``multistart.solve_explored`` ({} without exploration).
      start_source: where the candidate start states came from: "distribution" or "actor".
    """

    iteration: int
    solution: ILQRSolution
    keep: np.ndarray
    key: jax.Array
    warm_start: str
    ilqr: ILQRConfig
    pick: sampling.BiasedSample | None
    actor_share: float | None
    explore: dict
    start_source: str
    warm_stats: dict = dataclasses.field(default_factory=dict)

    @property
    def solved(self) -> int:
        """The TO problems the phase solved, exploratory solves included."""
        return int(self.keep.size) + self.explore.get("to_explored", 0)

    @property
    def failed(self) -> int:
        """The start states whose solve did not succeed (dropped)."""
        return int((~self.keep).sum())

    def metrics(self) -> dict:
        """The TO fields of the iteration's metrics row (plain Python values; ``to_mean_cost`` None when no
        solve succeeded; the ``bic_*`` log-variances only after a biased draw)."""
        keep, sol = self.keep, self.solution
        row = {
            "to_batch": int(keep.size),
            "to_success_rate": float(keep.mean()),
            "to_warm_start": self.warm_start,
            "to_start_sampling": "biased" if self.pick is not None else "uniform",
            "to_start_source": self.start_source,
            "to_max_iter": self.ilqr.max_iter,
            "to_capped_rate": float(np.mean(~np.asarray(sol.converged))),
            "to_mean_iterations": float(np.mean(np.asarray(sol.iterations))),
            "to_mean_cost": float(np.mean(np.asarray(sol.cost)[keep])) if keep.any() else None,
            **self.warm_stats,
            **self.explore,
        }
        if self.pick is not None:
            row["bic_selected_log_variance"] = float(np.mean(self.pick.selected_log_variance))
            row["bic_candidates_log_variance"] = float(np.mean(self.pick.log_variance[self.pick.feasible]))
        return row


def to_phase(
    task: Task,
    params: Params,
    config: CactoConfig,
    iteration: int,
    key: jax.Array,
    rollout: Rollout,
    log_variance: LogVariance | None,
) -> Phase:
    """Run TO phase ``iteration`` (see the module docstring).

    Args:
      task, params: the task.
      config: the run's config (its phase section and ``std_critic``).
      iteration: the phase's iteration (0-based).
      key: the run's key before the phase; the phase splits it once and draws from the split-off key.
      rollout: the actor's closed-loop rollout, start states [B, n] -> physical controls [B, T, m] (a jax or
        numpy array); called only from phase 1 on.
      log_variance: the std-critic, states [M, n] -> s(x) [M]; needed by biased phases only (else None).

    Returns:
      The Phase.
    """
    key, k_starts = jax.random.split(key)
    x0s, pick = start_states(task, params, config, iteration, k_starts, log_variance, rollout)
    warm, us_init, actor_share, warm_stats = "naive", None, None, {}
    if iteration > 0:
        warm = "actor"
        us_init, actor_share, warm_stats = warm_starts(task, params, config, x0s, rollout(x0s))
    ilqr = ilqr_config(task, config, warm)
    sol, explore = solve(task, params, config, iteration, x0s, us_init, ilqr, k_starts)
    return Phase(
        iteration=iteration,
        solution=sol,
        keep=np.asarray(sol.success),
        key=key,
        warm_start=warm,
        ilqr=ilqr,
        pick=pick,
        actor_share=actor_share,
        explore=explore,
        start_source=config.start_source if iteration > 0 else "distribution",
        warm_stats=warm_stats,
    )


def solve(task: Task, params: Params, config: CactoConfig, iteration: int, x0s, us_init, ilqr, key):
    """The batched solve of TO phase ``iteration``: (solutions [N_i], exploration stats).

    From the phase's warm starts ``us_init`` (None: naive) with ``ilqr``; with ``config.to_explore`` > 0 (in the
    first phase only if ``config.to_explore_first``), also from that many exploratory warm starts per start
    state (``config.to_explore_kind``) with the naive budget, keeping the best (``multistart.solve_explored``;
    its key is derived from the phase's start-state key ``key``, so the start states do not depend on
    ``to_explore``).
    """
    count = config.to_explore if iteration > 0 or config.to_explore_first else 0
    return multistart.solve_explored(
        task,
        params,
        x0s,
        us_init,
        ilqr,
        count=count,
        key=jax.random.fold_in(key, 1),
        explore_config=ilqr_config(task, config, "naive"),
        kind=config.to_explore_kind,
    )


def warm_starts(task: Task, params: Params, config: CactoConfig, x0s, actor_us) -> tuple[jax.Array, float, dict]:
    """The warm starts [N, T, m] of an actor-warm-started TO phase, the share of them that are the actor's, and
    how the actor's compare with the naive ones (``Phase.warm_stats``).

    The actor's rollouts ``actor_us``, except (``config.to_warm_start_fallback``) where the naive warm start
    (``task.naive_controls``) has the lower objective or the actor's is not finite.
    """
    actor_us = jnp.asarray(actor_us)
    x0s = jnp.asarray(x0s, actor_us.dtype)
    naive_us = jax.vmap(task.naive_controls, in_axes=(0, None))(x0s, params).astype(actor_us.dtype)
    objective = jax.vmap(lambda x0, us: functional.objective(task, params, x0, us))
    j_actor, j_naive = np.asarray(objective(x0s, actor_us)), np.asarray(objective(x0s, naive_us))
    use_actor = np.isfinite(j_actor) & (j_actor <= j_naive)
    finite = np.isfinite(j_actor)
    stats = {
        "to_actor_beats_naive": float(np.mean(use_actor)),
        "to_actor_warm_cost": float(np.median(j_actor[finite])) if finite.any() else None,
        "to_naive_warm_cost": float(np.median(j_naive)),
    }
    if not config.to_warm_start_fallback:
        return actor_us, 1.0, stats
    return jnp.where(jnp.asarray(use_actor)[:, None, None], actor_us, naive_us), float(np.mean(use_actor)), stats


def start_states(
    task: Task,
    params: Params,
    config: CactoConfig,
    iteration: int,
    key: jax.Array,
    log_variance: LogVariance | None,
    actor_controls: Rollout | None = None,
):
    """The start states of TO phase ``iteration``: (x0s [N_i, n], BiasedSample or None).

    N_i = ``config.problems_at(iteration)``. The first phase draws from the start distribution. Later phases
    draw their candidates from ``config.start_source``: the distribution, or ("actor") the states the actor's
    rollouts ``actor_controls`` (start states [B, n] -> controls [B, T, m]) visit
    (``sampling.actor_visited_states``); then uniform sampling keeps N_i of them, biased sampling the N_i
    highest-variance feasible ones by ``log_variance`` (states [M, n] -> s [M]; the std-critic's). With
    ``config.start_rest_fraction`` > 0 every phase's start states (the candidates of a draw) pass through
    ``sampling.rest_mixture``.
    """
    n = config.problems_at(iteration)
    fraction = config.start_rest_fraction
    k_rest = jax.random.fold_in(key, 2)  # the base draw keeps its key: the rest mixture changes no other state
    if iteration == 0:
        x0s = sampling.uniform_start_states(task, params, key, n)
        return sampling.rest_mixture(task, params, k_rest, x0s, fraction), None
    draw = None
    if config.start_source == "actor":
        if actor_controls is None:
            raise ValueError("start_source='actor' needs the actor's rollout (actor_controls)")
        draw = sampling.actor_visited_states(task, params, actor_controls)
    if fraction > 0:
        base = sampling.distribution_draw(task, params) if draw is None else draw
        draw = sampling.rest_draw(task, params, fraction, base)
    if config.start_sampling == "biased":
        pick = sampling.biased_start_states(task, params, key, n, config.oversampling, log_variance, draw=draw)
        return jnp.asarray(pick.selected), pick
    if draw is not None:
        return jnp.asarray(sampling.drawn_start_states(task, key, n, draw)), None
    return sampling.uniform_start_states(task, params, key, n), None


def ilqr_config(task: Task, config: CactoConfig, warm: str) -> ILQRConfig:
    """The iLQR settings of a TO phase whose warm start is ``warm`` ("naive" or "actor"): the calibrated budget of
    that warm start (``config.to_budget == "calibrated"``) or the naive one, from ``config.to_max_iter`` when it is
    set, else from the task's row of ``trajopt_defaults``; with ``config.to_keep_capped`` a
    solve that hits the cap still succeeds (``require_convergence=False``)."""
    budget = warm if config.to_budget == "calibrated" else "naive"
    fields = {"compact": config.to_compaction, "require_convergence": not config.to_keep_capped}
    if config.to_max_iter is not None:
        fields["max_iter"] = config.to_max_iter[0 if budget == "naive" else 1]
    return ILQRConfig.for_task(task.id, warm_start=budget, **fields)


#: The calibration of a task without a row in ``trajopt_defaults`` (``calibrated_config``).
CALIBRATION_STARTS = 256
CALIBRATION_CAP = 1000


def calibrated_config(task: Task, params: Params, config: CactoConfig, saved: CactoConfig | None = None, log=None):
    """``config`` with the iLQR budgets of a task that has no calibrated row (``trajopt_defaults``).

    A built-in task (its id in the table), or a config that names its budgets (``to_max_iter``), is returned as it
    is. Otherwise the budgets are those of ``saved`` (the run's own config.json, when it resumes and recorded
    them), else measured here: ``trajopt.calibration.calibrate(task, params, 256 start states, cap 1000)``, the
    naive budget its p99 and the actor budget its p50 (CACTO-BIC section IV-A, as for the table's rows). Why: a
    task without a row would otherwise solve every phase with ``ILQRConfig``'s default cap, which on a copy of the
    point mass is 200 iterations where its row's actor budget is 42 (docs/algorithm.md, "Defaults for a task
    without a row").

    Args:
      task, params: the task and its params.
      config: the run's configuration.
      saved: the configuration the run was started with (resume), or None.
      log: called with one line when a calibration runs (None: silent).
    """
    from cacto_algo import trajopt_defaults
    from cacto_algo.trajopt.calibration import calibrate

    if config.to_max_iter is not None or task.id in trajopt_defaults.ILQR_ITERATION_BUDGETS:
        return config
    if saved is not None and saved.to_max_iter is not None:
        return config.replace(to_max_iter=saved.to_max_iter)
    cal = calibrate(task, params, n_starts=CALIBRATION_STARTS, cap=CALIBRATION_CAP)
    budgets = (cal.budget.naive, cal.budget.actor)
    if log is not None:
        log(
            f"{task.id}: no calibrated iLQR budget; calibrated on {CALIBRATION_STARTS} start states in "
            f"{cal.seconds:.1f} s: naive {budgets[0]}, actor {budgets[1]} iterations"
        )
    return config.replace(to_max_iter=budgets)


__all__ = [
    "Phase",
    "Rollout",
    "LogVariance",
    "to_phase",
    "start_states",
    "warm_starts",
    "solve",
    "ilqr_config",
    "calibrated_config",
]
