"""The run shell shared by every training loop: what a run does around its computation, written once.

A training loop (``cacto_algo.training`` on JAX, ``cacto_algo.torchrl.trainer`` on TorchRL) computes the TO
phases and the updates; this module holds the rest, the same for every backend:

  * the run directory ``run_dir/`` (:class:`RunDir`):
      config.json      {"task", "seed", "config": the nested ``CactoConfig.to_dict()``, ...the backend's keys}
      provenance.json  package versions, git commit, device (``cacto_algo.provenance``)
      metrics.jsonl    one JSON row per iteration (plain JSON: :func:`json_safe`)
      checkpoints/     ``cacto_algo.checkpoint``'s atomic checkpoints;
    a directory "holds a run" once it has a checkpoint; training into it needs ``resume``;
  * the resume rule (:func:`check_resume`): the task, the seed and every config section but the run's budgets
    and bookkeeping (``CactoConfig.run``) must be those of the run being resumed;
  * the seed rule (:func:`check_seed`), the wall-time budget (:class:`Clock`), the updates of an iteration
    (:func:`iteration_updates`), the evaluation schedule (:func:`evaluates`), the progress bar;
  * plain JSON (:func:`json_safe`) written atomically (:func:`write_json`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os
import sys
import time
from pathlib import Path

import numpy as np

from cacto_algo.config import CactoConfig, RunConfig

#: Seeds are drawn from [0, SEED_LIMIT): ``jax.random.PRNGKey`` keeps the low 32 bits of a larger seed (so
#: 2**32 would silently be the run of seed 0) and torch's generators take at most 64 bits.
SEED_LIMIT = 2**32


def json_safe(obj):
    """``obj`` as plain JSON values, recursively.

    Numpy scalars become Python numbers (and numpy booleans Python bools), tuples become lists, and non-finite
    floats (NaN, +-inf, which JSON cannot hold) become None; dicts keep their keys; anything else is returned as
    it is.
    """
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json(path: str | os.PathLike, obj, indent: int | None = 1) -> Path:
    """Write ``json_safe(obj)`` to ``path`` atomically.

    The text goes to a temporary file in the same directory, is flushed to disk, then renamed over ``path`` in
    one step (``os.replace``): a reader sees the old file or the new one, never half of one.

    Returns:
      ``path`` as a Path.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "w") as f:
            f.write(json.dumps(json_safe(obj), indent=indent))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def check_seed(seed) -> int:
    """The seed rule of every run: an integer in [0, 2**32) (``SEED_LIMIT``).

    Python and numpy integers are accepted; ``bool`` (an int subclass, so ``True`` would silently be seed 1) is
    not, nor are floats, strings or None.

    Returns:
      ``seed`` as a Python int.

    Raises:
      ValueError: ``seed`` breaks the rule; the message names the value.
    """
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, numbers.Integral):
        raise ValueError(f"seed must be a non-negative int below 2**32, got {seed!r}")
    if not 0 <= seed < SEED_LIMIT:
        raise ValueError(f"seed must be a non-negative int below 2**32, got {seed!r}")
    return int(seed)


# ---- the run directory -------------------------------------------------------------------------------------

CONFIG_FILE = "config.json"
PROVENANCE_FILE = "provenance.json"
METRICS_FILE = "metrics.jsonl"
CHECKPOINTS = "checkpoints"


