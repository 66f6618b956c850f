"""Stable-Baselines3 PPO and SAC as :class:`baselines.api.Baseline`s: ``SB3PPO`` ("sb3-ppo"), ``SB3SAC`` ("sb3-sac").

What is built: SB3's own :class:`stable_baselines3.PPO` and :class:`stable_baselines3.SAC` (``MlpPolicy``), trained
on our Gymnasium env (``gym.make(task_id)``, e.g. ``CactoPointMass-v0``) vectorized the way SB3 users do it,
``make_vec_env(task_id, n_envs, seed, vec_env_cls=DummyVecEnv)`` (each sub-env in SB3's ``Monitor``), wrapped in
SB3's ``VecNormalize`` where the table says so. Nothing of the algorithms is re-implemented here: this module
resolves the hyperparameters, enforces the :class:`~baselines.api.Budget` with an SB3 ``BaseCallback``, and wraps
the trained model as a deterministic host-side :class:`SB3Policy`.

Hyperparameters (:data:`HYPERPARAMS`, resolved by ``hyperparameters(task_id)`` and written into every result):

- PPO: SB3 2.9.2's defaults (``PPO.__init__``, ``ActorCriticPolicy``: lr 3e-4, batch 64, 10 epochs, GAE 0.95,
  clip 0.2, pi/vf nets [64, 64] tanh), run the rl-zoo way for continuous control: 8 envs x ``n_steps`` 256 (a
  rollout of 2048 transitions, SB3's default rollout size) and ``VecNormalize`` of observations and rewards
  (rl-zoo's ``normalize: true``, set on every continuous-control PPO row of its ``hyperparams/ppo.yml``:
  BipedalWalker-v3, the PyBullet and MuJoCo rows). Normalizing matters here: the observations are raw states
  (positions up to 15 m, the time up to 10 s) that would saturate tanh layers, and episode returns reach the
  hundreds.
- SAC: SB3 2.9.2's defaults (``SAC.__init__``, ``SACPolicy``: lr 3e-4, buffer 1e6, batch 256, tau 0.005, one
  gradient step per env step, entropy coefficient "auto", nets [256, 256] ReLU) with rl-zoo's MuJoCo row
  (``hyperparams/sac.yml``: the defaults plus ``learning_starts`` 10000), one env, no normalization (as rl-zoo's
  SAC rows). CactoToy1D-v0 takes rl-zoo's Pendulum-v1 SAC row instead (lr 1e-3, SB3's ``learning_starts`` 100):
  a comparably small task.
- gamma: the tasks' objective is the UNdiscounted sum of rewards over a fixed horizon T (100-250 steps) that ends
  in a true termination, with the time t in the observation, so gamma = 1 would be unbiased but gives
  high-variance value targets that scale with T. Each task's row sets gamma = 1 - 1/T (an effective horizon of
  exactly one episode; the last step keeps weight gamma^T ~ e^-1): 0.99 for T = 100 (SB3's default),
  0.995 for T = 200 (CactoPointMass-v0, CactoDubinsCar-v0), 0.996 for T = 250 (CactoReacher-v0). A task without
  a row (e.g. a third-party one) gets SB3's 0.99.
- Both: ``device`` "cpu" (these MLPs are faster on CPU than on a GPU) and one torch thread while training
  (``torch_num_threads``; the machines are shared, and SB3 runs 6-10x slower with more threads on 2 cores).

Budget and checkpoints: ``Budget.env_steps`` counts transitions over all envs (SB3's ``num_timesteps``); steps
advance by ``n_envs`` per vector step, so training stops at the first multiple of ``n_envs`` >= ``env_steps``.
The wall-time budget and the checkpoints are checked after every vector step (PPO's update phase, between
rollouts, is not interrupted). ``Checkpoint.updates`` counts gradient steps (optimizer steps of PPO's
actor-critic, of SAC's critics). ``Checkpoint.wall_seconds`` is training time: from the start of ``train`` (env
construction and the env's JIT compilation included) minus the time spent at checkpoints (taking the snapshot,
saving it to ``run_dir``, the user's callback).

Resuming (``resumable = True``; :mod:`baselines.api` has the rule): with ``run_dir``, each checkpoint also saves
the training state (``run_dir/state_<n>/``, renamed into place, and ``resume.json``), at the next rollout start
after the checkpoint's callback (PPO: once the rollout under way is collected and trained on, so no collected
data is lost; SAC: after the next step's gradient update), or at once when training ends there (a final
checkpoint, a callback asking to stop):
``model.zip`` (SB3's ``model.save``: the networks, their optimizers, ``num_timesteps``, SAC's entropy coefficient
and its optimizer, the update count), ``replay_buffer.pkl`` (SAC, SAC + HER: ``save_replay_buffer``; it is
written whole at every checkpoint, its allocated size: about 60 MB for the 1e6 transitions of the point mass's
row, which stays in the scratch directory), ``vecnormalize.pkl`` (PPO: ``VecNormalize.save``, the running
statistics) and ``rng.pkl`` (python's, numpy's and torch's global RNG states and the action space's); the
counters (``resume.json``) are those at the save. A resume
loads them (``PPO.load`` / ``SAC.load`` with the new env; ``load_replay_buffer``) and continues ``learn`` with
``reset_num_timesteps=False`` to the same budget, its step and time budgets counted from the saved ones. It is a
continuation, not the uninterrupted run bit for bit: the envs start new episodes (the episodes under way at the
checkpoint are dropped, the new ones seeded ``seed + env_steps``); a PPO run stopped by its callback drops the
part of the rollout collected before that checkpoint (those env steps stay counted), and SB3's episode
statistics start anew.

Policies: the policy given to a callback (and returned by ``train``) is a snapshot of the model at that moment
(an SB3 save/load round trip in memory, plus a copy of the ``VecNormalize`` statistics), so later training does
not change it. :meth:`SB3Policy.save` writes a directory with ``model.zip`` (a normal SB3 zip:
``PPO.load(dir / "model.zip")``), ``vecnormalize.pkl`` when observations are normalized (SB3's
``VecNormalize.save``; ``VecNormalize.load(path, venv)`` reads it) and ``policy.json`` (algorithm, task id).
:meth:`SB3Policy.save_compact` writes SAC's actor alone instead of the model (``actor.pth``, SB3's
``Actor.save``: about 0.3 MB for [256, 256], against 1.4 MB for the model with its critics and optimizers);
:meth:`SB3Policy.load` reads either.
"""

