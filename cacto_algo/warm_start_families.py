"""The warm-start families of the reference-optimum search (``cacto_algo.reference``), as Gymnasium actions.

Every family is a set of action sequences in [-1, 1]^m (m = ``task.control_dim``), held or switched over the
episode, that the search maps to physical controls (``cacto_envs.functional.action_to_control``) and solves iLQR
from. The point masses and the car (m = 2):

  constant        one action held for the whole episode: 16 directions x 2 magnitudes (1, 0.5), i.e. around
                  either side of the obstacles, into the gap, away from the goal, ... (:func:`constant_actions`);
  two-phase       one action for a fraction of the episode, then another: point masses go up or down first
                  (to clear the C-shaped group), then towards the goal side; the car turns while speeding up,
                  then holds its heading (:func:`two_phase_actions`);
  heading         (the car only) per start heading: turn in place to one of 8 compass headings, then speed
                  up and cruise; or up/down first, then turn towards the goal side (:func:`car_heading_actions`);
  random smooth   a few random smooth sequences per point (3 cosine modes per axis, seeded)
                  (:func:`random_smooth_actions`).

The manipulator (a task id starting with ``MANIPULATOR_PREFIX``; m = 3 joint torques, the end-effector must swing
from the Hard Region around the three ellipses to the goal (-20, 0), behind the base at (-7, 0)). The goal lies
half a turn of the shoulder away, and the arm's inertia about the base (up to ~490 kg m^2 stretched) against
200 N m allows little more than that half turn in the 5 s episode, so the useful warm starts are the ones that
commit early to one way round (counter-clockwise: the end-effector passes above the obstacles; clockwise: below)
and spend the torque budget on it:

  constant        one torque direction held: the 26 directions of {-1, 0, 1}^3 (normalised) x magnitudes 1 and
                  0.5, 52 sequences -- every sign pattern of shoulder, elbow and wrist, e.g. swing the shoulder
                  while curling (smaller inertia) or stretching (a wider path around the ellipses);
  two-phase       accelerate then brake: a torque for 25%, 40% or 50% of the episode, then its opposite for as
                  long, then zero: shoulder alone, shoulder with both bends curling or stretching (half torque),
                  either sign, 18 sequences -- a held torque keeps accelerating; this one arrives at rest;
  via point       (per start) an end-effector path around the obstacle group, tracked in closed loop: from the
                  start radially out to a radius r_out (18 or 24 m, or none: the start's own radius), round the
                  base at that radius to half way (above the obstacles counter-clockwise, below clockwise), then
                  in to the goal, on two schedules; each path point mapped to joint targets by
                  ``manipulator_ik`` (q1 unwrapped along the path), tracked by a computed-torque PD law
                  (:func:`pd_tracking_controls`) in a rollout of the task's own dynamics, the torques (clipped to
                  the bounds) kept as an open-loop warm start (:func:`manipulator_via_actions`), 12 sequences.
                  The torque bound makes the tracking lag on the fast schedule; it is a warm start, not a plan:
                  what matters is that it commits to one way round, out of the obstacles, with the torque profile
                  of a swing that arrives;
  random smooth   as for the others, with 3 axes (:func:`random_smooth_actions`, ``dim=3``).
A task with other controls gets the constant (:func:`constant_actions` of its dimension) and random smooth
families.

:func:`family_actions` gathers them per grid point. Shapes: T is the horizon, F the number of sequences of a
family, K the number of grid points, m the actions' dimension.
"""

from __future__ import annotations

import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np

from cacto_envs import functional
from cacto_envs.task import Params, Task

CAR_PREFIX = "CactoDubinsCar"  #: task ids starting with it get the car's families (turns, jerks, headings)
#: task ids starting with it get the manipulator's families (3-D torques, via points by ``manipulator_ik``)
MANIPULATOR_PREFIX = "CactoManipulator"


def _hold(action, horizon: int) -> np.ndarray:
    """One action [m] held for ``horizon`` steps: [T, m] float32."""
    action = np.asarray(action, np.float32)
    return np.broadcast_to(action, (horizon, action.shape[-1])).copy()


