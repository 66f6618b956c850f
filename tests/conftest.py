"""Shared test setup: keep torch to one thread, import the third-party task so every registry-wide test
covers it, and expose the task ids."""

import os

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

try:  # torch on a shared 2-core machine: one thread, or SB3/TorchRL run 6-10x slower
    import torch

    torch.set_num_threads(1)
except ImportError:  # pragma: no cover
    pass

import cacto_envs  # noqa: E402,F401  (registers the Cacto* tasks)
import tests.thirdparty.pendulum  # noqa: E402,F401  (registers ThirdPartyPendulum-v0 via register_task only)

THIRD_PARTY_ID = "ThirdPartyPendulum-v0"

#: Registry tasks whose registry-wide cases run in the slow run only (``pytest -m slow``): the two step planners
#: (their registry-wide cases compile for ~80 s; tests/test_aliengo_planner.py covers them in the default run).
SLOW_REGISTRY_IDS = ("CactoAlienGoPlanner-v0", "CactoAlienGoPlanner-v1")


def registry_params(task_ids, slow=SLOW_REGISTRY_IDS):
    """``task_ids`` as pytest params, those in ``slow`` marked slow (for ``@pytest.mark.parametrize``)."""
    import pytest

    return [pytest.param(t, marks=pytest.mark.slow) if t in slow else t for t in task_ids]
