"""PPO and SAC from TorchRL, on cacto's JAX vector env: the ``torchrl-ppo`` and ``torchrl-sac`` baselines.

    from baselines.api import Budget
    from baselines.torchrl_agents import TorchRLPPO, TorchRLPolicy

    policy = TorchRLPPO().train("CactoPointMass-v0", seed=0, budget=Budget(wall_seconds=480, checkpoints=8))
    policy.act(observations)                              # [B, obs_dim] -> [B, m] in [-1, 1], deterministic
    policy.save("runs/pm/policy")                         # policy.json + policy.pt
    TorchRLPolicy.load("runs/pm/policy", "CactoPointMass-v0")

Everything that is RL maths comes from TorchRL (0.15); this module only wires the pieces and keeps the budget:

- Env: ``gym.make_vec(task_id, num_envs=N, vectorization_mode="vector_entry_point")`` -- cacto's
  ``CactoVectorEnv``, one jitted ``vmap`` steps all N sub-envs -- wrapped by ``torchrl.envs.GymWrapper`` (a batched
  env of batch size [N]; its terminal-observation reader restores the final observation of the SAME_STEP autoreset),
  inside a ``TransformedEnv`` with ``RewardSum`` (training returns). PPO adds ``VecNormV2`` + ``ClipTransform(-10,
  10)`` on the observation, as TorchRL's PPO MuJoCo example does. Why this vectorization and not ``SerialEnv`` /
  ``ParallelEnv`` (or ``GymEnv(num_envs=N)``, which builds a gymnasium AsyncVectorEnv): on a 2-core machine a
  worker process per sub-env each imports JAX, compiles the task and pays IPC on every step, and ``SerialEnv`` makes
  N Python-level step calls per step; the JAX vector env makes one call for all N, in-process, and is what a TorchRL
  user gets by wrapping a batched Gymnasium env.
- PPO (``TorchRLPPO``): ``ProbabilisticActor`` with ``TanhNormal`` (actions in [-1, 1]) over an ``MLP`` +
  ``AddStateIndependentNormalScale``; a ``ValueOperator`` critic; ``Collector``; ``GAE`` advantages (recomputed
  every epoch); ``ClipPPOLoss``; a ``ReplayBuffer(LazyTensorStorage, SamplerWithoutReplacement)`` that serves the
  minibatches of each epoch; Adam for actor and critic, learning rate annealed linearly over the budget.
- SAC (``TorchRLSAC``): ``ProbabilisticActor`` with ``TanhNormal`` over an ``MLP`` + ``NormalParamExtractor``; a
  ``ValueOperator`` Q(observation, action), twinned inside ``SACLoss`` (TD(0) value estimator, learned
  temperature); ``SoftUpdate`` target networks; ``Collector`` with uniform random actions for the first
  ``init_random_frames``; ``ReplayBuffer(LazyTensorStorage)``; Adam for actor, critics and temperature.

Hyperparameters (:data:`HYPERPARAMS`): the defaults are TorchRL's published sota-implementations (each key says
where it comes from: ``sota-implementations/ppo/config_mujoco.yaml`` + ``ppo_mujoco.py`` + ``utils_mujoco.py``;
``sota-implementations/sac/config.yaml`` + ``sac.py`` + ``utils.py``), except the number of envs (ours: the examples
run one env; a batched JAX env makes N envs nearly free). Per-task rows override them:

- gamma: the tasks are finite-horizon and undiscounted (the benchmark scores the plain sum of costs over the
  horizon H) with time in the observation, so any gamma <= 1 is well posed. gamma = 1 would match the objective but
  makes PPO's returns and SAC's TD backups span all H steps (high variance, slow bootstrapping); the examples'
  0.99 has an effective horizon of 100 steps and weighs the final (terminal-cost) step of a 200-step task by only
  0.99^199 = 0.14. We use gamma = 1 - 1/H: an effective horizon equal to the task's, the last step weighed e^-1
  (H = 100: 0.99, the default; H = 200: 0.995; H = 250: 0.996). Tasks without a row keep 0.99.
- SAC ``init_random_frames`` 25000 -> 5000 (25 episodes of 200 steps): the examples' value is tuned for 1M-step
  MuJoCo runs; at one update per env step (about 6-12 ms each on one CPU core) cacto's benchmark budget (8
  minutes) gives SAC some 4e4-8e4 env steps, most of which would otherwise be random actions.

Budget (see :mod:`baselines.api`): training stops at the first of ``budget.env_steps`` (transitions summed over the
N sub-envs) or ``budget.wall_seconds`` (training time; it starts when ``train`` is called, so env construction and
JIT compilation count; checkpoint saving and the callback do not). The env-step budget is checked after each
collector batch (``frames_per_batch`` transitions), the wall budget also between gradient updates. So a run
collects whole batches: it may pass ``env_steps`` by less than one batch, and a checkpoint comes at the first batch
boundary at or past each checkpoint step (``Checkpoint.env_steps`` is the actual count; when one batch passes
several checkpoint steps, one callback covers them). For a budget smaller than one batch, ``frames_per_batch`` (and
PPO's ``mini_batch_size``) are cut to the budget; the values actually used are written to
``run_dir/hyperparameters.json`` and into each saved policy. A callback returning True ends training at once (no
further callback); the final callback (``final=True``) comes when a budget is reached.

Resuming (``resumable = True``; :mod:`baselines.api` has the rule): with ``run_dir``, each checkpoint (a batch
boundary) also saves the training state after its callback, ``run_dir/state_<n>/state.pt`` (renamed into place;
``resume.json``): the loss module's ``state_dict`` (actor, critic(s), SAC's target critics and temperature), the
optimizers', the collector's (its frame count, so SAC's random phase is not redone, and the env transforms' state:
PPO's VecNormV2 statistics), SAC's replay buffer (``ReplayBuffer.state_dict``: its storage as allocated, i.e.
``buffer_size`` transitions of ~15 floats, about 60 MB for 1e6; ``buffer_size`` is cut to ``env_steps`` + one
batch under an env-step budget) and the torch RNG state. PPO's buffer holds one batch and is refilled from the next
one, so nothing of it is lost. A resume rebuilds the pieces, loads the states and goes on to the same budget
(resume with the same budget: the batch and buffer sizes derive from it); what it loses: the envs start new
episodes (those under way at the checkpoint are dropped; the env is seeded ``seed + env_steps``).
"""