def _switch(a1, a2, at: int, horizon: int) -> np.ndarray:
    seq = _hold(a2, horizon)
    seq[:at] = a1
    return seq


def unit_directions(dim: int = 2, n_directions: int | None = None) -> np.ndarray:
    """The held constants' unit directions in action space.

    Args:
      dim: m, the actions' dimension.
      n_directions: dim 2 only: that many directions evenly spaced counter-clockwise from +x (default 16); for
        dim 1 and dim >= 3 the directions are fixed (None, or their count 3^m - 1).

    Returns:
      [D, m] float64. dim 2: (cos a_j, sin a_j), a_j = 2 pi j / D. dim 1 and dim >= 3: the 3^m - 1 nonzero
      points of {-1, 0, 1}^m divided by their norms, in ``itertools.product`` order (the last coordinate fastest;
      dim 1: -1, +1).

    Raises:
      ValueError: dim < 1, or ``n_directions`` given for dim != 2 other than 3^m - 1.
    """
    if dim < 1:
        raise ValueError(f"held constant directions need dim >= 1, got {dim}")
    if dim == 2:
        n = 16 if n_directions is None else n_directions
        angles = 2 * np.pi * np.arange(n) / n
        return np.stack([np.cos(angles), np.sin(angles)], axis=1)
    if n_directions not in (None, 3**dim - 1):
        raise ValueError(f"{dim}-D held constants have the {3**dim - 1} directions of {{-1, 0, 1}}^{dim}")
    cube = np.asarray([v for v in itertools.product((-1.0, 0.0, 1.0), repeat=dim) if any(v)])
    return cube / np.linalg.norm(cube, axis=1, keepdims=True)


def constant_actions(horizon: int, n_directions: int | None = None, magnitudes=(1.0, 0.5), dim: int = 2) -> np.ndarray:
    """Constant actions held for the whole episode.

    Args:
      horizon: T, the episode's steps.
      n_directions: dim 2: unit directions, evenly spaced counter-clockwise from +x (default 16); dim >= 3: the
        3^m - 1 directions of :func:`unit_directions` (None).
      magnitudes: each direction is scaled by each of these (the outer loop).
      dim: m, the actions' dimension (``task.control_dim``).

    Returns:
      [F, T, m] float32 with F = len(magnitudes) * D; sequence ``i * D + j`` holds ``magnitudes[i] * d_j``, the
      directions d_j of :func:`unit_directions` (dim 2: ``(cos a_j, sin a_j)``, a_j = 2 pi j / D).
    """
    dirs = unit_directions(dim, n_directions)
    return np.stack([_hold(m * d, horizon) for m in magnitudes for d in dirs])


def two_phase_actions(task: Task, horizon: int) -> np.ndarray:
    """Two-phase pushes: one action for a fraction of the episode, then another.

    Point masses: (0, s) first (s = +-1: up or down, to clear the obstacle group), then (-1, 0) or
    (-0.71, -0.71 s) (towards the goal at (-7, 0), or down/up back to its axis), switching at 20%, 35% or 50% of
    the episode: 12 sequences. The car (a task id starting with ``CAR_PREFIX``): turn (omega = +-1 or +-0.5) while
    speeding up (jerk +0.5), then hold the heading (omega 0) with jerk 0 or -0.5, switching at 10%, 20% or 30%:
    24 sequences. The manipulator (``MANIPULATOR_PREFIX``): accelerate then brake, a torque a for n steps, then
    -a for n steps, then zero (n = 25%, 40% or 50% of the episode), with a = s (1, 0, 0), s (1, 0.5, 0.5) or
    s (1, -0.5, -0.5), s = +-1 (the shoulder alone, with both bends curling, or stretching): 18 sequences.

    Args:
      task: the task (only its id is read: car, manipulator or point mass).
      horizon: T.

    Returns:
      [F, T, m] float32 (m = 2; 3 for the manipulator).
    """
    seqs = []
    if task.id.startswith(MANIPULATOR_PREFIX):
        for s in (1.0, -1.0):
            for bend in (0.0, 0.5, -0.5):
                a = s * np.asarray([1.0, bend, bend], np.float32)
                for frac in (0.25, 0.4, 0.5):
                    n = int(frac * horizon)
                    seq = np.zeros((horizon, 3), np.float32)
                    seq[:n], seq[n : 2 * n] = a, -a
                    seqs.append(seq)
    elif task.id.startswith(CAR_PREFIX):
        for omega in (1.0, -1.0, 0.5, -0.5):
            for frac in (0.1, 0.2, 0.3):
                for jerk in (0.0, -0.5):
                    seqs.append(_switch((omega, 0.5), (0.0, jerk), int(frac * horizon), horizon))
    else:
        for s in (1.0, -1.0):
            for frac in (0.2, 0.35, 0.5):
                for a2 in ((-1.0, 0.0), (-0.7071, -0.7071 * s)):
                    seqs.append(_switch((0.0, s), a2, int(frac * horizon), horizon))
    return np.stack(seqs)


