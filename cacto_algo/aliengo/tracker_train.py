"""Training the AlienGO tracker with CaT-PPO under a wall-time budget: the epoch loop, its checkpoints, resume.

    outcome = train("runs/aliengo-tracking", TrackerOptions(minutes=30, backend="mujoco", num_envs=32))

The learner (:mod:`cacto_algo.cat`) trains in epochs of ``epoch_steps`` training steps, on MJX
(``AlienGoTrackingBraxEnv``, rollouts inside ``jit``: runs unchanged on a GPU) or on MuJoCo's C physics
(``AlienGoTrackingVectorEnv``, rollouts on the host: several times faster on a CPU), with the CaT spec of the
task's eight constraints (:func:`cacto_algo.aliengo.tracker.cat_spec`). Training stops when the budget
(``minutes``, counted over all resumed runs, compiles included) is spent.

After every epoch the run writes a checkpoint (:mod:`cacto_algo.aliengo.tracker_runs`: the snapshot, the settings,
the learning curve, the elapsed time); ``resume=True`` goes on from the newest one bit-for-bit on MJX (the
settings must match; on MuJoCo the host env's episodes restart). Every ``eval_every`` epochs (and after the
first and the last) the deterministic policy is evaluated (:mod:`cacto_algo.aliengo.tracker_eval`, the same plans
every time) and the curve gets a row: the evaluation's metrics, ``env_steps``, ``epoch``, ``wall_s``, ``eval_s``
and the epoch's training metrics (``mean_delta``, ``shaped_reward``, ``policy_loss``, ``v_loss``,
``entropy_loss``, ``epoch_seconds``). A fresh run also evaluates its untrained policy: the curve's first row
(``env_steps`` 0).

``plan_pool`` (MuJoCo only) draws ``pool_fraction`` of the training episodes' plans from a pool of the step
planner's walks (:func:`cacto_algo.aliengo.plan_pool.build`); the evaluations stay on random plans.
``init_from`` starts a fresh run from another run's snapshot (fine-tuning; its env-step count carries on).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import jax

from cacto_algo.aliengo import tracker, tracker_runs
from cacto_algo.aliengo.tracker_eval import make_evaluator, make_mujoco_evaluator
from cacto_algo.cat import brax_ppo, host_ppo
from cacto_algo.cat.brax_ppo import CaTPPOConfig, CaTPPOResult
from cacto_algo.cat.core import CaTSpec
from cacto_envs.tasks.aliengo import plan_pool, tracking_env
from cacto_envs.tasks.aliengo.tracking_vector import AlienGoTrackingVectorEnv

#: The training metrics copied into each curve row.
TRAINING_METRICS = ("mean_delta", "shaped_reward", "policy_loss", "v_loss", "entropy_loss", "epoch_seconds")


@dataclasses.dataclass(frozen=True)
class TrackerOptions:
    """The options of a tracker training run (the command line of ``benchmarks.aliengo_tracking``).

    Attributes:
      minutes: the wall-time budget over all resumed runs.
      seed: the PRNG seed (and the evaluation plans': ``10 000 + seed``).
      backend: "mjx" or "mujoco" (module docstring).
      num_envs, batch_size, num_minibatches, unroll_length, updates_per_batch, learning_rate, entropy_cost,
        epoch_steps: CaT-PPO's settings (:func:`cacto_algo.aliengo.tracker.ppo_config`).
      sigma_feet: the feet reward kernel's width (m); None: the task's default.
      eval_every: epochs between evaluations.
      eval_envs: evaluation episodes (random plans).
      plan_pool: a plan pool file (.npz) to draw training plans from (mujoco only), or None.
      pool_fraction: the share of training episodes whose plan is from the pool, in (0, 1].
      init_from: a run directory to start a fresh run from, or None.

    Raises:
      ValueError: an unknown backend, a pool without the mujoco backend, a pool fraction outside (0, 1].
    """

    minutes: float
    seed: int = 0
    backend: str = "mjx"
    num_envs: int = 64
    batch_size: int = 64
    num_minibatches: int = 4
    unroll_length: int = 20
    updates_per_batch: int = 4
    learning_rate: float = 3e-4
    entropy_cost: float = 1e-3
    epoch_steps: int = 2
    sigma_feet: float | None = None
    eval_every: int = 5
    eval_envs: int = 16
    plan_pool: str | None = None
    pool_fraction: float = 0.5
    init_from: str | None = None

    def __post_init__(self):
        if self.backend not in tracker.BACKENDS:
            raise ValueError(f"backend must be one of {tracker.BACKENDS}, got {self.backend!r}")
        if self.plan_pool and self.backend != "mujoco":
            raise ValueError("a plan pool needs the mujoco backend")
        if not 0.0 < self.pool_fraction <= 1.0:
            raise ValueError(f"pool_fraction must be in (0, 1], got {self.pool_fraction!r}")

    def ppo_config(self) -> CaTPPOConfig:
        """CaT-PPO's config of these options."""
        return tracker.ppo_config(
            num_envs=self.num_envs,
            batch_size=self.batch_size,
            num_minibatches=self.num_minibatches,
            unroll_length=self.unroll_length,
            updates_per_batch=self.updates_per_batch,
            learning_rate=self.learning_rate,
            entropy_cost=self.entropy_cost,
            epoch_steps=self.epoch_steps,
        )

    def settings(self) -> dict:
        """The run's settings (``tracker.run_settings``): what a checkpoint stores and a resume compares."""
        return tracker.run_settings(
            self.ppo_config(),
            seed=self.seed,
            eval_envs=self.eval_envs,
            epoch_steps=self.epoch_steps,
            eval_every=self.eval_every,
            backend=self.backend,
            sigma_feet=self.sigma_feet,
            plan_pool=self.plan_pool,
            pool_fraction=self.pool_fraction,
            init_from=self.init_from,
        )


class StartPoint(NamedTuple):
    """Where a run starts: a snapshot to go on from (None: fresh), the curve so far, the elapsed wall time and
    epochs before this process, and whether it resumes this run (False: fresh or ``init_from``)."""

    snapshot: object
    curve: list
    elapsed_s: float
    epochs: int
    resumed: bool


class TrainOutcome(NamedTuple):
    """What :func:`train` returns: the learner's result, the learning curve, the epochs done (all runs), the wall
    time (all runs), the settings and the CaT spec."""

    result: CaTPPOResult
    curve: list
    epochs: int
    wall_s: float
    settings: dict
    spec: CaTSpec


def start_point(out: str | Path, options: TrackerOptions, resume: bool, log: Callable[[str], None] = print):
    """The :class:`StartPoint` of a run in ``out``: its newest checkpoint when ``resume`` and one exists; else
    ``options.init_from``'s snapshot when set and ``out`` has no checkpoint; else a fresh start.

    Raises:
      ValueError: ``out``'s checkpoint was saved with other settings.
      FileNotFoundError: ``init_from`` holds no checkpoint.
    """
    out, settings = Path(out), options.settings()
    point = StartPoint(None, [], 0.0, 0, False)
    if options.init_from and not tracker_runs.has_checkpoint(out):
        source = Path(options.init_from)
        if not tracker_runs.has_checkpoint(source):
            raise FileNotFoundError(f"init_from: no tracker checkpoint in {source}")
        saved = tracker_runs.read(source)
        point = StartPoint(saved.snapshot, [], 0.0, 0, False)
        log(f"initialized from {saved.path}: {saved.snapshot.env_steps} env steps")
    if resume and tracker_runs.has_checkpoint(out):
        saved = tracker_runs.read(out)
        if saved.settings != settings:
            raise ValueError(f"{saved.path}: saved with other settings; use another out directory or the same options")
        point = StartPoint(saved.snapshot, saved.curve, saved.elapsed_s, saved.epochs, True)
        log(f"resumed from {saved.path}: {saved.snapshot.env_steps} env steps, {saved.elapsed_s / 60:.1f} min")
    return point


def train(
    out: str | Path,
    options: TrackerOptions,
    resume: bool = False,
    on_eval: Callable[[dict], None] | None = None,
    log: Callable[[str], None] = print,
) -> TrainOutcome:
    """Train (or go on training) the tracker in run directory ``out`` until the wall-time budget is spent.

    Args:
      out: the run directory (created; checkpoints in ``out/checkpoints``).
      options: the run's options.
      resume: go on from ``out``'s newest checkpoint if it has one (see :func:`start_point`).
      on_eval: called with every new curve row (progress reports).
      log: called with one-line messages (the start, a resume).

    Returns:
      A :class:`TrainOutcome`.

    Raises:
      ValueError: a resume with other settings.
    """
    wall_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec, cfg, settings = tracker.cat_spec(), options.ppo_config(), options.settings()
    task_config = tracker.task_config_of(settings)
    point = start_point(out, options, resume, log)
    curve = list(point.curve)
    budget_s = options.minutes * 60.0
    eval_key = jax.random.PRNGKey(10_000 + options.seed)  # the same plans at every evaluation
    if options.backend == "mjx":
        env = tracking_env.AlienGoTrackingBraxEnv(task_config)
        evaluate = make_evaluator(env, cfg, options.eval_envs)
    else:
        pool = None if not options.plan_pool else plan_pool.load(options.plan_pool)
        env = AlienGoTrackingVectorEnv(
            options.num_envs, task_config, plan_pool=pool, pool_fraction=options.pool_fraction if pool else 0.0
        )
        evaluate = make_mujoco_evaluator(cfg, options.eval_envs, seed=10_000 + options.seed, config=task_config)
    state = {"epochs": point.epochs, "last": None}

    def elapsed() -> float:
        return point.elapsed_s + time.perf_counter() - wall_start

    def evaluate_row(snapshot, metrics: dict) -> dict:
        ts = snapshot.training_state
        t = time.perf_counter()
        values = jax.device_get(evaluate(ts.normalizer_params, ts.params.policy, eval_key))
        row = {k: float(v) for k, v in values.items()}
        row.update(
            env_steps=int(snapshot.env_steps),
            epoch=state["epochs"],
            wall_s=round(elapsed(), 1),
            eval_s=round(time.perf_counter() - t, 2),
        )
        for name in TRAINING_METRICS:
            if f"training/{name}" in metrics:
                row[name] = metrics[f"training/{name}"]
        return row

    def snapshot_fn(snapshot, metrics: dict) -> bool:
        state["epochs"] += 1
        stop = elapsed() >= budget_s
        if state["epochs"] % options.eval_every == 0 or stop or not curve:
            curve.append(evaluate_row(snapshot, metrics))
            if on_eval is not None:
                on_eval(curve[-1])
        host = type(snapshot)(*jax.device_get(tuple(snapshot[:3])), int(snapshot.env_steps))
        state["last"] = (host, elapsed(), state["epochs"])
        tracker_runs.save(out, host, settings, curve, *state["last"][1:])
        return stop

    if point.snapshot is None:
        log(
            f"CaT-PPO on {type(env).__name__}: {options.num_envs} envs, {cfg.env_steps_per_training_step} env "
            f"steps per training step, budget {options.minutes:g} min (first epoch includes the compile)"
        )
    if options.backend == "mjx":
        result = brax_ppo.train(env, spec, cfg, seed=options.seed, resume=point.snapshot, snapshot_fn=snapshot_fn)
    else:
        result = host_ppo.train(
            env,
            spec,
            cfg,
            seed=options.seed,
            resume=point.snapshot,
            snapshot_fn=snapshot_fn,
            steps_per_epoch=options.epoch_steps,
        )
    wall = elapsed()
    if point.snapshot is None:
        # the untrained policy's row, for the curve's start (the same evaluation on the initial parameters)
        initial = result.initial_params
        start_row = {k: float(v) for k, v in jax.device_get(evaluate(initial[0], initial[1], eval_key)).items()}
        start_row.update(env_steps=0, epoch=0)
        if not curve or curve[0]["env_steps"] != 0:
            curve.insert(0, start_row)
        if state["last"] is not None:  # the checkpoint keeps it, for a later resume
            tracker_runs.save(out, state["last"][0], settings, curve, *state["last"][1:])
    return TrainOutcome(result, curve, state["epochs"], wall, settings, spec)


__all__ = ["TRAINING_METRICS", "StartPoint", "TrackerOptions", "TrainOutcome", "start_point", "train"]