from __future__ import annotations

import copy
import json
import math
import os
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import AddStateIndependentNormalScale, NormalParamExtractor, TensorDictModule
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.envs import ClipTransform, GymWrapper, RewardSum, TransformedEnv, VecNormV2
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss, SACLoss, SoftUpdate
from torchrl.objectives.value import GAE

import cacto_envs  # noqa: F401  (registers the Cacto* Gymnasium ids)
from baselines.api import (
    EPISODE_DISCOUNT,
    Baseline,
    Budget,
    Callback,
    Checkpoint,
    Policy,
    SavedProgress,
    TrainingClock,
    save_state,
)
from cacto_envs.registry import task_spec

# ---- the hyperparameter table ------------------------------------------------------------------------------------

_PPO_EX = "sota-implementations/ppo/"
_SAC_EX = "sota-implementations/sac/"

#: Where each default comes from (documentation; the values are in HYPERPARAMS).
SOURCES: dict[str, dict[str, str]] = {
    "ppo": {
        "num_envs": "ours (the example runs 1 env; the JAX vector env steps N envs in one call)",
        "frames_per_batch": _PPO_EX + "config_mujoco.yaml collector.frames_per_batch",
        "lr": _PPO_EX + "config_mujoco.yaml optim.lr",
        "anneal_lr": _PPO_EX + "config_mujoco.yaml optim.anneal_lr",
        "adam_eps": _PPO_EX + "ppo_mujoco.py (Adam eps=1e-5)",
        "gamma": _PPO_EX + "config_mujoco.yaml loss.gamma",
        "gae_lambda": _PPO_EX + "config_mujoco.yaml loss.gae_lambda",
        "mini_batch_size": _PPO_EX + "config_mujoco.yaml loss.mini_batch_size",
        "ppo_epochs": _PPO_EX + "config_mujoco.yaml loss.ppo_epochs",
        "clip_epsilon": _PPO_EX + "config_mujoco.yaml loss.clip_epsilon",
        "critic_coef": _PPO_EX + "config_mujoco.yaml loss.critic_coef",
        "entropy_coef": _PPO_EX + "config_mujoco.yaml loss.entropy_coef",
        "loss_critic_type": _PPO_EX + "config_mujoco.yaml loss.loss_critic_type",
        "normalize_advantage": _PPO_EX + "ppo_mujoco.py (ClipPPOLoss normalize_advantage=True)",
        "policy_hidden": _PPO_EX + "utils_mujoco.py (MLP num_cells=[64, 64])",
        "value_hidden": _PPO_EX + "utils_mujoco.py (MLP num_cells=[64, 64])",
        "activation": _PPO_EX + "utils_mujoco.py (torch.nn.Tanh)",
        "policy_init_gain": _PPO_EX + "utils_mujoco.py (orthogonal_ gain 1.0, zero bias)",
        "value_init_gain": _PPO_EX + "utils_mujoco.py (orthogonal_ gain 0.01, zero bias)",
        "scale_lb": _PPO_EX + "utils_mujoco.py (AddStateIndependentNormalScale scale_lb=1e-8)",
        "obs_norm": _PPO_EX + "utils_mujoco.py make_env (VecNorm on the observation)",
        "obs_norm_decay": _PPO_EX + "utils_mujoco.py make_env (VecNorm decay=0.99999)",
        "obs_norm_eps": _PPO_EX + "utils_mujoco.py make_env (VecNorm eps=1e-2)",
        "obs_clip": _PPO_EX + "utils_mujoco.py make_env (ClipTransform low=-10, high=10)",
    },
    "sac": {
        "num_envs": "ours (the example's env_per_collector is 1)",
        "frames_per_batch": _SAC_EX + "config.yaml collector.frames_per_batch",
        "init_random_frames": _SAC_EX + "config.yaml collector.init_random_frames",
        "buffer_size": _SAC_EX + "config.yaml replay_buffer.size",
        "utd_ratio": _SAC_EX + "config.yaml optim.utd_ratio (updates per batch = frames_per_batch * utd_ratio)",
        "gamma": _SAC_EX + "config.yaml optim.gamma",
        "loss_function": _SAC_EX + "config.yaml optim.loss_function",
        "lr": _SAC_EX + "config.yaml optim.lr",
        "weight_decay": _SAC_EX + "config.yaml optim.weight_decay",
        "adam_eps": _SAC_EX + "config.yaml optim.adam_eps",
        "alpha_lr": _SAC_EX + "utils.py make_sac_optimizer (alpha Adam lr=3e-4)",
        "batch_size": _SAC_EX + "config.yaml optim.batch_size",
        "target_update_polyak": _SAC_EX + "config.yaml optim.target_update_polyak (SoftUpdate eps)",
        "alpha_init": _SAC_EX + "config.yaml optim.alpha_init",
        "num_qvalue_nets": _SAC_EX + "utils.py make_loss_module (num_qvalue_nets=2)",
        "target_entropy": "SACLoss default ('auto': -action_dim)",
        "hidden_sizes": _SAC_EX + "config.yaml network.hidden_sizes (actor and critic)",
        "activation": _SAC_EX + "config.yaml network.activation",
        "default_policy_scale": _SAC_EX + "config.yaml network.default_policy_scale (biased_softplus)",
        "scale_lb": _SAC_EX + "config.yaml network.scale_lb",
        "obs_norm": _SAC_EX + "utils.py apply_env_transforms (no observation normalization)",
        "obs_norm_decay": "unused while obs_norm is False (PPO's value)",
        "obs_norm_eps": "unused while obs_norm is False (PPO's value)",
        "obs_clip": "unused while obs_norm is False (PPO's value)",
    },
}

