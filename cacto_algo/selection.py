"""The run's best policy, chosen on a validation set that the evaluation never uses.

A later iteration can undo an earlier one (the scores of a run are not monotone in training), so a run keeps,
beside its newest networks, the actor that did best so far on its validation set (``RunConfig.keep_best``):
  validation set    navigation tasks with a Hard Region grid: the grid shifted by half a cell in x and y
                    (``evaluate.hard_region_grid(offset=0.5)``, every second x column, the car's headings from
                    seed 1), none of whose points is an evaluation point; other tasks: ``VALIDATION_STATES``
                    start states drawn with seed 1, as many as the evaluation's (drawn with seed 0);
  validation cost   the mean TO cost from the actor's warm starts on it, with the evaluation's iLQR settings
                    (``evaluate.default_config``): what a user of the warm start pays, no reference needed;
  best policy       the actor of the evaluated iteration with the lowest validation cost so far (ties: the
                    earlier one), written atomically to ``run_dir/best/`` (``cacto_algo.checkpoint``: the actor's
                    layers, the iteration, the update count and the validation cost).
``cacto eval`` scores the best policy when the run has one (``--policy last`` for the newest) and says which.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from cacto_algo import checkpoint, evaluate
from cacto_envs.task import Params, Task

#: Start states of the validation set of a task without a Hard Region grid (drawn with seed 1).
VALIDATION_STATES = 64
#: The run directory's subdirectory that holds the best policy.
BEST_DIR = "best"


def validation_set(task: Task, params: Params, count: int = VALIDATION_STATES) -> np.ndarray:
    """The validation start states [K, n] of a task (see the module docstring); ``count``: how many a task without
    a grid draws."""
    if evaluate.has_hard_region_grid(task):
        grid = evaluate.hard_region_grid(task, params, seed=1, offset=0.5)
        columns = np.round(grid.points[:, 0] - 0.5).astype(int) % 2 == 0
        return np.asarray(grid.x0s[columns])
    return evaluate.sampled_start_states(task, params, count, seed=1)


def validation_cost(task: Task, params: Params, policy, x0s, compact: bool = False) -> float:
    """The mean TO cost from ``policy``'s warm starts on ``x0s`` (evaluation iLQR settings); inf if any is not
    finite."""
    result = evaluate.warmstart_costs(task, policy, x0s, params, config=evaluate.default_config(task, compact=compact))
    cost = np.asarray(result.cost, float)
    return float(np.mean(cost)) if np.all(np.isfinite(cost)) else float("inf")


@dataclasses.dataclass(frozen=True)
class Best:
    """The best policy so far: the actor's layers and where it came from."""

    actor: list
    iteration: int
    updates: int
    validation_cost: float


def save_best(run_dir: str | os.PathLike, best: Best) -> None:
    """Write ``best`` atomically to ``run_dir/best/`` (replacing the previous one)."""
    prog = checkpoint.Progress(iteration=best.iteration, updates=best.updates)
    checkpoint.save(
        Path(run_dir) / BEST_DIR,
        best.actor,
        prog,
        keep=1,
        extra={"validation_cost": best.validation_cost, "kind": "best policy"},
    )


def load_best(run_dir: str | os.PathLike, template_actor) -> Best | None:
    """The best policy of a run (``template_actor``: the actor's layers of the same config), or None if the run
    has none."""
    directory = Path(run_dir) / BEST_DIR
    if not checkpoint.list_checkpoints(directory):
        return None
    actor, prog, extra, _ = checkpoint.load_latest(directory, template_actor)
    return Best(actor=actor, iteration=prog.iteration, updates=prog.updates, validation_cost=extra["validation_cost"])


def improves(best: Best | None, cost: float) -> bool:
    """Whether a validation cost beats the best so far (strictly: ties keep the earlier policy)."""
    return np.isfinite(cost) and (best is None or cost < best.validation_cost)


__all__ = [
    "VALIDATION_STATES",
    "BEST_DIR",
    "Best",
    "validation_set",
    "validation_cost",
    "save_best",
    "load_best",
    "improves",
]
