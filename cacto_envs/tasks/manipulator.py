"""The 3-DoF planar manipulator of CACTO-SL / CACTO-BIC: its end-effector navigates the three-ellipse field."""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import jax
import jax.numpy as jnp

from cacto_envs import costs
from cacto_envs.task import rejection_sample
from cacto_envs.tasks import planar_arm
from cacto_envs.tasks.navigation import NavigationTask

MANIPULATOR_GOAL = (-20.0, 0.0)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ManipulatorParams:
    """Parameters of CactoManipulator-v0.

    Attributes:
      arm: the links' geometry and inertia (planar_arm.PlanarArm).
      cost: the shared navigation cost applied to the end-effector (goal (-20, 0)).
      u_max: joint torque bounds, shape [3]; also the scale of the soft control wall.
    """

    arm: planar_arm.PlanarArm
    cost: costs.NavigationCost
    u_max: jax.Array


@dataclasses.dataclass(frozen=True)
class Manipulator(NavigationTask):
    """CactoManipulator-v0: a 3-link planar arm whose end-effector must reach the goal around three ellipses.

    Three revolute joints about z, base fixed at (-7, 0); each link 10 m long, 0.5 kg, centre of mass at its
    middle, inertia 16.6667 kg m^2 about z at the centre of mass (the authors' URDF); gravity is out of plane.
    The MJCF twin is assets/manipulator.xml (MuJoCo gives the same accelerations, tests/test_arms_mujoco.py).

    State (n = 7):
      | index | name   | unit  | start distribution                               |
      |-------|--------|-------|--------------------------------------------------|
      | 0-2   | q1..q3 | rad   | U[-pi, pi]^3, end-effector outside the ellipses  |
      | 3-5   | qd1..3 | rad/s | U[-pi/4, pi/4]^3                                 |
      | 6     | t      | s     | 0                                                |
    q1 is the angle of link 1 from the x axis, q2 and q3 are relative to the previous link.

    Action (m = 3), physical units (Gymnasium: Box(-1, 1) mapped linearly to these bounds):
      | index | name   | unit | bounds      |
      |-------|--------|------|-------------|
      | 0-2   | tau1..3| N m  | [-200, 200] |

    Dynamics: M(q) qdd + C(q, qd) qd = tau (planar_arm.py, analytic), explicit Euler with dt = 0.05 s:
      q' = q + dt qd,  qd' = qd + dt qdd,  t' = t + dt.

    Cost: the shared navigation cost (costs.py; w_d 1e-3, w_p 5, w_ob 10, w_u 1e-4, w_b 1e-2) of the
    end-effector p(q) with goal p_g = (-20, 0):
      l(x, u) = w_d |p - p_g|^2 - w_p peak(p) + w_ob sum_k obs_k(p) + w_u |tau|^2 + w_b sum_i (tau_i / 200)^8,
      l_T(x)  = the same without the control terms.

    Episode: 100 steps (5 s), then terminated. Feasible: the end-effector outside every ellipse (the links may
    cross them). Evaluation starts: the Hard Region grid in end-effector space, mapped to joints by
    :func:`manipulator_ik`.

    Version history: v0 -- the numbers of reference/tasks.md; the control-wall exponent is 8 (the authors'
    JAX code used 6 for this arm).
    """

    mjcf_asset: ClassVar[str | None] = "manipulator.xml"

    id: str = "CactoManipulator-v0"
    state_dim: int = 7
    control_dim: int = 3
    horizon: int = 100
    dt: float = 0.05
    torque_max: float = 200.0
    velocity_range: float = math.pi / 4

    def default_params(self) -> ManipulatorParams:
        arm = planar_arm.PlanarArm(
            base=jnp.asarray([-7.0, 0.0]),
            lengths=jnp.full((3,), 10.0),
            masses=jnp.full((3,), 0.5),
            com=jnp.full((3,), 5.0),
            inertias=jnp.full((3,), 16.6667),
            armature=jnp.zeros((3,)),
            damping=jnp.zeros((3,)),
        )
        return ManipulatorParams(
            arm=arm, cost=costs.NavigationCost.paper(goal=MANIPULATOR_GOAL), u_max=jnp.full((3,), self.torque_max)
        )

    def dynamics(self, x, u, params):
        q, qd, t = x[:3], x[3:6], x[6]
        q_qd = planar_arm.euler_step(params.arm, q, qd, u, self.dt)
        return jnp.concatenate([q_qd, jnp.reshape(t + self.dt, (1,))])

    def position(self, x, params):
        return planar_arm.end_effector(params.arm, x[:3])

    def rest_state_at(self, p, key, params):
        """Joint angles from :func:`manipulator_ik` (the equal-bend branch), zero velocities, t = 0."""
        del key
        q = manipulator_ik(self, params, jnp.reshape(p, (1, 2)))[0]
        return jnp.concatenate([q, jnp.zeros(4, q.dtype)])

    def sample_initial_state(self, key, params):
        def draw(k):
            k_q, k_qd = jax.random.split(k)
            q = jax.random.uniform(k_q, (3,), minval=-jnp.pi, maxval=jnp.pi)
            qd = jax.random.uniform(k_qd, (3,), minval=-self.velocity_range, maxval=self.velocity_range)
            return jnp.concatenate([q, qd, jnp.zeros((1,))])

        return rejection_sample(key, draw, lambda x: self.is_feasible(x, params))