_CACTO_SAC = {"init_random_frames": 5000}  # 25 episodes of 200 steps; see the module docstring

#: algorithm -> {"defaults": the TorchRL examples' values, "tasks": {task_id: overrides}} (see the module docstring
#: for the overrides, SOURCES for where each default comes from).
HYPERPARAMS: dict[str, dict[str, Any]] = {
    "ppo": {
        "defaults": {
            "num_envs": 8,
            "frames_per_batch": 2048,
            "lr": 3e-4,
            "anneal_lr": True,
            "adam_eps": 1e-5,
            "gamma": 0.99,
            "gae_lambda": 0.95,
            "mini_batch_size": 64,
            "ppo_epochs": 10,
            "clip_epsilon": 0.2,
            "critic_coef": 0.25,
            "entropy_coef": 0.0,
            "loss_critic_type": "l2",
            "normalize_advantage": True,
            "policy_hidden": [64, 64],
            "value_hidden": [64, 64],
            "activation": "tanh",
            "policy_init_gain": 1.0,
            "value_init_gain": 0.01,
            "scale_lb": 1e-8,
            "obs_norm": True,
            "obs_norm_decay": 0.99999,
            "obs_norm_eps": 1e-2,
            "obs_clip": 10.0,
        },
        "tasks": {task_id: {"gamma": gamma} for task_id, gamma in EPISODE_DISCOUNT.items()},  # 1 - 1/horizon
    },
    "sac": {
        "defaults": {
            "num_envs": 4,
            "frames_per_batch": 1000,
            "init_random_frames": 25000,
            "buffer_size": 1_000_000,
            "utd_ratio": 1.0,
            "gamma": 0.99,
            "loss_function": "l2",
            "lr": 3e-4,
            "weight_decay": 0.0,
            "adam_eps": 1e-8,
            "alpha_lr": 3e-4,
            "batch_size": 256,
            "target_update_polyak": 0.995,
            "alpha_init": 1.0,
            "num_qvalue_nets": 2,
            "target_entropy": "auto",
            "hidden_sizes": [256, 256],
            "activation": "relu",
            "default_policy_scale": 1.0,
            "scale_lb": 0.1,
            "obs_norm": False,
            "obs_norm_decay": 0.99999,
            "obs_norm_eps": 1e-2,
            "obs_clip": 10.0,
        },
        "tasks": {task_id: {"gamma": gamma, **_CACTO_SAC} for task_id, gamma in EPISODE_DISCOUNT.items()},
    },
}

_ACTIVATIONS = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "leaky_relu": torch.nn.LeakyReLU}
_SAC_KEYS = ("observation", "action", ("next", "observation"), ("next", "reward"), ("next", "done"))
_SAC_KEYS += (("next", "terminated"),)

# ---- networks --------------------------------------------------------------------------------------------------


