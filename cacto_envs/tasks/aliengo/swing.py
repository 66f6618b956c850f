"""Swing-foot curves: from where a foot lifts off to its planned foothold, smooth, with a lift in between.

A swing lasts ``duration`` seconds; s = tau / duration in [0, 1]. With the minimum-jerk blend
b(u) = 10 u^3 - 15 u^4 + 6 u^5 (zero velocity and acceleration at both ends):

    xy(s) = start_xy + b(min(s / xy_fraction, 1)) (end_xy - start_xy)   the foot reaches its foothold's xy at
                                                                         s = xy_fraction and stays above it
    z(s)  = start_z + b(s) (end_z - start_z) + height 64 s^3 (1 - s)^3   the lift: apex ``height`` at s = 1/2,
                                                                         zero slope at lift-off and touch-down

so the foot comes down vertically onto the foothold: it touches down where it was sent even if it lands a little
early or late. Plain NumPy; ``position_velocity`` gives the curve and its time derivative.
"""

from __future__ import annotations

import dataclasses

import numpy as np


def min_jerk(u):
    """b(u) and db/du of the minimum-jerk blend, u clipped to [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2), 30 * u**2 * (1 - u) ** 2


@dataclasses.dataclass(frozen=True)
class SwingCurve:
    """One foot's swing (module docstring).

    Attributes:
      start: [3] the foot centre at lift-off (world).
      end: [3] the planned touch-down point (world).
      duration: the swing's length (s), > 0.
      height: the lift's apex above the straight line (m).
      xy_fraction: the share of the swing after which the foot is above its foothold, in (0, 1].
    """

    start: np.ndarray
    end: np.ndarray
    duration: float
    height: float = 0.08
    xy_fraction: float = 0.8

    def __post_init__(self):
        if not self.duration > 0:
            raise ValueError(f"duration must be positive, got {self.duration}")
        if not 0 < self.xy_fraction <= 1:
            raise ValueError(f"xy_fraction must be in (0, 1], got {self.xy_fraction}")

    def position_velocity(self, tau: float) -> tuple[np.ndarray, np.ndarray]:
        """The foot's target position [3] and velocity [3] at tau seconds after lift-off (held past the end)."""
        start, end = np.asarray(self.start, float), np.asarray(self.end, float)
        s = float(np.clip(tau / self.duration, 0.0, 1.0))
        b_xy, db_xy = min_jerk(s / self.xy_fraction)
        db_xy = db_xy / self.xy_fraction if s < self.xy_fraction else 0.0
        b_z, db_z = min_jerk(s)
        lift = 64.0 * s**3 * (1 - s) ** 3
        dlift = 64.0 * (3 * s**2 * (1 - s) ** 3 - 3 * s**3 * (1 - s) ** 2)
        position = np.empty(3)
        velocity = np.empty(3)
        position[:2] = start[:2] + b_xy * (end[:2] - start[:2])
        velocity[:2] = db_xy * (end[:2] - start[:2]) / self.duration
        position[2] = start[2] + b_z * (end[2] - start[2]) + self.height * lift
        velocity[2] = (db_z * (end[2] - start[2]) + self.height * dlift) / self.duration
        if tau >= self.duration:
            velocity[:] = 0.0
        return position, velocity


__all__ = ["SwingCurve", "min_jerk"]
