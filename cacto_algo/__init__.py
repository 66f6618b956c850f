"""cacto_algo: trajectory optimization (batched iLQR) and the CACTO family of TO-guided RL algorithms.

    import cacto_algo

    result = cacto_algo.train("CactoPointMass-v0", seed=0, run_dir="runs/pm")        # the training loop
    model = cacto_algo.Cacto("CactoPointMass-v0", algo="cacto-sl").learn(minutes=5)  # the notebook facade

The names are imported on first use, so ``import cacto_algo`` stays light (no jax until one is needed). The
training loop lives in ``cacto_algo.training`` (a module named ``train`` would be shadowed by this function).
"""

from __future__ import annotations

import importlib

_LAZY = {
    "train": ("cacto_algo.training", "train"),
    "load_run": ("cacto_algo.training", "load_run"),
    "TrainResult": ("cacto_algo.training", "TrainResult"),
    "Cacto": ("cacto_algo.facade", "Cacto"),
    "CactoConfig": ("cacto_algo.config", "CactoConfig"),
}


def __getattr__(name: str):
    if name in _LAZY:
        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'cacto_algo' has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *_LAZY})


__all__ = list(_LAZY)
