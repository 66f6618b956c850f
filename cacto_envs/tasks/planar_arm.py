"""Rigid-body dynamics of an n-link planar serial arm (revolute joints about z), written once for any n.

Used by CactoManipulator-v0 (3 links) and CactoReacher-v0 (2 links); cross-checked against MuJoCo in
tests/test_arms_mujoco.py. Gravity is out of the plane, so it does no work and is absent.

Notation:
  n links; joint angles q [n] (q_i relative to link i-1), velocities qd [n], torques tau [n].
  phi = S q, the absolute link angles, with S [n, n] the lower-triangular matrix of ones (phi_i = sum_{j<=i} q_j).
  e(a) = (cos a, sin a);  l_i the length of link i (joint i to joint i+1, the last one to the tip);
  c_i the distance from joint i to the centre of mass of link i (along the link), m_i its mass,
  I_i its rotational inertia about z at its centre of mass.

  Lever matrix R [n, n]: R_ij = l_j if j < i, c_i if j = i, 0 if j > i, so that the velocity of the centre
  of mass of link i is  v_i = sum_j R_ij phid_j e'(phi_j)  with  e'(a) = (-sin a, cos a),  e'(a).e'(b) = cos(a - b).

  Kinetic energy  T = 1/2 phid^T M_phi phid,   M_phi = H o cos(phi_j - phi_k) + diag(I),   H = R^T diag(m) R
  (o: the elementwise product). Lagrange's equations in phi give
    M_phi phidd + h_phi = tau_phi,   h_phi_j = sum_k H_jk sin(phi_j - phi_k) phid_k^2,
  and in joint coordinates (phid = S qd, tau = S^T tau_phi):
    M(q) = S^T M_phi S + diag(armature),   C(q, qd) qd = S^T h_phi(phi, S qd).
  Forward dynamics:  M(q) qdd = tau - C(q, qd) qd - damping o qd  (one linear solve).
  Armature (rotor inertia, as MuJoCo defines it) adds to the diagonal of the joint-space M; damping is a
  passive torque -damping_i qd_i.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PlanarArm:
    """The geometric and inertial parameters of an n-link planar arm (a pytree: batchable, differentiable).

    Attributes:
      base: position of joint 1 in the plane, shape [2].
      lengths: l_i, joint i to joint i+1 (the last: joint n to the tip), shape [n].
      masses: m_i, shape [n].
      com: c_i, distance from joint i to the centre of mass of link i along the link, shape [n].
      inertias: I_i, rotational inertia about z at the centre of mass of link i, shape [n].
      armature: rotor inertia added to the diagonal of the joint-space mass matrix, shape [n].
      damping: viscous joint damping (passive torque -damping_i qd_i), shape [n].
    """

    base: jax.Array
    lengths: jax.Array
    masses: jax.Array
    com: jax.Array
    inertias: jax.Array
    armature: jax.Array
    damping: jax.Array


@dataclasses.dataclass(frozen=True)
class LinkInertia:
    """Mass, centre-of-mass distance along the link and inertia about z at the centre of mass of one body.

    Used to build a link out of several rigid parts (e.g. the Reacher's forearm capsule plus its fingertip).
    """

    mass: float
    com: float
    inertia: float

    def merged(self, other: LinkInertia) -> LinkInertia:
        """The single rigid body made of ``self`` and ``other`` on the same link (parallel-axis theorem)."""
        mass = self.mass + other.mass
        com = (self.mass * self.com + other.mass * other.com) / mass
        inertia = self.inertia + self.mass * (self.com - com) ** 2 + other.inertia + other.mass * (other.com - com) ** 2
        return LinkInertia(mass=mass, com=com, inertia=inertia)


def _unit(a: jax.Array) -> jax.Array:
    """e(a) = (cos a, sin a), stacked on the last axis."""
    return jnp.stack([jnp.cos(a), jnp.sin(a)], axis=-1)


def link_angles(q: jax.Array) -> jax.Array:
    """phi = S q, the absolute angle of each link, shape [n]."""
    return jnp.cumsum(q)


def joint_positions(arm: PlanarArm, q: jax.Array) -> jax.Array:
    """The base, every joint and the tip, shape [n + 1, 2] (row 0 the base, row n the end-effector)."""
    steps = arm.lengths[:, None] * _unit(link_angles(q))
    return jnp.concatenate([arm.base[None], arm.base[None] + jnp.cumsum(steps, axis=0)], axis=0)


def end_effector(arm: PlanarArm, q: jax.Array) -> jax.Array:
    """The tip of the last link, shape [2]."""
    return arm.base + jnp.sum(arm.lengths[:, None] * _unit(link_angles(q)), axis=0)


def _lever_matrix(arm: PlanarArm) -> jax.Array:
    """R [n, n] with R_ij = l_j (j < i), c_i (j = i), 0 (j > i)."""
    n = arm.lengths.shape[0]
    strictly_lower = jnp.tril(jnp.ones((n, n), dtype=arm.lengths.dtype), k=-1)
    return strictly_lower * arm.lengths[None, :] + jnp.diag(arm.com)


def _coupling(arm: PlanarArm) -> jax.Array:
    """H = R^T diag(m) R, the constant coefficients of the absolute-angle mass matrix, shape [n, n]."""
    r = _lever_matrix(arm)
    return r.T @ (arm.masses[:, None] * r)


def _angle_map(arm: PlanarArm) -> jax.Array:
    """S [n, n], lower-triangular ones: phi = S q."""
    n = arm.lengths.shape[0]
    return jnp.tril(jnp.ones((n, n), dtype=arm.lengths.dtype))


def mass_matrix(arm: PlanarArm, q: jax.Array) -> jax.Array:
    """M(q) [n, n], the joint-space mass matrix (armature included), symmetric positive definite."""
    phi = link_angles(q)
    s = _angle_map(arm)
    m_phi = _coupling(arm) * jnp.cos(phi[:, None] - phi[None, :]) + jnp.diag(arm.inertias)
    return s.T @ m_phi @ s + jnp.diag(arm.armature)


def bias_torques(arm: PlanarArm, q: jax.Array, qd: jax.Array) -> jax.Array:
    """C(q, qd) qd [n], the Coriolis and centrifugal torques (what MuJoCo calls qfrc_bias without gravity)."""
    phi = link_angles(q)
    s = _angle_map(arm)
    phid = s @ qd
    h_phi = (_coupling(arm) * jnp.sin(phi[:, None] - phi[None, :])) @ (phid**2)
    return s.T @ h_phi


def joint_accelerations(arm: PlanarArm, q: jax.Array, qd: jax.Array, tau: jax.Array) -> jax.Array:
    """qdd [n] solving M(q) qdd = tau - C(q, qd) qd - damping o qd."""
    rhs = tau - bias_torques(arm, q, qd) - arm.damping * qd
    return jnp.linalg.solve(mass_matrix(arm, q), rhs)


def kinetic_energy(arm: PlanarArm, q: jax.Array, qd: jax.Array) -> jax.Array:
    """T = 1/2 qd^T M(q) qd (the armature's rotor energy included)."""
    return 0.5 * qd @ mass_matrix(arm, q) @ qd


def euler_step(arm: PlanarArm, q: jax.Array, qd: jax.Array, tau: jax.Array, dt: float) -> jax.Array:
    """One explicit Euler step: (q + dt qd, qd + dt qdd), concatenated, shape [2n]."""
    qdd = joint_accelerations(arm, q, qd, tau)
    return jnp.concatenate([q + dt * qd, qd + dt * qdd])
