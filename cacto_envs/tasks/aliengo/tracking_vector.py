"""The AlienGO tracking task as a Gymnasium vector env over N MuJoCo (C) simulations: fast CPU training.

``AlienGoTrackingVectorEnv(num_envs)`` steps N ``mujoco.MjData`` of one model in a loop (tracking_env.hold_targets:
the PD law over ``physics_steps`` physics steps, exactly what AlienGoTrackingEnv does) and evaluates all N with
ONE vmapped, jitted call of ``tracking.evaluate`` -- the task's single definition. Env i is the Gymnasium
``AlienGoTrackingEnv`` seeded alike except that its plans come from this env's generator. On one CPU core MuJoCo's
C physics is several times faster than MJX (``python -m benchmarks.aliengo_tracking --backend mujoco`` reports the
rate).

Autoreset: SAME_STEP (``metadata["autoreset_mode"]``). When env i's episode ends (``tracking.terminated``: a hard
violation, the plan's end or a diverged state; or truncation after ``max_episode_steps``), the step returns the
first observation of its next episode (a fresh random plan) and ``info["final_obs"][i]`` (rows valid where
``info["_final_obs"]``) the last one of the episode that ended.

``info`` (arrays with a leading N axis): ``constraint_violations`` [N, K] (CaT, ``tracking.CONSTRAINTS`` order; zeros
at a reset), ``trunk_or_thigh_contact``, ``upside_down``, ``diverged`` [N] bools, ``foot_contact`` [N, 4] bools,
``final_obs``, ``_final_obs``.
"""

from __future__ import annotations

import functools

import gymnasium
import jax
import mujoco
import numpy as np
from gymnasium.vector import AutoresetMode

from cacto_envs.tasks.aliengo import robot, tracking, tracking_env


@functools.partial(jax.jit, static_argnames="config")
def _evaluate_batch(readings, plans, t, actions, memory, config):
    return jax.vmap(lambda r, p, ti, a, m: tracking.evaluate(r, p, ti, a, m, config))(
        readings, plans, t, actions, memory
    )


@functools.partial(jax.jit, static_argnames="config")
def _joint_targets_batch(actions, config):
    return jax.vmap(lambda a: tracking.joint_targets(a, config))(actions)


def _stack(trees):
    return jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *trees)


def _set_row(batch, i, tree):
    """Write tree (unbatched) into row i of the batched numpy pytree ``batch`` in place."""
    for leaf, value in zip(jax.tree.leaves(batch), jax.tree.leaves(tree)):
        leaf[i] = np.asarray(value)


