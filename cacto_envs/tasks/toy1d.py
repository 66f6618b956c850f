"""The 1-D illustration of the CACTO papers: a single integrator on a landscape with several local minima."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from cacto_envs import costs
from cacto_envs.task import Task

# P(x) = prod_i (x - r_i): three wells, at about x = -1.81 (P = -5.82), 0.01 (-1.44) and 1.63 (-3.94),
# separated by humps at about -0.89 (P = 1.15) and 0.81 (P = 0.33).
TOY1D_ROOTS = (1.9, 1.0, 0.6, -0.5, -1.2, -2.1)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Toy1DParams:
    """Parameters of CactoToy1D-v0.

    Attributes:
      roots: the six roots of the landscape polynomial P, shape [6].
      w_x: weight of P(x) in the running and terminal cost.
      w_u: weight of the control effort u^2.
      w_b: weight of the soft control wall (u / u_max)^8.
      u_max: control bound, shape [1].
    """

    roots: jax.Array
    w_x: jax.Array
    w_u: jax.Array
    w_b: jax.Array
    u_max: jax.Array


def landscape(x: jax.Array, roots: jax.Array) -> jax.Array:
    """P(x) = prod_i (x - r_i), the multi-well cost landscape."""
    return jnp.prod(x - roots)


@dataclasses.dataclass(frozen=True)
class Toy1D(Task):
    """CactoToy1D-v0: drive a 1-D point into a well of a sixth-degree polynomial landscape.

    The illustration of CACTO-SL (Figs. 2-7) and CACTO-BIC (Fig. 1): TO from a zero warm start slides into the
    nearest well, so the locally-optimal value V(x0) is piecewise continuous and jumps where basins meet; a good
    warm start reaches the deepest well (x ~ -1.81) instead.

    State (n = 2):
      | index | name | unit | start distribution |
      |-------|------|------|--------------------|
      | 0     | x    | m    | U[-2, 2]           |
      | 1     | t    | s    | 0                  |

    Action (m = 1), physical units (Gymnasium: Box(-1, 1) mapped linearly to these bounds):
      | index | name | unit | bounds  |
      |-------|------|------|---------|
      | 0     | u    | m/s  | [-2, 2] |

    Dynamics: explicit Euler, dt = 0.05 s: x' = x + dt u, t' = t + dt.

    Cost: l(x, u) = w_x P(x) + w_u u^2 + w_b (u / u_max)^8 with P(x) = (x - 1.9)(x - 1.0)(x - 0.6)(x + 0.5)
    (x + 1.2)(x + 2.1), w_x = 0.05 (= dt, so the sum approximates the time integral of P), w_u = 1e-3,
    w_b = 1e-2; l_T(x) = w_x P(x).

    Episode: 100 steps (5 s), then terminated. Every state is feasible.

    Version history: v0 -- the landscape of reference/tasks.md; dt, horizon, bounds and weights are this
    library's choice (the papers give no numbers).
    """

    id: str = "CactoToy1D-v0"
    state_dim: int = 2
    control_dim: int = 1
    horizon: int = 100
    dt: float = 0.05
    u_max: float = 2.0
    start_range: float = 2.0

    def default_params(self) -> Toy1DParams:
        return Toy1DParams(
            roots=jnp.asarray(TOY1D_ROOTS),
            w_x=jnp.asarray(0.05),
            w_u=jnp.asarray(1e-3),
            w_b=jnp.asarray(1e-2),
            u_max=jnp.full((1,), self.u_max),
        )

    def dynamics(self, x, u, params):
        del params
        return jnp.stack([x[0] + self.dt * u[0], x[1] + self.dt])

    def running_cost(self, x, u, params):
        return self.terminal_cost(x, params) + costs.control_penalty(u, params.u_max, params.w_u, params.w_b)

    def terminal_cost(self, x, params):
        return params.w_x * landscape(x[0], params.roots)

    def sample_initial_state(self, key, params):
        del params
        x = jax.random.uniform(key, (), minval=-self.start_range, maxval=self.start_range)
        return jnp.stack([x, jnp.zeros(())])

    def control_bounds(self, params):
        return -params.u_max, params.u_max
