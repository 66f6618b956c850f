"""The one interface every RL baseline offers the benchmark runner.

    from baselines import registry
    policy = registry.get("sb3-ppo").train("CactoPointMass-v0", seed=0, budget=Budget(env_steps=200_000),
                                           callback=on_checkpoint)
    actions = policy.act(observations)            # [B, obs_dim] -> [B, m], the env's action space [-1, 1]^m

A baseline is a :class:`Baseline`: ``train(task_id, seed, budget, callback, run_dir=None, resume=False) -> Policy``,
over a real library implementation (Brax, Stable-Baselines3, TorchRL), with the hyperparameters of its data table
(written into every result). Training stops at the first budget reached (env steps or wall seconds, both recorded).

Checkpoints: ``budget.checkpoints`` times along training (evenly in env steps; the last one at the end), the
baseline calls ``callback(Checkpoint, Policy)``, at the first step at or past each checkpoint's step count (a
vectorized collector can pass it by up to num_envs - 1 steps, and one callback then covers every checkpoint it
passed, so there may be fewer calls than ``budget.checkpoints``). The checkpoint at the end of the budget has
``final=True``; a callback returning True stops training right there (that checkpoint stays the last, with
``final=False``). The policy handed to a callback is a snapshot: later training does not change it.
The training clock starts when ``train`` is called (env construction and compilation are training time a user
pays); the time spent inside the callback (the runner's evaluation) and in saving checkpoints is NOT counted in
``Checkpoint.wall_seconds``. ``Checkpoint.updates`` counts gradient steps (optimizer steps of the policy).
When ``run_dir`` is given, each checkpoint's policy is saved there first (``policy_<env_steps>``), so a run can be
inspected or re-evaluated later with :meth:`Baseline.load_policy`.

Resuming a stopped run (``resume=True``, with ``run_dir``): a baseline whose class says ``resumable = True`` also
saves its whole training state in ``run_dir`` at every checkpoint, after the callback has returned (so a run
killed during a callback resumes from the checkpoint before it, and that callback comes again); a backend may save
it a little later, at its next clean point (SB3: the next rollout start), the counters then being the state's own.
A state is ``run_dir/state_<n>/`` (written under a temporary name, then renamed) and ``run_dir/resume.json``
(replaced atomically: it names that directory and holds the counters, :class:`SavedProgress`); the older
``state_<n>`` directories then go, so a kill at any moment leaves one complete state. What a state holds, and what
a resume loses, is the backend's (its module docstring). ``train(..., run_dir=d, resume=True)`` with a saved state
continues it to the same budget: the env steps, the gradient updates and the training seconds go on from the
saved ones (the wall-time budget counts the saved seconds plus the new), and the callbacks come at the checkpoints
not yet passed only; without a saved state it starts afresh. A state saved at the final checkpoint is a finished
run: ``train`` returns its policy without training or calling back. :func:`saved_progress` reads a run
directory's counters (the benchmark runner keeps the rows of the checkpoints its state has passed). The Brax
baselines are not resumable (Brax's ``train`` owns its loop and state; ``baselines.brax_agents`` says why).

A policy is deterministic (the mean action of a stochastic policy) and host-side: numpy in, numpy out.
``cacto_algo.evaluate.policy_rollout(task, policy, x0s, host=True)`` rolls any such policy out through the task's
own dynamics to give TO its warm starts.

A backend implements :meth:`Baseline.hyperparameters` and :meth:`Baseline.fit`; :meth:`Baseline.train` checks the
arguments (one rule for every backend) and calls ``fit``.
"""

from __future__ import annotations

import abc
import contextlib
import dataclasses
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from cacto_algo.run import check_seed

#: The discount of every baseline's row for the cacto tasks: gamma = 1 - 1/H, H the task's horizon (in the comments).
#: The tasks' objective is the undiscounted sum of rewards over H steps ending in a true termination, with the time
#: in the observation, so gamma = 1 would be unbiased, but its value targets span all H steps (high variance, slow
#: bootstrapping); 1 - 1/H gives an effective horizon of one episode and keeps the last step at weight ~ e^-1.
#: A task without a row keeps its library's default.
EPISODE_DISCOUNT: dict[str, float] = {
    "CactoToy1D-v0": 0.99,  # H = 100
    "CactoSingleIntegrator-v0": 0.99,  # H = 100
    "CactoManipulator-v0": 0.99,  # H = 100
    "CactoPointMass-v0": 0.995,  # H = 200
    "CactoDubinsCar-v0": 0.995,  # H = 200
    "CactoReacher-v0": 0.996,  # H = 250
}


