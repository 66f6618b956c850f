"""The CACTO training loop: TO phase -> targets -> update phase, repeated until the update budget is spent.

    result = cacto_algo.train("CactoPointMass-v0", CactoConfig.for_task("CactoPointMass-v0", "cacto-bic"), seed=0,
                              run_dir="runs/pm")

One iteration i (docs/algorithm.md, "The loop"):
  1. TO phase (``cacto_algo.phase``, shared with the TorchRL loop): N start states from
     ``task.sample_initial_state`` in iteration 0, then N' = reduced_fraction * N (CACTO-BIC: N / 4), uniform or
     biased by the std-critic (sampling.py), among candidates from the start distribution or
     (``start_source="actor"``) the states the actor's rollouts visit; warm starts from the actor's closed-loop
     rollout (iteration 0: the naive warm start, ``task.naive_controls``); one ``solve_batch`` with the calibrated
     budget ``ILQRConfig.for_task(id, warm_start="naive" | "actor")``; unsuccessful solves are dropped and counted
     (the budget, the share of solves that hit it and the success rate go to the metrics row).
  2. Targets: the TD(n) samples of every kept solution go to the replay buffer (buffer.py).
  3. Update phase: K_i gradient steps (update.py), K_i from the increasing schedule, cut to the budget; then
     (``std_critic``) as many std-critic steps on fresh batches. Biased runs draw, in each later TO phase, a
     picture of the std-critic's variance map with the selected start states: ``run_dir/plots/bic/``.
  4. Evaluation (every ``eval_every`` iterations and at the end): TO warm-started by the actor on the evaluation
     set (the Hard Region grid for navigation tasks, else a fixed sample of start states), scored against the
     committed reference optimum, next to the naive / constant-push / side-push rows.
  5. A metrics row (metrics.jsonl) and an atomic checkpoint; the run directory, the resume rule and the budgets
     are ``cacto_algo.run``'s.

Nothing here is task-specific: the task's hooks are the only way it is touched, so a third-party task trains
as the built-in ones do. State lives in an explicit :class:`TrainState` pytree (networks, optimizer states,
buffer, RNG key) plus host counters (:class:`checkpoint.Progress`); a resumed run is the uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cacto_algo import buffer as replay
from cacto_algo import checkpoint, diagnostics, evaluate, networks, phase, run, sampling, selection, update
from cacto_algo.config import CactoConfig
from cacto_envs.task import Params, Task

#: Start states of the evaluation set of a task without a Hard Region grid (a fixed sample, seed 0).
GENERIC_EVAL_STATES = 64


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TrainState:
    """Everything a run carries from one iteration to the next on the device (a pytree)."""

    nets: update.Networks
    buffer: replay.ReplayBuffer
    key: jax.Array


@dataclasses.dataclass(frozen=True)
class EvalSet:
    """The start states a run is evaluated on, and the reference it is scored against (None: no R, G)."""

    x0s: np.ndarray
    reference: evaluate.ReferenceOptimum | None
    rows: dict  # name -> evaluate.Scores of the reference rows (naive, and for navigation tasks the pushes)
    kind: str  # "hard region grid" or "sampled start states"
    naive_costs: np.ndarray | None = None  # [K] the naive warm start's TO costs (for the policy's beats_naive)


@dataclasses.dataclass(frozen=True)
class TrainResult:
    """What ``train`` returns.

    Attributes:
      task_id, seed, config: what was run.
      state: the final TrainState (the actor is ``state.nets.actor``).
      progress: the final counters.
      metrics: one dict per iteration (also in ``run_dir/metrics.jsonl``).
      final_eval: the last evaluation row: {"policy": Scores-dict, "naive": ..., ...}.
      run_dir: where everything was written (None: nothing written).
      best: the best policy on the validation set (``cacto_algo.selection``), or None (``keep_best`` off, or no
        evaluation yet).
    """

    task_id: str
    seed: int
    config: CactoConfig
    state: TrainState
    progress: checkpoint.Progress
    metrics: list
    final_eval: dict
    run_dir: Path | None
    best: selection.Best | None = None

    def policy(self, which: str = "last") -> jax.tree_util.Partial:
        """An actor as a batched policy pytree (observations [B, obs_dim] -> actions in [-1, 1]).

        Args:
          which: "last" (the newest networks) or "best" (the best on the validation set; the newest when the run
            has no best policy).
        """
        if which not in ("last", "best"):
            raise ValueError(f"which must be 'last' or 'best', got {which!r}")
        nets = self.state.nets
        actor = self.best.actor if which == "best" and self.best is not None else nets.actor
        return networks.make_policy(self.config.network, actor, nets.normalizer)


def _resolve_task(task_or_id) -> Task:
    if isinstance(task_or_id, Task):
        return task_or_id
    import cacto_envs

    return cacto_envs.make_task(task_or_id)


def init_state(task: Task, params: Params, config: CactoConfig, seed: int) -> TrainState:
    """The state before the first iteration: fresh networks, an empty buffer, the run's key."""
    key = jax.random.PRNGKey(seed)
    key, k_nets = jax.random.split(key)
    nets = update.init_networks(k_nets, config.update, task, params)
    action_dim = task.control_dim if config.actor_imitation_weight > 0 else None
    buffer = replay.empty_buffer(config.buffer_size, task.state_dim, action_dim=action_dim)
    return TrainState(nets=nets, buffer=buffer, key=key)


