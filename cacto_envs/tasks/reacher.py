"""The customized Reacher of CACTO-BIC: Gymnasium's two-link MuJoCo Reacher as analytic JAX dynamics."""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import jax
import jax.numpy as jnp

from cacto_envs.task import Task
from cacto_envs.tasks import planar_arm

# Gymnasium's reacher.xml: capsules of radius 0.01 m and length 0.1 m (MuJoCo's default density 1000 kg/m^3),
# the forearm's fingertip a sphere of radius 0.01 m at 0.11 m from the elbow.
LINK_RADIUS = 0.01
LINK_LENGTH = 0.1
FINGERTIP_DISTANCE = 0.11
DENSITY = 1000.0


def capsule_link(radius: float, length: float, density: float) -> planar_arm.LinkInertia:
    """A capsule from the joint along the link: mass, centre of mass (length / 2), inertia about z there.

    A cylinder (length, radius) plus two hemispherical caps; the caps' inertia about the capsule's centre is
    that of a full sphere, 2/5 m_s r^2, shifted by the parallel-axis term m_s (L^2 / 4 + 3 L r / 8) (each
    cap's centre of mass sits 3 r / 8 beyond its end of the cylinder). The same as MuJoCo's
    ``inertiafromgeom`` for a capsule (checked in tests/test_arms_mujoco.py against Gymnasium's model).
    """
    m_cyl = density * math.pi * radius**2 * length
    m_sph = density * 4.0 / 3.0 * math.pi * radius**3
    i_cyl = m_cyl * (3.0 * radius**2 + length**2) / 12.0
    i_sph = 0.4 * m_sph * radius**2 + m_sph * (length**2 / 4.0 + 3.0 * length * radius / 8.0)
    return planar_arm.LinkInertia(mass=m_cyl + m_sph, com=length / 2.0, inertia=i_cyl + i_sph)


def sphere_body(radius: float, distance: float, density: float) -> planar_arm.LinkInertia:
    """A solid sphere centred at ``distance`` along the link."""
    mass = density * 4.0 / 3.0 * math.pi * radius**3
    return planar_arm.LinkInertia(mass=mass, com=distance, inertia=0.4 * mass * radius**2)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ReacherParams:
    """Parameters of CactoReacher-v0.

    Attributes:
      arm: the two links' geometry and inertia, armature and damping (planar_arm.PlanarArm).
      w_dist: weight of the squared fingertip-to-target distance.
      w_u: weight of the control effort |tau|^2.
      u_max: joint torque bounds, shape [2].
    """

    arm: planar_arm.PlanarArm
    w_dist: jax.Array
    w_u: jax.Array
    u_max: jax.Array