@dataclasses.dataclass(frozen=True)
class Budget:
    """When training stops (the first one reached) and how often it checkpoints.

    Attributes:
      env_steps: environment transitions (summed over parallel envs); None: no step limit.
      wall_seconds: training wall time (callbacks excluded); None: no time limit.
      checkpoints: callbacks along training (>= 1), evenly spaced in env steps when ``env_steps`` is set, else
        in wall time.
    """

    env_steps: int | None = None
    wall_seconds: float | None = None
    checkpoints: int = 10

    def __post_init__(self):
        if self.env_steps is None and self.wall_seconds is None:
            raise ValueError("a Budget needs env_steps or wall_seconds (or both)")
        if self.env_steps is not None and (not isinstance(self.env_steps, int) or self.env_steps < 1):
            raise ValueError(f"env_steps must be a positive int, got {self.env_steps!r}")
        if self.wall_seconds is not None and not (self.wall_seconds > 0 and math.isfinite(self.wall_seconds)):
            raise ValueError(f"wall_seconds must be > 0, got {self.wall_seconds!r}")
        if not isinstance(self.checkpoints, int) or self.checkpoints < 1:
            raise ValueError(f"checkpoints must be a positive int, got {self.checkpoints!r}")

    def checkpoint_steps(self) -> list[int] | None:
        """The env-step counts at which to checkpoint (None when the budget is wall time only)."""
        if self.env_steps is None:
            return None
        return [max(1, round(self.env_steps * (i + 1) / self.checkpoints)) for i in range(self.checkpoints)]


@dataclasses.dataclass(frozen=True)
class Checkpoint:
    """Where training stands at a callback: transitions collected, gradient updates done, training wall time."""

    env_steps: int
    updates: int
    wall_seconds: float
    final: bool = False


class TrainingClock:
    """Training wall time (``Checkpoint.wall_seconds``): since construction, minus the time spent inside
    :meth:`paused` blocks (a checkpoint's snapshot, its saving, the user's callback), plus ``offset`` (the training
    seconds of the run this one resumes)."""

    def __init__(self, offset: float = 0.0):
        self._start = time.perf_counter()
        self._paused = 0.0
        self._offset = float(offset)

    def elapsed(self) -> float:
        """The training seconds so far."""
        return self._offset + time.perf_counter() - self._start - self._paused

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        """A block whose time is not training time."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self._paused += time.perf_counter() - t0


class Policy(abc.ABC):
    """A trained, deterministic, host-side policy in the env's action space."""

    #: e.g. "sb3", "torchrl", "brax"
    framework: str = ""

    @abc.abstractmethod
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions [B, m] in [-1, 1] for observations [B, obs_dim] (float32)."""

    def __call__(self, obs) -> np.ndarray:
        """One observation [obs_dim] -> [m], or a batch [B, obs_dim] -> [B, m]."""
        obs = np.asarray(obs, np.float32)
        if obs.ndim == 1:
            return self.act(obs[None])[0]
        return self.act(obs)

    @abc.abstractmethod
    def save(self, path: str | os.PathLike) -> Path:
        """Write the policy under ``path`` (a directory or file the backend chooses); returns what was written."""

    def save_compact(self, path: str | os.PathLike) -> Path:
        """Write the smallest form of the policy that :meth:`load` reads back acting the same (the kept policy of
        a finished benchmark cell); by default :meth:`save`'s. A backend whose saved model carries more than the
        actor (SB3 SAC: the critics, the optimizers) writes the actor only."""
        return self.save(path)

    @classmethod
    @abc.abstractmethod
    def load(cls, path: str | os.PathLike, task_id: str) -> Policy:
        """A policy written by :meth:`save`."""


Callback = Callable[[Checkpoint, Policy], "bool | None"]


# ---- resumable training states (see the module docstring) ----------------------------------------------------------

#: the file of a run directory that names its newest training state
RESUME_FILE = "resume.json"
_STATE_PREFIX = "state_"


@dataclasses.dataclass(frozen=True)
class SavedProgress:
    """The counters of a saved training state (``run_dir/resume.json``).

    Attributes:
      baseline, task_id, seed: what was trained (a resume must ask for the same).
      env_steps, updates, wall_seconds: the state's counters (``Checkpoint``'s: those of its checkpoint, or a
        little later when the backend saves it at its next clean point).
      final: the state is the run's final checkpoint (a finished run).
      checkpoints_passed: how many checkpoints the run had called back (the resumed run calls back only at the
        later ones).
      state: the state's directory name in the run directory.
      extra: the backend's own entries (JSON).
    """

    baseline: str
    task_id: str
    seed: int
    env_steps: int
    updates: int
    wall_seconds: float
    final: bool
    checkpoints_passed: int
    state: str
    extra: dict = dataclasses.field(default_factory=dict)


def saved_progress(run_dir: str | os.PathLike) -> SavedProgress | None:
    """The newest training state's counters in ``run_dir`` (None: no state saved there)."""
    path = Path(run_dir) / RESUME_FILE
    if not path.is_file():
        return None
    saved = SavedProgress(**json.loads(path.read_text()))
    return saved if (Path(run_dir) / saved.state).is_dir() else None


