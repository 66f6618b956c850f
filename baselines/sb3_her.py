"""Stable-Baselines3 SAC + hindsight experience replay on a navigation task's goal view: ``SB3SACHER`` ("sb3-sac-her").

What is built: SB3's own :class:`stable_baselines3.SAC` with ``MultiInputPolicy`` and SB3's
:class:`stable_baselines3.HerReplayBuffer`, trained on the task's goal-conditioned view (``gym.make("<Name>Goal-vN")``,
a gymnasium-robotics ``GoalEnv``: ``cacto_envs.adapters.goal_env``; a goal drawn at each reset), one env through
``make_vec_env`` as sb3-sac. Training, the budget and the checkpoints are sb3-sac's (``baselines.sb3_agents``); this
module only changes the env, the policy type and the replay buffer, and wraps the model for the evaluation.

Hyperparameters: sb3-sac's row of the task (``HYPERPARAMS["sac"]``: SB3's defaults, rl-zoo's ``learning_starts``
10000, gamma 1 - 1/T), plus HER as SB3's docs and rl-zoo's HER rows (``hyperparams/her.yml``, e.g.
``parking-v0``) set it: ``replay_buffer_class`` HerReplayBuffer with ``n_sampled_goal`` 4 (four relabeled
transitions per real one: 80% of a batch is relabeled) and ``goal_selection_strategy`` "future" (a goal achieved
later in the same episode; SB3's is inclusive: the transition's own next achieved goal may be drawn).
``copy_info_dict`` is True: the reward of a relabeled transition reads the step's info (the position before the
step and the control cost, ``cacto_envs.goal``), so SB3 must keep the infos. ``policy`` is ``MultiInputPolicy``
(SB3's ``CombinedExtractor`` flattens and concatenates the three keys; the nets are sb3-sac's [256, 256] ReLU).

Evaluation: the runner evaluates every baseline on the fixed-goal task's evaluation set (the point mass's Hard
Region grid, goal (-7, 0)) with observations only. :class:`SB3HERPolicy` turns an observation into the goal view's
Dict: ``observation`` as is, ``achieved_goal`` = ``task.position`` of it (``cacto_envs.goal``
``achieved_goal_of_observations``; the policy checks that the task's position can be read from its observation),
``desired_goal`` = the fixed-goal task's own goal (``params.cost.goal``). Its warm starts feed TO, and the policy
alone is scored, as for every other row.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import DictReplayBuffer

import cacto_envs
from baselines.api import Policy
from baselines.sb3_agents import SB3Baseline, read_policy_meta, read_policy_model, write_policy_dir
from cacto_envs import goal

#: what HER adds to sb3-sac's row (JSON-serializable; ``replay_buffer_class`` by name)
HER_ROW = {
    "policy": "MultiInputPolicy",
    "replay_buffer_class": "HerReplayBuffer",
    "replay_buffer_kwargs": {"n_sampled_goal": 4, "goal_selection_strategy": "future", "copy_info_dict": True},
}

#: a policy needs no replay buffer, and SB3 cannot rebuild HER's without the env: a loaded model gets a one-slot
#: DictReplayBuffer in its place (SB3's ``load(custom_objects=...)`` replaces the saved entries)
_POLICY_ONLY = {"replay_buffer_class": DictReplayBuffer, "replay_buffer_kwargs": {}, "buffer_size": 1}


def _load_model(source) -> SAC:
    """A SAC model from a file or buffer SB3's ``save`` wrote (on the CPU, without its HER buffer)."""
    return SAC.load(source, device="cpu", custom_objects=_POLICY_ONLY)


