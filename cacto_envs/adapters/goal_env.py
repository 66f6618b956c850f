"""The goal-conditioned view of a navigation task as a gymnasium-robotics ``GoalEnv`` (``CactoPointMassGoal-v0``, ...).

No maths here: the goal distribution, the step and the reward split are ``cacto_envs.goal``'s; this module converts
types (a Dict of float32 arrays, Python float rewards, Python bool flags), validates input and manages seeds as the
fixed-goal env (``cacto_envs.adapters.gymnasium.CactoEnv``) does.

    import gymnasium as gym, cacto_envs
    env = gym.make("CactoPointMassGoal-v0")
    obs, info = env.reset(seed=0)                       # a goal drawn from the view's distribution
    obs, info = env.reset(options={"goal": (-7.0, 0.0)})  # the papers' goal: the fixed-goal task
    obs, r, terminated, truncated, info = env.step(env.action_space.sample())
    assert r == env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)

Stable-Baselines3's ``HerReplayBuffer`` needs ``copy_info_dict=True`` with this env: the reward of a relabeled
transition reads the step's info (``cacto_envs.goal``: the position before the step and the control cost).
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium_robotics.core import GoalEnv

from cacto_envs import functional, goal
from cacto_envs.adapters.gymnasium import check_array
from cacto_envs.registry import make_task
from cacto_envs.task import Params, Task

#: the info keys the reward reads (``cacto_envs.goal``); "diverged" is there too, as in the fixed-goal env
INFO_KEYS = ("previous_achieved_goal", "control_cost", "horizon_end")

_goal_is_feasible = jax.jit(goal.goal_is_feasible)


class _Kernels(NamedTuple):
    reset: Any
    step: Any


@functools.cache
def _kernels(task: Task) -> _Kernels:
    """Jitted reset and step of the goal view, compiled once per task."""

    def reset(params, key, x0, x0_given, g, goal_given):
        state, obs, drawn = goal.reset(task, params, key)
        given_state = functional.EpisodeState(x=x0, step=state.step, key=state.key)
        state = jax.tree_util.tree_map(lambda a, b: jnp.where(x0_given, a, b), given_state, state)
        obs = jnp.where(x0_given, task.observation(x0, params), obs)
        g = jnp.where(goal_given, g, drawn)
        return state, obs, g, task.position(state.x, params)

    def step(params, state, action, g):
        return goal.step(task, params, state, functional.action_to_control(task, params, action), g)

    return _Kernels(reset=jax.jit(reset), step=jax.jit(step))


class CactoGoalEnv(GoalEnv):
    """The goal-conditioned view of a navigation task: a gymnasium-robotics ``GoalEnv``.

    Args:
      task_id: a registered navigation task id (the fixed-goal one, e.g. ``"CactoPointMass-v0"``: what the
        ``...Goal-v0`` registration passes) or a Task instance.
      params: the task's parameter pytree (default ``task.default_params()``); its goal is replaced each episode.
      render_mode: None or ``"rgb_array"`` (the fixed-goal env's picture, with the episode's goal).
      **task_kwargs: passed to the task's factory.

    Spaces: actions Box(-1, 1, (m,), float32), as the fixed-goal env (mapped linearly to the physical bounds and
    clipped); observations a Dict of float32 Boxes: ``observation`` (``task.observation(x)``, as the fixed-goal
    env's), ``achieved_goal`` (``task.position(x)``, [2]) and ``desired_goal`` (the episode's goal, [2]).

    Reset: the start state is the fixed-goal env's for the same seed (or ``options["x0"]``, a finite [n] state);
    the goal is drawn from ``cacto_envs.goal.sample_goal``'s distribution (the position of a start state of the task,
    outside every obstacle) or given as ``options["goal"]`` (finite, shape [2], outside every obstacle, else a
    ValueError). Step: the task's dynamics and costs with that goal; the reward is
    ``compute_reward(obs["achieved_goal"], obs["desired_goal"], info)`` and equals the fixed-goal env's reward with
    the same goal (``cacto_envs.goal``: -l(x_k, u_k; g), minus l_T(x_T; g) on the last step). The episode terminates
    at the horizon or on divergence (``info["diverged"]``), exactly as the fixed-goal env; ``truncated`` is False.
    ``info`` also holds ``previous_achieved_goal`` (float32 [2]), ``control_cost`` and ``horizon_end``: what the
    reward needs beyond the goals.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self, task_id: Task | str, params: Params | None = None, render_mode: str | None = None, **task_kwargs
    ):
        if isinstance(task_id, Task):
            if task_kwargs:
                raise TypeError(f"unexpected keyword arguments {sorted(task_kwargs)} for an explicit task")
            self.task = task_id
        else:
            self.task = make_task(task_id, **task_kwargs)
        goal.check_goal_task(self.task)
        self.params = self.task.default_params() if params is None else params
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.task.dt))}
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.task.control_dim,), np.float32)
        point = gym.spaces.Box(-np.inf, np.inf, (goal.GOAL_DIM,), np.float32)
        self.observation_space = gym.spaces.Dict(
            {
                "observation": gym.spaces.Box(-np.inf, np.inf, (self.task.observation_dim,), np.float32),
                "achieved_goal": point,
                "desired_goal": point,
            }
        )
        self._kernels = _kernels(self.task)
        self._state: functional.EpisodeState | None = None
        self._goal: np.ndarray | None = None
        self._xs: list[np.ndarray] = []

    @property
    def goal(self) -> np.ndarray | None:
        """The episode's desired goal (float32 [2]), or None before the first reset."""
        return None if self._goal is None else self._goal.copy()

    @property
    def state(self) -> np.ndarray | None:
        """The current task state x (physical units, t last), or None before the first reset."""
        return None if self._state is None else np.asarray(self._state.x)

    def _obs(self, observation, achieved) -> dict:
        return {
            "observation": np.array(observation, dtype=np.float32),
            "achieved_goal": np.array(achieved, dtype=np.float32),
            "desired_goal": self._goal.copy(),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            key = jax.random.PRNGKey(np.uint32(seed % 2**32))
        elif self._state is None:
            key = jax.random.PRNGKey(np.uint32(self.np_random.integers(0, 2**32)))
        else:
            key = self._state.key
        options = options or {}
        unknown = sorted(set(options) - {"x0", "goal"})
        if unknown:
            raise ValueError(f"unknown reset options {unknown}; this env takes 'x0' and 'goal'")
        n = self.task.state_dim
        x0 = options.get("x0")
        x0 = np.zeros(n, np.float32) if x0 is None else check_array(x0, "options['x0']", (n,))
        g = options.get("goal")
        if g is not None:
            g = check_array(g, "options['goal']", (goal.GOAL_DIM,))
            if not bool(_goal_is_feasible(self.params, g)):
                raise ValueError(f"options['goal'] = {g.tolist()} is inside an obstacle; a goal must be outside them")
        given = (options.get("x0") is not None, g is not None)
        g = np.zeros(goal.GOAL_DIM, np.float32) if g is None else g
        self._state, obs, g, achieved = self._kernels.reset(self.params, key, x0, given[0], g, given[1])
        self._goal = np.array(g, dtype=np.float32)
        self._xs = [np.asarray(self._state.x)]
        return self._obs(obs, achieved), {}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        a = check_array(action, "the action", (self.task.control_dim,))
        out = self._kernels.step(self.params, self._state, a, self._goal)
        self._state = out.result.state
        self._xs.append(np.asarray(self._state.x))
        obs = self._obs(out.result.observation, out.achieved_goal)
        info = {
            "diverged": bool(out.result.diverged),
            "previous_achieved_goal": np.array(out.previous_achieved_goal, dtype=np.float32),
            "control_cost": float(out.control_cost),
            "horizon_end": bool(out.horizon_end),
        }
        reward = self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        return obs, float(reward), bool(out.result.terminated), False, info

    # ---- the GoalEnv interface: vectorized over a leading batch axis -------------------------------------------
    def _batch(self, achieved_goal, desired_goal, info) -> tuple[bool, np.ndarray, np.ndarray, list[dict]]:
        ag = np.asarray(achieved_goal, np.float32)
        dg = np.asarray(desired_goal, np.float32)
        if ag.shape != dg.shape or ag.ndim not in (1, 2) or ag.shape[-1] != goal.GOAL_DIM:
            raise ValueError(
                f"achieved_goal and desired_goal must both have shape [{goal.GOAL_DIM}] or [B, {goal.GOAL_DIM}], "
                f"got {ag.shape} and {dg.shape}"
            )
        single = ag.ndim == 1
        if single:
            if not isinstance(info, dict):
                raise TypeError(f"a single goal pair needs one info dict, got {type(info).__name__}")
            infos = [info]
        else:
            infos = list(info) if not isinstance(info, dict) else []
            if len(infos) != ag.shape[0]:
                raise ValueError(
                    f"a batch of {ag.shape[0]} goal pairs needs {ag.shape[0]} info dicts, got {info!r:.80}"
                )
        for i in infos:
            missing = [k for k in INFO_KEYS if k not in i]
            if missing:
                raise KeyError(
                    f"the info dict lacks {missing}: the reward of this env reads the step's info "
                    "(Stable-Baselines3's HerReplayBuffer: pass copy_info_dict=True)"
                )
        return single, ag.reshape(-1, goal.GOAL_DIM), dg.reshape(-1, goal.GOAL_DIM), infos

    def compute_reward(self, achieved_goal, desired_goal, info):
        """The reward of transitions (``cacto_envs.goal.goal_reward``) with the goal ``desired_goal``.

        Args:
          achieved_goal: the achieved goal after the step (the observation's ``achieved_goal``), [2] or [B, 2].
          desired_goal: the goal, the same shape.
          info: the step's info dict, or a sequence (list, numpy object array) of B of them.

        Returns:
          A float for one transition, a float64 array [B] for a batch; a transition's value is the same in both.

        Raises:
          ValueError / TypeError: shapes that do not match; KeyError: an info without the reward's keys.
        """
        single, ag, dg, infos = self._batch(achieved_goal, desired_goal, info)
        previous = np.stack([np.asarray(i["previous_achieved_goal"], np.float32) for i in infos])
        control = np.asarray([i["control_cost"] for i in infos], np.float32)
        horizon_end = np.asarray([i["horizon_end"] for i in infos], bool)
        r = goal.goal_reward(self.task, self.params, ag, dg, previous, control, horizon_end)
        return float(r[0]) if single else r

    def compute_terminated(self, achieved_goal, desired_goal, info):
        """True at the horizon end or on divergence (as the step's ``terminated``); [B] bools for a batch."""
        single, _, _, infos = self._batch(achieved_goal, desired_goal, info)
        done = np.asarray([bool(i["horizon_end"]) or bool(i.get("diverged", False)) for i in infos])
        return bool(done[0]) if single else done

    def compute_truncated(self, achieved_goal, desired_goal, info):
        """Always False (a user adds time limits on top); [B] bools for a batch."""
        single, ag, _, _ = self._batch(achieved_goal, desired_goal, info)
        return False if single else np.zeros(ag.shape[0], bool)

    # ---- pickling and rendering ---------------------------------------------------------------------------------
    def __getstate__(self):
        state = self.__dict__.copy()
        del state["_kernels"]  # jitted functions do not pickle; rebuilt (from the cache) on unpickling
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._kernels = _kernels(self.task)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from cacto_envs import render  # matplotlib stays out of the core import

        xs = np.stack(self._xs) if self._xs else np.zeros((0, self.task.state_dim))
        params = self.params if self._goal is None else goal.with_goal(self.params, self._goal)
        return render.render_trajectory(self.task, params, xs)


__all__ = ["INFO_KEYS", "CactoGoalEnv"]