from __future__ import annotations

import copy
import io
import json
import os
import pickle
import random
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch
import torch._dynamo  # noqa: F401  (torch's optimizers import it on first use: seconds, paid here, not in training)
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from stable_baselines3.sac.policies import Actor

import cacto_envs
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

# ---- the hyperparameter table ------------------------------------------------------------------------------------

#: SB3's normalization wrapper as rl-zoo's ``normalize: true`` builds it (VecNormalize's defaults; its gamma is the
#: algorithm's, as rl-zoo passes it).
_VEC_NORMALIZE = {"norm_obs": True, "norm_reward": True, "clip_obs": 10.0, "clip_reward": 10.0}

#: algorithm -> {"defaults": the row every task starts from, "tasks": {task_id: overrides}}. Keys are SB3 constructor
#: arguments, except: ``n_envs`` (DummyVecEnv sub-envs), ``normalize`` (VecNormalize kwargs, or None for none),
#: ``policy_kwargs.activation_fn`` (a name: "tanh", "relu", "elu"), ``torch_num_threads`` (torch threads while
#: training). Everything is JSON-serializable.
HYPERPARAMS: dict[str, dict[str, Any]] = {
    "ppo": {
        "defaults": {
            "policy": "MlpPolicy",
            # SB3 2.9.2 PPO.__init__ defaults
            "learning_rate": 3e-4,
            "batch_size": 64,
            "n_epochs": 10,
            "gamma": 0.99,
            "gae_lambda": 0.95,
            "clip_range": 0.2,
            "clip_range_vf": None,
            "normalize_advantage": True,
            "ent_coef": 0.0,
            "vf_coef": 0.5,
            "max_grad_norm": 0.5,
            "use_sde": False,
            "target_kl": None,
            # SB3 2.9.2 ActorCriticPolicy defaults for a flat Box observation
            "policy_kwargs": {
                "net_arch": {"pi": [64, 64], "vf": [64, 64]},
                "activation_fn": "tanh",
                "log_std_init": 0.0,
                "ortho_init": True,
            },
            # rl-zoo style for continuous control (hyperparams/ppo.yml runs 8-16 envs, e.g. ReacherBulletEnv-v0 8):
            # 8 envs x 256 steps = 2048 transitions per rollout, SB3's default rollout (1 env x n_steps 2048)
            "n_envs": 8,
            "n_steps": 256,
            # rl-zoo `normalize: true` (every continuous-control PPO row of hyperparams/ppo.yml)
            "normalize": dict(_VEC_NORMALIZE),
            # ours: small MLPs run faster on CPU; one torch thread on shared machines
            "device": "cpu",
            "torch_num_threads": 1,
        },
        "tasks": {task_id: {"gamma": gamma} for task_id, gamma in EPISODE_DISCOUNT.items()},  # (module docstring)
    },
    "sac": {
        "defaults": {
            "policy": "MlpPolicy",
            # SB3 2.9.2 SAC.__init__ defaults
            "learning_rate": 3e-4,
            "buffer_size": 1_000_000,
            "batch_size": 256,
            "tau": 0.005,
            "gamma": 0.99,
            "train_freq": 1,
            "gradient_steps": 1,
            "n_steps": 1,
            "ent_coef": "auto",
            "target_update_interval": 1,
            "target_entropy": "auto",
            "use_sde": False,
            # SB3 2.9.2 SACPolicy defaults
            "policy_kwargs": {"net_arch": [256, 256], "activation_fn": "relu"},
            # rl-zoo hyperparams/sac.yml MuJoCo rows (HalfCheetah-v3 etc.): SB3 defaults + learning_starts 10000
            "learning_starts": 10_000,
            # SB3's usual SAC setup: one env, no normalization (rl-zoo's SAC rows)
            "n_envs": 1,
            "normalize": None,
            "device": "cpu",
            "torch_num_threads": 1,
        },
        "tasks": {  # gamma = 1 - 1/horizon (module docstring)
            **{task_id: {"gamma": gamma} for task_id, gamma in EPISODE_DISCOUNT.items()},
            # rl-zoo hyperparams/sac.yml Pendulum-v1 row: lr 1e-3, SB3's learning_starts 100 (a small task)
            "CactoToy1D-v0": {
                "gamma": EPISODE_DISCOUNT["CactoToy1D-v0"],
                "learning_rate": 1e-3,
                "learning_starts": 100,
            },
        },
    },
}

_ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}
_ACTIVATIONS: dict[str, type[torch.nn.Module]] = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}
#: the table keys that are not SB3 constructor arguments
_OWN_KEYS = ("n_envs", "normalize", "torch_num_threads")

_MODEL_FILE = "model.zip"
#: a compact SAC policy's file instead of model.zip: SB3's ``Actor.save`` (``Actor.load`` reads it)
_ACTOR_FILE = "actor.pth"
_VECNORM_FILE = "vecnormalize.pkl"
_META_FILE = "policy.json"
#: a training state's files besides model.zip and vecnormalize.pkl (see the module docstring)
_BUFFER_FILE = "replay_buffer.pkl"
_RNG_FILE = "rng.pkl"


def resolve_hyperparameters(algorithm: str, task_id: str) -> dict:
    """The table row of ``(task_id, algorithm)``: the algorithm's defaults updated by the task's overrides.

    Args:
      algorithm: "ppo" or "sac".
      task_id: a Gymnasium id.

    Returns:
      A fresh, JSON-serializable dict (``policy_kwargs`` merged key by key).

    Raises:
      KeyError: an unknown algorithm.
    """
    if algorithm not in HYPERPARAMS:
        raise KeyError(f"unknown algorithm {algorithm!r}; choose one of {', '.join(HYPERPARAMS)}")
    row = copy.deepcopy(HYPERPARAMS[algorithm]["defaults"])
    overrides = copy.deepcopy(HYPERPARAMS[algorithm]["tasks"].get(task_id, {}))
    policy_kwargs = {**row.pop("policy_kwargs", {}), **overrides.pop("policy_kwargs", {})}
    row.update(overrides)
    row["policy_kwargs"] = policy_kwargs
    return row