class SB3HERPolicy(Policy):
    """A SAC + HER model as a deterministic host-side policy of the FIXED-goal task's observations.

    ``act(obs)`` builds the goal view's Dict (``observation`` = obs, ``achieved_goal`` = ``task.position(obs)``,
    ``desired_goal`` = ``desired_goal``) and returns SB3's ``model.predict(..., deterministic=True)`` (tanh of the
    mean), clipped to [-1, 1] as float32.

    Args:
      model: the SB3 SAC model trained on the goal view; it is used, not copied.
      task_id: the fixed-goal task (e.g. "CactoPointMass-v0").
      desired_goal: the goal the policy is asked for, [2]; default: the task's own (``params.cost.goal``).

    Raises:
      TypeError: ``task_id`` is not a navigation task.
      ValueError: the task's position cannot be read from its observation, or a bad goal.
    """

    framework = "sb3"
    algorithm = "sac-her"

    def __init__(self, model: BaseAlgorithm, task_id: str, desired_goal=None):
        self._model = model
        self.task_id = task_id
        self._task = cacto_envs.make_task(task_id)
        goal.check_goal_task(self._task)
        self._params = self._task.default_params()
        if not goal.position_reads_observation(self._task, self._params):
            raise ValueError(f"{task_id}'s position cannot be read from its observation: no achieved goal to give")
        g = np.asarray(self._params.cost.goal if desired_goal is None else desired_goal, np.float32)
        if g.shape != (goal.GOAL_DIM,) or not np.all(np.isfinite(g)):
            raise ValueError(f"desired_goal must be a finite [{goal.GOAL_DIM}] point, got {g!r}")
        self.desired_goal = g
        self._obs_dim = self._task.observation_dim
        self._act_dim = self._task.control_dim

    @property
    def model(self) -> BaseAlgorithm:
        """The SB3 SAC model (without an env), or its ``Actor`` for a compact policy."""
        return self._model

    def goal_observations(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """The goal view's Dict observations of fixed-goal observations [B, obs_dim]."""
        return {
            "observation": obs,
            "achieved_goal": goal.achieved_goal_of_observations(self._task, self._params, obs),
            "desired_goal": np.broadcast_to(self.desired_goal, (obs.shape[0], goal.GOAL_DIM)).copy(),
        }

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions [B, m] in [-1, 1] (float32) for fixed-goal observations [B, obs_dim].

        Raises:
          ValueError: ``obs`` is not 2-D with ``obs_dim`` columns.
        """
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self._obs_dim:
            raise ValueError(f"expected observations of shape [B, {self._obs_dim}], got {obs.shape}")
        actions, _ = self._model.predict(self.goal_observations(obs), deterministic=True)
        return np.clip(np.asarray(actions, np.float32).reshape(obs.shape[0], self._act_dim), -1.0, 1.0)

    def save(self, path: str | os.PathLike) -> Path:
        """Write ``model.zip`` (SB3's ``SAC.load`` reads it; a compact policy's ``actor.pth``) and ``policy.json``
        into the directory ``path``."""
        return self._save(Path(path), actor_only=not isinstance(self._model, BaseAlgorithm))

    def save_compact(self, path: str | os.PathLike) -> Path:
        """:meth:`save` with the actor alone (``actor.pth``: SB3's ``Actor.save``, ~0.3 MB) for ``model.zip``."""
        return self._save(Path(path), actor_only=True)

    def _save(self, out: Path, actor_only: bool) -> Path:
        meta = {
            "framework": self.framework,
            "algorithm": self.algorithm,
            "task_id": self.task_id,
            "goal_env": goal.goal_view_id(self.task_id),
            "desired_goal": self.desired_goal.tolist(),
        }
        write_policy_dir(out, self._model, meta, actor_only)
        return out

    @classmethod
    def load(cls, path: str | os.PathLike, task_id: str) -> SB3HERPolicy:
        """The policy that :meth:`save` wrote into ``path`` (on the CPU).

        Raises:
          FileNotFoundError: ``path`` is not such a directory.
          ValueError: the policy was trained for another task, or is not a SAC + HER policy.
        """
        root = Path(path)
        meta = read_policy_meta(root, "SB3HERPolicy")
        if meta.get("task_id") != task_id:
            raise ValueError(f"the policy in {root} was trained for {meta.get('task_id')!r}, not {task_id!r}")
        if meta.get("algorithm") != cls.algorithm:
            raise ValueError(f"the policy in {root} is {meta.get('algorithm')!r}, not {cls.algorithm!r}")
        return cls(read_policy_model(root, _load_model), task_id, meta["desired_goal"])


class SB3SACHER(SB3Baseline):
    """Stable-Baselines3 SAC + ``HerReplayBuffer`` on the goal view (module docstring); evaluated at the task's goal."""

    name = "sb3-sac-her"
    algorithm = "sac"
    policy_class = SB3HERPolicy

    def hyperparameters(self, task_id: str) -> dict:
        """sb3-sac's row of ``task_id`` with :data:`HER_ROW` and ``goal_env`` (the id trained on).

        Raises:
          gymnasium.error.NameNotFound: an unknown id; ValueError: a task without a goal view.
        """
        row = super().hyperparameters(task_id)
        spec = cacto_envs.task_spec(task_id)
        if spec.goal_id is None:
            raise ValueError(f"{task_id} has no goal-conditioned view (not a navigation task): sb3-sac-her needs one")
        return {**row, **HER_ROW, "goal_env": spec.goal_id}

    def train_env_id(self, task_id: str) -> str:
        """The goal view of ``task_id`` (``cacto_envs.goal_view_id``)."""
        return goal.goal_view_id(task_id)

    def model_kwargs(self, hyperparameters: dict) -> dict:
        kwargs = super().model_kwargs(hyperparameters)
        kwargs.pop("goal_env")
        if kwargs.get("replay_buffer_class") != "HerReplayBuffer":
            raise ValueError(
                f"sb3-sac-her's replay buffer is HerReplayBuffer, got {kwargs.get('replay_buffer_class')!r}"
            )
        kwargs["replay_buffer_class"] = HerReplayBuffer
        return kwargs

    def snapshot(self, model: BaseAlgorithm, task_id: str, vec_normalize) -> SB3HERPolicy:
        """An independent copy of ``model`` (SB3 save/load in memory; the replay buffer is not part of it)."""
        del vec_normalize  # sb3-sac's row normalizes nothing
        buffer = io.BytesIO()
        model.save(buffer)
        buffer.seek(0)
        return SB3HERPolicy(_load_model(buffer), task_id)


__all__ = ["HER_ROW", "SB3HERPolicy", "SB3SACHER"]