def evaluation_set(task: Task, params: Params) -> EvalSet:
    """The protocol's evaluation set of a task (see the module docstring), with its reference rows."""
    if evaluate.has_hard_region_grid(task):
        grid = evaluate.hard_region_grid(task, params)
        reference = evaluate.load_reference(task.id)
        rows = evaluate.reference_scores(task, reference)
        naive_costs = None if reference is None else np.asarray(reference.naive)
        return EvalSet(grid.x0s, reference, rows, "hard region grid", naive_costs)
    x0s = evaluate.sampled_start_states(task, params, GENERIC_EVAL_STATES, seed=0)
    naive_result = evaluate.solve_from_warm_starts(task, x0s, None, params)
    naive = evaluate.score(naive_result, None)
    return EvalSet(x0s, None, {"naive": naive}, "sampled start states", np.asarray(naive_result.cost))


def evaluate_policy(
    task: Task, params: Params, config: CactoConfig, nets: update.Networks, evalset: EvalSet
) -> tuple[dict, evaluate.WarmStartResult]:
    """The actor's row (TO from its warm starts, scored) next to the reference rows, and the raw result."""
    return evaluate_actor(
        task, params, config, networks.make_policy(config.network, nets.actor, nets.normalizer), evalset
    )


def evaluate_actor(
    task: Task, params: Params, config: CactoConfig, policy, evalset: EvalSet
) -> tuple[dict, evaluate.WarmStartResult]:
    """:func:`evaluate_policy` for any batched JAX policy (observations [B, obs_dim] -> actions [B, m])."""
    ilqr = evaluate.default_config(task, compact=config.to_compaction)
    result = evaluate.warmstart_costs(task, policy, evalset.x0s, params, config=ilqr)
    row = dataclasses.asdict(evaluate.score(result, evalset.reference))
    row["policy_alone_cost"] = float(np.mean(result.warm_start_cost))
    if evalset.naive_costs is not None:  # the share of start states where the warm start beats the naive one
        margin = np.maximum(evaluate.BASIN_RTOL * np.abs(evalset.naive_costs), evaluate.BASIN_ATOL)
        row["beats_naive"] = float(np.mean(np.asarray(result.cost) < evalset.naive_costs - margin))
    row["seconds"] = result.seconds
    rows = {"policy": row, **{name: dataclasses.asdict(s) for name, s in evalset.rows.items()}}
    return rows, result


def jax_phase(task: Task, params: Params, config: CactoConfig, state: TrainState, iteration: int) -> phase.Phase:
    """TO phase ``iteration`` of the JAX loop (``phase.to_phase``) with ``state``'s actor and std-critic."""
    log_variance = None
    if config.start_sampling == "biased" and iteration > 0:
        log_variance = sampling.std_critic_scores(config.network, state.nets, task, params)
    policy = networks.make_policy(config.network, state.nets.actor, state.nets.normalizer)
    rollout = lambda x0s: evaluate.policy_rollout(task, policy, x0s, params)  # noqa: E731
    return phase.to_phase(task, params, config, iteration, state.key, rollout, log_variance)


def _chunked(scan, nets, buffer, key, params, config, task, total, on_chunk):
    """``total`` steps of ``scan`` (run_updates / run_std_updates) in chunks of ``config.chunk``; ``on_chunk(steps,
    metrics)`` after each, returning True stops early. ``scan`` gets the update section alone (its compile key).
    Returns (nets, steps done, step-weighted metric sums)."""
    done, sums = 0, {}
    while done < total:
        steps = min(config.chunk, total - done)
        key, k_chunk = jax.random.split(key)
        nets, m = scan(nets, buffer, k_chunk, params, config=config.update, task=task, steps=steps)
        m = {k: float(v) for k, v in m.items()}
        for k, v in m.items():
            sums[k] = sums.get(k, 0.0) + v * steps
        done += steps
        if on_chunk(steps, m):
            break
    return nets, done, sums