@dataclasses.dataclass(frozen=True)
class RunDir:
    """A run directory (see the module docstring): where its files are, reading and writing them.

    Attributes:
      path: the directory.
    """

    path: Path

    def __post_init__(self):
        object.__setattr__(self, "path", Path(self.path))

    @property
    def checkpoints(self) -> Path:
        """The checkpoints directory."""
        return self.path / CHECKPOINTS

    def holds_run(self) -> bool:
        """Whether the directory holds a run (at least one complete checkpoint)."""
        from cacto_algo import checkpoint  # imports jax: not at this module's import (the CLI's start-up)

        return bool(checkpoint.list_checkpoints(self.checkpoints))

    def read_header(self) -> dict:
        """config.json: {"task", "seed", "config", ...}.

        Raises:
          FileNotFoundError: the directory has no config.json.
        """
        return json.loads((self.path / CONFIG_FILE).read_text())

    def read_metrics(self, iterations: int | None = None) -> list[dict]:
        """The rows of metrics.jsonl ([] without one); with ``iterations``, only those of iterations 0 ..
        iterations - 1 (a resumed run drops the rows written after its checkpoint)."""
        path = self.path / METRICS_FILE
        if not path.is_file():
            return []
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        return rows if iterations is None else [r for r in rows if r["iteration"] < iterations]

    def start(self, header: dict, metrics: list[dict]) -> None:
        """Write config.json (``header``), provenance.json, and metrics.jsonl holding ``metrics`` (the rows a
        resumed run keeps; [] for a new run)."""
        from cacto_algo.provenance import provenance

        self.path.mkdir(parents=True, exist_ok=True)
        write_json(self.path / CONFIG_FILE, header)
        write_json(self.path / PROVENANCE_FILE, provenance())
        with open(self.path / METRICS_FILE, "w") as f:
            f.writelines(json.dumps(json_safe(r)) + "\n" for r in metrics)

    def append_metrics(self, row: dict) -> None:
        """Append one row to metrics.jsonl."""
        with open(self.path / METRICS_FILE, "a") as f:
            f.write(json.dumps(json_safe(row)) + "\n")


def open_run(
    run_dir: str | os.PathLike | None, task_id: str, seed: int, config: CactoConfig, resume: bool
) -> RunDir | None:
    """Check that a training call may use ``run_dir``; nothing is written.

    Args:
      run_dir: the run directory (None: a run that writes nothing).
      task_id, seed, config: the run asked for (``config`` a CactoConfig).
      resume: continue the run in ``run_dir`` if it holds one (a new run if it does not).

    Returns:
      The RunDir (None for ``run_dir=None``); ``.holds_run()`` says whether the call resumes.

    Raises:
      ValueError: ``resume`` without a ``run_dir``, or a resume that breaks :func:`check_resume`.
      FileExistsError: ``run_dir`` holds a run and ``resume`` is False.
    """
    if run_dir is None:
        if resume:
            raise ValueError("resume=True needs a run_dir")
        return None
    rd = RunDir(run_dir)
    if rd.holds_run():
        if not resume:
            raise FileExistsError(f"{rd.path} already holds a run; pass resume=True (--resume) or another run_dir")
        check_resume(rd.read_header(), task_id, seed, config)
    return rd


def saved_config(run_dir: str | os.PathLike | None, resume: bool) -> CactoConfig | None:
    """The configuration a run that resumes was started with (its config.json); None for a new run, a run without
    a directory, or a directory that holds no run."""
    if not resume or run_dir is None:
        return None
    rd = RunDir(run_dir)
    if not rd.holds_run():
        return None
    return CactoConfig.from_dict(rd.read_header()["config"])


#: The CactoConfig fields a resumed run may change: the run section's (``config.RunConfig``). The budgets
#: (total_updates, max_minutes) say how long the run goes on; eval_every and keep_checkpoints say what is recorded
#: along the way; none of them changes what an iteration computes.
RESUMABLE_FIELDS = tuple(f.name for f in dataclasses.fields(RunConfig))


def check_resume(saved: dict, task_id: str, seed: int, config: CactoConfig) -> None:
    """The resume rule: a run resumes with its own task, seed and configuration, except the run section
    (:data:`RESUMABLE_FIELDS`), which may change.

    Args:
      saved: the run's config.json (:meth:`RunDir.read_header`); its config in the nested form or the flat form
        of earlier versions, fields added since taking their defaults.
      task_id, seed, config: those of the call that resumes it.

    Raises:
      ValueError: another task or seed, or a config that differs elsewhere (the message names the fields).
    """
    if saved["task"] != task_id or saved["seed"] != seed:
        raise ValueError(f"the run was {saved['task']} seed {saved['seed']}, not {task_id} seed {seed}")
    old, new = CactoConfig.from_dict(saved["config"]).flat_dict(), config.flat_dict()
    diff = [k for k in new if k not in RESUMABLE_FIELDS and old[k] != new[k]]
    if diff:
        raise ValueError(f"cannot resume with another configuration (differs in {', '.join(diff)})")


# ---- the iteration schedule ----------------------------------------------------------------------------------


