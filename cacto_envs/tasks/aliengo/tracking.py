"""The AlienGO tracking task's one definition; its envs are in tracking_env.py (registered as CactoAlienGoTracking-v0).

CactoAlienGoTracking-v0 is the low-level task of the hierarchy (CactoAlienGo-v0, hierarchy.py): the robot trots
with alternating diagonal pairs, following a trot plan (trot_plan.py: footholds, base targets, phase durations).
This module is its maths, as pure JAX functions of what the physics reports (``Readings``), so that a Gymnasium
env stepping MuJoCo (calling them jitted on NumPy readings) and a Brax env stepping MJX (calling them inside its
jitted step) share every line.

Time and actions. The policy acts every ``control_dt`` = 0.02 s (10 physics steps of 0.002 s). An action
a in [-1, 1]^12 (joint order = robot.JOINT_NAMES) sets joint targets q* = q_home + action_scale * a held by
robot.pd_torques with the config's gains.

Frames. "Heading frame" = the world frame turned by the trunk's yaw (x forward along the trunk's heading, z up):
position and velocity errors are expressed there, so observations do not change when the world and the plan are
translated or turned together. The plan's yaw target is 0 (the step planner has no yaw).

Observation (float32, ``OBSERVATION_FIELDS`` gives the layout; 69 values):

    | field                | size | meaning                                                                  |
    |----------------------|------|--------------------------------------------------------------------------|
    | base_height          | 1    | trunk z (m)                                                              |
    | base_quat            | 4    | trunk orientation (w, x, y, z), w >= 0                                   |
    | base_linvel          | 3    | trunk linear velocity, trunk frame (m/s)                                 |
    | base_angvel          | 3    | trunk angular velocity, trunk frame (rad/s)                              |
    | projected_gravity    | 3    | gravity direction in the trunk frame ((0, 0, -1) upright)                |
    | base_target_error    | 2    | target base xy - base xy, heading frame (m)                              |
    | base_target_velocity | 2    | target base xy velocity, heading frame (m/s)                             |
    | height_error         | 1    | target height - trunk z (m)                                              |
    | yaw_error            | 1    | target yaw (0) - trunk yaw (rad)                                         |
    | foot_errors          | 8    | foothold of the phase - foot xy, 4 feet (FR, FL, RR, RL), heading frame  |
    | stance               | 4    | 1 for the feet that should stand in this phase                           |
    | time_left            | 1    | time left in the phase (s)                                               |
    | joint_positions      | 12   | q - q_home (rad)                                                         |
    | joint_velocities     | 12   | qd (rad/s)                                                               |
    | previous_action      | 12   | the last action, in [-1, 1]                                              |

Reward (``reward_terms``, each in [0, 1]; ``reward`` = their weighted mean, 1 at perfect tracking):
exp(-|e|^2 / sigma^2) kernels of the base xy error, the base velocity error, the height error, the yaw error and
the feet's 3-D errors against their moving targets (``foot_targets_3d``: a stance foot stays on its foothold at
ground contact height; a swing foot goes from its previous foothold to the next one along a smoothstep, lifted
by swing_height sin(pi s) at phase progress s).

Constraints (``constraint_violations``, for CaT; c > 0 violated, c <= 0 satisfied; ``CONSTRAINTS`` gives the names
and kinds in order, ``ConstraintConfig`` the limits):

    | name                   | kind | c                                                                          |
    |------------------------|------|----------------------------------------------------------------------------|
    | joint_torque           | soft | max_j |tau_j| - limit_j   (the newer rating 35.278 / 35.278 / 44.4 N m)      |
    | joint_velocity         | soft | max_j |qd_j| - limit_j    (the newer rating 20 / 20 / 15.89 rad/s)          |
    | joint_acceleration     | soft | max_j |qdd_j| - 800 rad/s^2 (MuJoCo's qacc of the last physics step)        |
    | action_rate            | soft | max_j |q*_j - q*_j,previous| / control_dt - 40 rad/s                        |
    | base_orientation       | soft | |projected gravity xy| - 0.2  (a tilt of about 11.5 deg)                   |
    | foot_air_time          | soft | at a touch-down: 0.2 s - the foot's air time; -1 without a touch-down       |
    | trunk_or_thigh_contact | hard | 1 with a trunk or thigh floor contact, else -1                             |
    | upside_down            | hard | projected gravity z (> 0 upside down)                                      |

The constraint and observation functions need a little memory of the previous step (``Memory``: the action before
the current one, the feet's air times and contacts), which ``evaluate`` updates.

Episode end (``terminated``): a hard violation -- a trunk or thigh floor contact, or the trunk upside down
(projected gravity z > 0) -- or the plan's end.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from cacto_envs.tasks.aliengo import robot, trot_plan

OBSERVATION_FIELDS = (
    ("base_height", 1),
    ("base_quat", 4),
    ("base_linvel", 3),
    ("base_angvel", 3),
    ("projected_gravity", 3),
    ("base_target_error", 2),
    ("base_target_velocity", 2),
    ("height_error", 1),
    ("yaw_error", 1),
    ("foot_errors", 8),
    ("stance", 4),
    ("time_left", 1),
    ("joint_positions", 12),
    ("joint_velocities", 12),
    ("previous_action", 12),
)
OBSERVATION_DIM = sum(size for _, size in OBSERVATION_FIELDS)
ACTION_DIM = robot.N_JOINTS
#: The geoms whose floor contact is a hard violation, in this order in ``Readings.hard_contact``.
HARD_CONTACT_GEOMS = (robot.TRUNK_GEOM, *robot.THIGH_GEOMS)
#: The constraints (name, CaT kind), in the order of ``constraint_violations``.
CONSTRAINTS = (
    ("joint_torque", "soft"),
    ("joint_velocity", "soft"),
    ("joint_acceleration", "soft"),
    ("action_rate", "soft"),
    ("base_orientation", "soft"),
    ("foot_air_time", "soft"),
    ("trunk_or_thigh_contact", "hard"),
    ("upside_down", "hard"),
)


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """The reward's settings: the terms' weights (normalized in ``reward``) and kernel widths sigma."""

    weights: tuple[tuple[str, float], ...] = (
        ("base_position", 0.25),
        ("base_velocity", 0.2),
        ("height", 0.1),
        ("yaw", 0.05),
        ("feet", 0.4),
    )
    sigma_base_position: float = 0.1  # m
    sigma_base_velocity: float = 0.3  # m/s
    sigma_height: float = 0.05  # m
    sigma_yaw: float = 0.2  # rad
    sigma_feet: float = 0.05  # m
    swing_height: float = 0.08  # m, the swing feet's target apex above their contact height


@dataclasses.dataclass(frozen=True)
class ConstraintConfig:
    """The constraints' limits (module docstring table); per-joint limits are (hip, thigh, calf)."""

    torque_limits: tuple[float, float, float] = robot.NEWER_TORQUE_LIMITS  # N m
    velocity_limits: tuple[float, float, float] = (20.0, 20.0, 15.89)  # rad/s
    acceleration_limit: float = 800.0  # rad/s^2
    action_rate_limit: float = 40.0  # rad/s of the joint targets (half what a full action swing in one step gives)
    orientation_limit: float = 0.2  # |projected gravity xy|
    min_air_time: float = 0.2  # s


