"""The scores of a warm-start provider against the best known TO costs (see ``cacto_algo.evaluate``).

  mean cost    mean_i J_i over the feasible grid (the papers' metric);
  R            best-basin rate: the share of points with J_i <= J_best,i + max(1% |J_best,i|, 0.5);
  G            gap closed: (mean J_naive - mean J) / (mean J_naive - mean J_best).
Pure numpy on host arrays: nothing here solves anything.
"""

from __future__ import annotations

import dataclasses

import numpy as np

BASIN_RTOL = 0.01  # R's tolerance: within max(1% of |J_best|, 0.5) of the best known cost
BASIN_ATOL = 0.5


def best_basin_rate(costs, best, rtol: float = BASIN_RTOL, atol: float = BASIN_ATOL) -> float:
    """R: the share of points with cost_i <= best_i + max(rtol |best_i|, atol) (non-finite costs never count).

    A cost below best_i (a provider that beats the reference) counts as in the basin.
    """
    costs, best = np.asarray(costs, float), np.asarray(best, float)
    if costs.shape != best.shape or costs.ndim != 1:
        raise ValueError(f"costs and best must be 1-D of one shape, got {costs.shape} and {best.shape}")
    tol = np.maximum(rtol * np.abs(best), atol)
    with np.errstate(invalid="ignore"):
        return float(np.mean(np.isfinite(costs) & (costs - best <= tol)))


def gap_closed(costs, naive, best) -> float:
    """G = (mean naive - mean costs) / (mean naive - mean best): 0 at the naive costs, 1 at the best ones.

    NaN when the naive and best means coincide (nothing to close).
    """
    costs, naive, best = (np.asarray(a, float) for a in (costs, naive, best))
    if not costs.shape == naive.shape == best.shape:
        raise ValueError(f"costs, naive and best must have one shape, got {costs.shape}, {naive.shape}, {best.shape}")
    gap = naive.mean() - best.mean()
    return float((naive.mean() - costs.mean()) / gap) if gap != 0 else float("nan")


@dataclasses.dataclass(frozen=True)
class Scores:
    """The scores of one warm-start provider on the feasible grid (see the module docstring).

    Attributes:
      mean_cost: mean TO cost over all feasible grid points (failed solves included, see :func:`score`).
      best_basin_rate: R, in [0, 1].
      gap_closed: G (0 naive, 1 best known; can be < 0 or, against a stale reference, > 1).
      success_rate: the share of points where iLQR succeeded.
      n: the number of points scored.
    """

    mean_cost: float
    best_basin_rate: float
    gap_closed: float
    success_rate: float
    n: int


@dataclasses.dataclass(frozen=True)
class ReferenceOptimum:
    """The best known TO cost at each feasible grid point of a task, and the reference rows' costs there.

    Written by the search of ``cacto_algo.reference`` (``python -m benchmarks.reference_optimum``: many diverse
    warm starts per point, the best TO cost kept); read with :func:`load_reference`. For the task's default
    params and float32.

    Attributes:
      task_id: the task.
      points: the feasible grid points [K, 2] (``hard_region_grid(task).points``).
      x0s: their start states [K, n].
      best: [K], the best known TO cost J_best,i.
      naive: [K], the TO cost from the naive (zero) warm start, with :func:`default_config`.
      rows: the TO costs [K] of each reference row (``REFERENCE_ROWS``), with :func:`default_config`: the fixed
        rows, and the constant rows where the search recorded them ("best constant per point" is an oracle).
      best_family: [K], which warm-start family found ``best`` (for the record).
      held_actions: the held Gymnasium action [K, 2] at each point of each row that is one (the constant rows),
        from which ``reference_warm_starts`` rebuilds their warm starts; empty for an older entry.
    """

    task_id: str
    points: np.ndarray
    x0s: np.ndarray
    best: np.ndarray
    naive: np.ndarray
    rows: dict[str, np.ndarray]
    best_family: tuple[str, ...] = ()
    held_actions: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        k = self.points.shape[0]
        arrays = [("x0s", self.x0s), ("best", self.best), ("naive", self.naive), *self.rows.items()]
        for name, arr in [*arrays, *self.held_actions.items()]:
            if arr.shape[0] != k:
                raise ValueError(f"reference {self.task_id}: {name} has {arr.shape[0]} entries, points {k}")


def score(result_or_costs, reference: ReferenceOptimum | None) -> Scores:
    """The scores of a provider's TO costs on the feasible grid.

    How failed solves enter: every feasible point is scored. A failed solve keeps its returned cost when it is
    finite (a real trajectory's cost; it did not converge within the budget). When the returned cost is not
    finite, the warm-start rollout's cost is not finite either (iLQR only rejects a problem at the start, and
    never accepts a non-finite step), so it enters the mean cost and G with the naive TO cost of that point
    (what a user would fall back to), and never counts as in the best basin (R).

    Args:
      result_or_costs: a WarmStartResult, or the costs [K] (then success = finite).
      reference: the point's best and naive costs; None gives R = G = NaN and the plain mean cost.
    """
    if hasattr(result_or_costs, "cost"):  # an evaluate.WarmStartResult
        costs, success = np.asarray(result_or_costs.cost, float), np.asarray(result_or_costs.success, bool)
    else:
        costs = np.asarray(result_or_costs, float)
        success = np.isfinite(costs)
    finite = np.isfinite(costs)
    if reference is None:
        rate, gap, mean = float("nan"), float("nan"), float(np.mean(costs))
    else:
        if costs.shape != reference.best.shape:
            raise ValueError(f"{costs.shape[0]} costs for a reference of {reference.best.shape[0]} points")
        filled = np.where(finite, costs, reference.naive)
        rate = best_basin_rate(costs, reference.best)
        gap = gap_closed(filled, reference.naive, reference.best)
        mean = float(np.mean(filled))
    return Scores(
        mean_cost=mean,
        best_basin_rate=rate,
        gap_closed=gap,
        success_rate=float(np.mean(success)),
        n=int(costs.shape[0]),
    )


__all__ = ["BASIN_RTOL", "BASIN_ATOL", "best_basin_rate", "gap_closed", "Scores", "ReferenceOptimum", "score"]
