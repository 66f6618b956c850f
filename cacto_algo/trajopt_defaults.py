"""Calibrated iLQR iteration budgets per task (CACTO-BIC section IV-A). GENERATED: edit with
`python -m cacto_algo.trajopt.calibration --task ID --write`, not by hand.

naive: the 99th percentile of the iterations to converge from the naive (zero) warm start, cap 1000;
actor: the 50th percentile of the same run (the budget once the actor provides the warm starts).
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class IterationBudget:
    """max_iter for the naive warm start (p99) and for actor warm starts (p50), and how it was measured."""

    naive: int
    actor: int
    n_starts: int
    dtype: str
    converged_fraction: float


ILQR_ITERATION_BUDGETS: dict[str, IterationBudget] = {
    'CactoAlienGoPlanner-v0': IterationBudget(naive=41, actor=23, n_starts=500, dtype='float32', converged_fraction=1.0000),
    'CactoAlienGoPlanner-v1': IterationBudget(naive=40, actor=23, n_starts=500, dtype='float32', converged_fraction=1.0000),
    'CactoAlienGoPlanner-v2': IterationBudget(naive=41, actor=23, n_starts=500, dtype='float32', converged_fraction=1.0000),
    'CactoDubinsCar-v0': IterationBudget(naive=550, actor=135, n_starts=500, dtype='float32', converged_fraction=0.9980),
    'CactoManipulator-v0': IterationBudget(naive=221, actor=67, n_starts=500, dtype='float32', converged_fraction=1.0000),
    'CactoPointMass-v0': IterationBudget(naive=177, actor=42, n_starts=500, dtype='float32', converged_fraction=1.0000),
    'CactoReacher-v0': IterationBudget(naive=27, actor=7, n_starts=500, dtype='float32', converged_fraction=1.0000),
    'CactoSingleIntegrator-v0': IterationBudget(naive=61, actor=16, n_starts=500, dtype='float32', converged_fraction=1.0000),
    'CactoToy1D-v0': IterationBudget(naive=14, actor=7, n_starts=500, dtype='float32', converged_fraction=1.0000),
}
