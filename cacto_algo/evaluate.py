"""The evaluation protocol of the CACTO papers: the Hard Region grid of start states.

Both papers score a warm-start provider on the same start states: the points x in {0, 1, ..., 15},
y in {-5, -4, ..., 5} of the Hard Region (176 points), at rest, t = 0; for the manipulator the grid is in
end-effector space and mapped to joints by inverse kinematics, for the car the heading is drawn from a fixed
seed. Infeasible points are skipped and counted, never scored with a placeholder value.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from cacto_envs.task import Params, Task

HARD_REGION_X = tuple(float(v) for v in range(0, 16))
HARD_REGION_Y = tuple(float(v) for v in range(-5, 6))


@dataclasses.dataclass(frozen=True)
class EvalGrid:
    """The feasible start states of the protocol and what was skipped.

    Attributes:
      x0s: feasible start states [K, n].
      points: their grid points [K, 2] (the position the cost looks at).
      skipped_points: the grid points that were infeasible [S, 2] (inside an obstacle, or unreachable).
    """

    x0s: np.ndarray
    points: np.ndarray
    skipped_points: np.ndarray

    @property
    def n_skipped(self) -> int:
        return int(self.skipped_points.shape[0])


def hard_region_grid(task: Task, params: Params | None = None, seed: int = 0, atol: float = 1e-3) -> EvalGrid:
    """The Hard Region start states of a navigation task (``task.rest_state_at`` places each point).

    Args:
      task: a navigation task (point masses, car, manipulator).
      params: its parameters (default ``task.default_params()``).
      seed: the seed of the components the grid does not fix (the car's heading).
      atol: a state counts only if ``task.position`` is within this distance of its grid point (the
        manipulator's IK cannot reach every point).

    Returns:
      An EvalGrid; x0s are the feasible points, in x-major order.
    """
    if not getattr(task, "navigation", False) or not hasattr(task, "rest_state_at"):
        raise ValueError(f"{task.id} is not a navigation task: the Hard Region grid does not apply")
    params = task.default_params() if params is None else params
    xs, ys = np.meshgrid(np.asarray(HARD_REGION_X), np.asarray(HARD_REGION_Y), indexing="ij")
    points = np.stack([xs.ravel(), ys.ravel()], axis=1)
    keys = jax.random.split(jax.random.PRNGKey(seed), points.shape[0])
    states = jax.vmap(lambda p, k: task.rest_state_at(p, k, params))(jnp.asarray(points), keys)
    placed = jax.vmap(lambda x: task.position(x, params))(states)
    reached = np.linalg.norm(np.asarray(placed) - points, axis=1) <= atol
    feasible = np.asarray(jax.vmap(lambda x: task.is_feasible(x, params))(states)) & reached
    return EvalGrid(x0s=np.asarray(states)[feasible], points=points[feasible], skipped_points=points[~feasible])