def _check_task_id(task_id: str) -> None:
    """Raise gymnasium's own error (``NameNotFound`` etc.) for an id it does not know."""
    if not isinstance(task_id, str):
        raise TypeError(f"a task id is a string, got {type(task_id).__name__}")
    gym.spec(task_id)


# ---- the policy ----------------------------------------------------------------------------------------------------


def write_policy_dir(out: Path, model: BaseAlgorithm | Actor, meta: dict, actor_only: bool = False) -> None:
    """Write ``model.zip`` (SB3's ``model.save``), or with ``actor_only`` SAC's ``actor.pth`` (SB3's
    ``Actor.save``), and ``policy.json`` (``meta`` with the SB3 version) into ``out`` (created if needed): the
    directory layout of every SB3 policy here. ``model``: a SAC or PPO model, or a SAC actor (``actor_only``)."""
    out.mkdir(parents=True, exist_ok=True)
    if actor_only:
        (model.actor if isinstance(model, BaseAlgorithm) else model).save(str(out / _ACTOR_FILE))
    else:
        model.save(out / _MODEL_FILE)
    meta = {**meta, "stable_baselines3": stable_baselines3.__version__}
    (out / _META_FILE).write_text(json.dumps(meta, indent=1) + "\n")


def read_policy_meta(root: Path, writer: str) -> dict:
    """The ``policy.json`` of a directory that ``writer``'s save wrote (see :func:`write_policy_dir`).

    Raises:
      FileNotFoundError: ``root`` lacks ``policy.json``, or both ``model.zip`` and ``actor.pth``.
    """
    if not (root / _META_FILE).is_file() or not ((root / _MODEL_FILE).is_file() or (root / _ACTOR_FILE).is_file()):
        raise FileNotFoundError(
            f"{root} is not a directory written by {writer}.save ({_META_FILE}, {_MODEL_FILE} or {_ACTOR_FILE})"
        )
    return json.loads((root / _META_FILE).read_text())


def read_policy_model(root: Path, load_model: Callable[[Path], BaseAlgorithm]) -> BaseAlgorithm | Actor:
    """The model of a policy directory: its SAC actor (``actor.pth``, on the CPU) when it holds one, else
    ``load_model(root / "model.zip")``."""
    if (root / _ACTOR_FILE).is_file():
        return Actor.load(str(root / _ACTOR_FILE), device="cpu")
    return load_model(root / _MODEL_FILE)