def _plot_selection(task, params, config, nets, pick, iteration: int, run_dir: Path) -> None:
    """The std-critic's variance map with this iteration's selected start states (planar tasks only)."""
    from cacto_algo import plots

    if plots.is_planar(task):
        out = run_dir / "plots" / "bic"
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"iteration_{iteration:03d}.png"
        plots.plot_variance_map(task, params, config.network, nets, pick, path, note=f"of TO phase {iteration}")


def train(
    task_or_id,
    config: CactoConfig | None = None,
    seed: int = 0,
    run_dir: str | os.PathLike | None = None,
    resume: bool = False,
    progress: bool = True,
    params: Params | None = None,
    callback=None,
) -> TrainResult:
    """Train a CACTO-family policy on a task.

    Args:
      task_or_id: a Task or a registered id (third-party tasks included).
      config: default ``CactoConfig.for_task(id)`` (CACTO-BIC with the task's defaults).
      seed: the run's seed (networks, start states, batches: nothing else is random).
      run_dir: where config.json, provenance.json, metrics.jsonl, checkpoints/ and plots/ go (None: nothing is
        written, no checkpoints).
      resume: continue from the newest good checkpoint in ``run_dir`` (its task, seed and config must match,
        except the run section: ``cacto_algo.run.check_resume``).
      progress: show a progress bar (stderr).
      params: task params (default ``task.default_params()``).
      callback: called as ``callback(metrics_row, state)`` after each iteration; returning True stops training.

    Returns:
      A TrainResult.
    """
    task = _resolve_task(task_or_id)
    params = task.default_params() if params is None else params
    config = CactoConfig.for_task(task.id, task=task) if config is None else config
    seed = run.check_seed(seed)
    log = (lambda line: print(line, file=sys.stderr)) if progress else None  # noqa: E731
    config = phase.calibrated_config(task, params, config, run.saved_config(run_dir, resume), log)
    rd = run.open_run(run_dir, task.id, seed, config, resume)
    state = init_state(task, params, config, seed)
    prog = checkpoint.Progress()
    metrics: list = []
    if rd is not None:
        if rd.holds_run():
            state, prog, _, _ = checkpoint.load_latest(rd.checkpoints, state)
            metrics = rd.read_metrics(prog.iteration)
        rd.start({"task": task.id, "seed": seed, "config": config.to_dict()}, metrics)

    evalset = evaluation_set(task, params)
    val_x0s = selection.validation_set(task, params, GENERIC_EVAL_STATES) if config.keep_best else None
    best = selection.load_best(rd.path, state.nets.actor) if rd is not None and config.keep_best else None
    final_eval = metrics[-1]["eval"] if metrics and "eval" in metrics[-1] else {}
    clock = run.Clock(prog.wall_seconds)
    bar = run.progress_bar(config.total_updates, prog.updates, progress)
    try:
        while prog.updates < config.total_updates:
            i = prog.iteration
            t_iter = time.perf_counter()
            ph = jax_phase(task, params, config, state, i)
            t_to = time.perf_counter() - t_iter
            sol, keep, pick = ph.solution, ph.keep, ph.pick
            if pick is not None and rd is not None:
                _plot_selection(task, params, config, state.nets, pick, i, rd.path)
            held_out = diagnostics.fresh_solutions(task, params, config.network, state.nets, sol, keep)
            buf = replay.add_solutions(
                state.buffer, task, params, sol.xs, sol.us, sol.value_grad, jnp.asarray(keep), n=config.td_n
            )
            state = TrainState(nets=state.nets, buffer=buf, key=ph.key)
            if int(buf.size) == 0:  # e.g. a snapshot's continuation whose first phase failed: no row to sample
                raise RuntimeError(
                    f"{task.id}: no TO solve has succeeded yet (phase {i}: 0 of {keep.size}), so there is nothing to "
                    "train on; raise the iLQR budget or check the task's cost bound"
                )
            # update phase
            k_i = run.iteration_updates(config, i, prog.updates)
            key, k_upd = jax.random.split(state.key)
            stopped = False

            def on_chunk(steps, m, i=i, keep=keep):
                nonlocal stopped
                bar.update(steps)
                bar.set_postfix(
                    it=i,
                    to_ok=f"{keep.mean():.0%}",
                    critic=f"{m['critic_loss']:.3g}",
                    actor=f"{m['actor_loss']:.3g}",
                    refresh=False,
                )
                stopped = clock.out_of_time(config.max_minutes)
                return stopped

            t_upd = time.perf_counter()
            nets, done_steps, sums = _chunked(
                update.run_updates, state.nets, state.buffer, k_upd, params, config, task, k_i, on_chunk
            )
            t_upd = time.perf_counter() - t_upd
            t_std = time.perf_counter()
            if config.std_critic and done_steps > 0:  # as many steps, fresh batches (its own key)
                nets, _, std_sums = _chunked(
                    update.run_std_updates,
                    nets,
                    state.buffer,
                    jax.random.fold_in(k_upd, 1),
                    params,
                    config,
                    task,
                    done_steps,
                    lambda steps, m: False,
                )
                sums.update(std_sums)
            t_std = time.perf_counter() - t_std
            state = TrainState(nets=nets, buffer=state.buffer, key=key)
            prog, last = run.iteration_end(prog, i, ph, done_steps, clock, config.total_updates, stopped)
            row = run.iteration_row(
                i,
                prog,
                ph,
                extra={"to_actor_warm_start_share": ph.actor_share, **held_out},
                seconds={"to_seconds": t_to, "update_seconds": t_upd, "std_seconds": t_std},
                buffer_size=int(state.buffer.size),
                means={k: v / max(done_steps, 1) for k, v in sums.items()},
            )
            if run.evaluates(i, config.eval_every, last):
                final_eval, _ = evaluate_policy(task, params, config, state.nets, evalset)
                row["eval"] = final_eval
                pol = final_eval["policy"]
                if config.keep_best:
                    best = _select(task, params, config, state.nets, val_x0s, best, i, prog.updates, rd, row)
                bar.set_postfix(
                    it=i,
                    to_ok=f"{keep.mean():.0%}",
                    eval=f"{pol['mean_cost']:.2f}",
                    R=f"{pol['best_basin_rate']:.2f}",
                    G=f"{pol['gap_closed']:.2f}",
                    refresh=True,
                )
            prog = run.record_iteration(
                row,
                prog,
                clock,
                metrics,
                rd,
                lambda p, s=state: checkpoint.save(
                    rd.checkpoints, s, p, keep=config.keep_checkpoints, extra={"task": task.id, "seed": seed}
                ),
            )
            if callback is not None and callback(row, state):
                break
            if last:
                break
    finally:
        bar.close()
    return TrainResult(
        task_id=task.id,
        seed=seed,
        config=config,
        state=state,
        progress=prog,
        metrics=metrics,
        final_eval=final_eval,
        run_dir=None if rd is None else rd.path,
        best=best,
    )


