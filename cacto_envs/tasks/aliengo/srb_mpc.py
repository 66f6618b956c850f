"""Convex MPC on the single-rigid-body model: the stance feet's ground forces as one QP (OSQP) per update.

The model of Di Carlo et al. (IROS 2018, "Dynamic Locomotion in the MIT Cheetah 3 Through Convex
Model-Predictive Control"): the whole robot as one rigid body of mass m and inertia I (the AlienGO's composite
inertia at the home pose, legs included, about the whole-body CoM), driven by the four feet's ground reaction
forces. Notation (world frame, z up):

    x = [Theta (roll, pitch, yaw) 3, p (CoM) 3, omega (world angular velocity) 3, v (CoM velocity) 3]   [12]
    u = [f_FR, f_FL, f_RR, f_RL]  ground reaction forces on the feet (robot.LEGS order)                 [12]
    r_i = foot_i - p   the lever arm of foot i

    Theta' = Rz(yaw)^T omega         (small roll and pitch: the yaw-linearized map)
    p'     = v
    omega' = I_w^-1 sum_i r_i x f_i  (I_w = Rz(yaw) I Rz(yaw)^T; the gyroscopic term dropped)
    v'     = sum_i f_i / m + g

With yaw and the lever arms fixed along the horizon (the reference's), the prediction is linear time-varying.
omega and v have no state in their derivatives, so the continuous A_c is nilpotent (A_c^2 = 0) and the zero-order
hold over dt is exact: A = I + A_c dt, B_k = B_c,k dt + A_c B_c,k dt^2 / 2, and gravity adds c = (0, g dt^2 / 2,
0, g dt). Condensed over N steps, X = S_x x0 + S_u U + S_c, the cost

    sum_{k=1..N} |x_k - x_ref,k|_Q^2 + sum_{k=0..N-1} alpha |u_k|^2

is a dense QP in U [12 N] alone. Constraints per foot and step: the friction pyramid of MuJoCo's pyramidal cone
(condim 3: |f_x| + |f_y| <= mu f_z, the cone's four edges, with mu the MJCF's foot friction), a unilateral normal
force f_min <= f_z <= f_max on a stance foot, f_z = 0 (hence f = 0) on a swing foot. The constraint matrix
never changes, so one OSQP problem is set up once and each update only changes P, q and the bounds (warm-started
from the previous solution; ``reset`` starts afresh).

Plain NumPy and SciPy sparse matrices (OSQP's input); nothing here is jitted.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import osqp
from scipy import sparse

from cacto_envs.tasks.aliengo import robot

STATE_DIM = 12
FORCE_DIM = 3 * len(robot.LEGS)
GRAVITY = 9.81


@dataclasses.dataclass(frozen=True)
class MPCConfig:
    """The MPC's settings.

    Attributes:
      horizon: prediction steps N.
      dt: the prediction step (s); N dt is the horizon's length.
      weights: Q's diagonal over (roll, pitch, yaw, x, y, z, omega_x, omega_y, omega_z, v_x, v_y, v_z).
      force_weight: alpha, the weight of |f|^2 (N^-2).
      f_min, f_max: the normal force bounds of a stance foot (N).
      friction_margin: mu used = margin * the MJCF's foot friction (MuJoCo's pyramid is the cone's four edges).
    """

    horizon: int = 10
    dt: float = 0.03
    weights: tuple[float, ...] = (40.0, 40.0, 10.0, 30.0, 30.0, 200.0, 0.5, 0.5, 0.5, 3.0, 3.0, 3.0)
    force_weight: float = 1e-5
    f_min: float = 5.0
    f_max: float = 250.0
    friction_margin: float = 0.9

    def __post_init__(self):
        if self.horizon < 1 or not self.dt > 0:
            raise ValueError(f"horizon must be >= 1 and dt > 0, got {self.horizon}, {self.dt}")
        if len(self.weights) != STATE_DIM:
            raise ValueError(f"weights must have {STATE_DIM} entries, got {len(self.weights)}")
        if not 0 <= self.f_min < self.f_max:
            raise ValueError(f"need 0 <= f_min < f_max, got {self.f_min}, {self.f_max}")


@dataclasses.dataclass(frozen=True)
class RigidBody:
    """The single rigid body: total mass (kg), inertia about the CoM in the trunk frame [3, 3], the CoM's offset
    from the trunk origin in the trunk frame [3], and the feet's friction coefficient (all from the MJCF)."""

    mass: float
    inertia: np.ndarray
    com_offset: np.ndarray
    friction: float

    @classmethod
    def of(cls, model: mujoco.MjModel) -> RigidBody:
        """The AlienGO's: composite inertia of every body at the home keyframe (trunk upright at the origin)."""
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, model.key(robot.HOME_KEYFRAME).id)
        mujoco.mj_forward(model, data)
        trunk = model.body(robot.TRUNK_BODY).id
        com = data.subtree_com[trunk].copy()
        inertia = np.zeros((3, 3))
        for b in range(1, model.nbody):
            rotation = data.ximat[b].reshape(3, 3)
            d = data.xipos[b] - com
            m = model.body_mass[b]
            inertia += rotation @ np.diag(model.body_inertia[b]) @ rotation.T + m * (d @ d * np.eye(3) - np.outer(d, d))
        foot = model.geom(robot.FOOT_GEOMS[0]).id
        return cls(
            mass=float(model.body_mass[1:].sum()),
            inertia=inertia,
            com_offset=com - data.xpos[trunk],
            friction=float(model.geom_friction[foot, 0]),
        )