def random_smooth_actions(
    rng: np.random.Generator, n_points: int, n_seq: int, horizon: int, dim: int = 2
) -> np.ndarray:
    """Random smooth sequences: a few cosine modes per action axis, clipped to [-1, 1].

    Per point, sequence and axis, a(t) = clip(c_0 + sum_{j=1..3} c_j cos(pi j t / T + phi_j), -1, 1) with
    c ~ N(0, 0.6^2) and phi ~ U[0, 2 pi), t = 0..T-1.

    Args:
      rng: the generator (drawn from: the coefficients [K, F, m, 4], then the phases [K, F, m, 3]).
      n_points: K.
      n_seq: F, the sequences per point.
      horizon: T.
      dim: m, the action axes.

    Returns:
      [K, F, T, m] float32.
    """
    t = np.arange(horizon) / horizon
    c = rng.normal(0.0, 0.6, size=(n_points, n_seq, dim, 4))
    phi = rng.uniform(0.0, 2 * np.pi, size=(n_points, n_seq, dim, 3))
    modes = np.cos(np.pi * np.arange(1, 4)[:, None] * t[None, :] + phi[..., None])  # [K, F, m, 3, T]
    a = c[..., :1] + np.sum(c[..., 1:, None] * modes, axis=-2)  # [K, F, m, T]
    return np.clip(np.moveaxis(a, -2, -1), -1.0, 1.0).astype(np.float32)


def _turn(delta: float, rate: float) -> np.ndarray:
    """The omega actions (+-1 full rate, a fraction on the last step) that turn the heading by delta (rad),
    at ``rate`` rad per step of a full action."""
    n_full, rest = divmod(abs(delta), rate)
    return np.sign(delta) * np.concatenate([np.ones(int(n_full)), [rest / rate] if rest > 1e-9 else []])


