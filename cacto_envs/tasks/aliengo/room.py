"""The planner's room: four walls, a square-ish obstacle, the trunk's corners against them.

A room is the rectangle [x-, x+] x [y-, y+] around the target (the origin lies inside it). Its walls are slabs of
thickness 2 * WALL_HALF_THICKNESS centred on the lines x = x+, y = y+, x = x-, y = y-; the obstacle is a rounded
square of "radius" OBSTACLE_RADIUS. Both are super-ellipses (reference/aliengo.md):

    obstacle shape   q_o(z) = 1 - (dx / r)^P - (dy / r)^P                       (dx, dy) = z - o, r = 0.5
    wall shape       q_w(z) = 1 - (dn / 0.25)^P - (dt / L)^P                   dn across the wall, dt along it
                                                                                from the room's mid-line, L half
                                                                                the room's side along the wall

z is inside a shape when q > 0. The cost uses P = 4 (through softplus_50(q)); the feasibility check uses P = 2
(the authors' code does the same: a slightly larger, rounder keep-out region for start states).

Walls are stored as walls = (x+, y+, x-, y-) [4].
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cacto_envs import costs
from cacto_envs.tasks.aliengo import lipm

OBSTACLE_RADIUS = 0.5
WALL_HALF_THICKNESS = 0.25
COST_SHARPNESS = 50.0  # softplus_50 of the shapes


_CORNERS = jnp.asarray(lipm.BODY_CORNERS)  # [4, 2]


def corners(com) -> jax.Array:
    """The 4 trunk corners [4, 2] in the world (no yaw)."""
    return com + _CORNERS.astype(jnp.result_type(com, float))


def obstacle_shape(z, obstacle, power: int) -> jax.Array:
    """q_o(z) = 1 - (dx / r)^P - (dy / r)^P for points z [..., 2]; z is inside the obstacle when q_o > 0."""
    d = (z - obstacle) / OBSTACLE_RADIUS
    return 1.0 - d[..., 0] ** power - d[..., 1] ** power


def wall_shapes(z, walls, power: int) -> jax.Array:
    """q_w(z) [..., 4] of the four walls (x+, y+, x-, y-) for points z [..., 2]; z is inside a wall's slab when
    its q_w > 0."""
    x_plus, y_plus, x_minus, y_minus = walls[0], walls[1], walls[2], walls[3]
    mid_x, mid_y = 0.5 * (x_plus + x_minus), 0.5 * (y_plus + y_minus)
    half_x, half_y = 0.5 * (x_plus - x_minus), 0.5 * (y_plus - y_minus)
    t = WALL_HALF_THICKNESS
    zx, zy = z[..., 0], z[..., 1]
    vertical_along = ((zy - mid_y) / half_y) ** power  # x+ and x- walls run along y
    horizontal_along = ((zx - mid_x) / half_x) ** power  # y+ and y- walls run along x
    return jnp.stack(
        [
            1.0 - ((zx - x_plus) / t) ** power - vertical_along,
            1.0 - ((zy - y_plus) / t) ** power - horizontal_along,
            1.0 - ((zx - x_minus) / t) ** power - vertical_along,
            1.0 - ((zy - y_minus) / t) ** power - horizontal_along,
        ],
        axis=-1,
    )


# The two cost terms are vectorized over the corners (and walls), not unrolled as costs.py's obstacle term is:
# measured on a batch of 32 iLQR problems, the vectorized form compiles in 56 s instead of 97 s and runs no
# slower (0.33 vs 0.36 s for 20 iterations).
def obstacle_cost(com, obstacle) -> jax.Array:
    """sum over the 4 corners of softplus_50(q_o(corner)) with P = 4 (unweighted)."""
    return jnp.sum(costs.softplus(obstacle_shape(corners(com), obstacle, 4), COST_SHARPNESS))


def wall_cost(com, walls) -> jax.Array:
    """sum over the 4 corners and the 4 walls of softplus_50(q_w(corner)) with P = 4 (unweighted)."""
    return jnp.sum(costs.softplus(wall_shapes(corners(com), walls, 4), COST_SHARPNESS))


def collision_free(com, obstacle, walls) -> jax.Array:
    """The feasibility check (P = 2): the CoM inside the room and outside the obstacle, and the 4 corners outside
    the obstacle and every wall."""
    x_plus, y_plus, x_minus, y_minus = walls[0], walls[1], walls[2], walls[3]
    inside = (com[0] > x_minus) & (com[0] < x_plus) & (com[1] > y_minus) & (com[1] < y_plus)
    z = corners(com)
    clear = (obstacle_shape(com, obstacle, 2) <= 0.0) & jnp.all(obstacle_shape(z, obstacle, 2) <= 0.0)
    return inside & clear & jnp.all(wall_shapes(z, walls, 2) <= 0.0)


#: How many U(0, 1) numbers ``walls_from_uniforms`` reads.
WALL_UNIFORMS = 5


def walls_from_uniforms(z, min_wall: float = 1.0, max_side: float = 10.0) -> jax.Array:
    """Walls (x+, y+, x-, y-) of a random room around the origin from z ~ U(0, 1)^5: sides 2 to 10 m, each wall
    >= 1 m away.

    Two equally likely halves (z[0] < 0.5 picks A; the authors' code gives each half of a batch one of them;
    drawn per room here, which is the same distribution):
      A: x+, y+ ~ U(1, 9),  x-, y- ~ U(x+ - 10, -1)
      B: x-, y- ~ U(-9, -1), x+, y+ ~ U(1, x- + 10)      (decision: the mirror image of A; the authors' B,
                                                           x- ~ U(-10, -1), x+ ~ U(1, 9 + x-), is an empty
                                                           interval for x- < -8)
    (Uniforms in, not a key: the task draws all its start-state numbers with one PRNG call, which keeps its
    compilation short.)
    """
    first = min_wall + z[1:3] * (max_side - 2.0 * min_wall)
    fraction = z[3:5]
    # A: the positive walls first, then the negative ones between (x+ - 10) and -1.
    plus_a = first
    minus_a = (plus_a - max_side) + fraction * (max_side - min_wall - plus_a)
    # B: its mirror image.
    minus_b = -first
    plus_b = min_wall + fraction * (minus_b + max_side - min_wall)
    half_a = z[0] < 0.5
    plus = jnp.where(half_a, plus_a, plus_b)
    minus = jnp.where(half_a, minus_a, minus_b)
    return jnp.concatenate([plus, minus])


def point_in_room(z, walls) -> jax.Array:
    """The point [2] of the room's rectangle at z ~ U(0, 1)^2 (uniform in the room)."""
    low, high = walls[2:4], walls[0:2]
    return low + z * (high - low)