def rotation_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def skew(v: np.ndarray) -> np.ndarray:
    """[v]x: skew(v) @ w = v x w."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rpy(quat: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) of a unit quaternion (w, x, y, z), the z-y-x convention."""
    w, x, y, z = quat
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def discrete_dynamics(body: RigidBody, yaw: float, levers: np.ndarray, dt: float):
    """(A [12, 12], B [12, 12], c [12]) of one exact zero-order-hold step with lever arms ``levers`` [4, 3]."""
    rz = rotation_z(yaw)
    a_c = np.zeros((STATE_DIM, STATE_DIM))
    a_c[0:3, 6:9] = rz.T
    a_c[3:6, 9:12] = np.eye(3)
    inverse_inertia = np.linalg.inv(rz @ body.inertia @ rz.T)
    b_c = np.zeros((STATE_DIM, FORCE_DIM))
    for i, r in enumerate(levers):
        b_c[6:9, 3 * i : 3 * i + 3] = inverse_inertia @ skew(r)
        b_c[9:12, 3 * i : 3 * i + 3] = np.eye(3) / body.mass
    a = np.eye(STATE_DIM) + a_c * dt
    b = b_c * dt + a_c @ b_c * (dt * dt / 2)
    c = np.zeros(STATE_DIM)
    c[5] = -GRAVITY * dt * dt / 2
    c[11] = -GRAVITY * dt
    return a, b, c


def condensed(a_s, b_s, c_s):
    """S_x [12 N, 12], S_u [12 N, 12 N], S_c [12 N] of X = [x_1 .. x_N] = S_x x0 + S_u U + S_c."""
    n = len(a_s)
    s_x = np.zeros((n * STATE_DIM, STATE_DIM))
    s_u = np.zeros((n * STATE_DIM, n * FORCE_DIM))
    s_c = np.zeros(n * STATE_DIM)
    phi, offset = np.eye(STATE_DIM), np.zeros(STATE_DIM)
    for k in range(n):
        rows = slice(k * STATE_DIM, (k + 1) * STATE_DIM)
        phi = a_s[k] @ phi
        offset = a_s[k] @ offset + c_s[k]
        s_x[rows] = phi
        s_c[rows] = offset
        if k > 0:
            s_u[rows, : k * FORCE_DIM] = a_s[k] @ s_u[(k - 1) * STATE_DIM : k * STATE_DIM, : k * FORCE_DIM]
        s_u[rows, k * FORCE_DIM : (k + 1) * FORCE_DIM] = b_s[k]
    return s_x, s_u, s_c


def _constraint_matrix(horizon: int, mu: float) -> sparse.csc_matrix:
    """Per foot and step, rows: f_z (bounds), then the pyramid's four faces +-f_x +-f_y - mu f_z <= 0."""
    block = np.array(
        [
            [0.0, 0.0, 1.0],
            [1.0, 1.0, -mu],
            [1.0, -1.0, -mu],
            [-1.0, 1.0, -mu],
            [-1.0, -1.0, -mu],
        ]
    )
    return sparse.block_diag([block] * (horizon * len(robot.LEGS)), format="csc")


ROWS_PER_FOOT = 5


