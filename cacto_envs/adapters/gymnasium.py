"""Gymnasium views of a Task: a single ``Env`` and a JAX-batched ``VectorEnv``.

No maths here: the episode semantics are ``cacto_envs.functional``'s; this module converts types (numpy
float32 observations, Python float rewards, Python bool flags), validates input and manages seeds.

Seeding: ``reset(seed=s)`` starts the episode-key chain at ``jax.random.PRNGKey(s)``; later resets without a
seed continue the chain. The vector env seeds sub-env i with ``s + i`` (as Gymnasium's SyncVectorEnv does),
so ``CactoVectorEnv(num_envs=N).reset(seed=s)`` matches N single envs reset with seeds s, s+1, ..., s+N-1,
step for step, autoresets included (flags exactly; observations and rewards up to float32 rounding, since XLA
may fuse the batched kernel differently from the single one).
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.vector import AutoresetMode

from cacto_envs import functional
from cacto_envs.registry import make_task
from cacto_envs.task import Params, Task


class _Kernels(NamedTuple):
    reset: Any
    step: Any
    reset_from: Any


@functools.cache
def _single_kernels(task: Task) -> _Kernels:
    """Jitted single-env functions, compiled once per task (tasks are frozen and hashable)."""

    def step(params, state, action):
        return functional.step(task, params, state, functional.action_to_control(task, params, action))

    def reset_from(params, key, x0):
        state = functional.EpisodeState(x=x0, step=jnp.zeros((), jnp.int32), key=key)
        return state, task.observation(x0, params)

    return _Kernels(
        reset=jax.jit(functools.partial(functional.reset, task)),
        step=jax.jit(step),
        reset_from=jax.jit(reset_from),
    )


@functools.cache
def _vector_kernels(task: Task) -> _Kernels:
    """Jitted, vmapped functions of the vector env (params shared by all sub-envs)."""

    def step(params, states, actions):
        def one(state, action):
            u = functional.action_to_control(task, params, action)
            return functional.step_autoreset(task, params, state, u)

        return jax.vmap(one)(states, actions)

    def reset(params, keys):
        return jax.vmap(functools.partial(functional.reset, task), in_axes=(None, 0))(params, keys)

    return _Kernels(reset=jax.jit(reset), step=jax.jit(step), reset_from=None)


def _resolve(task_or_id: Task | str, params: Params | None, task_kwargs: dict) -> tuple[Task, Params]:
    if isinstance(task_or_id, Task):
        if task_kwargs:
            raise TypeError(f"unexpected keyword arguments {sorted(task_kwargs)} for an explicit task")
        task = task_or_id
    else:
        task = make_task(task_or_id, **task_kwargs)
    return task, task.default_params() if params is None else params


def _key_from_seed(seed: int) -> jax.Array:
    return jax.random.PRNGKey(np.uint32(seed % 2**32))


def check_array(value: Any, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a float32 array of ``shape``, all finite (a ValueError naming ``name`` otherwise): the input
    check of the envs' actions and reset options."""
    a = np.asarray(value, dtype=np.float32)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or inf: {a}")
    return a