def save_state(
    run_dir: Path,
    baseline: str,
    task_id: str,
    seed: int,
    counters: Checkpoint,
    checkpoints_passed: int,
    write: Callable[[Path], None],
    **extra,
) -> Path:
    """Save a training state atomically (see the module docstring); returns its directory.

    ``counters`` are the state's (env steps, updates, training seconds, final); ``checkpoints_passed`` how many
    checkpoints have called back. ``write(directory)`` fills a fresh, empty directory with the backend's files
    (nothing for a final state: a finished run needs only its ``policy_<env_steps>``); it is renamed to
    ``run_dir/state_<n>`` (n one more than the newest), ``resume.json`` is replaced to name it, then the older
    states are removed.
    """
    run_dir = Path(run_dir)
    previous = saved_progress(run_dir)
    n = 1 + (int(previous.state.removeprefix(_STATE_PREFIX)) if previous is not None else 0)
    tmp = run_dir / f".{_STATE_PREFIX}{n}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    if not counters.final:
        write(tmp)
    final_dir = run_dir / f"{_STATE_PREFIX}{n}"
    shutil.rmtree(final_dir, ignore_errors=True)  # a leftover of a run killed between these two renames
    os.replace(tmp, final_dir)
    meta = SavedProgress(
        baseline=baseline,
        task_id=task_id,
        seed=int(seed),
        env_steps=int(counters.env_steps),
        updates=int(counters.updates),
        wall_seconds=float(counters.wall_seconds),
        final=bool(counters.final),
        checkpoints_passed=int(checkpoints_passed),
        state=final_dir.name,
        extra=dict(extra),
    )
    pointer = run_dir / f".{RESUME_FILE}.tmp"
    pointer.write_text(json.dumps(dataclasses.asdict(meta), indent=1))
    os.replace(pointer, run_dir / RESUME_FILE)
    for old in run_dir.glob(f"{_STATE_PREFIX}*"):
        if old.name != final_dir.name:
            shutil.rmtree(old, ignore_errors=True)
    return final_dir


