"""The AlienGO trot as a linear inverted pendulum (LIPM): stance feet, centre of pressure, the exact phase map.

The high-level model of CACTO-BIC section V-D (reference/aliengo.md, "The high-level model"). The robot is a point
CoM at constant height h over flat ground; in each contact phase one diagonal pair of feet stands, and the centre
of pressure (CoP) p is a fixed point on the segment between them. With omega = sqrt(g / h), the CoM obeys
c'' = omega^2 (c - p), whose exact solution over a phase of duration dt is (ch = cosh(omega dt), sh = sinh(omega dt))

    c(dt)  = ch c + sh c' / omega + (1 - ch) p
    c'(dt) = omega sh (c - p) + ch c'

Notation: c, c' the CoM position and velocity [2] (world x forward, y left); offsets are stance-foot positions
relative to their shoulders, SUBTRACTED: foot = c + shoulder - offset (the authors' convention); k the phase index.
Even k: the front-left and rear-right feet stand (FL + RR); odd k: front-right and rear-left (FR + RL). No yaw:
the trunk stays aligned with the world axes.

Pure, unbatched, jittable functions; the task (planner.py) is their only user besides the tests and drawings.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

#: Shoulder (hip) positions relative to the CoM: x = +-0.2407 (front / rear), y = +-0.051 (left / right).
SHOULDER_X = 0.2407
SHOULDER_Y = 0.051
#: The body's collision check points: the 4 corners of the trunk rectangle, (+-0.31, +-0.15) from the CoM.
BODY_HALF_LENGTH = 0.31
BODY_HALF_WIDTH = 0.15
BODY_CORNERS = (
    (BODY_HALF_LENGTH, BODY_HALF_WIDTH),
    (BODY_HALF_LENGTH, -BODY_HALF_WIDTH),
    (-BODY_HALF_LENGTH, BODY_HALF_WIDTH),
    (-BODY_HALF_LENGTH, -BODY_HALF_WIDTH),
)


def omega(gravity, com_height) -> jax.Array:
    """The LIPM's natural frequency sqrt(g / h) [1/s] (4.429 for g = 9.81, h = 0.5)."""
    return jnp.sqrt(gravity / com_height)


def pair_sign(k) -> jax.Array:
    """+1 in even phases (FL + RR stand), -1 in odd ones (FR + RL), as cos(pi k).

    Written as a cosine rather than a parity test so that it is smooth in k (its derivative vanishes at the
    integers) and every view of the task (CasADi included) computes it the same way.
    """
    return jnp.cos(jnp.pi * k)


def stance_feet(com, front_offset, rear_offset, k) -> tuple[jax.Array, jax.Array]:
    """World positions [2] of the front and rear stance feet of phase k: foot = c + shoulder - offset."""
    sigma = pair_sign(k)
    front_shoulder = jnp.stack([SHOULDER_X, SHOULDER_Y * sigma])
    rear_shoulder = jnp.stack([-SHOULDER_X, -SHOULDER_Y * sigma])
    return com + front_shoulder - front_offset, com + rear_shoulder - rear_offset


def center_of_pressure(front_foot, rear_foot, alpha) -> jax.Array:
    """p = front + alpha (rear - front): alpha = 0 puts the CoP on the front foot, 1 on the rear one."""
    return front_foot + alpha * (rear_foot - front_foot)


def phase_map(com, com_velocity, cop, duration, w) -> tuple[jax.Array, jax.Array]:
    """The exact LIPM flow over one phase of ``duration`` seconds with a constant CoP: (c', c'') at its end."""
    ch, sh = jnp.cosh(w * duration), jnp.sinh(w * duration)
    new_com = ch * com + sh * com_velocity / w + (1.0 - ch) * cop
    new_velocity = w * sh * (com - cop) + ch * com_velocity
    return new_com, new_velocity


def com_acceleration(com, cop, w) -> jax.Array:
    """c'' = omega^2 (c - p), the LIPM's acceleration (the cost penalizes its square)."""
    return w**2 * (com - cop)