class SB3Policy(Policy):
    """A trained SB3 PPO or SAC model as a deterministic host-side policy.

    Actions are SB3's ``model.predict(obs, deterministic=True)`` (PPO: the Gaussian mean clipped to the action
    space; SAC: tanh of the mean), of observations normalized with the training run's ``VecNormalize``
    statistics when it had one, clipped to [-1, 1] as float32.

    Args:
      model: the SB3 algorithm (PPO or SAC), or a SAC ``Actor`` (a compact policy); it is used, not copied.
      algorithm: "ppo" or "sac".
      task_id: the task the model was trained on.
      vec_normalize: the observation statistics: the training run's ``VecNormalize`` (attached to its venv; its
        current statistics are copied), or the bytes SB3's ``VecNormalize.save`` writes, or None (no normalization).
    """

    framework = "sb3"

    def __init__(
        self,
        model: BaseAlgorithm | Actor,
        algorithm: str,
        task_id: str,
        vec_normalize: VecNormalize | bytes | None = None,
    ):
        if algorithm not in _ALGORITHMS:
            raise ValueError(f"unknown algorithm {algorithm!r}; choose one of {', '.join(_ALGORITHMS)}")
        self._model = model
        self.algorithm = algorithm
        self.task_id = task_id
        # SB3's own pickle of VecNormalize (venv dropped): saved as is, unpickled for the statistics
        self._vec_normalize_bytes: bytes | None = None
        self._obs_normalizer: VecNormalize | None = None
        if vec_normalize is not None:
            raw = vec_normalize if isinstance(vec_normalize, bytes) else pickle.dumps(vec_normalize)
            normalizer = pickle.loads(raw)
            if normalizer.norm_obs:
                normalizer.training = False
                self._vec_normalize_bytes, self._obs_normalizer = raw, normalizer
        self._obs_dim = int(np.prod(model.observation_space.shape))
        self._act_dim = int(np.prod(model.action_space.shape))

    @property
    def model(self) -> BaseAlgorithm | Actor:
        """The SB3 model (``PPO`` or ``SAC``, without an env), or SAC's ``Actor`` for a compact policy."""
        return self._model

    @property
    def obs_normalizer(self) -> VecNormalize | None:
        """The ``VecNormalize`` (no venv) whose statistics normalize observations, or None."""
        return self._obs_normalizer

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions [B, m] in [-1, 1] (float32) for observations [B, obs_dim].

        Raises:
          ValueError: ``obs`` is not 2-D with ``obs_dim`` columns.
        """
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self._obs_dim:
            raise ValueError(f"expected observations of shape [B, {self._obs_dim}], got {obs.shape}")
        if self._obs_normalizer is not None:
            obs = self._obs_normalizer.normalize_obs(obs).astype(np.float32)
        actions, _ = self._model.predict(obs, deterministic=True)
        actions = np.asarray(actions, dtype=np.float32).reshape(obs.shape[0], self._act_dim)
        return np.clip(actions, -1.0, 1.0)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the policy into the directory ``path`` (created if needed); returns that directory.

        It holds ``model.zip`` (SB3's ``model.save``: ``PPO.load`` / ``SAC.load`` read it; a compact policy's
        ``actor.pth`` instead), ``vecnormalize.pkl`` when observations are normalized (SB3's ``VecNormalize.save``)
        and ``policy.json`` (algorithm, task id, versions).
        """
        return self._save(Path(path), actor_only=not isinstance(self._model, BaseAlgorithm))

    def save_compact(self, path: str | os.PathLike) -> Path:
        """:meth:`save`, with SAC's actor alone (``actor.pth``: SB3's ``Actor.save``) in place of ``model.zip``."""
        return self._save(Path(path), actor_only=self.algorithm == "sac")

    def _save(self, out: Path, actor_only: bool) -> Path:
        meta = {
            "framework": self.framework,
            "algorithm": self.algorithm,
            "task_id": self.task_id,
            "obs_normalization": self._obs_normalizer is not None,
        }
        write_policy_dir(out, self._model, meta, actor_only)
        if self._vec_normalize_bytes is not None:  # = VecNormalize.save (a pickle of the wrapper without its venv)
            (out / _VECNORM_FILE).write_bytes(self._vec_normalize_bytes)
        return out

    @classmethod
    def load(cls, path: str | os.PathLike, task_id: str) -> SB3Policy:
        """The policy that :meth:`save` wrote into the directory ``path`` (loaded on the CPU).

        Raises:
          FileNotFoundError: ``path`` is not such a directory.
          ValueError: the policy was trained on another task, or its spaces do not fit ``task_id``'s env.
        """
        root = Path(path)
        meta = read_policy_meta(root, "SB3Policy")
        if meta.get("task_id") != task_id:
            raise ValueError(f"the policy in {root} was trained on {meta.get('task_id')!r}, not {task_id!r}")
        algorithm = meta["algorithm"]
        model = read_policy_model(root, lambda zip_path: _ALGORITHMS[algorithm].load(zip_path, device="cpu"))
        # VecNormalize.load(path, venv) without the venv: the statistics are all a policy needs
        normalizer = (root / _VECNORM_FILE).read_bytes() if meta.get("obs_normalization") else None
        if task_id in cacto_envs.list_tasks():  # a cacto task: check the shapes without building an env
            task = cacto_envs.make_task(task_id)
            want = ((task.observation_dim,), (task.control_dim,))
            got = (tuple(model.observation_space.shape), tuple(model.action_space.shape))
            if got != want:
                raise ValueError(f"the policy's (observation, action) shapes {got} do not fit {task_id} {want}")
        return cls(model, algorithm, task_id, normalizer)


def _snapshot(model: BaseAlgorithm, algorithm: str, task_id: str, vec_normalize: VecNormalize | None) -> SB3Policy:
    """An independent copy of ``model`` (SB3 save/load in memory) and of its VecNormalize statistics."""
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    clone = _ALGORITHMS[algorithm].load(buffer, device="cpu")
    return SB3Policy(clone, algorithm, task_id, vec_normalize)


