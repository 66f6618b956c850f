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


def corners(com) -> list[jax.Array]:
    """The 4 trunk corners [2] in the world (no yaw)."""
    return [com + jnp.asarray(c, dtype=jnp.result_type(com, float)) for c in lipm.BODY_CORNERS]


def obstacle_shape(z, obstacle, power: int) -> jax.Array:
    """q_o(z) = 1 - (dx / r)^P - (dy / r)^P; z is inside the obstacle when q_o > 0."""
    dx = (z[0] - obstacle[0]) / OBSTACLE_RADIUS
    dy = (z[1] - obstacle[1]) / OBSTACLE_RADIUS
    return 1.0 - dx**power - dy**power


def wall_shapes(z, walls, power: int) -> list[jax.Array]:
    """q_w(z) of the four walls (x+, y+, x-, y-); z is inside a wall's slab when its q_w > 0."""
    x_plus, y_plus, x_minus, y_minus = walls[0], walls[1], walls[2], walls[3]
    mid_x, mid_y = 0.5 * (x_plus + x_minus), 0.5 * (y_plus + y_minus)
    half_x, half_y = 0.5 * (x_plus - x_minus), 0.5 * (y_plus - y_minus)
    t = WALL_HALF_THICKNESS
    vertical_along = ((z[1] - mid_y) / half_y) ** power  # x+ and x- walls run along y
    horizontal_along = ((z[0] - mid_x) / half_x) ** power  # y+ and y- walls run along x
    return [
        1.0 - ((z[0] - x_plus) / t) ** power - vertical_along,
        1.0 - ((z[1] - y_plus) / t) ** power - horizontal_along,
        1.0 - ((z[0] - x_minus) / t) ** power - vertical_along,
        1.0 - ((z[1] - y_minus) / t) ** power - horizontal_along,
    ]


def obstacle_cost(com, obstacle) -> jax.Array:
    """sum over the 4 corners of softplus_50(q_o(corner)) with P = 4 (unweighted)."""
    total = jnp.zeros((), jnp.result_type(com, float))
    for z in corners(com):
        total = total + costs.softplus(obstacle_shape(z, obstacle, 4), COST_SHARPNESS)
    return total


def wall_cost(com, walls) -> jax.Array:
    """sum over the 4 corners and the 4 walls of softplus_50(q_w(corner)) with P = 4 (unweighted)."""
    total = jnp.zeros((), jnp.result_type(com, float))
    for z in corners(com):
        for q in wall_shapes(z, walls, 4):
            total = total + costs.softplus(q, COST_SHARPNESS)
    return total


def collision_free(com, obstacle, walls) -> jax.Array:
    """The feasibility check (P = 2): the CoM inside the room and outside the obstacle, and the 4 corners outside
    the obstacle and every wall."""
    x_plus, y_plus, x_minus, y_minus = walls[0], walls[1], walls[2], walls[3]
    inside = (com[0] > x_minus) & (com[0] < x_plus) & (com[1] > y_minus) & (com[1] < y_plus)
    clear = obstacle_shape(com, obstacle, 2) <= 0.0
    for z in corners(com):
        clear = clear & (obstacle_shape(z, obstacle, 2) <= 0.0)
        for q in wall_shapes(z, walls, 2):
            clear = clear & (q <= 0.0)
    return inside & clear


def sample_walls(key, min_wall: float = 1.0, max_side: float = 10.0) -> jax.Array:
    """Walls (x+, y+, x-, y-) of a random room around the origin: sides 2 to 10 m, each wall >= 1 m away.

    Two equally likely halves (the authors' code gives each half of a batch one of them; drawn per room here,
    which is the same distribution):
      A: x+, y+ ~ U(1, 9),  x-, y- ~ U(x+ - 10, -1)
      B: x-, y- ~ U(-9, -1), x+, y+ ~ U(1, x- + 10)      (decision: the mirror image of A; the authors' B,
                                                           x- ~ U(-10, -1), x+ ~ U(1, 9 + x-), is an empty
                                                           interval for x- < -8)
    """
    k_half, k_first, k_second = jax.random.split(key, 3)
    first = jax.random.uniform(k_first, (2,), minval=min_wall, maxval=max_side - min_wall)
    fraction = jax.random.uniform(k_second, (2,))
    # A: the positive walls first, then the negative ones between (x+ - 10) and -1.
    plus_a = first
    minus_a = (plus_a - max_side) + fraction * (max_side - min_wall - plus_a)
    # B: its mirror image.
    minus_b = -first
    plus_b = min_wall + fraction * (minus_b + max_side - min_wall)
    half_a = jax.random.bernoulli(k_half)
    plus = jnp.where(half_a, plus_a, plus_b)
    minus = jnp.where(half_a, minus_a, minus_b)
    return jnp.concatenate([plus, minus])


def uniform_in_room(key, walls) -> jax.Array:
    """A point [2] uniform in the room's rectangle."""
    low, high = walls[2:4], walls[0:2]
    return low + jax.random.uniform(key, (2,)) * (high - low)
