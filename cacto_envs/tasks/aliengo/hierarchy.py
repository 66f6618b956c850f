"""CactoAlienGo-v0: the AlienGO hierarchy -- the step planner decides each contact phase, a tracking policy walks
it in MuJoCo. CactoAlienGo-v1: the same env planning with CactoAlienGoPlanner-v2 (its cost the reward, its target
held reachable), truncated after 120 phases instead of 60.

One env step is one contact phase of the trot. The ACTION is the step planner's (CactoAlienGoPlanner-v1's, or
-v2's with ``HierarchyConfig.planner_id``: the same state and action, v2 another cost; its Gymnasium action:
[-1, 1]^6, mapped linearly to the next pair's offsets, the CoP fraction and the phase duration; clipped). The
env turns the measured robot state and that action into a one-phase trot plan (``phase_plan``: the LIPM's exact
flow about the phase's CoP as the trunk reference, the next pair's footholds, trot_plan.from_lipm) and lets the
tracking policy follow it in MuJoCo (``AlienGoTrackingEnv.follow`` then ``step``) for the phase's
duration rounded to control steps (0.02 s). Meanwhile the target and the obstacle move at their constant
velocities, in real time (the target as the planner task moves it, ``move_target``: v2 keeps it reachable).

OBSERVATION (24, float32): the planner's observation of the MEASURED state (``measured_state``):
  * CoM c := the trunk origin's xy (the plan's "base", see trot_plan); its velocity c' := by default
    (``HierarchyConfig.velocity_source="planned"``) the LIPM's velocity at the end of the phase just walked, the
    velocity of the reference the tracker followed, or ("measured") the trunk's measured world xy velocity. The
    default is a measured decision: the LIPM is unstable and its CoP bounded by the offsets, so the measured
    velocity's deviations from the LIPM's (0.1-0.7 m/s at phase ends) fed back into it made naive MPC plans run
    away (planned CoM speeds up to 3.2 m/s against the 0.7 m/s barrier, the controls saturated) while the
    tracker stayed within 7 cm of its reference: with "measured", 34 of the 100 evaluation rooms collided, with
    "planned" 5 (docs/aliengo.md, benchmarks.aliengo_phase_drift). The robot has the authority the LIPM lacks to
    absorb the velocity error; the position is fed back, so errors do not accumulate;
  * the offsets of the pair that stands in the coming phase, from where its feet are: the inverse of
    trot_plan.from_lipm's foothold map (foot = c + shoulder - offset, moved outward by trot_plan.LATERAL_SHIFT);
  * the obstacle, the walls, the target and the two velocities; the distances recomputed;
  * k = the phase index mod 2: every phase starts a fresh 10-phase planning window with the right stance pair, as
    the planner's receding-horizon walks do (outcomes.walk); ``info["phase"]`` is the true index.
So a planner policy (or TO from ``obs[:-1]``) acts on it directly.

REWARD: minus the planner's running cost at the measured state and the applied control.

EPISODE END (``terminated``), checked at every control step unless said otherwise:
  * collided: the trunk rectangle touches the obstacle or a wall (room.collision_free, the planner's test, on the
    trunk's measured xy and the moving obstacle);
  * fell: a hard violation of the tracking task (trunk or thigh on the floor, upside down) or a diverged state;
  * reached: at the end of a phase the trunk is within ``tolerance`` (0.15 m) of the target.
``info["success"]``: reached, with no collision or fall before. Truncated after ``max_phases`` phases.

RESET: a start state of the planner task (v1's distribution, which v2 shares: its room, obstacle, target, their
velocities and the CoM), or ``options={"planner_state": x}``; the robot stands at rest at the home pose with its
trunk at the CoM, so the CoM velocity and the offsets start at 0 (not at the planner's random draws).

The room exists only in the planner's geometry: the walls, the obstacle and the target are drawn in pictures but
never simulated (MuJoCo's floor is flat and empty); collisions are the planner's test.

The tracking policy: any callable observation [69] float32 -> action [12] (for CactoAlienGoTracking-v0; e.g. a
CaT-PPO policy, cacto_algo.aliengo.load_policy). One with a ``bind`` method is bound to the env's tracking env
(``policy.bind(env.tracker)``) before it is called: the model-based tracker (model_tracker.ModelTracker: convex
MPC on the single rigid body, Cartesian swing PD; no learning) reads the MuJoCo state and the plan from there.
Without one (None) the env walks with a ``ModelTracker()`` of the default settings. ``stand_still`` (zero
actions: the joints hold the home pose, the robot stands without stepping) is the old baseline, by name.

Rendering (``render_mode``): "rgb_array" (the current picture) or "rgb_array_list" (a picture every
``render_every`` control steps since the last ``render()`` call, the reset's included), from a free camera
above the room, through cacto_envs.mujoco_render.SceneRenderer (a worker process; headless EGL or OSMesa).
``write_video`` writes frames as GIF or MP4 (imageio).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

from cacto_envs import functional
from cacto_envs.tasks.aliengo import lipm, model_tracker, robot, room, tracking, tracking_env, trot_plan
from cacto_envs.tasks.aliengo.outcomes import TOLERANCE

#: The planner task the hierarchy uses by default (a moving target and obstacle).
PLANNER_ID = "CactoAlienGoPlanner-v1"
#: The planner tasks the hierarchy can use (``HierarchyConfig.planner_id``): those with the moving target and
#: obstacle, one state layout (v2 differs from v1 only in its cost: the reward).
PLANNER_IDS = ("CactoAlienGoPlanner-v1", "CactoAlienGoPlanner-v2")
#: Legs (robot.LEGS indices: FR 0, FL 1, RR 2, RL 3) of the (front, rear) stance feet in even and odd phases.
STANCE_LEGS = {0: (1, 2), 1: (0, 3)}
#: Where the CoM velocity of the planner's state comes from after a phase (``HierarchyConfig.velocity_source``).
VELOCITY_SOURCES = ("planned", "measured")

TrackingPolicy = Callable[[np.ndarray], Any]

WALL_RGBA = (0.45, 0.42, 0.4, 1.0)
OBSTACLE_RGBA = (0.75, 0.3, 0.25, 1.0)
TARGET_RGBA = (0.17, 0.63, 0.17, 1.0)
TRAIL_RGBA = (0.1, 0.35, 0.85, 0.9)
FOOTHOLD_RGBA = {0: (0.95, 0.6, 0.1, 1.0), 1: (0.55, 0.2, 0.75, 1.0)}


def stand_still(observation) -> np.ndarray:
    """The tracking action 0 whatever the observation: the joints hold the home pose (a baseline, not a walker)."""
    return np.zeros(tracking.ACTION_DIM, np.float32)


@dataclasses.dataclass(frozen=True)
class HierarchyConfig:
    """The hierarchy's settings.

    Attributes:
      max_phases: phases before truncation (the planner's walks use 60).
      tolerance: distance (m) from the target at a phase end that counts as reached.
      base_height: the trunk height the phase plans ask for (m).
      tracking: the tracking task's settings (the tracking policy must have been trained under them).
      render_every: control steps between the pictures of "rgb_array_list".
      size: (width, height) in pixels of each of a picture's two views (the room from above, and a close view
        following the trunk), side by side.
      planner_id: the planner task whose state, action, start rooms and cost (the reward) the env uses, one of
        ``PLANNER_IDS``.
      velocity_source: the CoM velocity c' of the planner's state after each phase (module docstring,
        OBSERVATION): "planned", the LIPM's velocity at the end of the phase just walked (the velocity of the
        reference the tracker followed), or "measured", the trunk's measured world velocity. The position, the
        offsets and the room are measured either way; at reset c' is 0 (the robot stands at rest).
    """

    max_phases: int = 60
    tolerance: float = TOLERANCE
    base_height: float = trot_plan.RandomPlanConfig().base_height
    tracking: tracking.TrackingConfig = tracking.TrackingConfig()
    render_every: int = 2
    size: tuple[int, int] = (480, 360)
    planner_id: str = PLANNER_ID
    velocity_source: str = "planned"

    def __post_init__(self):
        if self.planner_id not in PLANNER_IDS:
            raise ValueError(f"planner_id must be one of {PLANNER_IDS}, got {self.planner_id!r}")
        if self.velocity_source not in VELOCITY_SOURCES:
            raise ValueError(f"velocity_source must be one of {VELOCITY_SOURCES}, got {self.velocity_source!r}")
        if self.max_phases < 1 or self.render_every < 1:
            raise ValueError(
                f"max_phases and render_every must be positive, got {self.max_phases}, {self.render_every}"
            )
        if not self.tolerance > 0:
            raise ValueError(f"tolerance must be positive, got {self.tolerance}")


class Scene(NamedTuple):
    """The room of an episode, in the planner's terms (world xy)."""

    walls: np.ndarray  # [4] x+, y+, x-, y-
    obstacle: np.ndarray  # [2], moves
    obstacle_velocity: np.ndarray  # [2]
    target: np.ndarray  # [2], moves
    target_velocity: np.ndarray  # [2]