def _check_actions(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    return check_array(action, "the action", shape)


class CactoEnv(gym.Env):
    """A cacto Task as a Gymnasium environment.

    Args:
      task_id: a registered id (what ``gym.make`` passes) or a Task instance.
      params: the task's parameter pytree (default: ``task.default_params()``).
      render_mode: None or ``"rgb_array"`` (a matplotlib picture of the task and the trajectory so far).
      **task_kwargs: passed to the task's factory (e.g. ``horizon=50``).

    Spaces: actions Box(-1, 1, (m,), float32), mapped linearly to the physical control bounds and clipped;
    observations Box(-inf, inf, (obs_dim,), float32).

    ``reset(options={"x0": x0})`` starts from a given (finite, shape [n]) state instead of a sampled one.
    ``info["diverged"]`` is True on the step where the dynamics returned a non-finite state (the episode then
    terminates and the observation stays finite). The episode terminates at the horizon; ``truncated`` is
    always False (add ``gymnasium.wrappers.TimeLimit`` for a shorter limit).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self, task_id: Task | str, params: Params | None = None, render_mode: str | None = None, **task_kwargs
    ):
        self.task, self.params = _resolve(task_id, params, task_kwargs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.task.dt))}
        m = self.task.control_dim
        self.action_space = gym.spaces.Box(-1.0, 1.0, (m,), np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.task.observation_dim,), np.float32)
        self._kernels = _single_kernels(self.task)
        self._state: functional.EpisodeState | None = None
        self._xs: list[np.ndarray] = []
        self._mjcf_renderer = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            key = _key_from_seed(seed)
        elif self._state is None:
            key = _key_from_seed(int(self.np_random.integers(0, 2**32)))
        else:
            key = self._state.key
        x0 = (options or {}).get("x0")
        if x0 is None:
            self._state, obs = self._kernels.reset(self.params, key)
        else:
            x0 = np.asarray(x0, dtype=np.float32)
            if x0.shape != (self.task.state_dim,):
                raise ValueError(f"options['x0'] must have shape ({self.task.state_dim},), got {x0.shape}")
            if not np.all(np.isfinite(x0)):
                raise ValueError(f"options['x0'] contains NaN or inf: {x0}")
            self._state, obs = self._kernels.reset_from(self.params, jax.random.split(key)[0], jnp.asarray(x0))
        self._xs = [np.asarray(self._state.x)]
        return np.array(obs, dtype=np.float32), {}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        a = _check_actions(action, (self.task.control_dim,))
        result = self._kernels.step(self.params, self._state, a)
        self._state = result.state
        self._xs.append(np.asarray(result.state.x))
        obs = np.array(result.observation, dtype=np.float32)  # writable copy
        info = {"diverged": bool(result.diverged)}
        return obs, float(result.reward), bool(result.terminated), False, info

    def __getstate__(self):
        # jitted functions do not pickle; they are rebuilt (from the cache) on unpickling
        state = self.__dict__.copy()
        del state["_kernels"]
        state["_mjcf_renderer"] = None  # a worker process: a clone starts its own on demand
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._kernels = _single_kernels(self.task)

    @property
    def state(self) -> np.ndarray | None:
        """The current task state x (physical units, t last), or None before the first reset."""
        return None if self._state is None else np.asarray(self._state.x)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        xs = np.stack(self._xs) if self._xs else np.zeros((0, self.task.state_dim))
        if self.task.mjcf_asset and len(xs):
            # one MuJoCo render worker per env, kept between frames (starting one costs about a second)
            if self._mjcf_renderer is None:
                from cacto_envs.mujoco_render import MjcfRenderer

                self._mjcf_renderer = MjcfRenderer(self.task)
            trail = xs if self.task.navigation else None
            return self._mjcf_renderer.render(self.params, xs[-1], trail=trail)
        from cacto_envs import render  # matplotlib stays out of the core import

        return render.render_trajectory(self.task, self.params, xs)

    def close(self):
        if self._mjcf_renderer is not None:
            self._mjcf_renderer.close()
            self._mjcf_renderer = None
        super().close()


class CactoVectorEnv(gym.vector.VectorEnv):
    """A cacto Task as a JAX-batched Gymnasium VectorEnv (one jitted vmap per step).

    Args:
      task_id: a registered id (what ``gym.make_vec`` passes) or a Task instance.
      num_envs: the number of sub-environments.
      params: the parameter pytree shared by all sub-envs (default: ``task.default_params()``).
      **task_kwargs: passed to the task's factory.

    Autoreset mode SAME_STEP: a sub-env that ends is reset in the same ``step`` call; the returned observation
    is the new episode's first one, ``infos["final_obs"][i]`` (valid where ``infos["_final_obs"][i]``) the
    observation that ended it. ``infos["diverged"]`` flags diverged steps.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}
    #: also an attribute, as Gymnasium's own vector envs have it (TorchRL's GymWrapper reads the attribute)
    autoreset_mode = AutoresetMode.SAME_STEP

    def __init__(self, task_id: Task | str, num_envs: int = 1, params: Params | None = None, **task_kwargs):
        task_kwargs.pop("max_episode_steps", None)
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.task, self.params = _resolve(task_id, params, task_kwargs)
        self.num_envs = int(num_envs)
        m = self.task.control_dim
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (m,), np.float32)
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (self.task.observation_dim,), np.float32)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self._kernels = _vector_kernels(self.task)
        self._states: functional.EpisodeState | None = None

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        super().reset(seed=seed if isinstance(seed, (int, type(None))) else None)
        if seed is None:
            seeds = self.np_random.integers(0, 2**32, size=self.num_envs)
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs or any(s is None for s in seeds):
                raise ValueError(f"seed must be an int or a list of {self.num_envs} ints, got {seed!r}")
        keys = jnp.stack([_key_from_seed(int(s)) for s in seeds])
        self._states, obs = self._kernels.reset(self.params, keys)
        return np.array(obs, dtype=np.float32), {}

    def step(self, actions):
        if self._states is None:
            raise RuntimeError("call reset() before step()")
        a = _check_actions(actions, (self.num_envs, self.task.control_dim))
        result, final_obs = self._kernels.step(self.params, self._states, a)
        self._states = result.state
        terminated = np.array(result.terminated)
        infos = {
            "diverged": np.array(result.diverged),
            "_diverged": np.ones(self.num_envs, dtype=bool),
            "final_obs": np.array(final_obs, dtype=np.float32),
            "_final_obs": terminated.copy(),
        }
        return (
            np.array(result.observation, dtype=np.float32),
            np.array(result.reward, dtype=np.float64),
            terminated,
            np.zeros(self.num_envs, dtype=bool),
            infos,
        )

    def __getstate__(self):
        state = self.__dict__.copy()
        del state["_kernels"]
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._kernels = _vector_kernels(self.task)

    @property
    def states(self) -> np.ndarray | None:
        """The current task states [num_envs, n], or None before the first reset."""
        return None if self._states is None else np.asarray(self._states.x)