class Clock:
    """A run's wall time, across resumes.

    Args:
      before: the seconds of the run's earlier sessions (``Progress.wall_seconds`` of its checkpoint).
    """

    def __init__(self, before: float = 0.0):
        self.start = time.perf_counter() - before

    def seconds(self) -> float:
        """The run's wall time so far, earlier sessions included."""
        return time.perf_counter() - self.start

    def out_of_time(self, max_minutes: float | None) -> bool:
        """Whether the wall-time budget ``max_minutes`` (None: none) is spent."""
        return max_minutes is not None and self.seconds() / 60.0 >= max_minutes


def iteration_updates(config: CactoConfig, iteration: int, updates_done: int) -> int:
    """K of iteration ``iteration``: the schedule's (``config.updates_at``), cut to the budget that is left."""
    return min(config.updates_at(iteration), config.total_updates - updates_done)


def evaluates(iteration: int, eval_every: int, last: bool) -> bool:
    """Whether iteration ``iteration`` (0-based) ends with an evaluation: every ``eval_every`` iterations and at
    the last."""
    return (iteration + 1) % eval_every == 0 or last


def iteration_end(prog, iteration: int, phase, done_steps: int, clock: Clock, total_updates: int, stopped: bool):
    """The counters after iteration ``iteration``, and whether it is the run's last.

    Args:
      prog: the counters before it (``checkpoint.Progress``).
      iteration: its index (0-based).
      phase: its TO phase (``cacto_algo.phase.Phase``: ``solved`` problems, of which ``failed`` were dropped).
      done_steps: the gradient steps it did.
      clock: the run's clock (the new counters' ``wall_seconds``).
      total_updates: the run's update budget.
      stopped: the wall-time budget ran out during its update phase.

    Returns:
      (the new ``checkpoint.Progress``, last): last when the run stopped or spent its update budget.
    """
    from cacto_algo import checkpoint  # imports jax: not at this module's import (the CLI's start-up)

    prog = checkpoint.Progress(
        iteration=iteration + 1,
        updates=prog.updates + done_steps,
        to_problems=prog.to_problems + phase.solved,
        to_failed=prog.to_failed + phase.failed,
        wall_seconds=clock.seconds(),
    )
    return prog, stopped or prog.updates >= total_updates


def iteration_row(iteration: int, prog, phase, *, seconds: dict, buffer_size: int, means: dict, extra=None) -> dict:
    """The metrics row of iteration ``iteration``, the same fields in the same order for every backend.

    Fields: iteration, the counters after it (updates, to_problems, to_failed), the TO phase's fields
    (``phase.metrics()``), the backend's ``extra`` fields, the timings ``seconds`` (to_seconds, update_seconds,
    std_seconds), buffer_size, and the means of the update phase's metrics ``means``. The evaluation (``eval``) and
    ``wall_seconds`` (:func:`record_iteration`) are added after.
    """
    return {
        "iteration": iteration,
        "updates": prog.updates,
        "to_problems": prog.to_problems,
        "to_failed": prog.to_failed,
        **phase.metrics(),
        **(extra or {}),
        **seconds,
        "buffer_size": buffer_size,
        **means,
    }


def record_iteration(row: dict, prog, clock: Clock, metrics: list, rd: RunDir | None, save):
    """Close an iteration: stamp the run's wall time on its counters and its row, keep the row in ``metrics``,
    and with a run directory append it to metrics.jsonl and checkpoint with ``save(prog)``.

    Returns:
      The counters with the wall time stamped.
    """
    prog = dataclasses.replace(prog, wall_seconds=clock.seconds())
    row["wall_seconds"] = prog.wall_seconds
    metrics.append(row)
    if rd is not None:
        rd.append_metrics(row)
        save(prog)
    return prog


def progress_bar(total: int, initial: int, enabled: bool, desc: str = "updates"):
    """The run's progress bar over its update budget (tqdm on stderr; disabled: a no-op bar)."""
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=initial,
        unit="upd",
        desc=desc,
        file=sys.stderr,
        disable=not enabled,
        dynamic_ncols=True,
        mininterval=1.0,
    )


__all__ = [
    "SEED_LIMIT",
    "RESUMABLE_FIELDS",
    "Clock",
    "RunDir",
    "check_resume",
    "check_seed",
    "evaluates",
    "iteration_end",
    "iteration_row",
    "iteration_updates",
    "json_safe",
    "open_run",
    "progress_bar",
    "record_iteration",
    "write_json",
]