def car_heading_actions(task: Task, params: Params, x0s: np.ndarray) -> np.ndarray:
    """The car's warm starts that use each start's heading theta_0 (the car turns in place at zero speed).

    Per start and n in {30, 50}: turn at full rate to a compass heading psi (8 directions), then jerk +1 for n
    steps and -1 for n steps (speed n^2 dt^2, acceleration back to 0); and two-phase ones: the same to
    psi = +-90 deg, then at step 80 or 110 a full-rate turn to 180 deg (towards the goal side). 24 sequences.

    Args:
      task: the Dubins car (its horizon and dt are read).
      params: its params (``u_max[0]``, the full turn rate, is read).
      x0s: start states [K, n]; column 2 is the heading.

    Returns:
      [K, F, T, 2] float32: action 0 is the turn rate (omega), action 1 the jerk.
    """
    t = task.horizon
    rate = float(params.u_max[0]) * task.dt  # rad per step at omega action 1
    wrap = lambda a: (a + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
    out = []
    for theta0 in np.asarray(x0s)[:, 2]:
        seqs = []

        def drive(psi: float, n: int, switch: int | None = None, theta0=theta0) -> np.ndarray:
            a = np.zeros((t, 2), np.float32)
            turn = _turn(wrap(psi - theta0), rate)
            a[: turn.size, 0] = turn
            a[turn.size : turn.size + n, 1] = 1.0
            a[turn.size + n : turn.size + 2 * n, 1] = -1.0
            if switch is not None:
                second = _turn(wrap(np.pi - psi), rate)
                a[switch : switch + second.size, 0] = second
            return a

        for n in (30, 50):
            seqs += [drive(psi, n) for psi in 2 * np.pi * np.arange(8) / 8]
            seqs += [drive(psi, n, sw) for psi in (np.pi / 2, -np.pi / 2) for sw in (80, 110)]
        out.append(np.stack(seqs))
    return np.stack(out)


#: the via-point family's paths: the radii r_out (m from the base; None: the start's own radius) and the schedules
#: (the time fractions at which the path is out at r_out, half way round, at the goal)
VIA_RADII = (None, 18.0, 24.0)
VIA_SCHEDULES = ((0.1, 0.4, 0.7), (0.2, 0.55, 0.9))
#: the computed-torque PD law of the via-point family: natural frequency (rad/s) and damping ratio per joint
PD_OMEGA, PD_ZETA = 3.0, 1.0


def _smoothstep(tau: np.ndarray) -> np.ndarray:
    tau = np.clip(tau, 0.0, 1.0)
    return tau * tau * (3.0 - 2.0 * tau)


def via_point_paths(task: Task, params: Params, x0s) -> np.ndarray:
    """The via-point family's end-effector paths, one point per step boundary.

    Per start, with (theta_0, r_0) the polar coordinates of its end-effector about the arm's base and (theta_g, r_g)
    the goal's (theta_g = theta_0 + the counter-clockwise or clockwise angle to it, so +-pi-ish for the goal
    behind the base), four way points (time fraction, angle, radius):
      (0, theta_0, r_0) -> (f1, theta_0, r_out) -> (f2, (theta_0 + theta_g) / 2, r_out) -> (f3, theta_g, r_g),
    held after f3; angle and radius go from one to the next along a smoothstep in time (zero velocity at each
    way point). r_out in ``VIA_RADII`` (None: r_0, no radial move), (f1, f2, f3) in ``VIA_SCHEDULES``, both ways
    round: the order of the sequences is direction (counter-clockwise, i.e. above the obstacles, first), radius,
    schedule.

    Args:
      task: the manipulator (its horizon is read).
      params: its params (``arm.base``, ``cost.goal``).
      x0s: start states [K, n].

    Returns:
      [K, F, T + 1, 2] float64 end-effector points, F = 2 * len(VIA_RADII) * len(VIA_SCHEDULES).
    """
    t = task.horizon
    base = np.asarray(params.arm.base, float)
    goal = np.asarray(params.cost.goal, float) - base
    p0 = np.asarray(jax.vmap(lambda x: task.position(x, params))(jnp.asarray(x0s)), float) - base  # [K, 2]
    theta0, r0 = np.arctan2(p0[:, 1], p0[:, 0]), np.linalg.norm(p0, axis=1)
    theta_g, r_g = float(np.arctan2(goal[1], goal[0])), float(np.linalg.norm(goal))
    time = np.arange(t + 1) / t
    paths = []
    for direction in (1.0, -1.0):
        delta = np.mod(direction * (theta_g - theta0), 2 * np.pi) * direction  # [K], the way round
        for r_out in VIA_RADII:
            r1 = r0 if r_out is None else np.full_like(r0, r_out)
            for f1, f2, f3 in VIA_SCHEDULES:
                s1 = _smoothstep(time / f1)[None]
                s2 = _smoothstep((time - f1) / (f2 - f1))[None]
                s3 = _smoothstep((time - f2) / (f3 - f2))[None]
                angle = theta0[:, None] + (0.5 * s2 + 0.5 * s3) * delta[:, None]
                radius = r0[:, None] + s1 * (r1 - r0)[:, None] + s3 * (r_g - r1)[:, None]
                paths.append(np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=-1) + base)
    return np.stack(paths, axis=1)


