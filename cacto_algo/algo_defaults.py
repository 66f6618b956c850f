"""Per-task defaults of the CACTO family and the presets of its configurations (data, not code).

``TASK_DEFAULTS`` holds the numbers of the authors' JAX code: TO problems per iteration N, total updates, TD n,
batch, replay size, weight decays, with a few departures (why each row is what it is: docs/algorithm.md, "The
per-task table"). ``GENERIC`` is what a task missing from the table (a third party's) gets.
``ALGORITHM_PRESETS`` is what distinguishes CACTO, CACTO-SL and CACTO-BIC. ``CactoConfig.for_task`` merges
preset, task row and user overrides, in that order.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class TaskDefaults:
    """The per-task fields of a CactoConfig."""

    to_problems: int
    total_updates: int
    td_n: int
    batch_size: int
    buffer_size: int
    actor_weight_decay: float = 1e-3
    critic_weight_decay: float = 1e-1
    to_budget: str = "calibrated"
    to_warm_start_fallback: bool = False
    start_source: str = "distribution"
    gradient_weight: float = 1e3


_PLANNER = TaskDefaults(
    10_000,
    750_000,
    10,
    512,
    2**16,
    critic_weight_decay=1e-2,
    to_budget="naive",
    to_warm_start_fallback=True,
    start_source="actor",
    gradient_weight=10.0,
)

TASK_DEFAULTS: dict[str, TaskDefaults] = {
    # to_budget "naive": the p99 iLQR budget in every TO phase (why: docs/algorithm.md)
    "CactoSingleIntegrator-v0": TaskDefaults(200, 25_000, 25, 2048, 2**16, to_budget="naive"),
    # td_n 200 = T (the authors' code: 50): Monte-Carlo targets, no bootstrap (why: docs/algorithm.md)
    "CactoPointMass-v0": TaskDefaults(300, 30_000, 200, 2048, 2**17),
    "CactoDubinsCar-v0": TaskDefaults(500, 200_000, 50, 2048, 2**16, actor_weight_decay=1e-2),
    "CactoManipulator-v0": TaskDefaults(550, 330_000, 50, 1024, 2**17),
    "CactoReacher-v0": TaskDefaults(250, 150_000, 62, 2048, 2**17),
    # not in the authors' code: the naive budget and fallback, start states from the actor, gradient_weight 10
    # (why: docs/algorithm.md, "The AlienGO planners' row")
    "CactoAlienGoPlanner-v0": _PLANNER,
    # not in the authors' code: v1 (moving target and obstacle) takes v0's row
    "CactoAlienGoPlanner-v1": _PLANNER,
    # not in the authors' code: our choice for the 1-D illustration (horizon 100 steps)
    "CactoToy1D-v0": TaskDefaults(100, 5_000, 25, 512, 2**15),
}

#: A task missing from the table (a third party's): a mid-sized run.
GENERIC = TaskDefaults(200, 20_000, 25, 1024, 2**16)

#: N every iteration, uniform start states, no std-critic: what CACTO and CACTO-SL share.
_FULL_BATCHES = {"reduced_fraction": 1.0, "start_sampling": "uniform", "std_critic": False}

ALGORITHM_PRESETS: dict[str, dict] = {
    "cacto": {"critic_loss": "value", "network": {"critic_activation": "relu"}, **_FULL_BATCHES},
    "cacto-sl": {"critic_loss": "sobolev", "network": {"critic_activation": "siren"}, **_FULL_BATCHES},
    # CACTO-SL's critic, plus the std-critic and the biased, reduced batches (N' = N / 4 of 10 N' candidates)
    "cacto-bic": {
        "critic_loss": "sobolev",
        "network": {"critic_activation": "siren"},
        "reduced_fraction": 0.25,
        "start_sampling": "biased",
        "oversampling": 10,
        "std_critic": True,
    },
}
