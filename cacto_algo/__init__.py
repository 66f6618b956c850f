"""cacto_algo: trajectory optimization (batched iLQR) and the CACTO family of TO-guided RL algorithms.

    import cacto_algo

    result = cacto_algo.train("CactoPointMass-v0", seed=0, run_dir="runs/pm")        # the training loop
    model = cacto_algo.Cacto("CactoPointMass-v0", algo="cacto-sl").learn(minutes=5)  # the notebook facade

The names are imported on first use, so ``import cacto_algo`` stays light (no jax until one is needed).

``cacto_algo.train`` is the training-loop module, made callable: ``cacto_algo.train(task, config, seed, ...)``
calls :func:`cacto_algo.train.train`, and ``cacto_algo.train.load_run`` / ``import cacto_algo.train as m`` still
reach the module. (A package attribute cannot be both the submodule and the function: Python's import system
binds the submodule to it on import, and ``import cacto_algo.train as m`` reads that attribute.)
"""

from __future__ import annotations

import importlib
import sys
import types

_LAZY = {
    "Cacto": ("cacto_algo.facade", "Cacto"),
    "TrainResult": ("cacto_algo.train", "TrainResult"),
    "load_run": ("cacto_algo.train", "load_run"),
    "CactoConfig": ("cacto_algo.config", "CactoConfig"),
}


class _CallableModule(types.ModuleType):
    """The class of the ``cacto_algo.train`` module: calling it calls its ``train`` function."""

    def __call__(self, *args, **kwargs):
        return self.train(*args, **kwargs)


def _train_module() -> types.ModuleType:
    module = importlib.import_module("cacto_algo.train")
    if not isinstance(module, _CallableModule):
        module.__class__ = _CallableModule
    return module


class _Package(types.ModuleType):
    @property
    def train(self):
        """The training loop: call it as the function ``train(task_or_id, config, seed, run_dir, ...)``."""
        return _train_module()

    @train.setter
    def train(self, value):
        # the import system binds the submodule here after importing it; the getter already returns it
        pass


sys.modules[__name__].__class__ = _Package


def __getattr__(name: str):
    if name in _LAZY:
        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'cacto_algo' has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *_LAZY, "train"})


__all__ = ["train", *_LAZY]