def stance_offsets(com, feet_xy, k) -> tuple[jax.Array, jax.Array]:
    """(front, rear) offsets [2] of phase k's stance pair whose feet stand at feet_xy [4, 2] (robot.LEGS order):
    the inverse of trot_plan.from_lipm's footholds, foot = c + shoulder - offset, moved outward by LATERAL_SHIFT."""
    sigma = lipm.pair_sign(k)
    even = jnp.round(k) % 2 == 0
    front_foot = jnp.where(even, feet_xy[1], feet_xy[0])
    rear_foot = jnp.where(even, feet_xy[2], feet_xy[3])
    front_shoulder = jnp.stack([lipm.SHOULDER_X, sigma * (lipm.SHOULDER_Y + trot_plan.LATERAL_SHIFT)])
    rear_shoulder = jnp.stack([-lipm.SHOULDER_X, -sigma * (lipm.SHOULDER_Y + trot_plan.LATERAL_SHIFT)])
    return com + front_shoulder - front_foot, com + rear_shoulder - rear_foot


def measured_state(task, params, base_xy, base_velocity, feet_xy, scene: Scene, k) -> jax.Array:
    """The planner state [n] of the measured robot (module docstring): phase index k (the caller passes k mod 2)."""
    com = jnp.asarray(base_xy)
    front, rear = stance_offsets(com, jnp.asarray(feet_xy), k)
    parts = task.split(jnp.zeros(task.state_dim, com.dtype), params)
    return task.join(
        parts._replace(
            front_offset=front,
            rear_offset=rear,
            com=com,
            com_velocity=jnp.asarray(base_velocity, com.dtype),
            obstacle=jnp.asarray(scene.obstacle, com.dtype),
            walls=jnp.asarray(scene.walls, com.dtype),
            target=jnp.asarray(scene.target, com.dtype),
            target_velocity=jnp.asarray(scene.target_velocity, com.dtype),
            obstacle_velocity=jnp.asarray(scene.obstacle_velocity, com.dtype),
            k=jnp.asarray(k, com.dtype),
        )
    )


