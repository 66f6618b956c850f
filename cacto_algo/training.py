"""The CACTO training loop: TO phase -> targets -> update phase, repeated until the update budget is spent.

    result = cacto_algo.train("CactoPointMass-v0", CactoConfig.for_task("CactoPointMass-v0", "cacto-bic"), seed=0,
                              run_dir="runs/pm")

One iteration i (reference/algorithm.md, "The loop"):
  1. TO phase: N start states from ``task.sample_initial_state`` in iteration 0, then N' = reduced_fraction * N
     (CACTO-BIC: N / 4), uniform or biased by the std-critic (sampling.py), among candidates from the start
     distribution or (``start_source="actor"``) the states the actor's rollouts visit; warm starts from the actor's
     closed-loop rollout (iteration 0: the naive warm start, ``task.naive_controls``); one ``solve_batch`` with the
     calibrated budget ``ILQRConfig.for_task(id, warm_start="naive" | "actor")``; unsuccessful solves are dropped
     and counted (the budget, the share of solves that hit it and the success rate go to the metrics row).
  2. Targets: the TD(n) samples of every kept solution go to the replay buffer (buffer.py).
  3. Update phase: K_i gradient steps (update.py), K_i from the increasing schedule, cut to the budget; then
     (``std_critic``) as many std-critic steps on fresh batches. Biased runs draw, in each later TO phase, a
     picture of the std-critic's variance map with the selected start states: ``run_dir/plots/bic/``.
  4. Evaluation (every ``eval_every`` iterations and at the end): TO warm-started by the actor on the evaluation
     set (the Hard Region grid for navigation tasks, else a fixed sample of start states), scored against the
     committed reference optimum, next to the naive / constant-push / side-push rows.
  5. A metrics row (metrics.jsonl) and an atomic checkpoint.

Nothing here is task-specific: the task's hooks are the only way it is touched, so a third-party task trains
as the built-in ones do. State lives in an explicit :class:`TrainState` pytree (networks, optimizer states,
buffer, RNG key) plus host counters (:class:`checkpoint.Progress`); a resumed run is the uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cacto_algo import buffer as replay
from cacto_algo import checkpoint, evaluate, multistart, networks, sampling, update
from cacto_algo.config import CactoConfig, ILQRConfig
from cacto_envs import functional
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
    """

    task_id: str
    seed: int
    config: CactoConfig
    state: TrainState
    progress: checkpoint.Progress
    metrics: list
    final_eval: dict
    run_dir: Path | None

    def policy(self) -> jax.tree_util.Partial:
        """The actor as a batched policy pytree (observations [B, obs_dim] -> actions in [-1, 1])."""
        nets = self.state.nets
        return networks.make_policy(self.config.network, nets.actor, nets.normalizer)


def _resolve_task(task_or_id) -> Task:
    if isinstance(task_or_id, Task):
        return task_or_id
    import cacto_envs

    return cacto_envs.make_task(task_or_id)


def init_state(task: Task, params: Params, config: CactoConfig, seed: int) -> TrainState:
    """The state before the first iteration: fresh networks, an empty buffer, the run's key."""
    key = jax.random.PRNGKey(seed)
    key, k_nets = jax.random.split(key)
    nets = update.init_networks(k_nets, config, task, params)
    return TrainState(nets=nets, buffer=replay.empty_buffer(config.buffer_size, task.state_dim), key=key)


def evaluation_set(task: Task, params: Params) -> EvalSet:
    """The protocol's evaluation set of a task (see the module docstring), with its reference rows."""
    if getattr(task, "navigation", False) and hasattr(task, "rest_state_at") and task.control_dim == 2:
        grid = evaluate.hard_region_grid(task, params)
        reference = evaluate.load_reference(task.id)
        return EvalSet(grid.x0s, reference, evaluate.reference_scores(task, reference), "hard region grid")
    keys = jax.random.split(jax.random.PRNGKey(0), GENERIC_EVAL_STATES)
    x0s = np.asarray(jax.vmap(lambda k: task.sample_initial_state(k, params))(keys))
    naive = evaluate.score(evaluate.solve_from_warm_starts(task, x0s, None, params), None)
    return EvalSet(x0s, None, {"naive": naive}, "sampled start states")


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
    row["seconds"] = result.seconds
    rows = {"policy": row, **{name: dataclasses.asdict(s) for name, s in evalset.rows.items()}}
    return rows, result