@dataclasses.dataclass(frozen=True)
class TrackingConfig:
    """The task's static settings (defaults: the v0 choices)."""

    physics_steps: int = 10  # per control step; control_dt = physics_steps * 0.002 s
    action_scale: tuple[float, float, float] = (0.4, 0.8, 0.8)  # rad per unit action (hip, thigh, calf)
    kp: float = robot.STAND_KP
    kd: float = robot.STAND_KD
    reward: RewardConfig = RewardConfig()
    constraints: ConstraintConfig = ConstraintConfig()
    plan: trot_plan.RandomPlanConfig = trot_plan.RandomPlanConfig()

    @property
    def control_dt(self) -> float:
        """The policy's time step (s): physics_steps of the model's 0.002 s."""
        return self.physics_steps * robot.TIMESTEP


class Readings(NamedTuple):
    """What the physics reports after a control step (from MuJoCo or MJX data; see the readings_* functions)."""

    qpos: jax.Array  # [19]
    qvel: jax.Array  # [18]
    feet: jax.Array  # [4, 3] foot centres (world), robot.LEGS order
    hard_contact: jax.Array  # [5] bool: the HARD_CONTACT_GEOMS in an active contact (robot.geoms_in_contact)
    foot_contact: jax.Array  # [4] bool: the feet in an active contact
    torques: jax.Array  # [12] the joint torques of the last physics step (ctrl: gear-1 motors)
    joint_accelerations: jax.Array  # [12] qacc of the last physics step