class AlienGoTrackingVectorEnv(gymnasium.vector.VectorEnv):
    """N AlienGO tracking simulations in MuJoCo with one batched evaluation (module docstring).

    Args:
      num_envs: N >= 1.
      config: the task's settings (default ``tracking.TrackingConfig()``).
      max_episode_steps: control steps after which an episode is truncated (default: the longest random plan).
      plan_pool: optional plans [K, ...] (a batched TrotPlan with ``config.plan.n_phases`` phases, each starting
        at the origin at rest: ``plan_pool.planner_plans``, the step planner's walks).
      pool_fraction: the probability that an episode's plan is drawn (uniformly) from ``plan_pool`` instead of
        ``trot_plan.random_plan``; in [0, 1], > 0 needs a pool.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int,
        config: tracking.TrackingConfig | None = None,
        max_episode_steps: int | None = None,
        plan_pool=None,
        pool_fraction: float = 0.0,
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        self.config = config = tracking.TrackingConfig() if config is None else config
        plan = config.plan
        if not 0.0 <= pool_fraction <= 1.0:
            raise ValueError(f"pool_fraction must be in [0, 1], got {pool_fraction}")
        if pool_fraction > 0 and plan_pool is None:
            raise ValueError("pool_fraction > 0 needs a plan_pool")
        if plan_pool is not None:
            shape = np.shape(plan_pool.durations)
            if len(shape) != 2 or shape[0] < 1 or shape[1] != plan.n_phases:
                raise ValueError(f"plan_pool must hold [K >= 1, {plan.n_phases}] phase durations, got {shape}")
            plan_pool = jax.tree.map(lambda a: np.asarray(a, np.float32), plan_pool)
        self.plan_pool, self.pool_fraction = plan_pool, float(pool_fraction)
        longest_duration = plan.duration_range[1]
        if plan_pool is not None:
            longest_duration = max(longest_duration, float(np.max(plan_pool.durations)))
        longest = int(np.ceil(plan.n_phases * longest_duration / config.control_dt)) + 1
        self.max_episode_steps = longest if max_episode_steps is None else int(max_episode_steps)
        if self.max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be positive, got {max_episode_steps}")
        self.num_envs = num_envs
        self.model = robot.load_model()
        self.datas = [mujoco.MjData(self.model) for _ in range(num_envs)]
        self.ids = tracking.ModelIds.of(self.model)
        self.control_dt = config.control_dt
        self.single_observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (tracking.OBSERVATION_DIM,), np.float32)
        self.single_action_space = gymnasium.spaces.Box(-1.0, 1.0, (tracking.ACTION_DIM,), np.float32)
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, num_envs)
        self._home = self.model.key(robot.HOME_KEYFRAME).id
        self.plans = None
        self.memory = None
        self.t = np.zeros(num_envs, np.float32)
        self.steps = np.zeros(num_envs, np.int64)
        self._rng = np.random.default_rng()

    # ---- one env's episode start ------------------------------------------------------------------------------
    def _start(self, i: int) -> np.ndarray:
        """Reset env i (home keyframe, a fresh plan); its first observation."""
        key = jax.random.key(int(self._rng.integers(2**31 - 1)))
        if self.pool_fraction > 0 and self._rng.random() < self.pool_fraction:
            j = int(self._rng.integers(self.plan_pool.durations.shape[0]))
            plan = jax.tree.map(lambda a: a[j], self.plan_pool)
        else:
            plan = tracking_env._float32(tracking_env._random_plan(key, self.config.plan))
        data = self.datas[i]
        mujoco.mj_resetDataKeyframe(self.model, data, self._home)
        mujoco.mj_forward(self.model, data)
        readings = tracking_env._float32(tracking.readings_from_mujoco(self.ids, data))
        memory = tracking.initial_memory()
        evaluation = tracking_env._evaluate(
            readings, plan, np.float32(0.0), np.zeros(tracking.ACTION_DIM, np.float32), memory, self.config
        )
        _set_row(self.plans, i, plan)
        _set_row(self.memory, i, evaluation.memory)
        self.t[i] = 0.0
        self.steps[i] = 0
        return np.asarray(evaluation.observation, np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if self.plans is None:  # allocate the batched plan and memory with the shapes of one
            key = jax.random.key(0)
            one = tracking_env._float32(tracking_env._random_plan(key, self.config.plan))
            self.plans = _stack([one] * self.num_envs)
            self.memory = _stack([tracking_env._float32(tracking.initial_memory())] * self.num_envs)
        obs = np.stack([self._start(i) for i in range(self.num_envs)])
        return obs, {"constraint_violations": np.zeros((self.num_envs, len(tracking.CONSTRAINTS)), np.float32)}

    def step(self, actions):
        if self.plans is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions, np.float32)
        if actions.shape != (self.num_envs, tracking.ACTION_DIM):
            raise ValueError(f"expected actions of shape ({self.num_envs}, {tracking.ACTION_DIM}), got {actions.shape}")
        if not np.isfinite(actions).all():
            raise ValueError("the actions are not finite")
        actions = np.clip(actions, -1.0, 1.0)
        targets = np.asarray(_joint_targets_batch(actions, self.config), np.float64)
        for data, target in zip(self.datas, targets):
            tracking_env.hold_targets(self.model, data, target, self.config)
        self.t += np.float32(self.control_dt)
        self.steps += 1
        readings = _stack([tracking_env._float32(tracking.readings_from_mujoco(self.ids, d)) for d in self.datas])
        evaluation = jax.device_get(_evaluate_batch(readings, self.plans, self.t, actions, self.memory, self.config))
        self.memory = jax.tree.map(np.array, evaluation.memory)
        obs = np.array(evaluation.observation, np.float32)
        terminated = np.asarray(evaluation.terminated, bool)
        truncated = ~terminated & (self.steps >= self.max_episode_steps)
        done = terminated | truncated
        info = {
            "constraint_violations": np.array(evaluation.constraint_violations, np.float32),
            "trunk_or_thigh_contact": np.asarray(evaluation.violations["trunk_or_thigh_contact"], bool),
            "upside_down": np.asarray(evaluation.violations["upside_down"], bool),
            "diverged": np.asarray(evaluation.diverged, bool),
            "foot_contact": np.asarray(readings.foot_contact, bool),
            "final_obs": np.where(done[:, None], obs, 0.0).astype(np.float32),
            "_final_obs": done,
        }
        for i in np.flatnonzero(done):
            obs[i] = self._start(i)
        return obs, np.asarray(evaluation.reward, np.float32), terminated, truncated, info
