"""``Cacto``: the training loop behind a small object, for notebooks and scripts.

    from cacto_algo import Cacto

    model = Cacto("CactoPointMass-v0", algo="cacto-bic", seed=0).learn(minutes=5)
    action = model.policy(obs)          # Gymnasium actions in [-1, 1], one observation or a batch
    model.learn(total_updates=2000)     # continues the same run (resumed from its last checkpoint)
    model.save("runs/pm")               # config.json, metrics.jsonl, the newest checkpoint
    model = Cacto.load("runs/pm")
    rows = model.evaluate()             # {"policy": {...}, "naive": {...}, ...}, as in metrics.jsonl

A ``Cacto`` is one run directory: the one given, or a temporary one (removed with the object) when none is.
Every ``learn`` is ``cacto_algo.train(..., run_dir, resume=True)`` with a larger budget, so a run learned in
several calls is the run learned in one (the training loop's resume is bit-for-bit).
"""

from __future__ import annotations

import functools
import os
import shutil
import tempfile
import weakref
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cacto_algo import checkpoint, networks, run, training
from cacto_algo.config import DEFAULT_ALGO, CactoConfig

#: The files of a run directory that ``save`` copies (when present), besides the newest checkpoint.
RUN_FILES = ("config.json", "provenance.json", "metrics.jsonl", "eval.json")


@functools.partial(jax.jit, static_argnames=("config",))
def _act(config, actor, normalizer, obs):
    return jnp.clip(networks.actor_policy(config, actor, normalizer, obs), -1.0, 1.0)