def manipulator_ik(task: Manipulator, params: ManipulatorParams, points: jax.Array) -> jax.Array:
    """Joint angles q [K, 3] that put the end-effector at each of ``points`` [K, 2] (the equal-bend branch).

    The arm is redundant (3 joints, 2 coordinates); this picks the branch with equal, non-negative bends
    q2 = q3 = s in [0, pi] (the arm curls counter-clockwise like an arc), which is unique and closed-form. With
    v(s) = l1 + l2 e^{is} + l3 e^{2is} (the tip relative to the base when q1 = 0),
      |v(s)|^2 = A c^2 + B c + l1^2 + l2^2 + l3^2 - 2 l1 l3,  c = cos s,  A = 4 l1 l3,  B = 2 l2 (l1 + l3),
    so c is the larger root of |v|^2 = r^2 (r = |p - base|), and q1 = atan2(p - base) - arg v(s), wrapped to
    [-pi, pi). For equal links c = (r / l - 1) / 2. Every point with 0 < r <= l1 + l2 + l3 is reached exactly
    (r = 0, the base itself, has no unique q1); a point out of reach gets the configuration of the nearest
    reachable radius (c clipped to [-1, 1]), so check ``task.position`` when that matters.

    Args:
      task: the manipulator (only its type matters; the geometry comes from ``params.arm``).
      params: its parameters.
      points: end-effector targets, shape [K, 2].

    Returns:
      q, shape [K, 3]; build a start state with ``jnp.concatenate([q, zeros(3), zeros(1)])``.
    """
    del task
    arm = params.arm
    l1, l2, l3 = arm.lengths[0], arm.lengths[1], arm.lengths[2]
    a = 4.0 * l1 * l3
    b = 2.0 * l2 * (l1 + l3)

    def one(p):
        d = p - arm.base
        r2 = jnp.sum(d**2)
        c0 = l1**2 + l2**2 + l3**2 - 2.0 * l1 * l3 - r2
        c = (-b + jnp.sqrt(jnp.maximum(b**2 - 4.0 * a * c0, 0.0))) / (2.0 * a)
        s = jnp.arccos(jnp.clip(c, -1.0, 1.0))
        v = jnp.stack([l1 + l2 * jnp.cos(s) + l3 * jnp.cos(2 * s), l2 * jnp.sin(s) + l3 * jnp.sin(2 * s)])
        q1 = jnp.arctan2(d[1], d[0]) - jnp.arctan2(v[1], v[0])
        q1 = jnp.mod(q1 + jnp.pi, 2.0 * jnp.pi) - jnp.pi
        return jnp.stack([q1, s, s])

    return jax.vmap(one)(jnp.asarray(points))