@dataclasses.dataclass(frozen=True)
class ModelIds:
    """Ids the readings functions need, looked up once from the MjModel."""

    foot_sites: np.ndarray
    hard_geoms: np.ndarray
    foot_geoms: np.ndarray

    @classmethod
    def of(cls, model: mujoco.MjModel) -> ModelIds:
        sites = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name) for name in robot.FOOT_SITES]
        return cls(
            foot_sites=np.array(sites, dtype=np.int32),
            hard_geoms=robot.geom_ids(model, HARD_CONTACT_GEOMS),
            foot_geoms=robot.geom_ids(model, robot.FOOT_GEOMS),
        )


def readings_from_mujoco(ids: ModelIds, data: mujoco.MjData) -> Readings:
    """Readings of a ``mujoco.MjData`` after mj_step (NumPy arrays, copied)."""
    return Readings(
        qpos=data.qpos.copy(),
        qvel=data.qvel.copy(),
        feet=data.site_xpos[ids.foot_sites].copy(),
        hard_contact=robot.geoms_in_contact(data.contact, ids.hard_geoms),
        foot_contact=robot.geoms_in_contact(data.contact, ids.foot_geoms),
        torques=data.ctrl.copy(),
        joint_accelerations=data.qacc[robot.QVEL_JOINTS :].copy(),
    )


def readings_from_mjx(ids: ModelIds, data) -> Readings:
    """Readings of an ``mjx.Data`` after mjx.step (JAX arrays; jittable)."""
    return Readings(
        qpos=data.qpos,
        qvel=data.qvel,
        feet=data.site_xpos[ids.foot_sites],
        hard_contact=robot.geoms_in_contact(data._impl.contact, ids.hard_geoms),
        foot_contact=robot.geoms_in_contact(data._impl.contact, ids.foot_geoms),
        torques=data.ctrl,
        joint_accelerations=data.qacc[robot.QVEL_JOINTS :],
    )


# ---- small geometry ---------------------------------------------------------------------------------------------


def _quat_rotate_inverse(quat, v):
    """R(quat)^T v for a unit quaternion (w, x, y, z): v expressed in the rotated frame."""
    w, xyz = quat[0], quat[1:]
    t = 2.0 * jnp.cross(xyz, v)
    return v - w * t + jnp.cross(xyz, t)  # the rotation by the conjugate quaternion