def _actor_net(config: dict) -> torch.nn.Sequential:
    """The actor's torch module: normalized observation [..., obs_dim] -> (loc, scale) of the TanhNormal, [..., m].

    ``config`` is a policy's ``net`` entry (see :class:`TorchRLPolicy`): ``head`` "state_independent_scale" (PPO:
    MLP -> loc, a learned state-independent scale) or "normal_param_extractor" (SAC: MLP -> 2m, split into loc and
    a biased-softplus scale >= ``scale_lb``).
    """
    obs_dim, m = config["obs_dim"], config["action_dim"]
    act = _ACTIVATIONS[config["activation"]]
    if config["head"] == "state_independent_scale":
        mlp = MLP(in_features=obs_dim, out_features=m, num_cells=list(config["hidden"]), activation_class=act)
        return torch.nn.Sequential(mlp, AddStateIndependentNormalScale(m, scale_lb=config["scale_lb"]))
    if config["head"] == "normal_param_extractor":
        mlp = MLP(in_features=obs_dim, out_features=2 * m, num_cells=list(config["hidden"]), activation_class=act)
        extractor = NormalParamExtractor(
            scale_mapping=f"biased_softplus_{config['default_policy_scale']}", scale_lb=config["scale_lb"]
        )
        return torch.nn.Sequential(mlp, extractor)
    raise ValueError(f"unknown actor head {config['head']!r}")


def _net_entry(obs_dim: int, m: int, hp: dict, hidden, head: str, default_policy_scale) -> dict:
    """A policy's ``net`` entry (see :class:`TorchRLPolicy`) for a run's hyperparameters ``hp``."""
    return {
        "obs_dim": obs_dim,
        "action_dim": m,
        "hidden": list(hidden),
        "activation": hp["activation"],
        "head": head,
        "scale_lb": hp["scale_lb"],
        "default_policy_scale": default_policy_scale,
        "obs_clip": hp["obs_clip"] if hp["obs_norm"] else None,
    }


def _probabilistic_actor(net: torch.nn.Module, m: int, interaction: ExplorationType, **kwargs) -> ProbabilisticActor:
    """``net`` as a TorchRL actor: observation -> TanhNormal(loc, scale) on [-1, 1]^m -> "action"."""
    return ProbabilisticActor(
        TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -torch.ones(m), "high": torch.ones(m), "tanh_loc": False},
        default_interaction_type=interaction,
        **kwargs,
    )


def _orthogonal_init(module: torch.nn.Module, gain: float) -> None:
    for layer in module.modules():
        if isinstance(layer, torch.nn.Linear):
            torch.nn.init.orthogonal_(layer.weight, gain)
            torch.nn.init.zeros_(layer.bias)


# ---- the policy ------------------------------------------------------------------------------------------------


class TorchRLPolicy(Policy):
    """A trained TorchRL actor as a deterministic host policy.

    ``act`` normalizes the observation as training did (``(obs - obs_loc) / obs_scale`` clipped to
    ``[-obs_clip, obs_clip]``, the VecNormV2 statistics frozen at the checkpoint; nothing when the run had no
    observation normalization), runs the actor and returns the TanhNormal's deterministic action (tanh of the
    location), clipped to [-1, 1].

    Saved layout (:meth:`save`), a directory:
      - ``policy.json``: ``framework`` "torchrl", ``algorithm``, ``task_id``, ``net`` (obs_dim, action_dim, hidden,
        activation, head, scale_lb, default_policy_scale, obs_clip), ``hyperparameters`` (those used in training).
      - ``policy.pt``: ``torch.save`` of {"actor": the actor module's state_dict, "obs_loc": [obs_dim] or None,
        "obs_scale": [obs_dim] or None}; load it with ``torch.load(..., weights_only=True)``.

    Args:
      net: the ``net`` entry above.
      actor_state: a state_dict of :func:`_actor_net`'s module for ``net``.
      obs_loc, obs_scale: the observation normalization (both None for none).
      task_id, algorithm: what it was trained on and with.
      hyperparameters: the hyperparameters used in training (JSON-serializable).
    """

    framework = "torchrl"

    def __init__(
        self,
        net: dict,
        actor_state: dict,
        obs_loc: torch.Tensor | None,
        obs_scale: torch.Tensor | None,
        task_id: str,
        algorithm: str,
        hyperparameters: dict,
    ):
        if (obs_loc is None) != (obs_scale is None):
            raise ValueError("obs_loc and obs_scale go together (both None for no normalization)")
        self.net = dict(net)
        self.task_id = task_id
        self.algorithm = algorithm
        self.hyperparameters = copy.deepcopy(hyperparameters)
        module = _actor_net(self.net)
        module.load_state_dict({k: v.detach().clone() for k, v in actor_state.items()})
        module.eval()
        self._module = module
        self._actor = _probabilistic_actor(module, self.net["action_dim"], ExplorationType.DETERMINISTIC)
        self._obs_loc = None if obs_loc is None else obs_loc.detach().clone().float().reshape(-1)
        self._obs_scale = None if obs_scale is None else obs_scale.detach().clone().float().reshape(-1)

    @property
    def obs_dim(self) -> int:
        return int(self.net["obs_dim"])

    @property
    def action_dim(self) -> int:
        return int(self.net["action_dim"])

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions [B, m] (float32, in [-1, 1]) for observations [B, obs_dim].

        Raises:
          ValueError: ``obs`` is not [B, obs_dim] or holds NaN/inf.
        """
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"expected observations of shape [B, {self.obs_dim}], got shape {obs.shape}")
        if not np.all(np.isfinite(obs)):
            raise ValueError("the observations contain NaN or inf")
        x = torch.from_numpy(obs.copy())
        if self._obs_loc is not None:
            clip = float(self.net["obs_clip"])
            x = ((x - self._obs_loc) / self._obs_scale).clamp(-clip, clip)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            td = self._actor(TensorDict({"observation": x}, batch_size=[obs.shape[0]]))
        return td["action"].clamp(-1.0, 1.0).numpy().astype(np.float32, copy=False)

    def save(self, path: str | os.PathLike) -> Path:
        """Write ``policy.json`` and ``policy.pt`` into the directory ``path`` (created); returns it."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        meta = {
            "framework": self.framework,
            "algorithm": self.algorithm,
            "task_id": self.task_id,
            "net": self.net,
            "hyperparameters": self.hyperparameters,
        }
        (path / "policy.json").write_text(json.dumps(meta, indent=1))
        state = {"actor": self._module.state_dict(), "obs_loc": self._obs_loc, "obs_scale": self._obs_scale}
        torch.save(state, path / "policy.pt")
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, task_id: str) -> TorchRLPolicy:
        """The policy :meth:`save` wrote under ``path``.

        Raises:
          FileNotFoundError: ``path`` lacks policy.json or policy.pt.
          ValueError: it was not saved by a TorchRL baseline, or for another task.
        """
        path = Path(path)
        meta = json.loads((path / "policy.json").read_text())
        if meta.get("framework") != cls.framework:
            raise ValueError(f"{path} holds a {meta.get('framework')!r} policy, not a torchrl one")
        if meta["task_id"] != task_id:
            raise ValueError(f"{path} holds a policy for {meta['task_id']!r}, not for {task_id!r}")
        state = torch.load(path / "policy.pt", map_location="cpu", weights_only=True)
        net, hyperparameters = meta["net"], meta["hyperparameters"]
        return cls(
            net, state["actor"], state["obs_loc"], state["obs_scale"], task_id, meta["algorithm"], hyperparameters
        )


