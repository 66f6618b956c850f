"""Snapshots: a run without its replay buffer, small enough to commit, copy between machines and continue.

    cacto snapshot runs/aliengo-v1 benchmarks/results/snapshots/aliengo-v1     # write one (prints its size)
    cacto train CactoAlienGoPlanner-v1 --init-from benchmarks/results/snapshots/aliengo-v1 --out runs/more \
        --minutes 300                                                           # continue it in a new run dir

A snapshot is a run directory (``config.json``, ``provenance.json``, ``metrics.jsonl``, ``checkpoints/``) whose
one checkpoint holds the run's newest good checkpoint with the replay buffer emptied: the networks (critic,
target critic, actor, std-critic), their optimizer states, the input scale, the RNG key and the counters
(iteration, updates, TO problems, wall time) are kept bit for bit; the buffer keeps its capacity and shapes but
holds no sample (size 0, zeros), and the file is compressed, so it costs only what the networks do (e.g. about
1.7 MB for the AlienGO planner against 20 MB for its full checkpoint). ``snapshot.json`` says where it
came from and what was dropped.

Continuing (:func:`restore`, ``cacto train --init-from``) copies the snapshot into a new run directory and
resumes it there (``training.train(resume=True)``): the update schedule goes on from the snapshot's iteration,
the next TO phase refills the buffer (so the continuation is the run's own algorithm, not a bit-for-bit replay
of the run that kept its buffer), and the committed snapshot itself is never written to. Only the run
section (budgets, evaluation period, checkpoints kept) may change, as for any resume.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from pathlib import Path

from cacto_algo import buffer as replay
from cacto_algo import checkpoint, run, training

#: The snapshot's own description (beside the run's files).
MANIFEST = "snapshot.json"
#: The files of a run that a snapshot copies as they are.
RUN_FILES = ("config.json", "provenance.json")


def write(run_dir: str | os.PathLike, out_dir: str | os.PathLike) -> Path:
    """Write the snapshot of the run in ``run_dir`` (its newest good checkpoint) into ``out_dir``.

    Args:
      run_dir: a directory written by ``cacto train`` / ``training.train``.
      out_dir: where the snapshot goes; it must not exist or be empty.

    Returns:
      ``out_dir``.

    Raises:
      FileNotFoundError: ``run_dir`` is not a run directory.
      FileExistsError: ``out_dir`` holds files.
    """
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise FileExistsError(f"{out_dir} exists and is not an empty directory")
    result = training.load_run(run_dir)
    state = result.state
    capacity, state_dim = state.buffer.capacity, state.buffer.data.x.shape[-1]
    emptied = training.TrainState(
        nets=state.nets,
        buffer=replay.empty_buffer(
            capacity,
            state_dim,
            state.buffer.data.x.dtype,
            action_dim=None if state.buffer.data.action is None else state.buffer.data.action.shape[-1],
        ),
        key=state.key,
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    path = checkpoint.save(out_dir / "checkpoints", emptied, result.progress, keep=1, compress=True)
    for name in RUN_FILES:
        if (run_dir / name).is_file():
            shutil.copyfile(run_dir / name, out_dir / name)
    with open(out_dir / run.METRICS_FILE, "w") as f:
        f.writelines(json.dumps(run.json_safe(r)) + "\n" for r in result.metrics)
    run.write_json(
        out_dir / MANIFEST,
        {
            "source_run": str(run_dir),
            "checkpoint": path.name,
            "progress": dataclasses.asdict(result.progress),
            "dropped": f"the replay buffer ({int(state.buffer.size)} of {capacity} samples)",
        },
    )
    return out_dir


def restore(snapshot_dir: str | os.PathLike, run_dir: str | os.PathLike) -> Path:
    """Copy a snapshot into ``run_dir`` (absent or empty), ready for ``training.train(..., resume=True)``.

    Raises:
      FileNotFoundError: ``snapshot_dir`` is not a snapshot (no snapshot.json, config.json or checkpoint).
      FileExistsError: ``run_dir`` holds files.
    """
    snapshot_dir, run_dir = Path(snapshot_dir), Path(run_dir)
    if not (snapshot_dir / MANIFEST).is_file() or not checkpoint.list_checkpoints(snapshot_dir / "checkpoints"):
        raise FileNotFoundError(f"{snapshot_dir} is not a snapshot (written by `cacto snapshot`)")
    if run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
        raise FileExistsError(f"{run_dir} exists and is not an empty directory")
    shutil.copytree(snapshot_dir, run_dir, dirs_exist_ok=True)
    return run_dir


__all__ = ["MANIFEST", "restore", "write"]