def yaw(quat) -> jax.Array:
    """The heading angle (rad) of the trunk: its x axis projected on the ground, from the world x axis."""
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    return jnp.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _to_heading(angle, v_xy):
    """World xy vectors [..., 2] expressed in the heading frame (turned by -angle)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.stack([c * v_xy[..., 0] + s * v_xy[..., 1], -s * v_xy[..., 0] + c * v_xy[..., 1]], axis=-1)


def _wrap(angle):
    return jnp.arctan2(jnp.sin(angle), jnp.cos(angle))


# ---- the task ---------------------------------------------------------------------------------------------------


def joint_targets(action, config: TrackingConfig = TrackingConfig()) -> jax.Array:
    """q* = q_home + action_scale * clip(action, -1, 1), [12] in joint order."""
    scale = jnp.tile(jnp.asarray(config.action_scale), len(robot.LEGS))
    return jnp.asarray(robot.home_joint_positions(), dtype=scale.dtype) + scale * jnp.clip(action, -1.0, 1.0)


def foot_targets_3d(plan: trot_plan.TrotPlan, ref: trot_plan.Reference, swing_height) -> jax.Array:
    """[4, 3] where each foot centre should be now: stance feet on their foothold at contact height (the foot
    radius); swing feet from feet[k] to feet[k + 1] along a smoothstep in xy, lifted by swing_height sin(pi s)."""
    s = ref.progress
    blend = s * s * (3.0 - 2.0 * s)  # smoothstep: zero velocity at lift-off and touch-down
    start, end = plan.feet[ref.phase], ref.foot_targets
    swing_xy = start + blend * (end - start)
    xy = jnp.where(ref.stance[:, None] > 0.5, end, swing_xy)
    lift = (1.0 - ref.stance) * swing_height * jnp.sin(jnp.pi * s)
    return jnp.concatenate([xy, (robot.FOOT_RADIUS + lift)[:, None]], axis=-1)


def observation(readings: Readings, plan: trot_plan.TrotPlan, t, previous_action) -> jax.Array:
    """The [OBSERVATION_DIM] observation (module docstring table) at time t of the plan."""
    ref = trot_plan.reference(plan, t)
    qpos, qvel = readings.qpos, readings.qvel
    quat = qpos[3:7] / jnp.linalg.norm(qpos[3:7])
    quat = jnp.where(quat[0] < 0, -quat, quat)  # one of the two equal quaternions
    heading = yaw(quat)
    parts = {
        "base_height": qpos[2:3],
        "base_quat": quat,
        "base_linvel": _quat_rotate_inverse(quat, qvel[0:3]),  # MuJoCo's free-joint linear velocity is world-frame
        "base_angvel": qvel[3:6],  # and its angular velocity trunk-frame
        "projected_gravity": robot.projected_gravity(qpos),
        "base_target_error": _to_heading(heading, ref.base - qpos[0:2]),
        "base_target_velocity": _to_heading(heading, ref.base_velocity),
        "height_error": jnp.reshape(ref.base_height - qpos[2], (1,)),
        "yaw_error": jnp.reshape(_wrap(-heading), (1,)),
        "foot_errors": _to_heading(heading, ref.foot_targets - readings.feet[:, :2]).reshape(-1),
        "stance": ref.stance,
        "time_left": jnp.reshape(ref.time_left, (1,)),
        "joint_positions": qpos[robot.QPOS_JOINTS :] - robot.home_joint_positions(),
        "joint_velocities": qvel[robot.QVEL_JOINTS :],
        "previous_action": previous_action,
    }
    return jnp.concatenate([jnp.asarray(parts[name], jnp.float32) for name, _ in OBSERVATION_FIELDS])


def reward_terms(readings: Readings, plan: trot_plan.TrotPlan, t, config: RewardConfig = RewardConfig()) -> dict:
    """The tracking kernels, each in [0, 1] (1 = on target), by the names of ``config.weights``."""
    ref = trot_plan.reference(plan, t)
    qpos, qvel = readings.qpos, readings.qvel

    def kernel(squared_error, sigma):
        return jnp.exp(-squared_error / sigma**2)

    feet_error = jnp.sum((foot_targets_3d(plan, ref, config.swing_height) - readings.feet) ** 2, axis=-1)
    return {
        "base_position": kernel(jnp.sum((ref.base - qpos[0:2]) ** 2), config.sigma_base_position),
        "base_velocity": kernel(jnp.sum((ref.base_velocity - qvel[0:2]) ** 2), config.sigma_base_velocity),
        "height": kernel((ref.base_height - qpos[2]) ** 2, config.sigma_height),
        "yaw": kernel(_wrap(yaw(qpos[3:7])) ** 2, config.sigma_yaw),
        "feet": jnp.mean(kernel(feet_error, config.sigma_feet)),
    }


def reward(terms: dict, config: RewardConfig = RewardConfig()) -> jax.Array:
    """The weighted mean of the terms: in [0, 1], 1 at perfect tracking."""
    total = sum(weight for _, weight in config.weights)
    return sum(weight * terms[name] for name, weight in config.weights) / total


def hard_violations(readings: Readings) -> dict:
    """The hard constraints' violation flags (CaT's hard terminations): trunk/thigh floor contact, upside down."""
    return {
        "trunk_or_thigh_contact": jnp.any(readings.hard_contact),
        "upside_down": robot.projected_gravity(readings.qpos)[2] > 0.0,
    }


def diverged(readings: Readings) -> jax.Array:
    """The physics state is not finite."""
    return ~(jnp.all(jnp.isfinite(readings.qpos)) & jnp.all(jnp.isfinite(readings.qvel)))


def terminated(readings: Readings, plan: trot_plan.TrotPlan, t) -> jax.Array:
    """The episode ends on a hard violation, at the plan's end, or when the state is not finite."""
    violated = jnp.any(jnp.stack(list(hard_violations(readings).values())))
    return violated | trot_plan.reference(plan, t).done | diverged(readings)


