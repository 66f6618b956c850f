"""The AlienGO tracker's CaT-PPO setup: its constraints, its PPO settings, its networks, its episode length.

The tracker is a policy for CactoAlienGoTracking-v0 (``cacto_envs.tasks.aliengo.tracking``): observation [69]
-> action [12] in [-1, 1], trained by CaT-PPO (:mod:`cacto_algo.cat.brax_ppo` on MJX, or
:mod:`cacto_algo.cat.host_ppo` on MuJoCo's C physics) with the task's eight constraints as terminations.
:mod:`cacto_algo.aliengo.tracker_train` runs the training, :mod:`cacto_algo.aliengo.tracker_runs` reads its run
directories (``load_policy``), :mod:`cacto_algo.aliengo.tracker_eval` evaluates a policy.

The settings of a run (``run_settings``; stored with every checkpoint and compared on resume) are the JSON dict
``{"ppo": CaTPPOConfig as a dict, "seed", "eval_envs", "epoch_steps", "eval_every"}`` plus, only when they differ
from the defaults, ``"backend"`` ("mujoco"; absent: MJX), ``"sigma_feet"`` (the feet reward kernel's width),
``"plan_pool"`` ({"file", "fraction"}) and ``"init_from"`` (the run directory it was started from).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
from brax.training.agents.ppo import networks as ppo_networks

from cacto_algo.cat.brax_ppo import CaTPPOConfig, make_networks
from cacto_algo.cat.core import CaTSpec
from cacto_envs.tasks.aliengo import tracking

BACKENDS = ("mjx", "mujoco")


def observation_field(name: str) -> slice:
    """The slice of the tracking observation that holds field ``name`` (``tracking.OBSERVATION_FIELDS``).

    Raises:
      KeyError: no such field.
    """
    start = 0
    for field, size in tracking.OBSERVATION_FIELDS:
        if field == name:
            return slice(start, start + size)
        start += size
    raise KeyError(name)


#: The observation's foot errors [8] (foothold of the phase - foot xy, 4 feet) and stance flags [4].
FOOT_ERRORS, STANCE = observation_field("foot_errors"), observation_field("stance")


def cat_spec() -> CaTSpec:
    """The tracking env's constraints, in its order and with its kinds (six soft, two hard)."""
    return CaTSpec.create(dict(tracking.CONSTRAINTS))


def plan_steps(config: tracking.TrackingConfig | None = None) -> int:
    """Control steps of the longest random plan (every phase at its longest) plus one."""
    config = tracking.TrackingConfig() if config is None else config
    plan = config.plan
    return int(np.ceil(plan.n_phases * plan.duration_range[1] / config.control_dt)) + 1


def ppo_config(
    num_envs: int = 64,
    batch_size: int = 64,
    num_minibatches: int = 4,
    unroll_length: int = 20,
    updates_per_batch: int = 4,
    learning_rate: float = 3e-4,
    entropy_cost: float = 1e-3,
    epoch_steps: int = 2,
) -> CaTPPOConfig:
    """The tracker's CaT-PPO settings: epochs of ``epoch_steps`` training steps, as many as a wall-time budget
    allows (100 000 epochs, never reached), episodes as long as the longest random plan (:func:`plan_steps`),
    gamma 0.99, lambda 0.95, clip 0.2, gradient norm 1, ELU networks (256, 128, 128) for policy and value."""
    per_step = batch_size * num_minibatches * unroll_length
    max_epochs = 100_000  # the wall-time budget stops training long before
    return CaTPPOConfig(
        num_timesteps=max_epochs * epoch_steps * per_step,
        num_evals=max_epochs + 1,
        episode_length=plan_steps(),
        num_envs=num_envs,
        batch_size=batch_size,
        num_minibatches=num_minibatches,
        unroll_length=unroll_length,
        num_updates_per_batch=updates_per_batch,
        learning_rate=learning_rate,
        entropy_cost=entropy_cost,
        discounting=0.99,
        gae_lambda=0.95,
        clipping_epsilon=0.2,
        max_grad_norm=1.0,
        policy_hidden_layer_sizes=(256, 128, 128),
        value_hidden_layer_sizes=(256, 128, 128),
        activation="elu",
    )


def make_policy_fn(cfg: CaTPPOConfig):
    """Brax's ``make_policy(params, deterministic)`` for the tracker networks CaT-PPO builds under ``cfg``."""
    return ppo_networks.make_inference_fn(make_networks(cfg, tracking.OBSERVATION_DIM, tracking.ACTION_DIM))


def run_settings(
    cfg: CaTPPOConfig,
    seed: int,
    eval_envs: int,
    epoch_steps: int,
    eval_every: int,
    backend: str = "mjx",
    sigma_feet: float | None = None,
    plan_pool: str | None = None,
    pool_fraction: float = 0.5,
    init_from: str | None = None,
) -> dict:
    """A run's settings as JSON-ready data (the module docstring's layout; options at their default are left out
    so that runs saved before the option existed stay resumable)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    settings = {
        "ppo": dataclasses.asdict(cfg),
        "seed": seed,
        "eval_envs": eval_envs,
        "epoch_steps": epoch_steps,
        "eval_every": eval_every,
    }
    if backend != "mjx":
        settings["backend"] = backend
    if sigma_feet is not None:
        settings["sigma_feet"] = sigma_feet
    if plan_pool:
        settings["plan_pool"] = {"file": plan_pool, "fraction": pool_fraction}
    if init_from:
        settings["init_from"] = init_from
    return json.loads(json.dumps(settings))


def config_of(settings: dict) -> CaTPPOConfig:
    """The CaT-PPO config a run's settings hold (JSON lists back to tuples)."""
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in settings["ppo"].items()}
    return CaTPPOConfig(**fields)


def backend_of(settings: dict) -> str:
    """The backend a run's settings name ("mjx" when absent)."""
    return settings.get("backend", "mjx")


def task_config_of(settings: dict) -> tracking.TrackingConfig:
    """The tracking task's config a run trained on: the default one, with its ``sigma_feet`` if the run set it."""
    config = tracking.TrackingConfig()
    if settings.get("sigma_feet") is not None:
        reward = dataclasses.replace(config.reward, sigma_feet=settings["sigma_feet"])
        config = dataclasses.replace(config, reward=reward)
    return config


__all__ = [
    "BACKENDS",
    "FOOT_ERRORS",
    "STANCE",
    "backend_of",
    "cat_spec",
    "config_of",
    "make_policy_fn",
    "observation_field",
    "plan_steps",
    "ppo_config",
    "run_settings",
    "task_config_of",
]