def _select(task, params, config, nets, val_x0s, best, iteration, updates, rd, row):
    """Score the actor on the validation set, keep it (and write it to ``run_dir/best``) if it is the best so far;
    record both in the metrics row. Returns the best policy."""
    policy = networks.make_policy(config.network, nets.actor, nets.normalizer)
    cost = selection.validation_cost(task, params, policy, val_x0s, compact=config.to_compaction)
    if selection.improves(best, cost):
        actor = jax.tree_util.tree_map(jnp.copy, nets.actor)  # the update scan donates (deletes) the networks
        best = selection.Best(actor=actor, iteration=iteration + 1, updates=updates, validation_cost=cost)
        if rd is not None:
            selection.save_best(rd.path, best)
    row["validation_cost"] = cost
    row["best_iteration"] = None if best is None else best.iteration
    return best


def load_run(run_dir: str | os.PathLike) -> TrainResult:
    """A finished or interrupted run from its directory (its newest good checkpoint).

    Raises:
      FileNotFoundError: ``run_dir`` is not a run directory (no config.json or no checkpoint).
    """
    rd = run.RunDir(run_dir)
    if not (rd.path / run.CONFIG_FILE).is_file() or not rd.holds_run():
        raise FileNotFoundError(f"{rd.path} is not a cacto run directory (no config.json and checkpoints/)")
    saved = rd.read_header()
    config = CactoConfig.from_dict(saved["config"])
    task = _resolve_task(saved["task"])
    params = task.default_params()
    template = init_state(task, params, config, saved["seed"])
    state, prog, _, _ = checkpoint.load_latest(rd.checkpoints, template)
    metrics = rd.read_metrics(prog.iteration)
    final_eval = next((r["eval"] for r in reversed(metrics) if "eval" in r), {})
    best = selection.load_best(rd.path, state.nets.actor)
    return TrainResult(
        task_id=task.id,
        seed=saved["seed"],
        config=config,
        state=state,
        progress=prog,
        metrics=metrics,
        final_eval=final_eval,
        run_dir=rd.path,
        best=best,
    )


__all__ = [
    "TrainState",
    "TrainResult",
    "EvalSet",
    "train",
    "init_state",
    "evaluation_set",
    "evaluate_policy",
    "evaluate_actor",
    "jax_phase",
    "load_run",
]
