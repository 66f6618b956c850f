"""PPO and SAC from Brax (``brax.training.agents.ppo.train`` / ``sac.train``) on the Brax view of a cacto task.

    from baselines.brax_agents import BraxPPO
    policy = BraxPPO().train("CactoPointMass-v0", seed=0, budget=Budget(env_steps=2_000_000), callback=on_checkpoint)

Brax's trainers run unchanged (the same call on CPU and GPU); this module only chooses their arguments from the
data table :data:`HYPERPARAMS` and turns Brax's callbacks into the :mod:`baselines.api` checkpoints.

Hooks. Brax's training loop is a sequence of *epochs*: each one jitted call of ``training_epoch`` running
``training_steps_per_epoch`` training steps, with ``num_evals - 1`` epochs in all. After every epoch Brax calls
back on the host, and that is where checkpoints happen:

- PPO: ``policy_params_fn(step, make_policy, params)`` hands over the parameters, then
  ``progress_fn(step, metrics)`` the metrics (Brax's own evaluation is switched off, ``run_evals=False``: the
  runner evaluates through the callback). The checkpoint is taken in ``progress_fn``.
- SAC: brax 0.14's ``sac.train`` has no ``policy_params_fn``. It saves the parameters after every epoch when given
  ``checkpoint_logdir`` (Brax's own orbax checkpoint), then runs its evaluation (which cannot be switched off; it
  is kept to one env), then calls ``progress_fn``. The parameters of a checkpoint are read back from that
  temporary directory with ``brax.training.agents.sac.checkpoint.load``.

Rounding of env steps. A PPO training step does ``E = batch_size * unroll_length * num_minibatches`` env steps; a
SAC training step ``E = num_envs``, after a replay prefill of ``P = ceil(min_replay_size / num_envs) * num_envs``
env steps (counted as env steps; PPO has ``P = 0``). With an env-step budget ``N`` and ``K`` checkpoints, each
epoch is one checkpoint interval of ``c = ceil((N - P) / (K * E))`` training steps, so the run does
``P + K * c * E >= N`` env steps (Brax's own rounding up to its batch structure) and checkpoint ``i`` falls at
``P + i * c * E``. Every :class:`~baselines.api.Checkpoint` reports the env steps Brax actually did.

Wall-time budgets. Brax always runs to ``num_timesteps``; a wall-time budget is enforced from ``progress_fn``:
when the training time is past ``budget.wall_seconds`` the hook takes the final checkpoint and raises a private
exception, which :meth:`BraxPPO.fit` catches, returning that last policy. To check the clock often enough,
epochs are then shorter, ``m = max(1, round(wall_check_env_steps / E))`` training steps (at most ``c``), and a
checkpoint is taken at the first epoch end at or past each target (``budget.checkpoint_steps()`` with an env-step
budget; ``i * wall_seconds / K`` with a wall-time budget alone, up to a cap of 2**40 env steps). An epoch end
takes at most one checkpoint, so when epochs last longer than ``wall_seconds / K`` there are fewer than ``K``
(always a final one). The run ends at most one epoch past the wall budget.

Early stop by the callback: when it returns True, training stops right after that checkpoint, whose policy is
returned; that checkpoint keeps ``final=False`` (the callback has already seen it) unless it was the last anyway.

``Checkpoint.updates`` counts gradient steps: PPO ``num_minibatches * num_updates_per_batch`` per training step,
SAC ``grad_updates_per_step`` per training step (each one a critic, an actor and an entropy-temperature update).

Training wall time (``Checkpoint.wall_seconds``) = set-up + Brax's own ``training/walltime``. Set-up is the time
from the call of ``train`` to Brax's first host callback (env wrapping, the jitted env reset, network init,
replica placement, Brax's evaluator construction), minus Brax's first evaluation (SAC). ``training/walltime`` is
Brax's clock around each ``training_epoch`` call (SAC: also the replay prefill), JIT compilation of the first calls
included (on jax 0.9.2 PPO compiles its epoch function twice, in epochs 1 and 2: a jax/brax quirk that a user
pays, so it is counted). Excluded: the user callback, saving policies to ``run_dir``, Brax's evaluations and orbax
checkpoint writes (SAC), reading parameters back, and Brax's host-side bookkeeping between epochs.

Not resumable (``resumable = False``): a killed Brax run cannot be continued from our side. Brax's ``train``
owns its loop and its state: the optimizer states, the env states, the PRNG key, the env-step counter (which its
schedule of epochs and ``num_timesteps`` count from zero) and SAC's replay buffer live inside the jitted
``training_epoch`` and are never handed to a host callback; its restore arguments (``restore_checkpoint_path``,
``restore_params``) reload the networks' parameters only (normalizer, policy, value/Q), and start a new run from
them: step 0, fresh optimizers, an empty replay buffer. That is a warm start, not a continuation of the run (and
its budget), so ``train(..., resume=True)`` is refused and the benchmark runner restarts a killed Brax cell from
scratch.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path

import brax
import jax
import jax.numpy as jnp
import numpy as np
from brax import envs as brax_envs
from brax.io import model as brax_model
from brax.training import networks as brax_networks
from brax.training import types as brax_types
from brax.training.acme import running_statistics
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import train as ppo_train
from brax.training.agents.sac import checkpoint as sac_checkpoint
from brax.training.agents.sac import networks as sac_networks
from brax.training.agents.sac import train as sac_train

import cacto_envs.adapters.brax  # noqa: F401  (registers every cacto task with brax.envs)
from baselines.api import EPISODE_DISCOUNT, Baseline, Budget, Callback, Checkpoint, Policy
from cacto_envs.registry import list_tasks, make_task


def _cacto_ppo(task_id: str) -> dict:
    """Our PPO row for a cacto task (see the comments in :data:`HYPERPARAMS`)."""
    return {
        "num_envs": 256,
        "batch_size": 256,
        "num_minibatches": 8,
        "unroll_length": 20,
        "num_updates_per_batch": 4,
        "reward_scaling": 1.0,
        "discounting": EPISODE_DISCOUNT[task_id],
    }


def _cacto_sac(task_id: str) -> dict:
    """Our SAC row for a cacto task (see the comments in :data:`HYPERPARAMS`)."""
    return {"max_replay_size": 1_048_576, "discounting": EPISODE_DISCOUNT[task_id]}


#: The data table: per algorithm, ``"defaults"`` (Brax's published values) and per-task overrides. The resolved
#: row (:meth:`BraxPPO.hyperparameters`) is defaults | task row | instance overrides, plus ``episode_length`` =
#: the task's horizon. Network entries are the arguments of Brax's network builders (``make_ppo_networks``,
#: ``make_sac_networks``); ``activation`` names a function of ``brax.training.networks.ACTIVATION``.
#:
#: Task rows, the choices that hold for every cacto task:
#: - discounting = 1 - 1/H (``baselines.api.EPISODE_DISCOUNT``; 0.995 for the 200-step point mass). The task's
#:   objective is the undiscounted sum over H steps and the state carries t, so gamma = 1 is well posed; it was
#:   not chosen because the SAC critic would then bootstrap an undiscounted 200-step sum and PPO's returns get
#:   their highest variance. With 1 - 1/H the effective horizon 1/(1 - gamma) is the episode and the last step
#:   still weighs gamma^(H-1) ~ e^-1. Brax's 0.97 (a 33-step horizon, 1.6 s) would not see the goal from behind
#:   the obstacle. The horizon end is a true termination (the Brax env sets done there), so nothing bootstraps
#:   past it.
#: - reward_scaling = 1: cacto rewards are already O(0.1-1) per step (returns O(10-100)); Brax's 10 (PPO) was set
#:   for the +1-per-step pendulum.
#: - PPO batch structure scaled down from 2048 envs x 1024 x 5 x 32 (163,840 env steps per training step) to
#:   256 envs, batch 256 x unroll 20 x 8 minibatches (40,960 env steps per training step), so that CPU-sized
#:   budgets (~1e6 steps) still give tens of training steps and checkpoints round little; unroll 20 = a tenth of
#:   the 200-step episode. Learning rate, entropy cost, epochs (4) and networks stay Brax's.
#: - SAC keeps Brax's values; the replay holds 2**20 transitions (playground: 4 * 2**20), which is more than a
#:   CPU-sized run collects, at a quarter of the preallocated memory.
#: These rows are scale-downs by reasoning, not a tuning sweep.
HYPERPARAMS: dict[str, dict[str, dict]] = {
    "ppo": {
        # Brax's training notebook (google/brax notebooks/training.ipynb), the `inverted_pendulum` PPO config (its
        # smallest continuous-control task): num_envs 2048, batch_size 1024, num_minibatches 32, unroll_length 5,
        # num_updates_per_batch 4, learning_rate 3e-4, entropy_cost 1e-2, discounting 0.97, reward_scaling 10,
        # normalize_observations True. gae_lambda, clipping_epsilon, max_grad_norm: ppo.train's defaults; networks:
        # make_ppo_networks' defaults (policy 4 x 32, value 5 x 256, swish).
        "defaults": {
            "num_envs": 2048,
            "batch_size": 1024,
            "num_minibatches": 32,
            "unroll_length": 5,
            "num_updates_per_batch": 4,
            "learning_rate": 3e-4,
            "entropy_cost": 1e-2,
            "discounting": 0.97,
            "gae_lambda": 0.95,
            "clipping_epsilon": 0.3,
            "max_grad_norm": None,
            "reward_scaling": 10.0,
            "normalize_observations": True,
            "policy_hidden_layer_sizes": [32, 32, 32, 32],
            "value_hidden_layer_sizes": [256, 256, 256, 256, 256],
            "activation": "swish",
            # ours, not Brax's: env steps between hook calls when a wall-time budget is set (module docstring)
            "wall_check_env_steps": 81_920,
        },
        **{task_id: _cacto_ppo(task_id) for task_id in EPISODE_DISCOUNT},
    },
    "sac": {
        # MuJoCo Playground's Brax SAC config for the DM Control suite (google-deepmind/mujoco_playground,
        # mujoco_playground/config/dm_control_suite_params.py, brax_sac_config; its PointMass, Reacher and Cartpole
        # tasks use it unchanged): num_envs 128, batch_size 512, grad_updates_per_step 8, learning_rate 1e-3,
        # discounting 0.99, reward_scaling 1, normalize_observations True, min_replay_size 8192, max_replay_size
        # 4 * 2**20, q_network_layer_norm True. tau: sac.train's default; networks: make_sac_networks' defaults
        # (2 x 256, relu). (Brax's notebook configs, for 1000-step locomotion, use 64 updates per 128 env steps.)
        "defaults": {
            "num_envs": 128,
            "batch_size": 512,
            "grad_updates_per_step": 8,
            "learning_rate": 1e-3,
            "discounting": 0.99,
            "tau": 0.005,
            "reward_scaling": 1.0,
            "normalize_observations": True,
            "min_replay_size": 8192,
            "max_replay_size": 4_194_304,
            "hidden_layer_sizes": [256, 256],
            "activation": "relu",
            "q_network_layer_norm": True,
            # ours, not Brax's: env steps between hook calls when a wall-time budget is set (module docstring)
            "wall_check_env_steps": 16_384,
        },
        **{task_id: _cacto_sac(task_id) for task_id in EPISODE_DISCOUNT},
    },
}

#: Env steps a wall-time-only run may take at most (it is meant to stop on the clock first).
_WALL_ONLY_STEP_CAP = 2**40

#: the hyperparameters Brax's ``train`` takes as they are (the others: :meth:`_BraxBaseline._trainer_arguments`)
_TRAINER_KEYS = {
    "ppo": (
        "episode_length", "num_envs", "batch_size", "num_minibatches", "unroll_length", "num_updates_per_batch",
        "learning_rate", "entropy_cost", "discounting", "gae_lambda", "clipping_epsilon", "max_grad_norm",
        "reward_scaling", "normalize_observations",
    ),
    "sac": (
        "episode_length", "num_envs", "batch_size", "grad_updates_per_step", "learning_rate", "discounting", "tau",
        "reward_scaling", "normalize_observations", "min_replay_size",
    ),
}  # fmt: skip

_NETWORK_KEYS = {
    "ppo": ("policy_hidden_layer_sizes", "value_hidden_layer_sizes", "activation"),
    "sac": ("hidden_layer_sizes", "activation", "q_network_layer_norm"),
}


class _StopTraining(Exception):
    """Raised from a Brax hook to end training early (wall-time budget spent, or the callback asked)."""


# ---- the policy ------------------------------------------------------------------------------------------------


def _check_task(task_id) -> None:
    if not isinstance(task_id, str) or task_id not in list_tasks():
        raise ValueError(f"unknown task id {task_id!r}; registered: {', '.join(list_tasks())}")


def _build_networks(config: dict):
    """Brax's networks and inference-function maker for a network config (see :meth:`BraxPolicy.save`)."""
    normalize = (
        running_statistics.normalize
        if config["normalize_observations"]
        else brax_types.identity_observation_preprocessor
    )
    kwargs = _network_kwargs(config["algorithm"], config)
    if config["algorithm"] == "ppo":
        network = ppo_networks.make_ppo_networks(
            config["observation_size"], config["action_size"], preprocess_observations_fn=normalize, **kwargs
        )
        return network, ppo_networks.make_inference_fn(network)
    network = sac_networks.make_sac_networks(
        config["observation_size"], config["action_size"], preprocess_observations_fn=normalize, **kwargs
    )
    return network, sac_networks.make_inference_fn(network)