#: How sharply ``detour_distance`` rounds the radii of points near its disc onto it (softplus sharpness, 1/m).
DETOUR_SHARPNESS = 20.0
_DETOUR_EPS = 1e-12


def detour_distance(a, b, center, radius, sharpness: float = DETOUR_SHARPNESS) -> jax.Array:
    """The length of the shortest path from a [2] to b [2] that stays outside the disc (center [2], radius []).

    The straight distance when the segment a-b clears the disc; otherwise the path wraps it: the tangent from a,
    the arc, the tangent to b, of length sqrt(ra^2 - R^2) + sqrt(rb^2 - R^2) + R (theta - acos(R/ra) - acos(R/rb))
    (ra, rb the points' distances from the centre, theta the angle between them seen from it, the shorter side
    taken). The segment clears the disc exactly when theta <= acos(R/ra) + acos(R/rb), where both lengths agree,
    and the length is continuously differentiable across that switch. A point inside the disc counts as on its
    rim (its radius is a smooth max of its radius and R, softplus of ``sharpness``: 0.035 m above R at the rim
    for the default, under 1 mm once 0.2 m outside), so the length is finite with finite derivatives
    everywhere; behind the disc, on the line from b through the centre, the two sides tie and the length has a
    ridge (a maximum across it, never a minimum).
    """
    dtype = jnp.result_type(a, float)
    radius = jnp.asarray(radius, dtype)
    u, v = a - center, b - center

    def rim_radius(w):
        r = jnp.sqrt(jnp.sum(w**2) + _DETOUR_EPS)
        return radius + costs.softplus(r - radius, sharpness)

    ra, rb = rim_radius(u), rim_radius(v)
    cross = u[0] * v[1] - u[1] * v[0]
    theta = jnp.arctan2(jnp.sqrt(cross**2 + _DETOUR_EPS), jnp.sum(u * v))
    alpha, beta = jnp.arccos(radius / ra), jnp.arccos(radius / rb)
    wrapped = jnp.sqrt(ra**2 - radius**2) + jnp.sqrt(rb**2 - radius**2) + radius * (theta - alpha - beta)
    straight = jnp.sqrt(jnp.sum((a - b) ** 2) + _DETOUR_EPS)
    return jnp.where(theta > alpha + beta, wrapped, straight)