def phase_plan(task, params, x, u, feet_xy, base_height) -> trot_plan.TrotPlan:
    """The one-phase TrotPlan of the planner's phase from state x under the physical control u: the LIPM's flow
    about the phase's CoP to the planner's next state, the next pair's footholds; feet[0] = feet_xy [4, 2], where
    the feet are now."""
    x1 = task.dynamics(x, u, params)
    s0, s1 = task.split(x, params), task.split(x1, params)
    cop, duration = task.cop_and_duration(s0, u)
    plan = trot_plan.from_lipm(
        jnp.stack([s0.com, s1.com]),
        jnp.stack([s0.com_velocity, s1.com_velocity]),
        jnp.stack([s0.front_offset, s1.front_offset]),
        jnp.stack([s0.rear_offset, s1.rear_offset]),
        jnp.reshape(duration, (1,)),
        cop[None],
        lipm.omega(params.gravity, params.com_height),
        s0.k,
        base_height,
    )
    return dataclasses.replace(plan, feet=plan.feet.at[0].set(jnp.asarray(feet_xy, plan.feet.dtype)))


def scene_of(task, params, x) -> Scene:
    """The room of a planner state x."""
    s = task.split(jnp.asarray(x), params)
    return Scene(
        *(np.asarray(a, np.float64) for a in (s.walls, s.obstacle, s.obstacle_velocity, s.target, s.target_velocity))
    )


def write_video(path: str | Path, frames: Sequence[np.ndarray], fps: int = 25) -> Path:
    """Write frames (uint8 [H, W, 3] each) as a GIF, or as MP4 where the suffix says so (needs imageio-ffmpeg)."""
    if not len(frames):
        raise ValueError("no frames to write")
    from cacto_envs.planner_render import write_animation

    return write_animation(path, frames, fps=fps)


