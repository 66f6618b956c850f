"""Shared test setup: keep torch to one thread, import the third-party task so every registry-wide test
covers it, and expose the task ids."""

import os

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
# One persistent JAX compilation cache for the test run (both xdist workers and the CLI tests' subprocesses read
# these variables): many tests compile the same programs (a task's rollout, derivatives, iLQR loop) under new jit
# wrappers, and a program compiled once is then loaded from disk. Keys include the program and the jax/XLA
# versions, so a stale entry is never used; the folder is pytest's own cache (ignored by git).
_JAX_CACHE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".pytest_cache", "jax")
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", _JAX_CACHE)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

try:  # torch on a shared 2-core machine: one thread, or SB3/TorchRL run 6-10x slower
    import torch

    torch.set_num_threads(1)
except ImportError:  # pragma: no cover
    pass

import cacto_envs  # noqa: E402,F401  (registers the Cacto* tasks)
import tests.thirdparty.pendulum  # noqa: E402,F401  (registers ThirdPartyPendulum-v0 via register_task only)

THIRD_PARTY_ID = "ThirdPartyPendulum-v0"