def joint_targets(task: Task, params: Params, paths: np.ndarray, x0s) -> np.ndarray:
    """End-effector paths [K, F, S, 2] as joint targets [K, F, S, 3] by ``manipulator_ik`` (its equal-bend branch),
    q1 unwrapped along each path and shifted by a multiple of 2 pi to start within pi of the start's own q1."""
    from cacto_envs.tasks.manipulator import manipulator_ik

    shape = paths.shape[:-1]
    q = np.asarray(manipulator_ik(task, params, jnp.asarray(paths.reshape(-1, 2), jnp.float32)), float)
    q = q.reshape(*shape, 3)
    q[..., 0] = np.unwrap(q[..., 0], axis=-1)
    q1_start = np.asarray(x0s, float)[:, None, 0]  # [K, 1]
    q[..., 0] += 2 * np.pi * np.round((q1_start - q[..., 0, 0]) / (2 * np.pi))[..., None]
    return q


@functools.partial(jax.jit, static_argnums=0)
def _pd_rollout(task, params, x0s, q_ref, gains):
    from cacto_envs.tasks import planar_arm

    omega, zeta = gains[0], gains[1]
    dt = task.dt
    qd_ref = jnp.diff(q_ref, axis=1) / dt  # [B, T, 3], the velocity over each step
    qd_ref = jnp.concatenate([qd_ref, jnp.zeros_like(qd_ref[:, :1])], axis=1)  # [B, T + 1, 3]: at rest at the end
    qdd_ref = jnp.diff(qd_ref, axis=1) / dt  # [B, T, 3]
    low, high = task.control_bounds(params)

    def law(x, qr, qdr, qddr):
        q, qd = x[:3], x[3:6]
        acc = qddr + 2.0 * zeta * omega * (qdr - qd) + omega**2 * (qr - q)
        tau = planar_arm.mass_matrix(params.arm, q) @ acc + planar_arm.bias_torques(params.arm, q, qd)
        return jnp.clip(tau, low, high)

    def body(xs, refs):
        qr, qdr, qddr = refs
        us = jax.vmap(law)(xs, qr, qdr, qddr)
        return jax.vmap(task.dynamics, in_axes=(0, 0, None))(xs, us, params), (xs, us)

    refs = (jnp.swapaxes(q_ref[:, :-1], 0, 1), jnp.swapaxes(qd_ref[:, :-1], 0, 1), jnp.swapaxes(qdd_ref, 0, 1))
    x_end, (xs, us) = jax.lax.scan(body, x0s, refs)
    xs = jnp.concatenate([jnp.swapaxes(xs, 0, 1), x_end[:, None]], axis=1)
    return jnp.swapaxes(us, 0, 1), xs


def pd_tracking_controls(
    task: Task, params: Params, x0s, q_ref, omega: float = PD_OMEGA, zeta: float = PD_ZETA
) -> tuple[np.ndarray, np.ndarray]:
    """Joint targets tracked by a computed-torque PD law in a closed-loop rollout of the arm's own dynamics.

    u_k = clip(M(q_k) (qdd_ref,k + 2 zeta omega (qd_ref,k - qd_k) + omega^2 (q_ref,k - q_k)) + C(q_k, qd_k) qd_k,
    low, high), x_{k+1} = task.dynamics(x_k, u_k), with qd_ref and qdd_ref the finite differences of q_ref (at rest
    after the last target). Unclipped, each joint's error obeys e'' + 2 zeta omega e' + omega^2 e = 0 (up to the
    Euler step); the torque bound makes it lag behind a reference faster than the arm can follow.

    Args:
      task: a planar-arm task (the manipulator: state q [3], qd [3], t; ``params.arm``).
      params: its params.
      x0s: start states [B, n].
      q_ref: joint targets [B, T + 1, 3] (entry 0 is the start's own; the law uses entries 0..T-1 and the
        differences up to T).
      omega, zeta: the law's natural frequency (rad/s) and damping ratio.

    Returns:
      (physical controls [B, T, 3] within the bounds, states [B, T + 1, n]), numpy float32.
    """
    x0s = jnp.asarray(x0s, jnp.float32)
    q_ref = jnp.asarray(q_ref, jnp.float32)
    if q_ref.shape != (x0s.shape[0], task.horizon + 1, 3):
        raise ValueError(f"q_ref must have shape {[x0s.shape[0], task.horizon + 1, 3]}, got {list(q_ref.shape)}")
    gains = jnp.asarray([omega, zeta], jnp.float32)
    us, xs = _pd_rollout(task, params, x0s, q_ref, gains)
    return np.asarray(us), np.asarray(xs)