class Cacto:
    """A CACTO-family policy on one task, trained by the CACTO loop (see the module docstring).

    Args:
      task_id: a registered task id (``cacto_envs.list_tasks()``, third-party tasks included).
      algo: "cacto", "cacto-sl" or "cacto-bic" (the default).
      seed: the run's seed.
      run_dir: where the run lives (config, metrics, checkpoints); None: a temporary directory, removed when the
        object is garbage-collected (use :meth:`save` to keep the run).
      config: a full CactoConfig instead of ``CactoConfig.for_task(task_id, algo, **config_overrides)``.
      **config_overrides: CactoConfig fields, e.g. ``to_problems=100, batch_size=512``.

    Raises:
      gymnasium.error.NameNotFound: an unknown task id.
      ValueError: an unknown algo or a bad config value.
    """

    def __init__(
        self,
        task_id: str,
        algo: str = DEFAULT_ALGO,
        seed: int = 0,
        run_dir: str | os.PathLike | None = None,
        config: CactoConfig | None = None,
        **config_overrides,
    ):
        import cacto_envs

        self.task = cacto_envs.make_task(task_id)
        self.task_id = self.task.id
        self.params = self.task.default_params()
        if config is None:
            config = CactoConfig.for_task(self.task_id, algo, **config_overrides)
        elif config_overrides:
            config = config.replace(**config_overrides)
        self.config = config
        self.seed = run.check_seed(seed)
        if run_dir is None:
            run_dir = tempfile.mkdtemp(prefix="cacto-run-")
            self._cleanup = weakref.finalize(self, shutil.rmtree, run_dir, True)
        self.run_dir = Path(run_dir)
        self.result: training.TrainResult | None = None
        self._fresh_nets = None
        self._evalset = None

    def __repr__(self) -> str:
        updates = 0 if self.result is None else self.result.progress.updates
        return f"Cacto({self.task_id!r}, algo={self.config.algo!r}, seed={self.seed}, updates={updates})"

    # ---- training ------------------------------------------------------------------------------------------

    def learn(self, total_updates: int | None = None, minutes: float | None = None, progress: bool = True) -> Cacto:
        """Train for ``total_updates`` more gradient steps and/or ``minutes`` more minutes; returns self.

        Args:
          total_updates: the gradient steps this call adds (default: the config's ``total_updates`` on the first
            call; on a later call, the same number again).
          minutes: a wall-time budget for this call (training stops after the first update chunk past it);
            None: no time limit.
          progress: show the training loop's progress bar.

        Raises:
          ValueError: a non-positive budget; FileExistsError: the first ``learn`` into a ``run_dir`` that already
            holds a run of another object (load it with :meth:`load` instead).
        """
        if total_updates is not None and (
            not isinstance(total_updates, int) or isinstance(total_updates, bool) or total_updates < 1
        ):
            raise ValueError(f"total_updates must be a positive int, got {total_updates!r}")
        if minutes is not None and not minutes > 0:
            raise ValueError(f"minutes must be > 0, got {minutes!r}")
        done_updates = 0 if self.result is None else self.result.progress.updates
        done_minutes = 0.0 if self.result is None else self.result.progress.wall_seconds / 60.0
        more = self.config.total_updates if total_updates is None else total_updates
        budget = {
            "total_updates": done_updates + more,
            "max_minutes": None if minutes is None else done_minutes + minutes,
        }
        config = self.config.replace(**budget)
        self.result = training.train(
            self.task,
            config,
            seed=self.seed,
            run_dir=self.run_dir,
            resume=self.result is not None,
            progress=progress,
            params=self.params,
        )
        self.config = config
        return self

    # ---- acting --------------------------------------------------------------------------------------------

    @property
    def nets(self):
        """The current networks (fresh, untrained ones before the first ``learn``)."""
        if self.result is not None:
            return self.result.state.nets
        if self._fresh_nets is None:
            self._fresh_nets = training.init_state(self.task, self.params, self.config, self.seed).nets
        return self._fresh_nets

    def policy(self, obs) -> np.ndarray:
        """The actor's action for an observation [obs_dim] or a batch [B, obs_dim] (numpy or jax).

        Returns:
          float32 actions in the Gymnasium action space [-1, 1]: [m] for one observation, [B, m] for a batch.

        Raises:
          ValueError: a wrong shape, or a non-finite observation.
        """
        obs_dim = self.task.observation_dim
        arr = np.asarray(obs, dtype=np.float32)
        if arr.ndim not in (1, 2) or arr.shape[-1] != obs_dim:
            raise ValueError(
                f"{self.task_id} observations have shape [{obs_dim}] (or a batch [B, {obs_dim}]), got {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError("the observation holds NaN or infinite values")
        nets = self.nets
        batch = arr[None] if arr.ndim == 1 else arr
        actions = np.asarray(_act(self.config.network, nets.actor, nets.normalizer, jnp.asarray(batch)), np.float32)
        return actions[0] if arr.ndim == 1 else actions

    __call__ = policy

    # ---- evaluation ----------------------------------------------------------------------------------------

    def evaluate(self) -> dict:
        """The evaluation rows of the current policy: TO warm-started by it on the task's evaluation set (the
        Hard Region grid of a navigation task), next to the reference rows.

        Returns:
          {"policy": {"mean_cost", "best_basin_rate", "gap_closed", "success_rate", "n", "policy_alone_cost",
          "seconds"}, "naive": {...}, ...} (plain floats; R and G are NaN without a reference optimum).
        """
        if self._evalset is None:
            self._evalset = training.evaluation_set(self.task, self.params)
        rows, _ = training.evaluate_policy(self.task, self.params, self.config, self.nets, self._evalset)
        return rows

    # ---- saving and loading --------------------------------------------------------------------------------

    def save(self, directory: str | os.PathLike) -> Path:
        """Copy the run (config.json, metrics.jsonl, provenance, the newest checkpoint) into ``directory``.

        Raises:
          RuntimeError: nothing learned yet; FileExistsError: ``directory`` already holds another run.
        """
        if self.result is None:
            raise RuntimeError("nothing to save: call learn() first")
        directory = Path(directory)
        if directory.resolve() == self.run_dir.resolve():
            return directory
        if checkpoint.list_checkpoints(directory / "checkpoints"):
            raise FileExistsError(f"{directory} already holds a run")
        newest = checkpoint.list_checkpoints(self.run_dir / "checkpoints")[-1]
        (directory / "checkpoints").mkdir(parents=True, exist_ok=True)
        for name in RUN_FILES:
            if (self.run_dir / name).is_file():
                shutil.copy2(self.run_dir / name, directory / name)
        # copy under a temporary name, then rename: a reader never sees half a checkpoint
        tmp = directory / "checkpoints" / f".tmp_{newest.name}"
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(newest, tmp)
        os.replace(tmp, directory / "checkpoints" / newest.name)
        return directory

    @classmethod
    def load(cls, directory: str | os.PathLike) -> Cacto:
        """A saved (or any) run directory as a Cacto; a later ``learn`` continues that run in that directory.

        Raises:
          FileNotFoundError: ``directory`` is not a run directory.
        """
        result = training.load_run(directory)
        model = cls(result.task_id, seed=result.seed, run_dir=directory, config=result.config)
        model.result = result
        return model


__all__ = ["Cacto"]