# ---- training states (resume) ----------------------------------------------------------------------------------


def _write_training_state(out: Path, model: BaseAlgorithm, vec_normalize: VecNormalize | None) -> None:
    """The files of a training state (module docstring) into the directory ``out``."""
    model.save(out / _MODEL_FILE)
    if getattr(model, "replay_buffer", None) is not None:
        model.save_replay_buffer(out / _BUFFER_FILE)
    if vec_normalize is not None:
        vec_normalize.save(str(out / _VECNORM_FILE))
    space = model.action_space
    rng = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
        "action_space": space.np_random.bit_generator.state if space is not None else None,
    }
    (out / _RNG_FILE).write_bytes(pickle.dumps(rng))


def _load_training_state(algorithm: str, state_dir: Path, venv) -> BaseAlgorithm:
    """The model of a training state, on ``venv``, with its replay buffer and the saved RNG states."""
    model = _ALGORITHMS[algorithm].load(state_dir / _MODEL_FILE, env=venv, device="cpu")
    if (state_dir / _BUFFER_FILE).is_file():
        with warnings.catch_warnings():  # HER truncates the episode under way at the save: right, the envs restart
            warnings.filterwarnings("ignore", message="The last trajectory in the replay buffer will be truncated")
            model.load_replay_buffer(state_dir / _BUFFER_FILE)
    model._last_obs = None  # saved with the model; the new envs start new episodes (learn resets them)
    rng = pickle.loads((state_dir / _RNG_FILE).read_bytes())
    random.setstate(rng["python"])
    np.random.set_state(rng["numpy"])
    torch.set_rng_state(rng["torch"])
    if rng["action_space"] is not None:
        model.action_space.np_random.bit_generator.state = rng["action_space"]
    return model


# ---- budget and checkpoints ----------------------------------------------------------------------------------------


class _BudgetCallback(BaseCallback):
    """Stops SB3's ``learn`` at the budget and runs the checkpoints (see the module docstring).

    After each vector step: once the step or time budget is reached, the final checkpoint runs and training stops;
    otherwise the intermediate checkpoint targets passed since the last step (env-step counts, or training times
    for a wall-time-only budget) run ONE checkpoint. A user callback returning True stops training there.

    Args:
      budget: the run's budget.
      clock: the training clock (the checkpoints' time is excluded from it).
      user_callback: the user's ``callback(Checkpoint, SB3Policy)`` or None.
      run_dir: where each checkpoint's policy is saved first, or None.
      snapshot: model -> an independent policy of it (``SB3Baseline.snapshot`` with the run's task and
        VecNormalize).
      updates: a one-element list, incremented by an optimizer hook (the gradient steps so far).
      save_training_state: ``save_training_state(counters, checkpoints passed)``, or None: called at the rollout
        start after a checkpoint, or at once when training ends at the checkpoint (final, or stopped).
      passed: the intermediate checkpoints already passed (a resumed run's).
    """

    def __init__(
        self,
        budget: Budget,
        clock: TrainingClock,
        user_callback: Callback | None,
        run_dir: Path | None,
        snapshot: Callable[[BaseAlgorithm], Policy],
        updates: list[int],
        save_training_state: Callable[[Checkpoint, int], None] | None = None,
        passed: int = 0,
    ):
        super().__init__(verbose=0)
        self.budget, self.clock, self.user_callback, self.run_dir = budget, clock, user_callback, run_dir
        self.snapshot, self.updates, self.save_training_state = snapshot, updates, save_training_state
        steps = budget.checkpoint_steps()
        if steps is not None:
            self._targets = [float(s) for s in steps[:-1]]  # the last one is the end: the final checkpoint
            self._by_steps = True
        else:
            k = budget.checkpoints
            self._targets = [budget.wall_seconds * (i + 1) / k for i in range(k - 1)]
            self._by_steps = False
        self._next = passed
        self._calls = passed  # the checkpoints called back (a resumed run's count on)
        self._pending = False  # a checkpoint's training state waits for the next rollout start
        self.checkpoints: list[Checkpoint] = []
        self.policy_at_stop: Policy | None = None
        self.finished = False  # a final checkpoint ran, or the user callback stopped training

    def _on_step(self) -> bool:
        wall = self.clock.elapsed()
        steps = self.num_timesteps
        b = self.budget
        if (b.env_steps is not None and steps >= b.env_steps) or (
            b.wall_seconds is not None and wall >= b.wall_seconds
        ):
            self.checkpoint(wall, final=True)
            return False
        due = False
        progress = steps if self._by_steps else wall
        while self._next < len(self._targets) and progress >= self._targets[self._next]:
            self._next += 1
            due = True
        if due and self.checkpoint(wall, final=False):
            return False
        return True

    def _on_rollout_start(self) -> None:
        if self._pending:
            self._pending = False
            with self.clock.paused():
                counters = Checkpoint(int(self.num_timesteps), int(self.updates[0]), self.clock.elapsed())
                self.save_training_state(counters, self._calls)

    def checkpoint(self, wall: float, final: bool) -> bool:
        """Snapshot, save to run_dir, call the user; returns whether the user asked to stop."""
        with self.clock.paused():
            ckpt = Checkpoint(int(self.num_timesteps), int(self.updates[0]), wall, final=final)
            policy = self.snapshot(self.model)
            if self.run_dir is not None:
                policy.save(self.run_dir / f"policy_{ckpt.env_steps}")
            stop = bool(self.user_callback(ckpt, policy)) if self.user_callback is not None else False
            self._calls += 1
            if self.save_training_state is not None:
                if final or stop:  # training ends here
                    self.save_training_state(ckpt, self._calls)
                else:
                    self._pending = True
            self.checkpoints.append(ckpt)
            self.policy_at_stop = policy
            self.finished = final or stop
            return stop


