"""The AlienGO tracking task as environments (the Gymnasium one is registered as CactoAlienGoTracking-v0).

Two views of tracking.py's one definition, which differ only in who steps the physics:

* ``AlienGoTrackingEnv`` -- a Gymnasium env stepping MuJoCo (C, float64) and calling ``tracking.evaluate`` jitted
  on its readings;
* ``AlienGoTrackingBraxEnv`` -- a ``brax.envs.Env`` stepping MJX (JAX, jittable and vmappable, CPU or GPU), calling
  the same ``tracking.evaluate`` inside its step.

Both: reset puts the robot at the home keyframe at the origin and draws a plan with trot_plan.random_plan (the
Gymnasium env also takes ``options={"plan": plan}``, which the hierarchy uses); a step holds the joint targets
``tracking.joint_targets(action)`` with ``robot.pd_torques`` for ``config.physics_steps`` physics steps (0.02 s),
then evaluates. Actions live in [-1, 1]^12 (clipped). The episode ends as ``tracking.terminated`` says; a
diverged state ends it with ``info["diverged"]`` and a zero observation (never NaN).

Fresh plans in Brax: Brax's AutoResetWrapper (``brax.envs.training.wrap``) restores ``info["first_pipeline_state"]``
and ``info["first_obs"]`` when an episode ends, which alone would make an env slot replay its first plan forever.
So the Brax env keeps a PRNG key in ``info["plan_key"]`` and, at every step, draws the NEXT episode's plan and
writes its reset state (the state ``reset`` would give for that plan: home keyframe, t = 0, fresh memory, the
observation under the new plan) into those two entries when they are present. Whatever ends the episode (a
termination here, or the EpisodeWrapper's step limit) the wrapper then restores a state with a plan never used
before. Without those entries (no auto-reset wrapper) the step only advances the key.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import gymnasium
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env as BraxEnv
from brax.envs.base import State as BraxState
from mujoco import mjx

from cacto_envs.tasks.aliengo import robot, tracking, trot_plan


@functools.partial(jax.jit, static_argnames="config")
def _evaluate(readings, plan, t, action, memory, config):
    return tracking.evaluate(readings, plan, t, action, memory, config)


_observation = jax.jit(tracking.observation)


@functools.partial(jax.jit, static_argnames="config")
def _joint_targets(action, config):
    return tracking.joint_targets(action, config)


@functools.partial(jax.jit, static_argnames="config")
def _random_plan(key, config):
    return trot_plan.random_plan(key, config)


def _float32(tree):
    return jax.tree.map(lambda a: np.asarray(a, np.float32) if np.asarray(a).dtype.kind == "f" else np.asarray(a), tree)


def hold_targets(model: mujoco.MjModel, data: mujoco.MjData, targets: np.ndarray, config: tracking.TrackingConfig):
    """One control step in MuJoCo: ``config.physics_steps`` physics steps, each with the PD torques toward the
    joint targets [12] (``robot.pd_torques``, gains ``config.kp``, ``config.kd``)."""
    for _ in range(config.physics_steps):
        data.ctrl[:] = robot.pd_torques(model, data.qpos, data.qvel, targets, config.kp, config.kd)
        mujoco.mj_step(model, data)


def _info(evaluation: tracking.Evaluation) -> dict[str, Any]:
    info = {f"reward_{name}": float(value) for name, value in evaluation.terms.items()}
    info.update({name: bool(value) for name, value in evaluation.violations.items()})
    info["diverged"] = bool(evaluation.diverged)
    info["constraint_violations"] = np.asarray(evaluation.constraint_violations, np.float32)
    return info


class AlienGoTrackingEnv(gymnasium.Env):
    """The tracking task in MuJoCo (see the module docstring and tracking.py for the spec).

    Args:
        config: the task's settings (default: ``tracking.TrackingConfig()``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        config: tracking.TrackingConfig | None = None,
        render_mode: str | None = None,
        size: tuple[int, int] = (480, 360),
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.config = config = tracking.TrackingConfig() if config is None else config
        self.render_mode = render_mode
        self.size = (int(size[0]), int(size[1]))
        self._renderer = None
        self.model = robot.load_model()
        self.data = mujoco.MjData(self.model)
        self.ids = tracking.ModelIds.of(self.model)
        self.control_dt = config.control_dt
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / config.control_dt))}
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (tracking.OBSERVATION_DIM,), np.float32)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (tracking.ACTION_DIM,), np.float32)
        self.plan: trot_plan.TrotPlan | None = None
        self.t = 0.0
        self.memory = tracking.initial_memory()

    def _evaluate(self, action) -> tracking.Evaluation:
        readings = _float32(tracking.readings_from_mujoco(self.ids, self.data))
        evaluation = _evaluate(readings, self.plan, np.float32(self.t), action, self.memory, self.config)
        self.memory = evaluation.memory
        return evaluation

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Options: ``plan`` (a TrotPlan; default a random one), ``base_xy`` (where the trunk stands, default the
        origin: the home keyframe moved there)."""
        super().reset(seed=seed)
        options = options or {}
        plan = options.get("plan")
        if plan is None:
            key = jax.random.key(int(self.np_random.integers(2**31 - 1)))
            plan = _random_plan(key, self.config.plan)
        self.plan = _float32(plan)
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key(robot.HOME_KEYFRAME).id)
        base_xy = options.get("base_xy")
        if base_xy is not None:
            base_xy = np.asarray(base_xy, np.float64)
            if base_xy.shape != (2,) or not np.isfinite(base_xy).all():
                raise ValueError(f"base_xy must be 2 finite numbers, got {base_xy}")
            self.data.qpos[0:2] = base_xy
        mujoco.mj_forward(self.model, self.data)
        self.t = 0.0
        self.memory = tracking.initial_memory()
        evaluation = self._evaluate(np.zeros(tracking.ACTION_DIM, np.float32))
        return np.asarray(evaluation.observation, np.float32), _info(evaluation)

    def follow(self, plan: trot_plan.TrotPlan) -> np.ndarray:
        """Go on from the current physical state under a new plan (the hierarchy's next phases): the plan's clock
        restarts at 0, the memory (previous action, air times, contacts) carries over. Returns the observation
        under the new plan."""
        if self.plan is None:
            raise RuntimeError("call reset() before follow()")
        self.plan = _float32(plan)
        self.t = 0.0
        readings = _float32(tracking.readings_from_mujoco(self.ids, self.data))
        observation = _observation(readings, self.plan, np.float32(0.0), self.memory.previous_action)
        return np.asarray(observation, np.float32)

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (tracking.ACTION_DIM,):
            raise ValueError(f"expected an action of shape ({tracking.ACTION_DIM},), got {action.shape}")
        if not np.isfinite(action).all():
            raise ValueError(f"the action is not finite: {action}")
        action = np.clip(action, -1.0, 1.0)
        targets = np.asarray(_joint_targets(action.astype(np.float32), self.config), np.float64)
        hold_targets(self.model, self.data, targets, self.config)
        self.t += self.control_dt
        evaluation = self._evaluate(action.astype(np.float32))
        obs = np.asarray(evaluation.observation, np.float32)
        return obs, float(evaluation.reward), bool(evaluation.terminated), False, _info(evaluation)

    def render(self):
        """rgb_array: uint8 [H, W, 3], a view that follows the trunk; discs where the feet should be now (the
        stance pair's footholds and the swinging feet's landing spots), a line to the trunk's target position."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: pass render_mode='rgb_array' to the env")
            return None
        if self.plan is None:
            raise RuntimeError("call reset() before render()")
        if self._renderer is None:
            from cacto_envs.mujoco_render import SceneRenderer

            self._renderer = SceneRenderer(robot.SCENE_XML, self.size)
        ref = trot_plan.reference(self.plan, self.t)
        geoms = [
            ("mjGEOM_CYLINDER", (0.035, 0.035, 0.003), (*xy, 0.003), FOOTHOLD_RGBA[int(stance > 0.5)])
            for xy, stance in zip(np.asarray(ref.foot_targets, np.float64), np.asarray(ref.stance))
        ]
        base = self.data.qpos[0:3]
        target = np.asarray(ref.base, np.float64)
        segments = [(0.01, (base[0], base[1], 0.01), (target[0], target[1], 0.01), TARGET_RGBA)]
        return self._renderer.render(
            self.data.qpos, self.data.qvel, camera=follow_camera(base), geoms=geoms, segments=segments
        )

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()


def follow_camera(base) -> dict:
    """A free camera (mujoco_render.SceneRenderer) 1.6 m from the trunk at base [3], from behind and to the left."""
    return {"lookat": (float(base[0]), float(base[1]), 0.2), "distance": 1.6, "azimuth": 135.0, "elevation": -25.0}


#: Picture colours: the footholds of standing feet (1) and the landing spots of swinging ones (0); the target.
FOOTHOLD_RGBA = {1: (0.95, 0.6, 0.1, 1.0), 0: (0.55, 0.2, 0.75, 1.0)}
TARGET_RGBA = (0.17, 0.63, 0.17, 1.0)


class TrackingState(NamedTuple):
    """The Brax env's pipeline state: the physics and the episode's plan, clock and last action."""

    data: Any  # mjx.Data
    plan: trot_plan.TrotPlan
    t: jax.Array
    memory: tracking.Memory


class AlienGoTrackingBraxEnv(BraxEnv):
    """The tracking task in MJX as a ``brax.envs.Env`` (jittable; batch with jax.vmap or Brax's wrappers).

    ``metrics`` carry the reward terms (``reward_<name>``), the hard violations and ``diverged`` (floats);
    ``info["constraint_violations"]`` [len(tracking.CONSTRAINTS)] the constraints (zeros at reset), for CaT;
    ``info["plan_key"]`` the PRNG key of the next episodes' plans (module docstring: fresh plans in Brax).
    """

    def __init__(self, config: tracking.TrackingConfig | None = None):
        self.config = config = tracking.TrackingConfig() if config is None else config
        model = robot.load_model()
        self._ids = tracking.ModelIds.of(model)
        self._mx = mjx.put_model(model)
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, model.key(robot.HOME_KEYFRAME).id)
        mujoco.mj_forward(model, data)
        self._data0 = mjx.put_data(model, data)
        self.control_dt = config.control_dt

    @property
    def observation_size(self) -> int:
        return tracking.OBSERVATION_DIM

    @property
    def action_size(self) -> int:
        return tracking.ACTION_DIM

    @property
    def backend(self) -> str:
        return "mjx"

    def _metrics(self, evaluation: tracking.Evaluation) -> dict:
        metrics = {f"reward_{name}": value.astype(jnp.float32) for name, value in evaluation.terms.items()}
        metrics.update({name: value.astype(jnp.float32) for name, value in evaluation.violations.items()})
        metrics["diverged"] = evaluation.diverged.astype(jnp.float32)
        return metrics

    def _initial(self, plan: trot_plan.TrotPlan) -> tuple[TrackingState, tracking.Evaluation]:
        """The pipeline state and evaluation at the start of an episode on ``plan``."""
        zero_action = jnp.zeros(tracking.ACTION_DIM, jnp.float32)
        t = jnp.zeros((), jnp.float32)
        readings = tracking.readings_from_mjx(self._ids, self._data0)
        evaluation = tracking.evaluate(readings, plan, t, zero_action, tracking.initial_memory(), self.config)
        return TrackingState(self._data0, plan, t, evaluation.memory), evaluation

    def reset(self, rng: jax.Array) -> BraxState:
        # the first plan is random_plan(rng) (tests rely on it); later episodes' plans come from another stream
        pipeline_state, evaluation = self._initial(trot_plan.random_plan(rng, self.config.plan))
        return BraxState(
            pipeline_state=pipeline_state,
            obs=evaluation.observation,
            reward=jnp.zeros((), jnp.float32),
            done=jnp.zeros((), jnp.float32),
            metrics=self._metrics(evaluation),
            info={
                "constraint_violations": jnp.zeros(len(tracking.CONSTRAINTS), jnp.float32),
                "plan_key": jax.random.fold_in(rng, 1),
            },
        )

    def _next_episode(self, info: dict) -> dict:
        """Advance ``info["plan_key"]`` and, under Brax's AutoResetWrapper, put a fresh plan's reset state where
        the wrapper restores from (module docstring)."""
        plan_key, key = jax.random.split(info["plan_key"])
        info = {**info, "plan_key": plan_key}
        if "first_pipeline_state" in info and "first_obs" in info:
            pipeline_state, evaluation = self._initial(trot_plan.random_plan(key, self.config.plan))
            info["first_pipeline_state"] = pipeline_state
            info["first_obs"] = evaluation.observation
        return info

    def step(self, state: BraxState, action: jax.Array) -> BraxState:
        episode = state.pipeline_state
        action = jnp.clip(action, -1.0, 1.0)
        targets = tracking.joint_targets(action, self.config)

        def physics_step(_, data):
            torques = robot.pd_torques(self._mx, data.qpos, data.qvel, targets, self.config.kp, self.config.kd)
            return mjx.step(self._mx, data.replace(ctrl=torques))

        data = jax.lax.fori_loop(0, self.config.physics_steps, physics_step, episode.data)
        t = episode.t + self.control_dt
        readings = tracking.readings_from_mjx(self._ids, data)
        evaluation = tracking.evaluate(readings, episode.plan, t, action, episode.memory, self.config)
        return state.replace(
            pipeline_state=TrackingState(data, episode.plan, t, evaluation.memory),
            info={**self._next_episode(state.info), "constraint_violations": evaluation.constraint_violations},
            obs=evaluation.observation,
            reward=evaluation.reward,
            done=evaluation.terminated.astype(jnp.float32),
            metrics={**state.metrics, **self._metrics(evaluation)},
        )