def _network_kwargs(algorithm: str, hp: dict) -> dict:
    """The keyword arguments of Brax's network builder from a hyperparameter row (lists -> tuples, names -> fns)."""
    kwargs = {}
    for key in _NETWORK_KEYS[algorithm]:
        value = hp[key]
        if key == "activation":
            value = brax_networks.ACTIVATION[value]
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[key] = value
    return kwargs


@functools.cache
def _inference(config_json: str):
    """(apply, jitted apply) for a network config; one per architecture, so compiled code is shared.

    ``apply(params, obs)`` maps observations [B, obs_dim] to Brax's deterministic actions
    (``make_policy(params, deterministic=True)``, the tanh of the Gaussian mean), clipped to [-1, 1].
    """
    _, make_policy = _build_networks(json.loads(config_json))

    def apply(params, obs):
        actions, _ = make_policy(params, deterministic=True)(obs, jax.random.PRNGKey(0))  # the key is unused
        return jnp.clip(actions, -1.0, 1.0)

    return apply, jax.jit(apply)


class BraxPolicy(Policy):
    """A trained Brax PPO/SAC policy: deterministic, batched, numpy in and out.

    Args:
      params: Brax's inference parameters ``(normalizer_params, policy_params)`` (host or device arrays).
      network_config: what rebuilds the network: ``algorithm`` ("ppo" | "sac"), ``task_id``,
        ``observation_size``, ``action_size``, ``normalize_observations`` and the network builder's arguments of
        that algorithm (PPO: policy/value hidden layer sizes, activation; SAC: hidden layer sizes, activation,
        q_network_layer_norm). JSON-serializable.
    """

    framework = "brax"

    def __init__(self, params, network_config: dict):
        self.network_config = dict(network_config)
        self._config_json = json.dumps(self.network_config, sort_keys=True)
        self._params = jax.device_put(tuple(params))
        self._apply, self._jitted = _inference(self._config_json)

    @property
    def params(self):
        """Brax's ``(normalizer_params, policy_params)`` (device arrays)."""
        return self._params

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions [B, m] in [-1, 1] (float32) for observations [B, obs_dim]; one jitted call."""
        obs = jnp.asarray(obs, jnp.float32)
        return np.asarray(self._jitted(self._params, obs), np.float32)

    def jax_policy(self) -> jax.tree_util.Partial:
        """This policy as a JAX function of a batch of observations, for jitted rollouts.

        Returns ``Partial(apply, params)``: ``apply`` is shared by every policy of the same architecture and the
        parameters are its traced leaves, so ``cacto_algo.evaluate.policy_rollout`` compiles its rollout once
        and reuses it for every checkpoint. ``apply(params, obs [B, obs_dim]) -> actions [B, m]`` in [-1, 1].
        """
        return jax.tree_util.Partial(self._apply, self._params)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the policy as the directory ``path``: ``params.pkl`` (``brax.io.model.save_params`` of the numpy
        parameters) and ``network.json`` (the network config, with ``framework`` and the brax version). Returns
        ``path``."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        brax_model.save_params(str(path / "params.pkl"), jax.device_get(self._params))
        (path / "network.json").write_text(
            json.dumps(
                {**self.network_config, "framework": "brax", "brax_version": brax.__version__}, indent=1, sort_keys=True
            )
        )
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, task_id: str) -> BraxPolicy:
        """A policy written by :meth:`save`.

        ``params.pkl`` is a pickle (as ``brax.io.model`` writes it): load only files you trust.

        Raises:
          ValueError: an unknown task id; ``path`` holds no saved policy, or one trained on another task or with
            other sizes.
        """
        _check_task(task_id)
        path = Path(path)
        if not (path / "network.json").is_file() or not (path / "params.pkl").is_file():
            raise ValueError(f"{path} holds no Brax policy (network.json and params.pkl)")
        config = json.loads((path / "network.json").read_text())
        config.pop("brax_version", None)
        config.pop("framework", None)
        if config.get("task_id") != task_id:
            raise ValueError(f"{path} holds a policy for {config.get('task_id')!r}, not {task_id!r}")
        task = make_task(task_id)
        if (config["observation_size"], config["action_size"]) != (task.observation_dim, task.control_dim):
            raise ValueError(f"{path}: the policy's sizes do not match {task_id}")
        return cls(brax_model.load_params(str(path / "params.pkl")), config)


# ---- when hooks checkpoint and stop ----------------------------------------------------------------------------


class EpochSchedule:
    """Brax's epoch structure for a budget, and at each epoch end whether to checkpoint and whether it is final.

    Args:
      budget: the run's budget.
      offset: env steps before the first training step (SAC's replay prefill; 0 for PPO).
      env_steps_per_step: E, env steps per Brax training step.
      wall_check_env_steps: the wanted epoch length in env steps when a wall-time budget is set.

    Attributes:
      steps_per_epoch: training steps per epoch (Brax's ``training_steps_per_epoch``).
      epochs: epochs (Brax's ``num_evals - 1``).
      num_timesteps: what to pass Brax; the run's env steps when it is not stopped early.
    """

    def __init__(self, budget: Budget, offset: int, env_steps_per_step: int, wall_check_env_steps: int):
        self.budget, self.offset, self.E = budget, offset, env_steps_per_step
        K, E = budget.checkpoints, env_steps_per_step
        m_wall = max(1, round(wall_check_env_steps / E))
        if budget.env_steps is not None:
            if budget.env_steps <= offset:
                raise ValueError(
                    f"budget.env_steps={budget.env_steps} does not exceed the {offset} env steps of the replay prefill"
                )
            c = math.ceil((budget.env_steps - offset) / (K * E))  # training steps per checkpoint interval
            if budget.wall_seconds is None:
                self.steps_per_epoch, self.epochs = c, K
                self._targets = [offset + (i + 1) * c * E for i in range(K)]
            else:
                self.steps_per_epoch = min(c, m_wall)
                self.epochs = math.ceil((budget.env_steps - offset) / (self.steps_per_epoch * E))
                self._targets = budget.checkpoint_steps()
        else:
            self.steps_per_epoch = m_wall
            self.epochs = max(1, (_WALL_ONLY_STEP_CAP - offset) // (m_wall * E))
            self._targets = [budget.wall_seconds * (i + 1) / K for i in range(K)]
        self.num_timesteps = offset + self.epochs * self.steps_per_epoch * E
        self._next = 0

    def at_epoch_end(self, env_steps: int, train_seconds: float) -> tuple[bool, bool, bool]:
        """(checkpoint now, final, stop early) after an epoch ending at ``env_steps`` and ``train_seconds``.

        A checkpoint is due when a target (env steps, or training seconds for a wall-time-only budget) has been
        reached since the last one; the final checkpoint is at the end of Brax's run or once the wall budget is
        spent (then training stops early).
        """
        value = env_steps if self.budget.env_steps is not None else train_seconds
        due = False
        while self._next < len(self._targets) and value >= self._targets[self._next]:
            self._next, due = self._next + 1, True
        out_of_time = self.budget.wall_seconds is not None and train_seconds >= self.budget.wall_seconds
        end = env_steps >= self.num_timesteps
        final = end or out_of_time
        return due or final, final, out_of_time and not end


# ---- the baselines ---------------------------------------------------------------------------------------------


class _BraxBaseline(Baseline):
    """What PPO and SAC share: the table lookup, argument checks, the hooks' bookkeeping.

    Args:
      overrides: hyperparameters that replace the table's for every task (keys of the table's defaults, so not
        ``episode_length``, which is always the task's horizon); they show in :meth:`hyperparameters`.

    Raises:
      ValueError: an unknown key.
    """

    library = "brax"
    policy_class = BraxPolicy
    resumable = False  # Brax's train owns its loop and state (module docstring)

    def __init__(self, overrides: dict | None = None):
        overrides = dict(overrides or {})
        unknown = set(overrides) - set(HYPERPARAMS[self.algorithm]["defaults"])
        if unknown:
            raise ValueError(f"unknown {self.name} hyperparameters {sorted(unknown)}")
        self.overrides = overrides

    def hyperparameters(self, task_id: str) -> dict:
        """The resolved row for ``task_id``: defaults | task row | instance overrides, episode_length = horizon.

        Raises:
          ValueError: an unknown task id.
        """
        _check_task(task_id)
        table = HYPERPARAMS[self.algorithm]
        hp = {**table["defaults"], **table.get(task_id, {}), **self.overrides}
        hp["episode_length"] = int(make_task(task_id).horizon)
        return json.loads(json.dumps(hp))  # a deep, JSON-clean copy (tuples -> lists)

    def _network_config(self, task_id: str, hp: dict) -> dict:
        task = make_task(task_id)
        return {
            "algorithm": self.algorithm,
            "task_id": task_id,
            "observation_size": int(task.observation_dim),
            "action_size": int(task.control_dim),
            "normalize_observations": bool(hp["normalize_observations"]),
            **{key: hp[key] for key in _NETWORK_KEYS[self.algorithm]},
        }

    def fit(
        self,
        task_id: str,
        seed: int,
        budget: Budget,
        hyperparameters: dict,
        callback: Callback | None,
        run_dir,
        saved=None,
    ) -> BraxPolicy:
        """Train with Brax (``seed`` is Brax's) until the budget is spent; returns the last checkpoint's policy.

        See the module docstring for the hooks, the rounding of env steps and the wall-time stop. ``saved`` is
        always None (not resumable).

        Raises:
          ValueError: an env-step budget that the batch structure cannot honour (SAC: not above the replay
            prefill); inconsistent batch sizes.
        """
        run = _Run(self, task_id, hyperparameters, budget, callback, run_dir, time.perf_counter())
        try:
            self._run_brax(seed, hyperparameters, run)
        except _StopTraining:
            pass
        if run.policy is None:  # pragma: no cover  (every run ends with a final checkpoint)
            raise RuntimeError("Brax training ended without a checkpoint")
        return run.policy

    def _trainer_arguments(self, seed: int, run: _Run, network_builder, **arguments) -> dict:
        """The arguments of Brax's ``train``: the row's entries Brax takes as they are, the epoch schedule, the
        network builder with the row's network arguments, one chip, a minimal evaluator; then ``arguments``."""
        hp, schedule = run.hp, run.schedule
        return {
            "environment": brax_envs.get_environment(run.task_id),
            "num_timesteps": schedule.num_timesteps,
            "num_evals": schedule.epochs + 1,
            "action_repeat": 1,
            **{key: hp[key] for key in _TRAINER_KEYS[self.algorithm]},
            "network_factory": functools.partial(network_builder, **_network_kwargs(self.algorithm, hp)),
            "seed": seed,
            "max_devices_per_host": 1,  # one chip per run, like every other baseline
            "num_eval_envs": 1,  # Brax builds its evaluator even when it does not run it; keep it minimal
            **arguments,
        }


@dataclasses.dataclass
class _Run:
    """One training run's state, shared by the Brax hooks."""

    baseline: _BraxBaseline
    task_id: str
    hp: dict
    budget: Budget
    callback: Callback | None
    run_dir: Path | None
    start: float
    setup_seconds: float | None = None
    schedule: EpochSchedule | None = None
    policy: BraxPolicy | None = None
    checkpoints: list = dataclasses.field(default_factory=list)

    def epoch_end(self, env_steps: int, brax_walltime: float, updates: int, get_params) -> None:
        """Checkpoint if due (save, callback); raise :class:`_StopTraining` to stop early."""
        seconds = self.setup_seconds + float(brax_walltime)
        due, final, out_of_time = self.schedule.at_epoch_end(env_steps, seconds)
        if not due:
            return
        self.policy = BraxPolicy(get_params(), self.baseline._network_config(self.task_id, self.hp))
        checkpoint = Checkpoint(env_steps=int(env_steps), updates=int(updates), wall_seconds=seconds, final=final)
        self.checkpoints.append(checkpoint)
        if self.run_dir is not None:
            self.policy.save(self.run_dir / f"policy_{int(env_steps)}")
        stop = bool(self.callback(checkpoint, self.policy)) if self.callback is not None else False
        if out_of_time or (stop and not final):
            raise _StopTraining


class BraxPPO(_BraxBaseline):
    """Brax's PPO (``brax.training.agents.ppo.train``), see the module docstring."""

    name = "brax-ppo"
    algorithm = "ppo"

    def _run_brax(self, seed: int, hp: dict, run: _Run) -> None:
        if (hp["batch_size"] * hp["num_minibatches"]) % hp["num_envs"]:
            raise ValueError("brax PPO needs batch_size * num_minibatches divisible by num_envs")
        E = hp["batch_size"] * hp["unroll_length"] * hp["num_minibatches"]
        run.schedule = EpochSchedule(run.budget, 0, E, hp["wall_check_env_steps"])
        updates_per_step = hp["num_minibatches"] * hp["num_updates_per_batch"]
        latest = {}

        def policy_params_fn(step, make_policy, params):
            del make_policy
            if run.setup_seconds is None:  # Brax's first host callback (step 0): set-up is done
                run.setup_seconds = time.perf_counter() - run.start
            latest["step"], latest["params"] = int(step), params

        def progress_fn(step, metrics):
            step = int(step)
            if latest.get("step") != step:  # pragma: no cover  (brax calls policy_params_fn first)
                raise RuntimeError(f"brax PPO: progress_fn at step {step} without policy_params_fn")
            params = latest["params"]
            run.epoch_end(
                step,
                metrics["training/walltime"],
                step // E * updates_per_step,
                lambda: jax.device_get((params[0], params[1])),  # (normalizer, policy); the value net is not needed
            )

        ppo_train.train(
            **self._trainer_arguments(
                seed,
                run,
                ppo_networks.make_ppo_networks,
                run_evals=False,  # the runner evaluates through the callback
                progress_fn=progress_fn,
                policy_params_fn=policy_params_fn,
            )
        )


class BraxSAC(_BraxBaseline):
    """Brax's SAC (``brax.training.agents.sac.train``), see the module docstring."""

    name = "brax-sac"
    algorithm = "sac"

    def _run_brax(self, seed: int, hp: dict, run: _Run) -> None:
        E = hp["num_envs"]
        prefill = math.ceil(hp["min_replay_size"] / E) * E
        run.schedule = schedule = EpochSchedule(run.budget, prefill, E, hp["wall_check_env_steps"])
        with tempfile.TemporaryDirectory(prefix="cacto_brax_sac_") as logdir:

            def load_params(step):
                params = sac_checkpoint.load(os.path.join(logdir, f"{step:012d}"))
                return params[0], params[1]

            def progress_fn(step, metrics):
                step = int(step)
                if run.setup_seconds is None:  # the evaluation before training (step 0)
                    run.setup_seconds = time.perf_counter() - run.start - float(metrics["eval/epoch_eval_time"])
                    return
                try:
                    run.epoch_end(
                        step,
                        metrics["training/walltime"],
                        (step - prefill) // E * hp["grad_updates_per_step"],
                        lambda: load_params(step),
                    )
                finally:  # Brax writes a checkpoint every epoch; keep none on disk
                    for entry in os.listdir(logdir):
                        shutil.rmtree(os.path.join(logdir, entry), ignore_errors=True)

            sac_train.train(  # sac.train cannot skip its evaluation: it runs on the one evaluation env
                **self._trainer_arguments(
                    seed,
                    run,
                    sac_networks.make_sac_networks,
                    max_replay_size=min(hp["max_replay_size"], schedule.num_timesteps),  # never more is inserted
                    checkpoint_logdir=logdir,
                    progress_fn=progress_fn,
                )
            )


__all__ = ["HYPERPARAMS", "BraxPPO", "BraxSAC", "BraxPolicy", "EpochSchedule"]