# ---- training: shared machinery --------------------------------------------------------------------------------


class _Schedule:
    """When a run checkpoints and stops, for one Budget (see the module docstring)."""

    def __init__(self, budget: Budget, clock: TrainingClock, passed: int = 0):
        self.budget = budget
        self.clock = clock
        steps = budget.checkpoint_steps()
        if steps is not None:
            self._marks, self._by_steps = list(steps), True
        else:
            n = budget.checkpoints
            self._marks, self._by_steps = [budget.wall_seconds * (i + 1) / n for i in range(n)], False
        del self._marks[:passed]  # a resumed run's checkpoints already passed
        self._count = len(self._marks) + passed

    @property
    def passed(self) -> int:
        """The checkpoint marks passed so far (a resumed run's included)."""
        return self._count - len(self._marks)

    def wall_over(self) -> bool:
        return self.budget.wall_seconds is not None and self.clock.elapsed() >= self.budget.wall_seconds

    def over(self, env_steps: int) -> bool:
        steps_over = self.budget.env_steps is not None and env_steps >= self.budget.env_steps
        return steps_over or self.wall_over()

    def due(self, env_steps: int) -> bool:
        """Whether a checkpoint mark has been passed since the last call (consumes the passed marks)."""
        now = env_steps if self._by_steps else self.clock.elapsed()
        passed = False
        while self._marks and now >= self._marks[0]:
            self._marks.pop(0)
            passed = True
        return passed

    def progress(self, env_steps: int) -> float:
        """The fraction of the budget spent (the larger of steps and time), in [0, 1]."""
        fractions = [0.0]
        if self.budget.env_steps is not None:
            fractions.append(env_steps / self.budget.env_steps)
        if self.budget.wall_seconds is not None:
            fractions.append(self.clock.elapsed() / self.budget.wall_seconds)
        return min(1.0, max(fractions))


_STATE_FILE = "state.pt"


def _write_training_state(out: Path, parts: dict) -> None:
    """A training state (module docstring) as ``out/state.pt``; ``parts`` are :meth:`_TorchRLBaseline._build`'s
    pieces with the collector."""
    collector_state = dict(parts["collector"].state_dict())
    collector_state.pop("policy_state_dict", None)  # the loss module's state holds the actor
    buffer = parts.get("buffer")
    state = {
        "loss": parts["loss"].state_dict(),
        "optimizers": [o.state_dict() for o in parts["optimizers"]],
        "collector": collector_state,
        "buffer": None if buffer is None else buffer.state_dict(),
        "torch_rng": torch.get_rng_state(),
    }
    torch.save(state, out / _STATE_FILE)


def _load_training_state(state_dir: Path, parts: dict) -> None:
    """Load :func:`_write_training_state`'s file into freshly built pieces (and the torch RNG)."""
    state = torch.load(state_dir / _STATE_FILE, map_location="cpu", weights_only=False)  # our own file
    parts["loss"].load_state_dict(state["loss"])
    for optimizer, optimizer_state in zip(parts["optimizers"], state["optimizers"], strict=True):
        optimizer.load_state_dict(optimizer_state)
    parts["collector"].load_state_dict(state["collector"], strict=False)
    if state["buffer"] is not None:
        parts["buffer"].load_state_dict(state["buffer"])
    torch.set_rng_state(state["torch_rng"])