class Memory(NamedTuple):
    """What the constraints and observation remember from the previous control step."""

    previous_action: jax.Array  # [12] the action before the current one
    air_time: jax.Array  # [4] how long each foot has been off the ground (s)
    foot_contact: jax.Array  # [4] bool: the feet's contacts at the previous step


def initial_memory() -> Memory:
    """The memory at reset: no action yet, all four feet on the ground."""
    return Memory(jnp.zeros(ACTION_DIM, jnp.float32), jnp.zeros(4, jnp.float32), jnp.ones(4, bool))


def constraint_violations(
    readings: Readings, action, memory: Memory, config: ConstraintConfig, action_scale, control_dt
) -> tuple[jax.Array, Memory]:
    """The [len(CONSTRAINTS)] violations c (module docstring table) after a step under ``action``, and the memory
    for the next step."""
    legs = len(robot.LEGS)
    torque = jnp.max(jnp.abs(readings.torques) - jnp.tile(jnp.asarray(config.torque_limits), legs))
    velocity = jnp.max(
        jnp.abs(readings.qvel[robot.QVEL_JOINTS :]) - jnp.tile(jnp.asarray(config.velocity_limits), legs)
    )
    acceleration = jnp.max(jnp.abs(readings.joint_accelerations)) - config.acceleration_limit
    target_step = jnp.tile(jnp.asarray(action_scale), legs) * (action - memory.previous_action)
    action_rate = jnp.max(jnp.abs(target_step)) / control_dt - config.action_rate_limit
    gravity = robot.projected_gravity(readings.qpos)
    orientation = jnp.linalg.norm(gravity[:2]) - config.orientation_limit
    touchdown = readings.foot_contact & ~memory.foot_contact
    air_time = jnp.max(jnp.where(touchdown, config.min_air_time - memory.air_time, -1.0))
    violations = jnp.stack(
        [
            torque,
            velocity,
            acceleration,
            action_rate,
            orientation,
            air_time,
            jnp.where(jnp.any(readings.hard_contact), 1.0, -1.0),
            gravity[2],
        ]
    ).astype(jnp.float32)
    new_memory = Memory(
        previous_action=jnp.asarray(action, jnp.float32),
        air_time=jnp.where(readings.foot_contact, 0.0, memory.air_time + control_dt).astype(jnp.float32),
        foot_contact=readings.foot_contact,
    )
    return violations, new_memory


class Evaluation(NamedTuple):
    """Everything an env reports after a control step (``evaluate``)."""

    observation: jax.Array  # [OBSERVATION_DIM] float32, zeros where the state diverged
    reward: jax.Array  # scalar in [0, 1]; 0 where the state diverged
    terms: dict  # reward_terms
    violations: dict  # hard_violations
    constraint_violations: jax.Array  # [len(CONSTRAINTS)] float32; +inf where the state diverged
    terminated: jax.Array  # bool
    diverged: jax.Array  # bool
    memory: Memory  # for the next step


def evaluate(readings: Readings, plan: trot_plan.TrotPlan, t, action, memory: Memory, config: TrackingConfig):
    """Observation, reward, constraints and episode end at time t after a step under ``action`` (zeros at reset):
    the one function both envs call after their physics. Returns an ``Evaluation``."""
    bad = diverged(readings)
    terms = reward_terms(readings, plan, t, config.reward)
    obs = observation(readings, plan, t, action)
    violations, new_memory = constraint_violations(
        readings, action, memory, config.constraints, config.action_scale, config.control_dt
    )
    return Evaluation(
        observation=jnp.where(bad, 0.0, jnp.nan_to_num(obs)),
        reward=jnp.where(bad, 0.0, jnp.nan_to_num(reward(terms, config.reward))).astype(jnp.float32),
        terms=terms,
        violations=hard_violations(readings),
        constraint_violations=jnp.where(bad, jnp.inf, violations),
        terminated=terminated(readings, plan, t),
        diverged=bad,
        memory=new_memory,
    )
