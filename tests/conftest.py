"""Shared test setup: keep torch to one thread, share JAX's compiled programs between the test processes, import
the third-party task so every registry-wide test covers it, and expose the task ids."""

import os
import shutil
import tempfile

import pytest

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
# Most of the test time is XLA compiling programs that then run for a fraction of a second: LLVM's level 1 instead
# of its default 2 compiles the iLQR loop ~22% faster (Toy1D, 16 problems: 16.5 s -> 12.9 s) and ran it as fast
# (level 0 compiles faster still but runs 4x slower). Tests only; set XLA_FLAGS yourself to override.
if "XLA_FLAGS" not in os.environ:
    os.environ["XLA_FLAGS"] = "--xla_backend_optimization_level=1"

try:  # torch on a shared 2-core machine: one thread, or SB3/TorchRL run 6-10x slower
    import torch

    torch.set_num_threads(1)
except ImportError:  # pragma: no cover
    pass

import cacto_envs  # noqa: E402,F401  (registers the Cacto* tasks)
import tests.thirdparty.pendulum  # noqa: E402,F401  (registers ThirdPartyPendulum-v0 via register_task only)

THIRD_PARTY_ID = "ThirdPartyPendulum-v0"

#: Registry tasks whose registry-wide cases (the conformance suites, the torch and CasADi views) run in the slow run
#: only (``pytest -m slow``), so that the default run fits 10 minutes on 2 cores: the three step planners (their
#: cases compile for ~80 s; tests/test_aliengo_planner.py covers them in the default run) and the three costliest
#: of the rest to compile, the car and the two MuJoCo arms (~40% of the registry-wide time; their own tests,
#: tests/test_arms_mujoco.py, tests/test_new_tasks.py, tests/test_evaluate.py, stay in the default run). The
#: default run keeps the registry-wide cases of the point mass, the single integrator, the 1-D toy and the
#: third-party task registered from outside (tests/thirdparty): every code path of the views, on fewer tasks. The
#: finite-difference check of every task's derivatives keeps all but the planners (``PLANNER_IDS``).
PLANNER_IDS = ("CactoAlienGoPlanner-v0", "CactoAlienGoPlanner-v1", "CactoAlienGoPlanner-v2")
SLOW_REGISTRY_IDS = (
    *PLANNER_IDS,
    "CactoDubinsCar-v0",
    "CactoManipulator-v0",
    "CactoReacher-v0",
)


def registry_params(task_ids, slow=SLOW_REGISTRY_IDS):
    """``task_ids`` as pytest params, those in ``slow`` marked slow (for ``@pytest.mark.parametrize``)."""
    import pytest

    return [pytest.param(t, marks=pytest.mark.slow) if t in slow else t for t in task_ids]


#: The environment variable naming the test run's JAX compilation cache (set by the controlling process).
JAX_CACHE_ENV = "CACTO_TEST_JAX_CACHE"


def pytest_configure(config):
    """One JAX persistent compilation cache per test run, shared by the pytest-xdist workers.

    Most of the test time is XLA compiling; the workers (and tests within one, where each builds its own jitted
    closure of the same program) compile many identical programs, which the cache compiles once. The controlling
    process makes a fresh directory (so a run never reads a previous run's programs) before the workers start, and
    they inherit it through the environment; ``pytest_unconfigure`` removes it. Set ``CACTO_TEST_JAX_CACHE`` to a
    directory of your own to keep (and reuse) the programs across runs, or to ``off`` for no cache.
    """
    if os.environ.get(JAX_CACHE_ENV) == "off":
        return
    if not hasattr(config, "workerinput") and JAX_CACHE_ENV not in os.environ:
        os.environ[JAX_CACHE_ENV] = tempfile.mkdtemp(prefix="cacto-test-jax-cache-")
        config._cacto_jax_cache_owned = os.environ[JAX_CACHE_ENV]
    import jax

    jax.config.update("jax_compilation_cache_dir", os.environ[JAX_CACHE_ENV])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def pytest_unconfigure(config):
    owned = getattr(config, "_cacto_jax_cache_owned", None)
    if owned:
        shutil.rmtree(owned, ignore_errors=True)
        os.environ.pop(JAX_CACHE_ENV, None)


@pytest.fixture(scope="module")
def small_generic_eval_set():
    """16 sampled evaluation states instead of ``training.GENERIC_EVAL_STATES`` (64) for a module's tests: a tiny
    run's evaluations then reuse its TO phases' compiled batch (16 problems; speed only). Use it with
    ``pytestmark = pytest.mark.usefixtures("small_generic_eval_set")``."""
    from cacto_algo import training

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(training, "GENERIC_EVAL_STATES", 16)
        yield
