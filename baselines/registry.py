"""The baselines by name: ``registry.get("sb3-ppo")`` -> a :class:`baselines.api.Baseline` (backends load lazily,
so asking for one library never imports the others)."""

from __future__ import annotations

import importlib

from baselines.api import Baseline

#: name -> (module, class). Each module holds its library's hyperparameter table (``HYPERPARAMS``).
BASELINES: dict[str, tuple[str, str]] = {
    "brax-ppo": ("baselines.brax_agents", "BraxPPO"),
    "brax-sac": ("baselines.brax_agents", "BraxSAC"),
    "sb3-ppo": ("baselines.sb3_agents", "SB3PPO"),
    "sb3-sac": ("baselines.sb3_agents", "SB3SAC"),
    "sb3-sac-her": ("baselines.sb3_her", "SB3SACHER"),
    "torchrl-ppo": ("baselines.torchrl_agents", "TorchRLPPO"),
    "torchrl-sac": ("baselines.torchrl_agents", "TorchRLSAC"),
}


def names() -> list[str]:
    """The registered baseline names."""
    return list(BASELINES)


def get(name: str) -> Baseline:
    """A fresh instance of the baseline ``name``.

    Raises:
      KeyError: an unknown name (the message lists the known ones).
    """
    if name not in BASELINES:
        raise KeyError(f"unknown baseline {name!r}; choose one of {', '.join(BASELINES)}")
    module, cls = BASELINES[name]
    return getattr(importlib.import_module(module), cls)()


__all__ = ["BASELINES", "names", "get"]