# ---- the baselines -------------------------------------------------------------------------------------------------


class SB3Baseline(Baseline):
    """Shared implementation of the SB3 baselines (see the module docstring).

    A variant changes what it trains on and builds through three hooks (``baselines.sb3_her`` does):
    :meth:`train_env_id`, :meth:`model_kwargs` and :meth:`snapshot`.
    """

    library = "stable-baselines3"
    policy_class = SB3Policy
    resumable = True

    def train_env_id(self, task_id: str) -> str:
        """The Gymnasium id trained on for ``task_id`` (here the task's own env)."""
        return task_id

    def model_kwargs(self, hyperparameters: dict) -> dict:
        """The SB3 constructor arguments of a resolved row, ``policy_kwargs`` excepted (the table's own keys out)."""
        return {k: v for k, v in hyperparameters.items() if k not in _OWN_KEYS and k != "policy_kwargs"}

    def snapshot(self, model: BaseAlgorithm, task_id: str, vec_normalize: VecNormalize | None) -> Policy:
        """An independent policy of ``model`` as it is now (the checkpoints' and ``train``'s policies)."""
        return _snapshot(model, self.algorithm, task_id, vec_normalize)

    def hyperparameters(self, task_id: str) -> dict:
        """The resolved hyperparameters of this algorithm on ``task_id`` (:data:`HYPERPARAMS`), JSON-serializable.

        Raises:
          gymnasium.error.NameNotFound: ``task_id`` is not a registered Gymnasium id.
        """
        _check_task_id(task_id)
        return resolve_hyperparameters(self.algorithm, task_id)

    def fit(
        self,
        task_id: str,
        seed: int,
        budget: Budget,
        hyperparameters: dict,
        callback: Callback | None,
        run_dir,
        saved: SavedProgress | None = None,
    ) -> Policy:
        """Train SB3's algorithm on ``task_id`` until the budget is spent (see the module docstring).

        Args:
          task_id: a registered Gymnasium id, e.g. "CactoPointMass-v0" (trained on ``train_env_id(task_id)``).
          seed: SB3's seed (python, numpy, torch, action space) and the vec env's (sub-env i is reset with
            ``seed + i``).
          budget: env steps (over all envs) and/or training wall seconds, the first reached ends training; its
            ``checkpoints`` spaced in env steps (or in wall time for a wall-time-only budget).
          hyperparameters: the resolved row (:meth:`hyperparameters`).
          callback: ``callback(Checkpoint, SB3Policy)`` at each checkpoint, the last with ``final=True``;
            returning True stops training (that checkpoint is then the last one). Its time is not training time.
          run_dir: when given, each checkpoint's policy is first saved as ``run_dir/policy_<env_steps>``
            (:meth:`SB3Policy.save`), and after the callback the training state (module docstring).
          saved: the training state in ``run_dir`` to continue (``train(..., resume=True)``), or None.

        Returns:
          The policy at the end of training (a snapshot, as given to the last callback).
        """
        clock = TrainingClock(saved.wall_seconds if saved is not None else 0.0)
        hp = hyperparameters
        threads = torch.get_num_threads()
        if hp.get("torch_num_threads"):
            torch.set_num_threads(int(hp["torch_num_threads"]))
        venv = None
        handle = None
        try:
            state_dir = None if saved is None else run_dir / saved.state
            env_seed = seed if saved is None else seed + saved.env_steps  # new episodes, not the opening ones again
            venv = make_vec_env(
                self.train_env_id(task_id), n_envs=int(hp["n_envs"]), seed=env_seed, vec_env_cls=DummyVecEnv
            )
            vec_normalize = None
            if hp.get("normalize"):
                if state_dir is not None:
                    vec_normalize = venv = VecNormalize.load(str(state_dir / _VECNORM_FILE), venv)
                else:
                    vec_normalize = venv = VecNormalize(venv, gamma=hp["gamma"], **hp["normalize"])
            if state_dir is None:
                kwargs = self.model_kwargs(hp)
                policy_kwargs = dict(hp["policy_kwargs"])
                if "activation_fn" in policy_kwargs:
                    policy_kwargs["activation_fn"] = _ACTIVATIONS[policy_kwargs["activation_fn"]]
                model = _ALGORITHMS[self.algorithm](
                    env=venv, seed=seed, policy_kwargs=policy_kwargs, verbose=0, **kwargs
                )
            else:
                model = _load_training_state(self.algorithm, state_dir, venv)

            updates = [0 if saved is None else saved.updates]

            def count(*_):
                updates[0] += 1

            optimizer = model.policy.optimizer if self.algorithm == "ppo" else model.critic.optimizer
            handle = optimizer.register_step_post_hook(count)
            snapshot = lambda m: self.snapshot(m, task_id, vec_normalize)  # noqa: E731
            save = None
            if run_dir is not None:

                def save(counters: Checkpoint, passed: int) -> None:
                    write = lambda d: _write_training_state(d, model, vec_normalize)  # noqa: E731
                    save_state(run_dir, self.name, task_id, seed, counters, passed, write)

            passed = 0 if saved is None else saved.checkpoints_passed
            stopper = _BudgetCallback(budget, clock, callback, run_dir, snapshot, updates, save, passed)
            # the callback ends training at the budget; SB3's own step limit is only a backstop (a resumed model
            # counts it from its saved num_timesteps: reset_num_timesteps=False adds them)
            start = int(model.num_timesteps)
            total = budget.env_steps - start if budget.env_steps is not None else 2**62
            model.learn(
                total_timesteps=max(1, total), callback=stopper, progress_bar=False, reset_num_timesteps=saved is None
            )
            if not stopper.finished:  # SB3 stopped by itself (not expected): the end still gets its final checkpoint
                stopper.checkpoint(clock.elapsed(), final=True)
            return stopper.policy_at_stop
        finally:
            if handle is not None:
                handle.remove()
            if venv is not None:
                venv.close()
            torch.set_num_threads(threads)


class SB3PPO(SB3Baseline):
    """Stable-Baselines3 PPO (``MlpPolicy``, 8 envs, VecNormalize); hyperparameters: ``HYPERPARAMS["ppo"]``."""

    name = "sb3-ppo"
    algorithm = "ppo"


class SB3SAC(SB3Baseline):
    """Stable-Baselines3 SAC (``MlpPolicy``, one env); hyperparameters: ``HYPERPARAMS["sac"]``."""

    name = "sb3-sac"
    algorithm = "sac"


__all__ = ["HYPERPARAMS", "resolve_hyperparameters", "SB3Policy", "SB3Baseline", "SB3PPO", "SB3SAC"]
