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
from jax.custom_derivatives import SymbolicZero

from cacto_envs import small_linalg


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


def _prefix_sums(v: list) -> list:
    """(S v)_i = sum_{j<=i} v_j, entry by entry."""
    out, acc = [], None
    for a in v:
        acc = a if acc is None else acc + a
        out.append(acc)
    return out


def _suffix_sums(v: list) -> list:
    """(S^T v)_i = sum_{j>=i} v_j, entry by entry."""
    out, acc = [None] * len(v), None
    for i in reversed(range(len(v))):
        acc = v[i] if acc is None else acc + v[i]
        out[i] = acc
    return out


def _angle_differences(q: jax.Array) -> tuple[list[list], list[list]]:
    """cos(phi_j - phi_k) and sin(phi_j - phi_k) as nested lists, from one cos and sin per link angle (the
    angle-difference identities: n transcendental pairs instead of n^2); the diagonal is exactly 1 and 0."""
    n = q.shape[0]
    phi = _prefix_sums([q[i] for i in range(n)])
    c, s = [jnp.cos(a) for a in phi], [jnp.sin(a) for a in phi]
    one, zero = jnp.ones((), q.dtype), jnp.zeros((), q.dtype)
    cos_d = [[one if j == k else c[j] * c[k] + s[j] * s[k] for k in range(n)] for j in range(n)]
    sin_d = [[zero if j == k else s[j] * c[k] - c[j] * s[k] for k in range(n)] for j in range(n)]
    return cos_d, sin_d


def _mass_entries(arm: PlanarArm, h: jax.Array, cos_d: list[list]) -> list[list]:
    """M(q) as nested lists of scalars, from H (:func:`_coupling`) and cos(phi_j - phi_k):
    M_ij = sum_{k>=i} sum_{l>=j} (M_phi)_kl + armature_i [i = j]."""
    n = len(cos_d)
    m_phi = [[h[j, k] * cos_d[j][k] + (arm.inertias[j] if j == k else 0.0) for k in range(n)] for j in range(n)]
    rows = [_suffix_sums(r) for r in m_phi]  # rows[k][j] = sum_{l>=j} (M_phi)_kl
    cols = [_suffix_sums([rows[k][j] for k in range(n)]) for j in range(n)]  # cols[j][i] = sum_{k>=i} rows[k][j]
    return [[cols[j][i] + (arm.armature[i] if i == j else 0.0) for j in range(n)] for i in range(n)]


def _bias_entries(h: jax.Array, sin_d: list[list], qd: jax.Array) -> list:
    """C(q, qd) qd as a list of scalars, from H and sin(phi_j - phi_k): S^T h_phi,
    h_phi_j = sum_{k != j} H_jk sin(phi_j - phi_k) phid_k^2."""
    n = len(sin_d)
    phid = _prefix_sums([qd[i] for i in range(n)])
    h_phi = [sum(h[j, k] * sin_d[j][k] * phid[k] ** 2 for k in range(n) if k != j) for j in range(n)]
    return _suffix_sums([jnp.zeros((), qd.dtype) + v for v in h_phi])


def mass_matrix(arm: PlanarArm, q: jax.Array) -> jax.Array:
    """M(q) [n, n], the joint-space mass matrix (armature included), symmetric positive definite."""
    cos_d, _ = _angle_differences(q)
    return jnp.stack([jnp.stack(row) for row in _mass_entries(arm, _coupling(arm), cos_d)])


def bias_torques(arm: PlanarArm, q: jax.Array, qd: jax.Array) -> jax.Array:
    """C(q, qd) qd [n], the Coriolis and centrifugal torques (what MuJoCo calls qfrc_bias without gravity)."""
    _, sin_d = _angle_differences(q)
    return jnp.stack(_bias_entries(_coupling(arm), sin_d, qd))


