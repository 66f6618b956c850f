"""Shared cost blocks: ellipse obstacles, the goal valley, the control penalty, the navigation cost.

Every task that navigates a point ``p = (p_x, p_y)`` through the three-ellipse field of the CACTO papers (the
point masses, the car, the manipulator's end-effector) builds its cost from these blocks, so the formula exists
once. All functions are pure, unbatched and jittable; batch them with ``jax.vmap``.

Notation (reference/tasks.md):
  softplus_a(z) = log(1 + exp(a z)) / a
  e_k(p)   = ((p_x - x_c)/(a/2))^2 + ((p_y - y_c)/(b/2))^2        (p inside ellipse k when e_k(p) < 1)
  obs_k(p) = softplus_50(1 - e_k(p))
  s(p)     = sqrt((p_x - x_g)^2 + 0.1) + sqrt((p_y - y_g)^2 + 0.1) - 0.2 - 2 sqrt(0.1)
  peak(p)  = softplus_5(-s(p))                                       (0.2627 at the goal)
  l(x, u)  = w_d |p - p_g|^2 - w_p peak(p) + w_ob sum_k obs_k(p) + w_u |u|^2 + w_b sum_i (u_i / u_max,i)^8
  l_T(x)   = the same without the two control terms.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

# The field of the CACTO papers: centres and FULL axis lengths (a, b) of the three ellipses.
PAPER_OBSTACLE_CENTERS = ((-2.0, 0.0), (3.0, 4.0), (3.0, -4.0))
PAPER_OBSTACLE_AXES = ((6.0, 10.0), (12.0, 4.0), (12.0, 4.0))
PAPER_GOAL = (-7.0, 0.0)

_VALLEY_EPS = 0.1  # the 0.1 under the square roots of s(p)


def softplus(z: jax.Array, sharpness: float) -> jax.Array:
    """softplus_a(z) = log(1 + exp(a z)) / a, stable in both tails (logaddexp never overflows)."""
    return jnp.logaddexp(0.0, sharpness * z) / sharpness


def ellipse_values(p: jax.Array, centers: jax.Array, axes: jax.Array) -> jax.Array:
    """e_k(p) for every ellipse k.

    Args:
      p: point, shape [2].
      centers: ellipse centres, shape [K, 2].
      axes: FULL axis lengths (a, b), shape [K, 2].

    Returns:
      shape [K]; p is inside ellipse k when the value is < 1.
    """
    half = 0.5 * axes
    return jnp.sum(((p[None, :] - centers) / half) ** 2, axis=-1)


def obstacle_cost(p: jax.Array, centers: jax.Array, axes: jax.Array, sharpness: float = 50.0) -> jax.Array:
    """sum_k softplus_50(1 - e_k(p)): ~0 outside every ellipse, growing linearly with depth inside."""
    # Written on scalars and unrolled over the (static, few) ellipses rather than vectorized over them and
    # summed with jnp.sum: XLA's CPU backend does not vectorize exp/log inside reductions, which made this
    # cost and its derivatives 3-7x slower under vmap (measured; the values are the same).
    px, py = p[0], p[1]
    total = jnp.zeros((), p.dtype)
    for k in range(centers.shape[0]):
        dx = (px - centers[k, 0]) / (0.5 * axes[k, 0])
        dy = (py - centers[k, 1]) / (0.5 * axes[k, 1])
        total = total + softplus(1.0 - (dx * dx + dy * dy), sharpness)
    return total


def outside_obstacles(p: jax.Array, centers: jax.Array, axes: jax.Array) -> jax.Array:
    """True when p is outside every ellipse (e_k(p) > 1 for all k)."""
    return jnp.all(ellipse_values(p, centers, axes) > 1.0)


def goal_valley(p: jax.Array, goal: jax.Array, sharpness: float = 5.0) -> jax.Array:
    """peak(p) = softplus_5(-s(p)): a narrow bonus centred on the goal (0.2627 there, ~0 far away)."""
    dx, dy = p[0] - goal[0], p[1] - goal[1]  # on scalars: see obstacle_cost
    s = jnp.sqrt(dx * dx + _VALLEY_EPS) + jnp.sqrt(dy * dy + _VALLEY_EPS) - 0.2 - 2.0 * jnp.sqrt(_VALLEY_EPS)
    return softplus(-s, sharpness)


def control_penalty(u: jax.Array, u_max: jax.Array, w_u: float, w_b: float, exponent: int = 8) -> jax.Array:
    """w_u |u|^2 + w_b sum_i (u_i / u_max_i)^exponent: effort plus a soft wall at the control bounds."""
    return w_u * jnp.sum(u**2) + w_b * jnp.sum((u / u_max) ** exponent)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class NavigationCost:
    """Parameters of the shared 2-D navigation cost (a pytree: every field can be batched or differentiated).

    Attributes:
      goal: p_g, shape [2].
      obstacle_centers: ellipse centres, shape [K, 2].
      obstacle_axes: FULL axis lengths, shape [K, 2].
      w_d, w_p, w_ob, w_u, w_b: weights of distance, goal valley, obstacles, control effort, control wall.
    """

    goal: jax.Array
    obstacle_centers: jax.Array
    obstacle_axes: jax.Array
    w_d: jax.Array
    w_p: jax.Array
    w_ob: jax.Array
    w_u: jax.Array
    w_b: jax.Array

    @classmethod
    def paper(cls, goal=PAPER_GOAL) -> NavigationCost:
        """The weights and obstacle field of the CACTO papers (the code's weights times its scale 1e-5)."""
        return cls(
            goal=jnp.asarray(goal, dtype=float),
            obstacle_centers=jnp.asarray(PAPER_OBSTACLE_CENTERS, dtype=float),
            obstacle_axes=jnp.asarray(PAPER_OBSTACLE_AXES, dtype=float),
            w_d=jnp.asarray(1e-3),
            w_p=jnp.asarray(5.0),
            w_ob=jnp.asarray(10.0),
            w_u=jnp.asarray(1e-4),
            w_b=jnp.asarray(1e-2),
        )


def navigation_state_cost(p: jax.Array, cost: NavigationCost) -> jax.Array:
    """The state part of the navigation cost: w_d |p - p_g|^2 - w_p peak(p) + w_ob sum_k obs_k(p).

    This is also the terminal cost (the running cost without its control terms).
    """
    distance = jnp.sum((p - cost.goal) ** 2)
    return (
        cost.w_d * distance
        - cost.w_p * goal_valley(p, cost.goal)
        + cost.w_ob * obstacle_cost(p, cost.obstacle_centers, cost.obstacle_axes)
    )


def navigation_running_cost(
    p: jax.Array, u: jax.Array, u_max: jax.Array, cost: NavigationCost, exponent: int = 8
) -> jax.Array:
    """The running cost l(x, u) of the navigation tasks, given the point p the cost looks at."""
    return navigation_state_cost(p, cost) + control_penalty(u, u_max, cost.w_u, cost.w_b, exponent)