class ForceMPC:
    """The stance-force QP of the module docstring, set up once (OSQP), solved at every update.

    Args:
      body: the rigid body (``RigidBody.of(model)``).
      config: the MPC's settings.
    """

    def __init__(self, body: RigidBody, config: MPCConfig | None = None):
        self.body = body
        self.config = config = MPCConfig() if config is None else config
        self.mu = config.friction_margin * body.friction
        n = config.horizon
        self._q_diag = np.tile(np.asarray(config.weights, float), n)
        self._a = _constraint_matrix(n, self.mu)
        # P's pattern: the whole upper triangle (dense), in CSC order, so that updates never change it
        size = n * FORCE_DIM
        self._p_cols = np.concatenate([np.full(j + 1, j) for j in range(size)])
        self._p_rows = np.concatenate([np.arange(j + 1) for j in range(size)])
        self._p_indptr = np.concatenate([[0], np.cumsum(np.arange(1, size + 1))])
        self._solver: osqp.OSQP | None = None
        self.last_status = ""

    def reset(self) -> None:
        """Forget the previous solutions (OSQP's warm start and step size): the next solve starts afresh, so that
        equal inputs give equal forces whatever was solved before."""
        self._solver = None

    def bounds(self, stance: np.ndarray):
        """(l, u) of the constraint rows for stance flags [N, 4] (1: the foot stands at that step)."""
        c = self.config
        stance = np.asarray(stance, float).reshape(-1)
        low = np.full((stance.size, ROWS_PER_FOOT), -np.inf)
        high = np.zeros((stance.size, ROWS_PER_FOOT))
        low[:, 0] = np.where(stance > 0.5, c.f_min, 0.0)
        high[:, 0] = np.where(stance > 0.5, c.f_max, 0.0)
        return low.reshape(-1), high.reshape(-1)

    def solve(
        self, x0: np.ndarray, x_ref: np.ndarray, levers: np.ndarray, stance: np.ndarray, yaw: float
    ) -> np.ndarray:
        """The optimal forces over the horizon.

        Args:
          x0: the measured state [12] (module docstring's layout).
          x_ref: the reference states [N, 12] of steps 1..N.
          levers: [N, 4, 3] each step's lever arms r_i (foot - CoM).
          stance: [N, 4] which feet stand at each step (the others get zero force).
          yaw: the heading the model is linearized about.

        Returns:
          [N, 4, 3] the forces (world frame, on the feet). Where OSQP fails to solve, the static split of the
          weight over the stance feet of each step (and ``last_status`` says why).
        """
        c = self.config
        n = c.horizon
        steps = [discrete_dynamics(self.body, yaw, levers[k], c.dt) for k in range(n)]
        s_x, s_u, s_c = condensed(*zip(*steps))
        error0 = s_x @ x0 + s_c - np.asarray(x_ref, float).reshape(-1)
        weighted = s_u.T * self._q_diag
        hessian = 2.0 * (weighted @ s_u + c.force_weight * np.eye(n * FORCE_DIM))
        gradient = 2.0 * weighted @ error0
        low, high = self.bounds(stance)
        p_values = hessian[self._p_rows, self._p_cols]
        if self._solver is None:
            self._solver = osqp.OSQP()
            p = sparse.csc_matrix((p_values, self._p_rows, self._p_indptr), shape=hessian.shape)
            self._solver.setup(
                p,
                gradient,
                self._a,
                low,
                high,
                verbose=False,
                eps_abs=1e-4,
                eps_rel=1e-4,
                max_iter=4000,
                polishing=False,
            )
        else:
            self._solver.update(Px=p_values, q=gradient, l=low, u=high)
        result = self._solver.solve(raise_error=False)
        self.last_status = str(result.info.status)
        if result.x is None or not np.all(np.isfinite(result.x)) or "solved" not in self.last_status.lower():
            return self.static_split(stance)
        forces = np.asarray(result.x).reshape(n, len(robot.LEGS), 3)
        # a swing foot's force is zero up to OSQP's tolerance: make it exactly zero
        return np.where(np.asarray(stance, float)[:, :, None] > 0.5, forces, 0.0)

    def static_split(self, stance: np.ndarray) -> np.ndarray:
        """[N, 4, 3] the weight m g shared equally by each step's stance feet (a fallback)."""
        stance = np.asarray(stance, float)
        forces = np.zeros((*stance.shape, 3))
        count = np.maximum(stance.sum(axis=-1, keepdims=True), 1.0)
        forces[..., 2] = stance * self.body.mass * GRAVITY / count
        return forces


__all__ = ["ForceMPC", "MPCConfig", "RigidBody", "condensed", "discrete_dynamics", "rpy", "rotation_z", "skew"]