def _to_phase(task, params, config, state: TrainState, iteration: int):
    """Draw the start states, warm-start and solve them.

    Returns:
      (solution, keep mask, new key, warm start, budget config, BiasedSample or None, the share of actor warm
      starts kept by ``phase_warm_starts`` (None in a naive phase)).
    """
    key, k_starts = jax.random.split(state.key)
    scores = None
    if config.start_sampling == "biased" and iteration > 0:
        scores = sampling.std_critic_scores(config.network, state.nets, task, params)
    policy = networks.make_policy(config.network, state.nets.actor, state.nets.normalizer)
    rollout = lambda x0s: evaluate.policy_warm_starts(task, policy, x0s, params)  # noqa: E731
    x0s, pick = phase_start_states(task, params, config, iteration, k_starts, scores, rollout)
    warm, us_init, kept = "naive", None, None
    if iteration > 0:
        warm = "actor"
        us_init, kept = phase_warm_starts(task, params, config, x0s, rollout(x0s))
    ilqr = phase_ilqr_config(task, config, warm)
    sol, explore = phase_solve(task, params, config, iteration, x0s, us_init, ilqr, k_starts)
    return sol, np.asarray(sol.success), key, warm, ilqr, pick, kept, explore


def phase_solve(task: Task, params: Params, config: CactoConfig, iteration: int, x0s, us_init, ilqr, key):
    """The batched solve of TO phase ``iteration``: (solutions [N_i], exploration stats).

    From the phase's warm starts ``us_init`` (None: naive) with ``ilqr``; with ``config.to_explore`` > 0 (in the
    first phase only if ``config.to_explore_first``), also from that many random-prefix warm starts per start
    state with the naive budget, keeping the best (``multistart.solve_explored``; its key is derived from the
    phase's start-state key ``key``, so the start states do not depend on ``to_explore``).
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
        explore_config=phase_ilqr_config(task, config, "naive"),
    )


def phase_warm_starts(task: Task, params: Params, config: CactoConfig, x0s, actor_us) -> tuple[jax.Array, float]:
    """The warm starts [N, T, m] of an actor-warm-started TO phase and the share of them that are the actor's.

    The actor's rollouts ``actor_us``, except (``config.to_warm_start_fallback``) where the naive warm start
    (``task.naive_controls``) has the lower objective or the actor's is not finite.
    """
    actor_us = jnp.asarray(actor_us)
    if not config.to_warm_start_fallback:
        return actor_us, 1.0
    x0s = jnp.asarray(x0s, actor_us.dtype)
    naive_us = jax.vmap(task.naive_controls, in_axes=(0, None))(x0s, params).astype(actor_us.dtype)
    objective = jax.vmap(lambda x0, us: functional.objective(task, params, x0, us))
    j_actor, j_naive = objective(x0s, actor_us), objective(x0s, naive_us)
    use_actor = jnp.isfinite(j_actor) & (j_actor <= j_naive)
    return jnp.where(use_actor[:, None, None], actor_us, naive_us), float(jnp.mean(use_actor))


def phase_start_states(
    task: Task,
    params: Params,
    config: CactoConfig,
    iteration: int,
    key: jax.Array,
    log_variance,
    actor_controls=None,
):
    """The start states of TO phase ``iteration``: (x0s [N_i, n], BiasedSample or None).

    N_i = ``config.problems_at(iteration)``. The first phase draws from the start distribution. Later phases
    draw their candidates from ``config.start_source``: the distribution, or ("actor") the states the actor's
    rollouts ``actor_controls`` (start states [B, n] -> controls [B, T, m]) visit
    (``sampling.actor_visited_states``); then uniform sampling keeps N_i of them, biased sampling the N_i
    highest-variance feasible ones by ``log_variance`` (states [M, n] -> s [M]; the std-critic's).
    """
    n = config.problems_at(iteration)
    if iteration == 0:
        return sampling.uniform_start_states(task, params, key, n), None
    draw = None
    if config.start_source == "actor":
        if actor_controls is None:
            raise ValueError("start_source='actor' needs the actor's rollout (actor_controls)")
        draw = sampling.actor_visited_states(task, params, actor_controls)
    if config.start_sampling == "biased":
        pick = sampling.biased_start_states(task, params, key, n, config.oversampling, log_variance, draw=draw)
        return jnp.asarray(pick.selected), pick
    if draw is not None:
        return jnp.asarray(sampling.drawn_start_states(task, key, n, draw)), None
    return sampling.uniform_start_states(task, params, key, n), None


def phase_ilqr_config(task: Task, config: CactoConfig, warm: str) -> ILQRConfig:
    """The iLQR settings of a TO phase whose warm start is ``warm`` ("naive" or "actor"): the calibrated budget of
    that warm start (``config.to_budget == "calibrated"``) or the naive one."""
    budget = warm if config.to_budget == "calibrated" else "naive"
    return ILQRConfig.for_task(task.id, warm_start=budget, compact=config.to_compaction)


def _chunked(run, nets, buffer, key, params, config, task, total, on_chunk):
    """``total`` steps of ``run`` (run_updates / run_std_updates) in chunks of ``config.chunk``; ``on_chunk(steps,
    metrics)`` after each, returning True stops early. Returns (nets, steps done, step-weighted metric sums)."""
    done, sums = 0, {}
    while done < total:
        steps = min(config.chunk, total - done)
        key, k_chunk = jax.random.split(key)
        nets, m = run(nets, buffer, k_chunk, params, config=config, task=task, steps=steps)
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


def _json_safe(obj):
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, (np.floating, np.integer)):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _write_json(path: Path, obj) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(_json_safe(obj), indent=1))
    os.replace(tmp, path)


def _read_metrics(path: Path, up_to_iteration: int) -> list:
    if not path.is_file():
        return []
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return [r for r in rows if r["iteration"] <= up_to_iteration]


def _progress_bar(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=initial,
        unit="upd",
        desc="updates",
        file=sys.stderr,
        disable=not enabled,
        dynamic_ncols=True,
        mininterval=1.0,
    )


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
      resume: continue from the newest good checkpoint in ``run_dir`` (its config and seed must match, except the
        budget fields ``total_updates`` and ``max_minutes``).
      progress: show a progress bar (stderr).
      params: task params (default ``task.default_params()``).
      callback: called as ``callback(metrics_row, state)`` after each iteration; returning True stops training.

    Returns:
      A TrainResult.
    """
    task = _resolve_task(task_or_id)
    params = task.default_params() if params is None else params
    config = CactoConfig.for_task(task.id) if config is None else config
    if not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    run_dir = None if run_dir is None else Path(run_dir)
    if resume and run_dir is None:
        raise ValueError("resume=True needs a run_dir")
    state = init_state(task, params, config, seed)
    prog = checkpoint.Progress()
    metrics: list = []
    if run_dir is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
        ckpt_dir = run_dir / "checkpoints"
        if resume and checkpoint.list_checkpoints(ckpt_dir):
            saved = json.loads((run_dir / "config.json").read_text())
            _check_resumable(saved, task.id, seed, config)
            state, prog, _, _ = checkpoint.load_latest(ckpt_dir, state)
            metrics = _read_metrics(run_dir / "metrics.jsonl", prog.iteration - 1)
        elif not resume and checkpoint.list_checkpoints(ckpt_dir):
            raise FileExistsError(f"{run_dir} already holds a run; pass resume=True (--resume) or another run_dir")
        from cacto_algo.provenance import provenance

        _write_json(run_dir / "config.json", {"task": task.id, "seed": seed, "config": config.to_dict()})
        _write_json(run_dir / "provenance.json", provenance())
        with open(run_dir / "metrics.jsonl", "w") as f:
            f.writelines(json.dumps(_json_safe(r)) + "\n" for r in metrics)

    evalset = evaluation_set(task, params)
    final_eval = metrics[-1]["eval"] if metrics and "eval" in metrics[-1] else {}
    t_start = time.perf_counter() - prog.wall_seconds
    bar = _progress_bar(config.total_updates, prog.updates, progress)
    try:
        while prog.updates < config.total_updates:
            i = prog.iteration
            t_iter = time.perf_counter()
            sol, keep, key, warm, ilqr, pick, actor_kept, explore = _to_phase(task, params, config, state, i)
            t_to = time.perf_counter() - t_iter
            if pick is not None and run_dir is not None:
                _plot_selection(task, params, config, state.nets, pick, i, run_dir)
            buf = replay.add_solutions(
                state.buffer, task, params, sol.xs, sol.us, sol.value_grad, jnp.asarray(keep), n=config.td_n
            )
            state = TrainState(nets=state.nets, buffer=buf, key=key)
            if int(buf.size) == 0:  # e.g. a snapshot's continuation whose first phase failed: no row to sample
                raise RuntimeError(
                    f"{task.id}: no TO solve has succeeded yet (phase {i}: 0 of {keep.size}), so there is nothing to "
                    "train on; raise the iLQR budget or check the task's cost bound"
                )
            # update phase
            k_i = min(config.updates_at(i), config.total_updates - prog.updates)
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
                minutes = (time.perf_counter() - t_start) / 60.0
                stopped = config.max_minutes is not None and minutes >= config.max_minutes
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
            prog = checkpoint.Progress(
                iteration=i + 1,
                updates=prog.updates + done_steps,
                to_problems=prog.to_problems + int(keep.size) + explore.get("to_explored", 0),
                to_failed=prog.to_failed + int((~keep).sum()),
                wall_seconds=time.perf_counter() - t_start,
            )
            last = stopped or prog.updates >= config.total_updates
            row = {
                "iteration": i,
                "updates": prog.updates,
                "to_problems": prog.to_problems,
                "to_failed": prog.to_failed,
                "to_success_rate": float(keep.mean()),
                "to_warm_start": warm,
                "to_actor_warm_start_share": actor_kept,
                "to_batch": int(keep.size),
                "to_start_sampling": "biased" if pick is not None else "uniform",
                "to_start_source": config.start_source if i > 0 else "distribution",
                "to_max_iter": ilqr.max_iter,
                "to_capped_rate": float(np.mean(~np.asarray(sol.converged))),
                "to_mean_iterations": float(np.mean(np.asarray(sol.iterations))),
                "to_mean_cost": float(np.mean(np.asarray(sol.cost)[keep])) if keep.any() else None,
                "to_seconds": t_to,
                "update_seconds": t_upd,
                "std_seconds": t_std,
                "buffer_size": int(state.buffer.size),
                **explore,
                **{k: v / max(done_steps, 1) for k, v in sums.items()},
            }
            if pick is not None:
                row["bic_selected_log_variance"] = float(np.mean(pick.selected_log_variance))
                row["bic_candidates_log_variance"] = float(np.mean(pick.log_variance[pick.feasible]))
            if (i + 1) % config.eval_every == 0 or last:
                final_eval, _ = evaluate_policy(task, params, config, state.nets, evalset)
                row["eval"] = final_eval
                pol = final_eval["policy"]
                bar.set_postfix(
                    it=i,
                    to_ok=f"{keep.mean():.0%}",
                    eval=f"{pol['mean_cost']:.2f}",
                    R=f"{pol['best_basin_rate']:.2f}",
                    G=f"{pol['gap_closed']:.2f}",
                    refresh=True,
                )
            prog = dataclasses.replace(prog, wall_seconds=time.perf_counter() - t_start)
            row["wall_seconds"] = prog.wall_seconds
            metrics.append(row)
            if run_dir is not None:
                with open(run_dir / "metrics.jsonl", "a") as f:
                    f.write(json.dumps(_json_safe(row)) + "\n")
                checkpoint.save(
                    run_dir / "checkpoints",
                    state,
                    prog,
                    keep=config.keep_checkpoints,
                    extra={"task": task.id, "seed": seed},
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
        run_dir=run_dir,
    )


#: Fields a resumed run may change: the budget.
RESUMABLE_CHANGES = ("total_updates", "max_minutes")


def _check_resumable(saved: dict, task_id: str, seed: int, config: CactoConfig) -> None:
    if saved["task"] != task_id or saved["seed"] != seed:
        raise ValueError(f"the run was {saved['task']} seed {saved['seed']}, not {task_id} seed {seed}")
    saved_config = _json_safe(CactoConfig.from_dict(saved["config"]).to_dict())  # fields added since: defaults
    old = {k: v for k, v in saved_config.items() if k not in RESUMABLE_CHANGES}
    new = {k: v for k, v in _json_safe(config.to_dict()).items() if k not in RESUMABLE_CHANGES}
    if old != new:
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        raise ValueError(f"cannot resume with another configuration (differs in {', '.join(diff)})")


def load_run(run_dir: str | os.PathLike) -> TrainResult:
    """A finished or interrupted run from its directory (its newest good checkpoint).

    Raises:
      FileNotFoundError: ``run_dir`` is not a run directory (no config.json or no checkpoint).
    """
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").is_file() or not checkpoint.list_checkpoints(run_dir / "checkpoints"):
        raise FileNotFoundError(f"{run_dir} is not a cacto run directory (no config.json and checkpoints/)")
    saved = json.loads((run_dir / "config.json").read_text())
    config = CactoConfig.from_dict(saved["config"])
    task = _resolve_task(saved["task"])
    params = task.default_params()
    template = init_state(task, params, config, saved["seed"])
    state, prog, _, _ = checkpoint.load_latest(run_dir / "checkpoints", template)
    metrics = _read_metrics(run_dir / "metrics.jsonl", prog.iteration - 1)
    final_eval = next((r["eval"] for r in reversed(metrics) if "eval" in r), {})
    return TrainResult(
        task_id=task.id,
        seed=saved["seed"],
        config=config,
        state=state,
        progress=prog,
        metrics=metrics,
        final_eval=final_eval,
        run_dir=run_dir,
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
    "phase_start_states",
    "phase_ilqr_config",
    "load_run",
]
