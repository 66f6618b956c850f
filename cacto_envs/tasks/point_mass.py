"""The point masses of the CACTO papers: a double integrator (the main benchmark) and a single integrator."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from cacto_envs import costs
from cacto_envs.task import rejection_sample
from cacto_envs.tasks.navigation import NavigationTask


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PointMassParams:
    """Parameters of the point-mass tasks.

    Attributes:
      cost: the shared navigation cost (goal, obstacles, weights).
      u_max: control bound per axis, shape [2]; controls are in [-u_max, u_max] and the soft wall
        w_b (u / u_max)^8 is scaled by it.
    """

    cost: costs.NavigationCost
    u_max: jax.Array


@dataclasses.dataclass(frozen=True)
class _NavigationPointTask(NavigationTask):
    """Shared parts of the two point masses: p = x[:2] and the start position range."""

    u_max: float = 2.0
    position_range: float = 15.0  # p ~ U[-position_range, position_range]^2 at reset

    def default_params(self) -> PointMassParams:
        return PointMassParams(cost=costs.NavigationCost.paper(), u_max=jnp.full((2,), self.u_max))

    def position(self, x, params):
        del params
        return x[:2]

    def rest_state_at(self, p, key, params):
        del key, params
        return jnp.zeros(self.state_dim, dtype=jnp.result_type(p, float)).at[:2].set(p)

    def _sample_position(self, key):
        r = self.position_range
        return jax.random.uniform(key, (2,), minval=-r, maxval=r)


@dataclasses.dataclass(frozen=True)
class PointMass(_NavigationPointTask):
    """CactoPointMass-v0: a 2-D double integrator that must reach the goal around three ellipses.

    The main benchmark of the CACTO papers. Starting in the Hard Region (x in [0, 15], y in [-5, 5]), TO from a
    zero warm start usually ends behind the C-shaped obstacle group; a good warm start goes around it.

    State (n = 5):
      | index | name | unit  | start distribution          |
      |-------|------|-------|-----------------------------|
      | 0     | p_x  | m     | U[-15, 15], feasible only   |
      | 1     | p_y  | m     | U[-15, 15], feasible only   |
      | 2     | v_x  | m/s   | U[-6, 6]                    |
      | 3     | v_y  | m/s   | U[-6, 6]                    |
      | 4     | t    | s     | 0                           |

    Action (m = 2), physical units (Gymnasium: Box(-1, 1) mapped linearly to these bounds):
      | index | name | unit   | bounds   |
      |-------|------|--------|----------|
      | 0     | a_x  | m/s^2  | [-2, 2]  |
      | 1     | a_y  | m/s^2  | [-2, 2]  |

    Dynamics: explicit Euler, dt = 0.05 s: p' = p + dt v, v' = v + dt u, t' = t + dt.

    Cost (costs.py, weights w_d 1e-3, w_p 5, w_ob 10, w_u 1e-4, w_b 1e-2, goal (-7, 0), three ellipses):
      l(x, u) = w_d |p - p_g|^2 - w_p peak(p) + w_ob sum_k obs_k(p) + w_u |u|^2 + w_b sum_i (u_i / 2)^8,
      l_T(x)  = the same without the control terms; no velocity cost. At the goal with zero control l = -1.3135.

    Episode: 200 steps (10 s), then terminated (a true end). Reward r_k = -l(x_k, u_k), the last one also
    -l_T(x_T). Feasible: p outside every ellipse.

    Version history: v0 -- the numbers of the authors' JAX code (reference/tasks.md).
    """

    id: str = "CactoPointMass-v0"
    state_dim: int = 5
    control_dim: int = 2
    horizon: int = 200
    dt: float = 0.05
    u_max: float = 2.0
    velocity_range: float = 6.0

    def dynamics(self, x, u, params):
        del params
        p, v, t = x[:2], x[2:4], x[4]
        return jnp.concatenate([p + self.dt * v, v + self.dt * u, jnp.reshape(t + self.dt, (1,))])

    def sample_initial_state(self, key, params):
        def draw(k):
            kp, kv = jax.random.split(k)
            v = jax.random.uniform(kv, (2,), minval=-self.velocity_range, maxval=self.velocity_range)
            return jnp.concatenate([self._sample_position(kp), v, jnp.zeros((1,))])

        return rejection_sample(key, draw, lambda x: self.is_feasible(x, params))


@dataclasses.dataclass(frozen=True)
class SingleIntegrator(_NavigationPointTask):
    """CactoSingleIntegrator-v0: a 2-D single integrator (velocity-controlled point) among three ellipses.

    The point mass of the CACTO-SL activation study (SIREN vs ELU vs ReLU critics, CACTO-SL Fig. 9).

    State (n = 3):
      | index | name | unit | start distribution        |
      |-------|------|------|---------------------------|
      | 0     | p_x  | m    | U[-15, 15], feasible only |
      | 1     | p_y  | m    | U[-15, 15], feasible only |
      | 2     | t    | s    | 0                         |

    Action (m = 2), physical units (Gymnasium: Box(-1, 1) mapped linearly to these bounds):
      | index | name | unit | bounds  |
      |-------|------|------|---------|
      | 0     | v_x  | m/s  | [-6, 6] |
      | 1     | v_y  | m/s  | [-6, 6] |

    Dynamics: explicit Euler, dt = 0.05 s: p' = p + dt u, t' = t + dt.

    Cost: the navigation cost of CactoPointMass-v0 with u_max = 6 in the control wall; -1.3135 at the goal
    with zero control.

    Episode: 100 steps (5 s), then terminated. Feasible: p outside every ellipse.

    Version history: v0 -- the numbers of the authors' JAX code (reference/tasks.md).
    """

    id: str = "CactoSingleIntegrator-v0"
    state_dim: int = 3
    control_dim: int = 2
    horizon: int = 100
    dt: float = 0.05
    u_max: float = 6.0

    def dynamics(self, x, u, params):
        del params
        return jnp.concatenate([x[:2] + self.dt * u, jnp.reshape(x[2] + self.dt, (1,))])

    def sample_initial_state(self, key, params):
        def draw(k):
            return jnp.concatenate([self._sample_position(k), jnp.zeros((1,))])

        return rejection_sample(key, draw, lambda x: self.is_feasible(x, params))