class _Compiled:
    """The env's jitted functions, the task static (so that every env of a process shares their compilations)."""

    sample = staticmethod(jax.jit(lambda task, params, key: task.sample_initial_state(key, params), static_argnums=0))
    measure = staticmethod(jax.jit(measured_state, static_argnums=0))
    observe = staticmethod(jax.jit(lambda task, params, x: task.observation(x, params), static_argnums=0))
    to_control = staticmethod(jax.jit(functional.action_to_control, static_argnums=0))
    plan = staticmethod(jax.jit(phase_plan, static_argnums=0))
    cost = staticmethod(jax.jit(lambda task, params, x, u: task.running_cost(x, u, params), static_argnums=0))
    free = staticmethod(jax.jit(room.collision_free))
    move_target = staticmethod(jax.jit(lambda task, *args: task.move_target(*args), static_argnums=0))


_COMPILED = _Compiled()


class AlienGoHierarchyEnv(gymnasium.Env):
    """CactoAlienGo-v0 (module docstring: the spec).

    Args:
      tracking_policy: observation [69] -> action [12] of the tracking task (bound to the tracking env first if it
        has a ``bind`` method); None: a ``model_tracker.ModelTracker()``; ``stand_still``: zero actions.
      config: the hierarchy's settings.
      render_mode: None, "rgb_array" or "rgb_array_list".
      planner_id, max_phases, velocity_source: replace these fields of ``config`` (how the registered ids set
        them: CactoAlienGo-v1 is ``planner_id="CactoAlienGoPlanner-v2", max_phases=120``).
    """

    metadata = {"render_modes": ["rgb_array", "rgb_array_list"], "render_fps": 25}

    def __init__(
        self,
        tracking_policy: TrackingPolicy | None = None,
        config: HierarchyConfig | None = None,
        render_mode: str | None = None,
        planner_id: str | None = None,
        max_phases: int | None = None,
        velocity_source: str | None = None,
    ):
        import cacto_envs

        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        if tracking_policy is not None and not callable(tracking_policy):
            raise TypeError(f"tracking_policy must be callable (obs -> action), got {type(tracking_policy).__name__}")
        config = HierarchyConfig() if config is None else config
        fields = (("planner_id", planner_id), ("max_phases", max_phases), ("velocity_source", velocity_source))
        overrides = {k: v for k, v in fields if v is not None}
        self.config = config = dataclasses.replace(config, **overrides)
        self.render_mode = render_mode
        self.task = task = cacto_envs.make_task(config.planner_id)
        self.params = params = task.default_params()
        self.tracker = tracking_env.AlienGoTrackingEnv(config.tracking)
        if tracking_policy is None:
            tracking_policy = model_tracker.ModelTracker()
        if callable(getattr(tracking_policy, "bind", None)):
            tracking_policy.bind(self.tracker)
        self.tracking_policy = tracking_policy
        self.metadata = {
            **self.metadata,
            "render_fps": int(round(1.0 / (config.render_every * self.tracker.control_dt))),
        }
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (task.state_dim + 1,), np.float32)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (task.control_dim,), np.float32)
        # the jitted pieces are shared by every env of the process (compiled once): see _Compiled
        self._sample = functools.partial(_COMPILED.sample, task, params)
        self._measure = functools.partial(_COMPILED.measure, task, params)
        self._observe = functools.partial(_COMPILED.observe, task, params)
        self._to_control = functools.partial(_COMPILED.to_control, task, params)
        self._plan = lambda x, u, f: _COMPILED.plan(task, params, x, u, f, config.base_height)
        self._cost = functools.partial(_COMPILED.cost, task, params)
        self._move_target = functools.partial(_COMPILED.move_target, task)
        self._free = _COMPILED.free
        self._renderer = None
        self._frames: list[np.ndarray] = []
        self.scene: Scene | None = None
        self.state: np.ndarray | None = None
        self.phase = 0
        self.trail: list[np.ndarray] = []
        self.footholds: np.ndarray | None = None

    # ---- the measured state ---------------------------------------------------------------------------------
    def _feet_xy(self) -> np.ndarray:
        return self.tracker.data.site_xpos[self.tracker.ids.foot_sites, :2].copy()

    def _measured(self, planned_velocity: np.ndarray | None = None) -> np.ndarray:
        """The planner state of the robot now; its CoM velocity ``planned_velocity`` where given and the config's
        ``velocity_source`` is "planned", else the trunk's measured one."""
        data = self.tracker.data
        velocity = data.qvel[0:2].copy()
        if planned_velocity is not None and self.config.velocity_source == "planned":
            velocity = np.asarray(planned_velocity, np.float64)
        x = self._measure(data.qpos[0:2].copy(), velocity, self._feet_xy(), self.scene, self.phase % 2)
        return np.asarray(x, np.float64)

    # ---- Gymnasium ----------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        x0 = options.get("planner_state")
        if x0 is None:
            x0 = self._sample(jax.random.key(int(self.np_random.integers(2**31 - 1))))
        x0 = np.asarray(x0, np.float64)
        if x0.shape != (self.task.state_dim,) or not np.isfinite(x0).all():
            raise ValueError(f"planner_state must be {self.task.state_dim} finite numbers, got shape {x0.shape}")
        self.scene = scene_of(self.task, self.params, x0)
        com = np.asarray(self.task.split(jnp.asarray(x0), self.params).com, np.float64)
        # the tracker needs a plan to reset with: standing still at the CoM until the first phase's plan
        self.tracker.reset(
            seed=int(self.np_random.integers(2**31 - 1)), options={"plan": self._standing_plan(com), "base_xy": com}
        )
        self.phase = 0
        self.state = self._measured()
        self.trail = [com.copy()]
        self.footholds = None
        self._frames = []
        if self.render_mode == "rgb_array_list":
            self._frames.append(self._picture())
        info = {"phase": 0, "success": False, "reached": False, "collided": False, "fell": False}
        return np.asarray(self._observe(self.state), np.float32), info

    def _standing_plan(self, com) -> trot_plan.TrotPlan:
        feet = trot_plan.home_feet(jnp.asarray(com))
        base = jnp.stack([jnp.asarray(com)] * 2)
        return trot_plan.TrotPlan(
            durations=jnp.ones(1),
            base=base,
            base_velocity=jnp.zeros((2, 2)),
            feet=jnp.stack([feet, feet]),
            stance=jnp.ones((1, 4)),
            base_height=jnp.asarray(self.config.base_height),
            cop=jnp.zeros((1, 2)),
            lipm_phase=jnp.zeros(1),
            omega=jnp.zeros(()),
        )

    def step(self, action):
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"expected an action of shape {self.action_space.shape}, got {action.shape}")
        if not np.isfinite(action).all():
            raise ValueError(f"the action is not finite: {action}")
        action = np.clip(action, -1.0, 1.0)
        x = self.state
        u = np.asarray(self._to_control(jnp.asarray(action, jnp.float32)), np.float64)
        reward = -float(self._cost(x, u))
        plan = self._plan(x, u, self._feet_xy())
        self.footholds = np.asarray(plan.feet[1], np.float64)
        duration = float(plan.durations[0])
        dt = self.tracker.control_dt
        steps = max(1, int(round(duration / dt)))
        obs = self.tracker.follow(plan)
        scene = self.scene
        collided = fell = False
        touchdown_errors = []
        contact = np.asarray(self.tracker.memory.foot_contact, bool)
        tracking_rewards = []
        for i in range(steps):
            tracking_action = self.tracking_policy(obs)
            obs, tracking_reward, _, _, info = self.tracker.step(np.asarray(tracking_action, np.float32))
            tracking_rewards.append(tracking_reward)
            scene = scene._replace(
                obstacle=scene.obstacle + dt * scene.obstacle_velocity,
                target=np.asarray(self._move_target(scene.target, scene.target_velocity, scene.walls, dt), np.float64),
            )
            base = self.tracker.data.qpos[0:2].copy()
            now = np.asarray(self.tracker.memory.foot_contact, bool)  # (the step's own readings)
            landed = now & ~contact
            if landed.any():
                touchdown_errors.extend(np.linalg.norm(self.footholds - self._feet_xy(), axis=-1)[landed].tolist())
            contact = now
            fell = bool(info["trunk_or_thigh_contact"] or info["upside_down"] or info["diverged"])
            collided = not bool(self._free(base, scene.obstacle, scene.walls))
            if self.render_mode == "rgb_array_list" and (i + 1) % self.config.render_every == 0:
                self.scene = scene
                self._frames.append(self._picture())
            if fell or collided:
                break
        self.scene = scene
        self.phase += 1
        self.trail.append(self.tracker.data.qpos[0:2].copy())
        # (a diverged state: zeros, and the episode ends)
        self.state = np.nan_to_num(self._measured(np.asarray(plan.base_velocity[1], np.float64)))
        base = self.tracker.data.qpos[0:2]
        distance = float(np.linalg.norm(base - scene.target))
        reached = not (fell or collided) and distance <= self.config.tolerance
        terminated = bool(fell or collided or reached)
        truncated = not terminated and self.phase >= self.config.max_phases
        observation = np.nan_to_num(np.asarray(self._observe(self.state), np.float32))
        info = {
            "phase": self.phase,
            "success": reached,
            "reached": reached,
            "collided": collided,
            "fell": fell,
            "distance": distance,
            "control_steps": i + 1,
            "phase_duration": duration,
            "touchdown_errors": np.asarray(touchdown_errors, np.float64),
            "tracking_reward": float(np.mean(tracking_rewards)),
        }
        return observation, reward, terminated, truncated, info

    # ---- pictures --------------------------------------------------------------------------------------------
    def cameras(self) -> tuple[dict, dict]:
        """The two free cameras of a picture: the whole room from above, and a close view that follows the trunk."""
        walls = self.scene.walls
        centre = (0.5 * (walls[0] + walls[2]), 0.5 * (walls[1] + walls[3]), 0.0)
        side = max(walls[0] - walls[2], walls[1] - walls[3]) + 2.0 * room.WALL_HALF_THICKNESS + 0.5
        room_view = {
            "lookat": centre,
            "distance": side / (2.0 * np.tan(np.radians(22.5))),
            "azimuth": 90.0,
            "elevation": -89.0,
        }
        return room_view, tracking_env.follow_camera(self.tracker.data.qpos[0:3])

    def scene_geoms(self) -> tuple[list, list]:
        """The pictures' extra geoms (walls, obstacle, target, the next footholds) and segments (the trunk's path)."""
        x_plus, y_plus, x_minus, y_minus = self.scene.walls
        t, h = room.WALL_HALF_THICKNESS, 0.15
        half_x, half_y = 0.5 * (x_plus - x_minus), 0.5 * (y_plus - y_minus)
        mid_x, mid_y = x_minus + half_x, y_minus + half_y
        geoms = [
            ("mjGEOM_BOX", (t, half_y + t, h), (x_plus, mid_y, h), WALL_RGBA),
            ("mjGEOM_BOX", (t, half_y + t, h), (x_minus, mid_y, h), WALL_RGBA),
            ("mjGEOM_BOX", (half_x + t, t, h), (mid_x, y_plus, h), WALL_RGBA),
            ("mjGEOM_BOX", (half_x + t, t, h), (mid_x, y_minus, h), WALL_RGBA),
            (
                "mjGEOM_CYLINDER",
                (room.OBSTACLE_RADIUS, room.OBSTACLE_RADIUS, 0.2),
                (*self.scene.obstacle, 0.2),
                OBSTACLE_RGBA,
            ),
            (
                "mjGEOM_CYLINDER",
                (self.config.tolerance, self.config.tolerance, 0.005),
                (*self.scene.target, 0.005),
                TARGET_RGBA,
            ),
        ]
        if self.footholds is not None:
            pair = (self.phase + 1) % 2  # the pair that lands at the end of the current phase
            for leg in STANCE_LEGS[pair]:
                geoms.append(
                    ("mjGEOM_CYLINDER", (0.04, 0.04, 0.004), (*self.footholds[leg], 0.004), FOOTHOLD_RGBA[pair])
                )
        points = self.trail + [self.tracker.data.qpos[0:2].copy()]
        segments = [
            (0.02, (*p, 0.01), (*q, 0.01), TRAIL_RGBA) for p, q in zip(points[:-1], points[1:]) if np.any(p != q)
        ]
        return geoms, segments

    def _picture(self) -> np.ndarray:
        if self._renderer is None:
            from cacto_envs.mujoco_render import SceneRenderer

            self._renderer = SceneRenderer(robot.SCENE_XML, self.config.size)
        geoms, segments = self.scene_geoms()
        data = self.tracker.data
        views = [
            self._renderer.render(data.qpos, data.qvel, camera=camera, geoms=geoms, segments=segments)
            for camera in self.cameras()
        ]
        return np.concatenate(views, axis=1)

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: pass render_mode='rgb_array' to the env")
            return None
        if self.scene is None:
            raise RuntimeError("call reset() before render()")
        if self.render_mode == "rgb_array":
            return self._picture()
        frames, self._frames = self._frames, []
        return frames

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