def _residual(arm: PlanarArm, q, qd, tau, qdd) -> jax.Array:
    """M(q) qdd + C(q, qd) qd + damping o qd - tau [n], zero at the forward dynamics' qdd."""
    n = q.shape[0]
    h, (cos_d, sin_d) = _coupling(arm), _angle_differences(q)
    mass, bias = _mass_entries(arm, h, cos_d), _bias_entries(h, sin_d, qd)
    rows = [sum(mass[i][j] * qdd[j] for j in range(n)) + bias[i] + arm.damping[i] * qd[i] - tau[i] for i in range(n)]
    return jnp.stack(rows)


def _solve(arm: PlanarArm, q, qd, tau) -> tuple[jax.Array, list[list]]:
    """The forward dynamics: qdd [n] and the Cholesky factor of M(q) that solved for it."""
    n = q.shape[0]
    h, (cos_d, sin_d) = _coupling(arm), _angle_differences(q)
    ell = small_linalg.cholesky_lower(_mass_entries(arm, h, cos_d))
    bias = _bias_entries(h, sin_d, qd)
    rhs = [tau[i] - bias[i] - arm.damping[i] * qd[i] for i in range(n)]
    return jnp.stack(small_linalg.cholesky_solve(ell, rhs)), ell


@jax.custom_jvp
def joint_accelerations(arm: PlanarArm, q: jax.Array, qd: jax.Array, tau: jax.Array) -> jax.Array:
    """qdd [n] solving M(q) qdd = tau - C(q, qd) qd - damping o qd.

    Written entry by entry (no matrix products, an unrolled Cholesky solve: ``small_linalg``), so a batch of
    arms vectorizes elementwise. Its derivative is implicit: with r(arm, q, qd, tau, qdd) = M qdd + C qd +
    damping o qd - tau = 0, a tangent gives dqdd = -M^{-1} dr (qdd held fixed in dr), reusing the primal's
    Cholesky factor instead of differentiating through the factorization (tangents that are symbolic zeros,
    e.g. of the arm's parameters under a state Jacobian, are skipped).
    """
    return _solve(arm, q, qd, tau)[0]


def _is_zero(t) -> bool:
    return isinstance(t, SymbolicZero)


def _accelerations_jvp(primals, tangents):
    qdd, ell = _solve(*primals)
    # the residual's tangent at fixed qdd, over the inputs whose tangent is not a symbolic zero
    live = [not all(map(_is_zero, jax.tree_util.tree_leaves(tan, is_leaf=_is_zero))) for tan in tangents]
    if not any(live):
        return qdd, jnp.zeros_like(qdd)
    fixed = [p for p, keep in zip(primals, live) if not keep]

    def residual(*args):
        it_live, it_fixed = iter(args), iter(fixed)
        full = [next(it_live) if keep else next(it_fixed) for keep in live]
        return _residual(*full, qdd)  # qdd is held fixed here, yet stays differentiable for higher orders

    live_primals = tuple(p for p, keep in zip(primals, live) if keep)
    instantiate = lambda t, p: jnp.zeros_like(p) if _is_zero(t) else t  # noqa: E731
    live_tangents = tuple(
        jax.tree_util.tree_map(instantiate, tan, p, is_leaf=_is_zero)
        for tan, p, keep in zip(tangents, primals, live)
        if keep
    )
    _, dr = jax.jvp(residual, live_primals, live_tangents)
    return qdd, -jnp.stack(small_linalg.cholesky_solve(ell, [dr[i] for i in range(qdd.shape[0])]))


joint_accelerations.defjvp(_accelerations_jvp, symbolic_zeros=True)


def kinetic_energy(arm: PlanarArm, q: jax.Array, qd: jax.Array) -> jax.Array:
    """T = 1/2 qd^T M(q) qd (the armature's rotor energy included)."""
    return 0.5 * qd @ mass_matrix(arm, q) @ qd


def euler_step(arm: PlanarArm, q: jax.Array, qd: jax.Array, tau: jax.Array, dt: float) -> jax.Array:
    """One explicit Euler step: (q + dt qd, qd + dt qdd), concatenated, shape [2n]."""
    qdd = joint_accelerations(arm, q, qd, tau)
    return jnp.concatenate([q + dt * qd, qd + dt * qdd])
