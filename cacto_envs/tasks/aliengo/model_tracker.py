"""A model-based trot tracker for the AlienGO: convex MPC for the stance feet, Jacobian-driven swing feet.

No learning: a controller written from the robot's model, to stand beside (and by default replace) the CaT-PPO
tracking policy in CactoAlienGo-v0. At every control step (0.02 s) of the tracking env it

1. reads the plan's references over the next ``mpc.horizon`` x ``mpc.dt`` seconds (``trot_plan.reference``: trunk
   xy and velocity, the contact schedule, the footholds), extrapolated past the plan's end as a trot going on
   with the last phase's duration and end velocity (a one-phase hierarchy plan ends inside the horizon);
2. solves the single-rigid-body QP (``srb_mpc.ForceMPC``, OSQP) for the stance feet's ground forces f (zero on
   the swing feet) and maps the first step's onto the legs: tau = bias - J^T f (J the foot site's world position
   Jacobian over the leg's three joints, ``mujoco.mj_jacSite``; bias = MuJoCo's ``qfrc_bias`` of those joints:
   gravity and Coriolis of the leg);
3. moves each swing foot along a ``swing.SwingCurve`` from where it lifted off to its PLANNED foothold (the plan's
   ``feet[k + 1]``), corrected Raibert-style by the trunk's tracking error: + k_v (v - v_ref) sqrt(h / g) +
   k_p (c - c_ref), at most 0.1 m per axis (``raibert_gain`` k_v, ``position_gain`` k_p; 0.5 each). The
   correction is needed: with two diagonal feet on the ground no force has a moment about the line through them,
   so the trunk's offset from that line grows like an inverted pendulum's (cosh(omega t), omega ~ 5.7/s) whatever
   the stance forces do, and only where the next feet land can catch it (docs/aliengo.md, "The model-based
   tracker", measures the tracker with and without it). The swing foot is driven through the same Jacobian: its
   position error is mapped to joint steps dq = J^-1 (p_d - p), its velocity to dq_d = J^-1 (v_d - v_carried)
   (v_carried: what the trunk's motion gives the foot), and the env's own joint PD (500 Hz) tracks q + dq at
   dq_d, with the leg's bias as feed-forward. (A Cartesian PD force J^T (Kp e + Kd e'), changed only every 20 ms
   through the bridge below, asked for joint targets outside the action's range in the fast swings.)

The bridge to the action. The tracking env's action is a joint-target vector: it holds q* = q_home +
action_scale * action with the PD law tau = kp (q* - q) - kd qd for 10 physics steps. The tracker asks for
torques, so it inverts that law: over the hold q(t) ~ q + qd t, the mean torque of the 10 steps (their mean time
t_bar = 9 ms) is tau when

    q* = q + qd t_bar + (tau + kd qd) / kp,       action = (q* - q_home) / action_scale, clipped to [-1, 1].

So the tracker goes through exactly the same actuation, torque limits and constraint readings as the CaT policy.

The protocol. A tracker is a callable observation [69] -> action [12], like a policy; it also needs what the
observation lacks (the plan ahead, the MuJoCo state, the Jacobians), so it is bound to the MuJoCo tracking env
it drives: ``tracker.bind(env)`` (an ``AlienGoTrackingEnv``; ``ModelTracker(env=env)`` does the same). From then
on each call reads ``env.model``, ``env.data``, ``env.plan``, ``env.t`` and ``env.config`` (it never writes them)
and ignores the observation. ``AlienGoHierarchyEnv`` binds any tracking policy that has a ``bind`` method to its
tracking env, so ``gym.make("CactoAlienGo-v0")`` walks with a ``ModelTracker`` and
``gym.make("CactoAlienGo-v0", tracking_policy=ModelTracker(config))`` with a configured one. A new plan (the
env's ``plan`` object changes: reset or ``follow``) or a new phase starts the swings from where the feet are.
"""

from __future__ import annotations

import dataclasses

import jax
import mujoco
import numpy as np

from cacto_envs.tasks.aliengo import robot, srb_mpc, swing, tracking, trot_plan


@dataclasses.dataclass(frozen=True)
class ModelTrackerConfig:
    """The tracker's settings.

    Attributes:
      mpc: the stance-force MPC's settings.
      swing_height: the swing's apex (m) above the line from lift-off to touch-down.
      xy_fraction: the share of a swing after which the foot is above its foothold (it then comes straight down).
      touchdown_depth: how far below the floor the swing aims its last point (m), so that the foot lands by the
        phase's end.
      lead: how far ahead (s) of the control step the swing target is read (the hold's middle).
      raibert_gain, position_gain: the footholds' corrections (``_raibert``): k_v (v - v_ref) sqrt(h / g) +
        k_p (c - c_ref), from the trunk's velocity and position errors, at most 0.1 m per axis, followed until the
        foot is above its foothold (0 and 0: the planned footholds exactly).
    """

    mpc: srb_mpc.MPCConfig = srb_mpc.MPCConfig()
    swing_height: float = 0.08
    xy_fraction: float = 0.8
    touchdown_depth: float = 0.01
    lead: float = 0.01
    raibert_gain: float = 0.5
    position_gain: float = 0.5


