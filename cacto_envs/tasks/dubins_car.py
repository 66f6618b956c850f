"""The jerk-controlled Dubins car of CACTO-BIC: a car that turns and changes its acceleration among three ellipses."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from cacto_envs import costs
from cacto_envs.task import rejection_sample
from cacto_envs.tasks.navigation import NavigationTask


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class DubinsCarParams:
    """Parameters of CactoDubinsCar-v0.

    Attributes:
      cost: the shared navigation cost (goal, obstacles, weights).
      u_max: control bounds (omega_max, j_max), shape [2]; controls are in [-u_max, u_max] and the soft wall
        w_b (u / u_max)^8 is scaled by it.
    """

    cost: costs.NavigationCost
    u_max: jax.Array


@dataclasses.dataclass(frozen=True)
class DubinsCar(NavigationTask):
    """CactoDubinsCar-v0: a car with heading, speed and acceleration, steered by turn rate and jerk.

    The second system of CACTO-BIC. The cost looks at the car's position p = (x, y) through the shared
    navigation cost (goal (-7, 0), three ellipses); the heading is not penalised.

    State (n = 6):
      | index | name  | unit   | start distribution        |
      |-------|-------|--------|---------------------------|
      | 0     | x     | m      | U[-15, 15], feasible only |
      | 1     | y     | m      | U[-15, 15], feasible only |
      | 2     | theta | rad    | U[-pi, pi]                |
      | 3     | v     | m/s    | U[-10, 10]                |
      | 4     | a     | m/s^2  | U[-3, 3]                  |
      | 5     | t     | s      | 0                         |

    Observation (7): (x, y, cos theta, sin theta, v, a, t) -- the heading as a point on the circle, so a policy
    sees no jump at theta = +-pi. The state keeps theta (unwrapped).

    Action (m = 2), physical units (Gymnasium: Box(-1, 1) mapped linearly to these bounds):
      | index | name  | unit   | bounds   |
      |-------|-------|--------|----------|
      | 0     | omega | rad/s  | [-2, 2]  |
      | 1     | j     | m/s^3  | [-1, 1]  |

    Dynamics, dt = 0.05 s, exact for a constant acceleration a and heading theta over the step:
      x' = x + dt v cos(theta) + dt^2/2 a cos(theta),   y' = y + dt v sin(theta) + dt^2/2 a sin(theta),
      theta' = theta + dt omega,   v' = v + dt a,   a' = a + dt j,   t' = t + dt.

    Cost (costs.py; w_d 1e-3, w_p 5, w_ob 10, w_u 1e-4, w_b 1e-2):
      l(x, u) = w_d |p - p_g|^2 - w_p peak(p) + w_ob sum_k obs_k(p) + w_u |u|^2 + w_b sum_i (u_i / u_max,i)^8,
      l_T(x)  = the same without the control terms.

    Episode: 200 steps (10 s), then terminated (a true end). Reward r_k = -l(x_k, u_k), the last one also
    -l_T(x_T). Feasible: p outside every ellipse.

    Version history: v0 -- the numbers of the authors' JAX code (reference/tasks.md), except theta at reset:
    uniform on [-pi, pi] (their code drew only sin(theta) >= 0).
    """

    id: str = "CactoDubinsCar-v0"
    state_dim: int = 6
    control_dim: int = 2
    horizon: int = 200
    dt: float = 0.05
    omega_max: float = 2.0
    jerk_max: float = 1.0
    position_range: float = 15.0
    speed_range: float = 10.0
    acceleration_range: float = 3.0

    def default_params(self) -> DubinsCarParams:
        return DubinsCarParams(
            cost=costs.NavigationCost.paper(),
            u_max=jnp.asarray([self.omega_max, self.jerk_max], dtype=float),
        )

    def dynamics(self, x, u, params):
        del params
        px, py, theta, v, a, t = x[0], x[1], x[2], x[3], x[4], x[5]
        omega, jerk = u[0], u[1]
        dt = self.dt
        travel = dt * v + 0.5 * dt**2 * a  # distance covered along the heading during the step
        return jnp.stack(
            [
                px + travel * jnp.cos(theta),
                py + travel * jnp.sin(theta),
                theta + dt * omega,
                v + dt * a,
                a + dt * jerk,
                t + dt,
            ]
        )

    def position(self, x, params):
        del params
        return x[:2]

    def observation(self, x, params):
        del params
        return jnp.concatenate([x[:2], jnp.stack([jnp.cos(x[2]), jnp.sin(x[2])]), x[3:]])

    def rest_state_at(self, p, key, params):
        """At p with zero speed and acceleration, t = 0, heading theta ~ U[-pi, pi] drawn with ``key``."""
        del params
        theta = jax.random.uniform(key, (), minval=-jnp.pi, maxval=jnp.pi)
        return jnp.concatenate([jnp.asarray(p, float), jnp.stack([theta]), jnp.zeros(3)])

    def sample_initial_state(self, key, params):
        def draw(k):
            k_p, k_theta, k_v, k_a = jax.random.split(k, 4)
            r = self.position_range
            p = jax.random.uniform(k_p, (2,), minval=-r, maxval=r)
            theta = jax.random.uniform(k_theta, (1,), minval=-jnp.pi, maxval=jnp.pi)
            v = jax.random.uniform(k_v, (1,), minval=-self.speed_range, maxval=self.speed_range)
            a = jax.random.uniform(k_a, (1,), minval=-self.acceleration_range, maxval=self.acceleration_range)
            return jnp.concatenate([p, theta, v, a, jnp.zeros((1,))])

        return rejection_sample(key, draw, lambda x: self.is_feasible(x, params))