@dataclasses.dataclass(frozen=True)
class Reacher(Task):
    """CactoReacher-v0: a two-link arm that must bring its fingertip to a target drawn at each reset.

    The Reacher of CACTO-BIC (Fig. 7), a standalone-policy comparison against PPO. The geometry is that of
    Gymnasium's MuJoCo Reacher: link 1 (shoulder to elbow) 0.1 m, link 2 (elbow to fingertip) 0.11 m; each link
    a capsule (r 0.01 m, length 0.1 m, 0.0356 kg), the fingertip a sphere (r 0.01 m, 0.00419 kg) welded to
    link 2; joint armature 1 kg m^2 and damping 1 N m s, as in the authors' model. The MJCF twin is
    assets/reacher.xml.

    State (n = 9):
      | index | name        | unit  | start distribution                        |
      |-------|-------------|-------|-------------------------------------------|
      | 0-1   | q1, q2      | rad   | U[-pi, pi]^2                              |
      | 2-3   | qd1, qd2    | rad/s | U[-pi/4, pi/4]^2                          |
      | 4-5   | target x, y | m     | rho (cos phi, sin phi), rho ~ U[0, 0.2], phi ~ U[-pi, pi] |
      | 6-7   | ee - target | m     | fingertip(q) - target                     |
      | 8     | t           | s     | 0                                         |
    The target is constant within an episode; components 6-7 are kept equal to fingertip(q) - target by the
    dynamics (they are there for the policy; the cost recomputes the fingertip from q).

    Action (m = 2), physical units (Gymnasium: Box(-1, 1) mapped linearly to these bounds):
      | index | name       | unit | bounds    |
      |-------|------------|------|-----------|
      | 0-1   | tau1, tau2 | N m  | [-25, 25] |

    Dynamics: M(q) qdd + C(q, qd) qd = tau - qd (planar_arm.py; M includes the armature, -qd is the damping),
    explicit Euler with dt = 0.02 s (Gymnasium's 0.01 s x 2 frames):
      q' = q + dt qd,  qd' = qd + dt qdd,  target' = target,  e' = fingertip(q') - target,  t' = t + dt.

    Cost (the authors' weights): l(x, u) = |fingertip(q) - target|^2 + |tau|^2 / 15;
    l_T(x) = |fingertip(q) - target|^2 (the running cost without its control term).

    Episode: 250 steps (5 s), then terminated. Every state is feasible. Evaluation starts:
    :func:`reacher_eval_states` (a seeded, fixed set of starts and targets).

    Version history: v0 -- the numbers of reference/tasks.md.
    """

    mjcf_asset: ClassVar[str | None] = "reacher.xml"

    id: str = "CactoReacher-v0"
    state_dim: int = 9
    control_dim: int = 2
    horizon: int = 250
    dt: float = 0.02
    torque_max: float = 25.0
    velocity_range: float = math.pi / 4
    target_radius: float = 0.2

    def default_params(self) -> ReacherParams:
        upper = capsule_link(LINK_RADIUS, LINK_LENGTH, DENSITY)
        fore = upper.merged(sphere_body(LINK_RADIUS, FINGERTIP_DISTANCE, DENSITY))
        arm = planar_arm.PlanarArm(
            base=jnp.zeros((2,)),
            lengths=jnp.asarray([LINK_LENGTH, FINGERTIP_DISTANCE]),
            masses=jnp.asarray([upper.mass, fore.mass]),
            com=jnp.asarray([upper.com, fore.com]),
            inertias=jnp.asarray([upper.inertia, fore.inertia]),
            armature=jnp.ones((2,)),
            damping=jnp.ones((2,)),
        )
        return ReacherParams(
            arm=arm, w_dist=jnp.asarray(1.0), w_u=jnp.asarray(1.0 / 15.0), u_max=jnp.full((2,), self.torque_max)
        )

    def fingertip(self, x, params):
        """The fingertip position, shape [2]."""
        return planar_arm.end_effector(params.arm, x[:2])

    def target(self, x, params):
        """The episode's target, shape [2]."""
        del params
        return x[4:6]

    def dynamics(self, x, u, params):
        q, qd, target, t = x[:2], x[2:4], x[4:6], x[8]
        q_qd = planar_arm.euler_step(params.arm, q, qd, u, self.dt)
        error = planar_arm.end_effector(params.arm, q_qd[:2]) - target
        return jnp.concatenate([q_qd, target, error, jnp.reshape(t + self.dt, (1,))])

    def running_cost(self, x, u, params):
        return self.terminal_cost(x, params) + params.w_u * jnp.sum(u**2)

    def terminal_cost(self, x, params):
        return params.w_dist * jnp.sum((self.fingertip(x, params) - self.target(x, params)) ** 2)

    def control_bounds(self, params):
        return -params.u_max, params.u_max

    def sample_initial_state(self, key, params):
        k_q, k_qd, k_rho, k_phi = jax.random.split(key, 4)
        q = jax.random.uniform(k_q, (2,), minval=-jnp.pi, maxval=jnp.pi)
        qd = jax.random.uniform(k_qd, (2,), minval=-self.velocity_range, maxval=self.velocity_range)
        rho = jax.random.uniform(k_rho, (), minval=0.0, maxval=self.target_radius)
        phi = jax.random.uniform(k_phi, (), minval=-jnp.pi, maxval=jnp.pi)
        target = rho * jnp.stack([jnp.cos(phi), jnp.sin(phi)])
        error = planar_arm.end_effector(params.arm, q) - target
        return jnp.concatenate([q, qd, target, error, jnp.zeros((1,))])

    def mjcf_markers(self, x, params):
        """Positions of the MJCF model's mocap markers: {"target": [2]} (used by mujoco_render)."""
        return {"target": self.target(x, params)}


def reacher_eval_states(task: Reacher, params: ReacherParams, n: int, seed: int = 0) -> jax.Array:
    """A fixed evaluation set of n Reacher start states x0s [n, 9] (start and target fixed by ``seed``).

    The same n problems for every policy and every call: state i is ``task.sample_initial_state`` with the key
    ``jax.random.fold_in(jax.random.PRNGKey(seed), i)``, so the set of n states is the first n of any larger set.
    Starts come from the task's own start distribution, so policies are scored on the distribution they were
    trained on, with targets that do not change between runs.
    """
    base_key = jax.random.PRNGKey(seed)
    keys = jax.vmap(lambda i: jax.random.fold_in(base_key, i))(jnp.arange(n))
    return jax.vmap(task.sample_initial_state, in_axes=(0, None))(keys, params)