def _check_task(task_id: str) -> None:
    """Raise ``gymnasium.error.NameNotFound`` (listing close ids) for an id that is not a registered cacto task."""
    task_spec(task_id)


def _make_env(task_id: str, hp: dict) -> tuple[TransformedEnv, VecNormV2 | None]:
    """The training env (see the module docstring) and its VecNormV2 transform (None without obs_norm)."""
    venv = gym.make_vec(task_id, num_envs=hp["num_envs"], vectorization_mode="vector_entry_point")
    env = GymWrapper(venv)
    if not isinstance(env, TransformedEnv):  # a batched gym env comes back inside a VecGymEnvTransform
        env = TransformedEnv(env)
    vecnorm = None
    if hp["obs_norm"]:
        vecnorm = VecNormV2(
            in_keys=["observation"], decay=hp["obs_norm_decay"], eps=hp["obs_norm_eps"], reduce_batch_dims=True
        )
        env.append_transform(vecnorm)
        env.append_transform(ClipTransform(in_keys=["observation"], low=-hp["obs_clip"], high=hp["obs_clip"]))
    env.append_transform(RewardSum())
    return env, vecnorm


def _round_batch(frames: int, num_envs: int) -> int:
    """``frames`` rounded down to a multiple of ``num_envs`` (at least one step of every sub-env)."""
    return max(num_envs, (frames // num_envs) * num_envs)


class _TorchRLBaseline(Baseline):
    """Shared by TorchRLPPO and TorchRLSAC: the table, validation, env, budget, checkpoints.

    Args:
      overrides: hyperparameters that replace the table's values for every task (keys of the algorithm's
        defaults), e.g. a smaller ``frames_per_batch`` for a quick run. They show in :meth:`hyperparameters`.

    Raises:
      ValueError: an override key the algorithm does not have.
    """

    library = "torchrl"
    policy_class = TorchRLPolicy
    algorithm = ""
    resumable = True

    def __init__(self, overrides: dict | None = None):
        known = HYPERPARAMS[self.algorithm]["defaults"]
        unknown = sorted(set(overrides or {}) - set(known))
        if unknown:
            raise ValueError(f"unknown {self.name} hyperparameters {unknown}; known: {sorted(known)}")
        self.overrides = copy.deepcopy(dict(overrides or {}))

    def hyperparameters(self, task_id: str) -> dict:
        """The resolved hyperparameters for ``task_id``: TorchRL's example defaults < the task's row < overrides.

        Raises:
          gymnasium.error.NameNotFound: ``task_id`` is not a registered cacto task.
        """
        _check_task(task_id)
        table = HYPERPARAMS[self.algorithm]
        hp = {**table["defaults"], **table["tasks"].get(task_id, {}), **self.overrides}
        return copy.deepcopy(hp)

    def _effective(self, hp: dict, budget: Budget) -> dict:
        """``hp`` with the collector batch (and what depends on it) cut to an env-step budget smaller than it."""
        hp = copy.deepcopy(hp)
        fpb = _round_batch(hp["frames_per_batch"], hp["num_envs"])
        if budget.env_steps is not None:
            fpb = min(fpb, _round_batch(-(-budget.env_steps // hp["num_envs"]) * hp["num_envs"], hp["num_envs"]))
        hp["frames_per_batch"] = fpb
        return hp

    def fit(
        self,
        task_id: str,
        seed: int,
        budget: Budget,
        hyperparameters: dict,
        callback: Callback | None,
        run_dir,
        saved: SavedProgress | None = None,
    ) -> TorchRLPolicy:
        """Train on ``task_id`` until ``budget`` is spent (see the module docstring and :mod:`baselines.api`).

        Args:
          task_id: a registered cacto task id.
          seed: seeds torch (inside a forked RNG: the caller's global torch RNG is left as it was) and the env
            (sub-env i starts its episode chain at seed + i).
          budget: env steps and/or wall seconds, and the number of checkpoints.
          hyperparameters: the resolved row (:meth:`hyperparameters`).
          callback: called as ``callback(Checkpoint, TorchRLPolicy)`` at each checkpoint; returning True stops.
          run_dir: when given, ``hyperparameters.json`` (the values used) and each checkpoint's policy
            (``policy_<env_steps>/``, see :meth:`TorchRLPolicy.save`) are written there, and after each callback the
            training state (module docstring).
          saved: the training state in ``run_dir`` to continue (``train(..., resume=True)``), or None.

        Returns:
          The policy at the last checkpoint (final, or the one whose callback stopped training).
        """
        hp = self._effective(hyperparameters, budget)
        if run_dir is not None:
            (run_dir / "hyperparameters.json").write_text(json.dumps(hp, indent=1))
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # a shared CPU: more threads make these small nets slower, not faster
        try:
            with torch.random.fork_rng(devices=[]), warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Support of VecNormV2 for containers with non-empty")
                torch.manual_seed(seed)
                return self._train(task_id, seed, budget, hp, callback, run_dir, saved)
        finally:
            torch.set_num_threads(threads)

    def _train(self, task_id, seed, budget, hp, callback, run_dir, saved=None) -> TorchRLPolicy:
        clock = TrainingClock(0.0 if saved is None else saved.wall_seconds)
        schedule = _Schedule(budget, clock, 0 if saved is None else saved.checkpoints_passed)
        env, vecnorm = _make_env(task_id, hp)
        env.set_seed(seed if saved is None else seed + saved.env_steps)  # a resume: new episodes
        obs_dim = env.observation_spec["observation"].shape[-1]
        m = env.action_spec_unbatched.shape[-1]
        state = {"env_steps": 0, "updates": 0, "policy": None}
        if saved is not None:
            state["env_steps"], state["updates"] = saved.env_steps, saved.updates
        parts = {}

        def checkpoint(actor_net: torch.nn.Module, net: dict, final: bool) -> bool:
            wall = clock.elapsed()
            with clock.paused():
                loc = scale = None
                if vecnorm is not None:
                    loc, scale = vecnorm.loc["observation"], vecnorm.scale["observation"]
                policy = TorchRLPolicy(net, actor_net.state_dict(), loc, scale, task_id, self.algorithm, hp)
                state["policy"] = policy
                if run_dir is not None:
                    policy.save(run_dir / f"policy_{state['env_steps']}")
                ckpt = Checkpoint(
                    env_steps=state["env_steps"], updates=state["updates"], wall_seconds=wall, final=final
                )
                stop = bool(callback(ckpt, policy)) if callback is not None else False
                if run_dir is not None:
                    write = lambda d: _write_training_state(d, parts)  # noqa: E731
                    save_state(run_dir, self.name, task_id, seed, ckpt, schedule.passed, write)
                return stop

        try:
            actor_net, net, collector, learn, pieces = self._build(env, obs_dim, m, hp, schedule, state)
            parts.update(pieces, collector=collector)
            if saved is not None:
                _load_training_state(run_dir / saved.state, parts)
            try:
                for data in collector:
                    learn(data)
                    collector.update_policy_weights_()
                    if self._after_batch(schedule, state, lambda final: checkpoint(actor_net, net, final)):
                        break
            finally:
                collector.shutdown()
        finally:
            if not env.is_closed:
                env.close()
        return state["policy"]

    def _build(self, env, obs_dim: int, m: int, hp: dict, schedule: _Schedule, state: dict):
        """The algorithm's pieces: (actor module, its ``net`` entry, the collector, ``learn(batch)``, the pieces
        of its training state: {"loss": the loss module, "optimizers": [...], "buffer": a buffer to keep or None}).

        ``learn`` counts the batch's env steps into ``state["env_steps"]`` and its gradient steps into
        ``state["updates"]``, and updates the networks from it.
        """
        raise NotImplementedError

    @staticmethod
    def _after_batch(schedule: _Schedule, state: dict, do_checkpoint) -> bool:
        """Checkpoint if a mark was passed or the budget is spent; whether training ends now."""
        final = schedule.over(state["env_steps"])
        due = schedule.due(state["env_steps"])
        if final or due:
            stop = do_checkpoint(final)
            return stop or final
        return False


# ---- PPO -------------------------------------------------------------------------------------------------------


class TorchRLPPO(_TorchRLBaseline):
    """PPO (clipped objective, GAE) from TorchRL's components; see the module docstring."""

    name = "torchrl-ppo"
    algorithm = "ppo"

    def _effective(self, hp: dict, budget: Budget) -> dict:
        hp = super()._effective(hp, budget)
        hp["mini_batch_size"] = min(hp["mini_batch_size"], hp["frames_per_batch"])
        return hp

    def _build(self, env, obs_dim, m, hp, schedule, state):
        act = _ACTIVATIONS[hp["activation"]]
        net = _net_entry(obs_dim, m, hp, hp["policy_hidden"], "state_independent_scale", None)
        actor_net = _actor_net(net)
        _orthogonal_init(actor_net, hp["policy_init_gain"])
        actor = _probabilistic_actor(
            actor_net, m, ExplorationType.RANDOM, spec=env.full_action_spec_unbatched, return_log_prob=True
        )
        value_mlp = MLP(in_features=obs_dim, out_features=1, num_cells=list(hp["value_hidden"]), activation_class=act)
        _orthogonal_init(value_mlp, hp["value_init_gain"])
        critic = ValueOperator(value_mlp, in_keys=["observation"])

        advantage = GAE(gamma=hp["gamma"], lmbda=hp["gae_lambda"], value_network=critic, average_gae=False)
        loss_module = ClipPPOLoss(
            actor_network=actor,
            critic_network=critic,
            clip_epsilon=hp["clip_epsilon"],
            entropy_coeff=hp["entropy_coef"],
            critic_coeff=hp["critic_coef"],
            loss_critic_type=hp["loss_critic_type"],
            normalize_advantage=hp["normalize_advantage"],
        )
        actor_optim = torch.optim.Adam(actor.parameters(), lr=hp["lr"], eps=hp["adam_eps"])
        critic_optim = torch.optim.Adam(critic.parameters(), lr=hp["lr"], eps=hp["adam_eps"])
        fpb = hp["frames_per_batch"]
        buffer = ReplayBuffer(
            storage=LazyTensorStorage(fpb), sampler=SamplerWithoutReplacement(), batch_size=hp["mini_batch_size"]
        )
        collector = Collector(env, actor, frames_per_batch=fpb, total_frames=-1, auto_register_policy_transforms=False)

        def learn(data):
            env_steps_before = state["env_steps"]
            state["env_steps"] += data.numel()
            for _ in range(hp["ppo_epochs"]):
                if schedule.wall_over():
                    break
                with torch.no_grad():
                    data = advantage(data)
                buffer.extend(data.reshape(-1))
                for batch in buffer:
                    if schedule.wall_over():
                        break
                    if hp["anneal_lr"]:
                        lr = hp["lr"] * (1.0 - schedule.progress(env_steps_before))
                        for group in (*actor_optim.param_groups, *critic_optim.param_groups):
                            group["lr"] = lr
                    loss = loss_module(batch)
                    (loss["loss_objective"] + loss["loss_entropy"] + loss["loss_critic"]).backward()
                    actor_optim.step()
                    critic_optim.step()
                    actor_optim.zero_grad(set_to_none=True)
                    critic_optim.zero_grad(set_to_none=True)
                    state["updates"] += 1

        return actor_net, net, collector, learn, {"loss": loss_module, "optimizers": [actor_optim, critic_optim]}


# ---- SAC -------------------------------------------------------------------------------------------------------


class TorchRLSAC(_TorchRLBaseline):
    """SAC (twin Q, learned temperature, soft target updates) from TorchRL's components; see the module docstring."""

    name = "torchrl-sac"
    algorithm = "sac"

    def _effective(self, hp: dict, budget: Budget) -> dict:
        hp = super()._effective(hp, budget)
        fpb = hp["frames_per_batch"]
        # the collector's random phase covers whole batches; updates start once it is over
        hp["init_random_frames"] = math.ceil(hp["init_random_frames"] / fpb) * fpb
        if budget.env_steps is not None:  # no storage beyond what the run can fill
            hp["buffer_size"] = min(hp["buffer_size"], budget.env_steps + fpb)
        return hp

    def _build(self, env, obs_dim, m, hp, schedule, state):
        act = _ACTIVATIONS[hp["activation"]]
        net = _net_entry(obs_dim, m, hp, hp["hidden_sizes"], "normal_param_extractor", hp["default_policy_scale"])
        actor_net = _actor_net(net)
        actor = _probabilistic_actor(actor_net, m, ExplorationType.RANDOM, spec=env.full_action_spec_unbatched)
        q_mlp = MLP(in_features=obs_dim + m, out_features=1, num_cells=list(hp["hidden_sizes"]), activation_class=act)
        qvalue = ValueOperator(q_mlp, in_keys=["action", "observation"])

        loss_module = SACLoss(
            actor_network=actor,
            qvalue_network=qvalue,
            num_qvalue_nets=hp["num_qvalue_nets"],
            loss_function=hp["loss_function"],
            alpha_init=hp["alpha_init"],
            target_entropy=hp["target_entropy"],
            delay_actor=False,
            delay_qvalue=True,
        )
        loss_module.make_value_estimator(gamma=hp["gamma"])
        target_updater = SoftUpdate(loss_module, eps=hp["target_update_polyak"])
        adam = {"lr": hp["lr"], "weight_decay": hp["weight_decay"], "eps": hp["adam_eps"]}
        optimizers = [
            torch.optim.Adam(list(loss_module.actor_network_params.flatten_keys().values()), **adam),
            torch.optim.Adam(list(loss_module.qvalue_network_params.flatten_keys().values()), **adam),
            torch.optim.Adam([loss_module.log_alpha], lr=hp["alpha_lr"]),
        ]
        fpb = hp["frames_per_batch"]
        buffer = ReplayBuffer(storage=LazyTensorStorage(hp["buffer_size"]), batch_size=hp["batch_size"])
        collector = Collector(
            env,
            actor,
            frames_per_batch=fpb,
            total_frames=-1,
            init_random_frames=hp["init_random_frames"],
            auto_register_policy_transforms=False,
        )
        updates_per_batch = max(1, int(fpb * hp["utd_ratio"]))

        def learn(data):
            state["env_steps"] += data.numel()
            buffer.extend(data.reshape(-1).select(*_SAC_KEYS))
            if state["env_steps"] < hp["init_random_frames"]:
                return
            for _ in range(updates_per_batch):
                if schedule.wall_over():
                    break
                loss = loss_module(buffer.sample())
                (loss["loss_actor"] + loss["loss_qvalue"] + loss["loss_alpha"]).backward()
                for optimizer in optimizers:
                    optimizer.step()
                    optimizer.zero_grad(set_to_none=True)
                target_updater.step()
                state["updates"] += 1

        return actor_net, net, collector, learn, {"loss": loss_module, "optimizers": optimizers, "buffer": buffer}


__all__ = ["HYPERPARAMS", "SOURCES", "TorchRLPPO", "TorchRLSAC", "TorchRLPolicy"]
