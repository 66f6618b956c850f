"""The warm-start families of the reference-optimum search (``cacto_algo.reference``), as Gymnasium actions.

Every family is a set of action sequences in [-1, 1]^2, held or switched over the episode, that the search maps
to physical controls (``cacto_envs.functional.action_to_control``) and solves iLQR from:

  constant        one action held for the whole episode: 16 directions x 2 magnitudes (1, 0.5), i.e. around
                  either side of the obstacles, into the gap, away from the goal, ... (:func:`constant_actions`);
  two-phase       one action for a fraction of the episode, then another: point masses go up or down first
                  (to clear the C-shaped group), then towards the goal side; the car turns while speeding up,
                  then holds its heading (:func:`two_phase_actions`);
  heading         (the car only) per start heading: turn in place to one of 8 compass headings, then speed
                  up and cruise; or up/down first, then turn towards the goal side (:func:`car_heading_actions`);
  random smooth   a few random smooth sequences per point (3 cosine modes per axis, seeded)
                  (:func:`random_smooth_actions`).

:func:`family_actions` gathers them per grid point. Shapes: T is the horizon, F the number of sequences of a
family, K the number of grid points.
"""

from __future__ import annotations

import numpy as np

from cacto_envs.task import Params, Task

CAR_PREFIX = "CactoDubinsCar"  #: task ids starting with it get the car's families (turns, jerks, headings)


def _hold(action, horizon: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(action, np.float32), (horizon, 2)).copy()


def _switch(a1, a2, at: int, horizon: int) -> np.ndarray:
    seq = _hold(a2, horizon)
    seq[:at] = a1
    return seq


def constant_actions(horizon: int, n_directions: int = 16, magnitudes=(1.0, 0.5)) -> np.ndarray:
    """Constant actions held for the whole episode.

    Args:
      horizon: T, the episode's steps.
      n_directions: unit directions, evenly spaced counter-clockwise from +x.
      magnitudes: each direction is scaled by each of these (the outer loop).

    Returns:
      [F, T, 2] float32 with F = len(magnitudes) * n_directions; sequence ``i * n_directions + j`` holds
      ``magnitudes[i] * (cos a_j, sin a_j)``, a_j = 2 pi j / n_directions.
    """
    angles = 2 * np.pi * np.arange(n_directions) / n_directions
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return np.stack([_hold(m * d, horizon) for m in magnitudes for d in dirs])


def two_phase_actions(task: Task, horizon: int) -> np.ndarray:
    """Two-phase pushes: one action for a fraction of the episode, then another.

    Point masses: (0, s) first (s = +-1: up or down, to clear the obstacle group), then (-1, 0) or
    (-0.71, -0.71 s) (towards the goal at (-7, 0), or down/up back to its axis), switching at 20%, 35% or 50% of
    the episode: 12 sequences. The car (a task id starting with ``CAR_PREFIX``): turn (omega = +-1 or +-0.5) while
    speeding up (jerk +0.5), then hold the heading (omega 0) with jerk 0 or -0.5, switching at 10%, 20% or 30%:
    24 sequences.

    Args:
      task: the task (only its id is read: car or point mass).
      horizon: T.

    Returns:
      [F, T, 2] float32.
    """
    seqs = []
    if task.id.startswith(CAR_PREFIX):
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


def random_smooth_actions(rng: np.random.Generator, n_points: int, n_seq: int, horizon: int) -> np.ndarray:
    """Random smooth sequences: a few cosine modes per action axis, clipped to [-1, 1].

    Per point, sequence and axis, a(t) = clip(c_0 + sum_{j=1..3} c_j cos(pi j t / T + phi_j), -1, 1) with
    c ~ N(0, 0.6^2) and phi ~ U[0, 2 pi), t = 0..T-1.

    Args:
      rng: the generator (drawn from: the coefficients [K, F, 2, 4], then the phases [K, F, 2, 3]).
      n_points: K.
      n_seq: F, the sequences per point.
      horizon: T.

    Returns:
      [K, F, T, 2] float32.
    """
    t = np.arange(horizon) / horizon
    c = rng.normal(0.0, 0.6, size=(n_points, n_seq, 2, 4))
    phi = rng.uniform(0.0, 2 * np.pi, size=(n_points, n_seq, 2, 3))
    modes = np.cos(np.pi * np.arange(1, 4)[:, None] * t[None, :] + phi[..., None])  # [K, F, 2, 3, T]
    a = c[..., :1] + np.sum(c[..., 1:, None] * modes, axis=-2)  # [K, F, 2, T]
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


def family_actions(task: Task, params: Params, grid, rng: np.random.Generator, n_random: int) -> dict[str, np.ndarray]:
    """Every searched family's warm starts per grid point (the reference rows are solved apart).

    Args:
      task: a navigation task with 2 actions.
      params: its params.
      grid: the evaluation grid (``cacto_algo.evaluate.EvalGrid``: ``points`` [K, 2], ``x0s`` [K, n]).
      rng: the generator of the random smooth family.
      n_random: the random smooth sequences per point.

    Returns:
      name -> actions [K, F, T, 2], in this order: "constant", "two-phase", "heading" (the car only), "random
      smooth". The point-independent families are read-only broadcasts over K.
    """
    k, t = grid.points.shape[0], task.horizon
    per_point = lambda a: np.broadcast_to(a[None], (k, *a.shape))  # noqa: E731
    families = {
        "constant": per_point(constant_actions(t)),
        "two-phase": per_point(two_phase_actions(task, t)),
    }
    if task.id.startswith(CAR_PREFIX):
        families["heading"] = car_heading_actions(task, params, grid.x0s)
    families["random smooth"] = random_smooth_actions(rng, k, n_random, t)
    return families