class Baseline(abc.ABC):
    """An RL algorithm of one library (see the module docstring)."""

    #: the runner's name, e.g. "sb3-ppo"
    name: str = ""
    library: str = ""
    algorithm: str = ""
    #: the Policy subclass this baseline's ``train`` returns (and :meth:`load_policy` reads)
    policy_class: type[Policy] | None = None
    #: whether ``train(..., run_dir=d, resume=True)`` continues a stopped run from its last checkpoint (the module
    #: docstring); False: the backend cannot save its training state (its docstring says why)
    resumable: bool = False

    def load_policy(self, path: str | os.PathLike, task_id: str) -> Policy:
        """A policy this baseline saved (a checkpoint ``run_dir/policy_<env_steps>`` or ``Policy.save``'s output)."""
        if self.policy_class is None:
            raise NotImplementedError(f"{type(self).__name__} declares no policy_class")
        return self.policy_class.load(path, task_id)

    @abc.abstractmethod
    def hyperparameters(self, task_id: str) -> dict:
        """The resolved hyperparameters for a task (the data table's row: library defaults, task overrides)."""

    def train(
        self,
        task_id: str,
        seed: int,
        budget: Budget,
        callback: Callback | None = None,
        run_dir: str | os.PathLike | None = None,
        resume: bool = False,
    ) -> Policy:
        """Train on ``task_id`` until the budget is spent; returns the final policy (see the module docstring).

        Args:
          task_id: a registered task id.
          seed: an int in [0, 2**32) (``cacto_algo.run.check_seed``); what it seeds is the backend's (its
            ``fit`` says).
          budget: env steps and/or training wall seconds (the first reached ends training), and the checkpoints.
          callback: ``callback(Checkpoint, Policy)`` at each checkpoint; returning True stops training there.
          run_dir: when given, created, and each checkpoint's policy is saved there first (``policy_<env_steps>``);
            a resumable baseline also saves its training state there (``state_<n>/``, ``resume.json``).
          resume: continue the run saved in ``run_dir`` (same baseline, task and seed) from its last checkpoint;
            without a saved state there, start afresh. Default False: a fresh run (a state there is overwritten).

        Raises:
          ValueError or gymnasium.error.NameNotFound: an unknown task id (as :meth:`hyperparameters` raises it);
            a seed that breaks the seed rule.
          TypeError: ``budget`` is not a :class:`Budget`, or ``callback`` is not callable.
          ValueError: ``resume`` without ``run_dir``, on a baseline that is not :attr:`resumable`, or with a state
            of another baseline, task or seed.
        """
        hyperparameters = self.hyperparameters(task_id)
        seed = check_seed(seed)
        if not isinstance(budget, Budget):
            raise TypeError(f"budget must be a baselines.api.Budget, got {type(budget).__name__}")
        if callback is not None and not callable(callback):
            raise TypeError(f"callback must be callable or None, got {type(callback).__name__}")
        saved = None
        if resume:
            if run_dir is None:
                raise ValueError("resume=True needs the run_dir to resume from")
            if not self.resumable:
                raise ValueError(f"{self.name} cannot resume a run ({type(self).__name__}.resumable is False)")
            saved = saved_progress(run_dir)
            if saved is not None and (saved.baseline, saved.task_id, saved.seed) != (self.name, task_id, seed):
                raise ValueError(
                    f"{run_dir} holds a state of {saved.baseline} on {saved.task_id} seed {saved.seed}, "
                    f"not of {self.name} on {task_id} seed {seed}"
                )
        if run_dir is not None:
            run_dir = Path(run_dir)
            run_dir.mkdir(parents=True, exist_ok=True)
            if saved is None:  # a fresh run: an old state must not be taken for this run's
                (run_dir / RESUME_FILE).unlink(missing_ok=True)
        if saved is not None and saved.final:  # a finished run: its final policy
            return self.load_policy(run_dir / f"policy_{saved.env_steps}", task_id)
        return self.fit(task_id, seed, budget, hyperparameters, callback, run_dir, saved)

    @abc.abstractmethod
    def fit(
        self,
        task_id: str,
        seed: int,
        budget: Budget,
        hyperparameters: dict,
        callback: Callback | None,
        run_dir,
        saved: SavedProgress | None = None,
    ) -> Policy:
        """The backend's training run, called by :meth:`train` with checked arguments (call ``train``, not this).

        Args:
          task_id: a known task id.
          seed: a valid seed (a Python int).
          budget: a :class:`Budget`.
          hyperparameters: ``self.hyperparameters(task_id)``.
          callback: a callable or None.
          run_dir: an existing directory (a Path) or None.
          saved: the state to resume (in ``run_dir``; not a final one), or None: a fresh run. Only a
            :attr:`resumable` backend gets one.
        """


__all__ = [
    "EPISODE_DISCOUNT",
    "Budget",
    "Checkpoint",
    "TrainingClock",
    "Policy",
    "Callback",
    "Baseline",
    "RESUME_FILE",
    "SavedProgress",
    "saved_progress",
    "save_state",
]