def manipulator_via_actions(task: Task, params: Params, x0s) -> np.ndarray:
    """The manipulator's via-point warm starts (see the module docstring): :func:`via_point_paths` mapped to joint
    targets (:func:`joint_targets`), tracked by :func:`pd_tracking_controls`, as Gymnasium actions.

    Args:
      task: the manipulator.
      params: its params.
      x0s: start states [K, n].

    Returns:
      [K, F, T, 3] float32 in [-1, 1], F = 2 * len(VIA_RADII) * len(VIA_SCHEDULES) (12).
    """
    x0s = np.asarray(x0s, np.float32)
    k, t = x0s.shape[0], task.horizon
    q_ref = joint_targets(task, params, via_point_paths(task, params, x0s), x0s)  # [K, F, T + 1, 3]
    f = q_ref.shape[1]
    us, _ = pd_tracking_controls(task, params, np.repeat(x0s, f, axis=0), q_ref.reshape(k * f, t + 1, 3))
    to_action = jax.vmap(lambda u: functional.control_to_action(task, params, u))
    actions = np.clip(np.asarray(to_action(jnp.asarray(us.reshape(-1, 3)))), -1.0, 1.0)
    return actions.reshape(k, f, t, 3).astype(np.float32)


def shared_actions(task: Task) -> np.ndarray:
    """The point-independent families of ``task`` pooled, the warm starts that need no start state: "constant"
    (every task) and "two-phase" (2-D actions and the manipulator), in :func:`family_actions`' order.

    Returns:
      [F, T, m] float32 Gymnasium actions (the manipulator: 52 + 18 = 70 sequences; the point masses and the car:
      32 + 12 or 32 + 24; any other task: its 2 (3^m - 1) held constants, 4 for m = 1).
    """
    t, m = task.horizon, task.control_dim
    families = [constant_actions(t, dim=m)]
    if m == 2 or task.id.startswith(MANIPULATOR_PREFIX):
        families.append(two_phase_actions(task, t))
    return np.concatenate(families).astype(np.float32)


def family_actions(task: Task, params: Params, grid, rng: np.random.Generator, n_random: int) -> dict[str, np.ndarray]:
    """Every searched family's warm starts per grid point (the reference rows are solved apart).

    Args:
      task: a navigation task.
      params: its params.
      grid: the evaluation grid (``cacto_algo.evaluate.EvalGrid``: ``points`` [K, 2], ``x0s`` [K, n]).
      rng: the generator of the random smooth family.
      n_random: the random smooth sequences per point.

    Returns:
      name -> actions [K, F, T, m], in this order: "constant", "two-phase" (2-D actions and the manipulator),
      "heading" (the car only), "via point" (the manipulator only), "random smooth". The point-independent
      families are read-only broadcasts over K.
    """
    k, t, m = grid.points.shape[0], task.horizon, task.control_dim
    per_point = lambda a: np.broadcast_to(a[None], (k, *a.shape))  # noqa: E731
    manipulator = task.id.startswith(MANIPULATOR_PREFIX)
    families = {"constant": per_point(constant_actions(t, dim=m))}
    if m == 2 or manipulator:
        families["two-phase"] = per_point(two_phase_actions(task, t))
    if task.id.startswith(CAR_PREFIX):
        families["heading"] = car_heading_actions(task, params, grid.x0s)
    if manipulator:
        families["via point"] = manipulator_via_actions(task, params, grid.x0s)
    families["random smooth"] = random_smooth_actions(rng, k, n_random, t, dim=m)
    return families