#: The PD hold's mean lag: the 10 physics steps of a control step see the state 0, 2, ..., 18 ms after it.
def _hold_lag(config: tracking.TrackingConfig) -> float:
    return 0.5 * (config.physics_steps - 1) * robot.TIMESTEP


_references = jax.jit(jax.vmap(trot_plan.reference, in_axes=(None, 0)))


class ModelTracker:
    """The model-based tracker (module docstring). Call ``bind(env)`` (or pass ``env``) before the first call.

    Args:
      config: its settings.
      env: the ``AlienGoTrackingEnv`` to bind to now (optional).
    """

    def __init__(self, config: ModelTrackerConfig | None = None, env=None):
        self.config = ModelTrackerConfig() if config is None else config
        self.env = None
        self.mpc: srb_mpc.ForceMPC | None = None
        self._plan = None
        self._phase_key = None
        self._swings: dict[int, swing.SwingCurve] = {}
        self.last_forces: np.ndarray | None = None
        if env is not None:
            self.bind(env)

    def bind(self, env) -> ModelTracker:
        """Drive ``env`` (an ``AlienGoTrackingEnv``: its model, data, plan, t and config are read at each call)."""
        self.env = env
        model = env.model
        self.body = srb_mpc.RigidBody.of(model)
        self.mpc = srb_mpc.ForceMPC(self.body, self.config.mpc)
        self._sites = np.array([model.site(name).id for name in robot.FOOT_SITES])
        self._jacp = np.zeros((3, model.nv))
        task = env.config
        self._kp, self._kd = task.kp, task.kd
        self._scale = np.tile(np.asarray(task.action_scale, float), len(robot.LEGS))
        self._lag = _hold_lag(task)
        self._home = robot.home_joint_positions()
        self._plan = None
        return self

    # ---- the plan ahead --------------------------------------------------------------------------------------
    def _horizon(self, plan, t: float):
        """References at t + k dt, k = 0..N: trunk xy [N+1, 2], its velocity, stance [N+1, 4], feet [N+1, 4, 2],
        and the current phase's index, progress and time left."""
        c = self.config.mpc
        times = t + c.dt * np.arange(c.horizon + 1)
        ref = _references(plan, np.asarray(times, np.float32))
        base = np.asarray(ref.base, float)
        velocity = np.asarray(ref.base_velocity, float)
        stance = np.asarray(ref.stance, float)
        feet = np.asarray(ref.foot_targets, float)
        durations = np.asarray(plan.durations, float)
        end = float(durations.sum())
        past = times > end
        if past.any():
            # a trot going on: the last phase's duration, its end velocity, the pairs alternating
            beyond = times[past] - end
            base[past] = np.asarray(plan.base[-1], float) + beyond[:, None] * np.asarray(plan.base_velocity[-1], float)
            velocity[past] = np.asarray(plan.base_velocity[-1], float)
            last = np.asarray(plan.stance[-1], float)
            swapped = (np.floor(beyond / durations[-1]).astype(int) % 2) == 0
            stance[past] = np.where(swapped[:, None], 1.0 - last, last)
            feet[past] = np.asarray(plan.feet[-1], float)
        return base, velocity, stance, feet, int(ref.phase[0]), float(ref.time_left[0])

    # ---- the control step ------------------------------------------------------------------------------------
    def __call__(self, observation=None) -> np.ndarray:
        if self.env is None:
            raise RuntimeError("bind the tracker to its AlienGoTrackingEnv first: tracker.bind(env)")
        env, c = self.env, self.config
        model, data, plan, t = env.model, env.data, env.plan, float(env.t)
        if plan is not self._plan:
            self._plan, self._phase_key, self._swings = plan, None, {}
            self.mpc.reset()  # each plan's control is then a function of the state alone (reproducible episodes)
        base, velocity, stance, feet, phase, time_left = self._horizon(plan, t)

        quat = data.qpos[3:7] / np.linalg.norm(data.qpos[3:7])
        rotation = np.empty(9)
        mujoco.mju_quat2Mat(rotation, quat)
        rotation = rotation.reshape(3, 3)
        angles = srb_mpc.rpy(quat)
        com = data.qpos[0:3] + rotation @ self.body.com_offset
        omega = rotation @ data.qvel[3:6]
        x0 = np.concatenate([angles, com, omega, data.qvel[0:3]])
        foot_now = data.site_xpos[self._sites].copy()  # [4, 3] foot centres

        if self._phase_key != phase:
            self._phase_key = phase
            self._start_swings(
                foot_now, feet[0], stance[0], time_left, data.qpos[0:2] - base[0], data.qvel[0:2] - velocity[0]
            )

        # the MPC: references and lever arms of steps 1..N
        n = c.mpc.horizon
        x_ref = np.zeros((n, srb_mpc.STATE_DIM))
        x_ref[:, 3:5] = base[1:] + self.body.com_offset[:2]
        x_ref[:, 5] = float(plan.base_height) + self.body.com_offset[2]
        x_ref[:, 9:11] = velocity[1:]
        contact_points = np.concatenate([feet[1:], np.zeros((n, 4, 1))], axis=-1)  # planned footholds on the floor
        same_phase_stance = (stance[1:] > 0.5) & (stance[0] > 0.5)
        measured = foot_now - np.array([0.0, 0.0, robot.FOOT_RADIUS])
        contact_points = np.where(same_phase_stance[:, :, None], measured[None], contact_points)
        levers = contact_points - com
        forces = self.mpc.solve(x0, x_ref, levers, stance[1:], angles[2])
        self.last_forces = forces[0]

        # torques per leg
        tau = np.empty(robot.N_JOINTS)
        targets = np.full(robot.N_JOINTS, np.nan)  # swing joints: the joint-space targets of their foot targets
        velocities = np.zeros(robot.N_JOINTS)
        for i, site in enumerate(self._sites):
            dofs = slice(robot.QVEL_JOINTS + 3 * i, robot.QVEL_JOINTS + 3 * i + 3)
            mujoco.mj_jacSite(model, data, self._jacp, None, site)
            jacobian = self._jacp[:, dofs]
            bias = data.qfrc_bias[dofs]
            if stance[0, i] > 0.5:
                tau[3 * i : 3 * i + 3] = bias - jacobian.T @ forces[0, i]
            else:
                curve = self._swings[i]
                if (c.raibert_gain or c.position_gain) and curve.duration - time_left < c.xy_fraction * curve.duration:
                    # the Raibert correction follows the velocity error until the foot is above its foothold
                    end = curve.end.copy()
                    end[:2] = feet[0, i] + self._raibert(data.qpos[0:2] - base[0], data.qvel[0:2] - velocity[0])
                    curve = self._swings[i] = dataclasses.replace(curve, end=end)
                target, target_velocity = curve.position_velocity(curve.duration - time_left + c.lead)
                # the foot's velocity that the trunk's motion gives it: the legs' joints must make up the rest
                carried = self._jacp[:, : robot.QVEL_JOINTS] @ data.qvel[: robot.QVEL_JOINTS]
                step = np.linalg.solve(jacobian + 1e-6 * np.eye(3), target - foot_now[i])
                joint_velocity = np.linalg.solve(jacobian + 1e-6 * np.eye(3), target_velocity - carried)
                targets[3 * i : 3 * i + 3] = self._joints(i) + step
                velocities[3 * i : 3 * i + 3] = joint_velocity
                tau[3 * i : 3 * i + 3] = bias
        return self.action_for(tau, targets, velocities)

    def _start_swings(self, foot_now, footholds, stance, time_left, position_error, velocity_error):
        """A new phase: each swing foot gets a curve from where it is to its foothold, over the time left."""
        c = self.config
        correction = self._raibert(position_error, velocity_error)
        self._swings = {}
        for i in range(len(robot.LEGS)):
            if stance[i] < 0.5:
                end = np.array([*(footholds[i] + correction), robot.FOOT_RADIUS - c.touchdown_depth])
                self._swings[i] = swing.SwingCurve(
                    foot_now[i].copy(), end, max(time_left, 1e-3), c.swing_height, c.xy_fraction
                )

    def _joints(self, leg: int) -> np.ndarray:
        return self.env.data.qpos[robot.QPOS_JOINTS + 3 * leg : robot.QPOS_JOINTS + 3 * leg + 3]

    def _raibert(self, position_error, velocity_error) -> np.ndarray:
        """The foothold correction [2], at most 0.1 m per axis: k_v (v - v_ref) sqrt(h / g) + k_p (c - c_ref), the
        trunk's velocity and position errors (zero at gains 0: the planned footholds)."""
        c = self.config
        height = float(self.env.plan.base_height)
        correction = c.raibert_gain * np.sqrt(height / srb_mpc.GRAVITY) * np.asarray(velocity_error)
        correction = correction + c.position_gain * np.asarray(position_error)
        return np.clip(correction, -0.1, 0.1)

    def action_for(self, tau: np.ndarray, targets=None, velocities=None) -> np.ndarray:
        """The action [12] whose PD hold gives, on average over the hold, the torques tau [12] (module docstring:
        the bridge); where ``targets`` [12] is finite, the joint PD toward it at the joint velocity ``velocities``
        plus tau: q* = targets + (kd velocities + tau) / kp."""
        data = self.env.data
        q = data.qpos[robot.QPOS_JOINTS :]
        qd = data.qvel[robot.QVEL_JOINTS :]
        target = q + qd * self._lag + (tau + self._kd * qd) / self._kp
        if targets is not None:
            tracked = np.isfinite(targets)
            target = np.where(tracked, targets + (self._kd * velocities + tau) / self._kp, target)
        return np.clip((target - self._home) / self._scale, -1.0, 1.0).astype(np.float32)


__all__ = ["ModelTracker", "ModelTrackerConfig"]
