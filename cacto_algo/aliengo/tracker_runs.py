"""A tracker run directory: its checkpoints, written and read, and the tracking policy it holds (``load_policy``).

Layout (written by :mod:`cacto_algo.aliengo.tracker_train`):

    OUT/checkpoints/ckpt_<epoch:06d>/state.npz       the CaT-PPO snapshot's arrays (``cacto_algo.checkpoint``)
    OUT/checkpoints/ckpt_<epoch:06d>/manifest.json   its counters, and in ``extra``: the run's settings
                                                     (``tracker.run_settings``), the learning curve so far, the
                                                     env steps, the epochs and the elapsed wall time

The snapshot is a pytree of arrays: the learner (``TrainingState``: the PPO networks' parameters, Adam's state,
the observation normalizer), then on MJX the batched Brax env state (the simulations, CaT's running maxima) or on
MuJoCo (C) CaT's running maxima alone (the host env's MuJoCo states are not saved: a resumed run's episodes
start afresh), and the loop's PRNG key. ``cacto_algo.checkpoint`` writes it atomically and verifies it on load
(a truncated or corrupt newest checkpoint falls back to the previous one).

Runs written before this layout hold one pickle, ``OUT/checkpoint.pkl`` (the snapshot, curve, settings, elapsed
time and epochs, its classes then in ``baselines.cat``); :func:`read` reads it when OUT has no ``checkpoints/``,
so such a run still loads and resumes (its next checkpoints use the layout above).
"""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cacto_algo import checkpoint
from cacto_algo.aliengo.tracker import backend_of, cat_spec, config_of, make_policy_fn, task_config_of
from cacto_algo.cat import brax_ppo, host_ppo
from cacto_envs.tasks.aliengo import tracking, tracking_env

CHECKPOINTS = "checkpoints"
LEGACY_CHECKPOINT = "checkpoint.pkl"
#: ``extra["kind"]`` of a tracker checkpoint's manifest.
KIND = "aliengo-tracker-cat-ppo"


@dataclasses.dataclass(frozen=True)
class SavedRun:
    """A tracker run as its newest good checkpoint holds it.

    Attributes:
      snapshot: ``brax_ppo.CaTPPOSnapshot`` (MJX) or ``host_ppo.HostSnapshot`` (MuJoCo), ``env_steps`` an int.
      settings: the run's settings (``tracker.run_settings``).
      curve: the learning curve's rows so far.
      elapsed_s: the wall time of the run so far, across resumes.
      epochs: the epochs done.
      path: the checkpoint read.
    """

    snapshot: object
    settings: dict
    curve: list
    elapsed_s: float
    epochs: int
    path: Path


def snapshot_template(settings: dict):
    """A zero snapshot with the structure of the snapshots of a run with these settings (to load one into)."""
    cfg, spec = config_of(settings), cat_spec()
    if backend_of(settings) == "mjx":
        env = tracking_env.AlienGoTrackingBraxEnv(task_config_of(settings))
        return brax_ppo.snapshot_template(env, spec, cfg)
    return host_ppo.snapshot_template(tracking.OBSERVATION_DIM, tracking.ACTION_DIM, spec, cfg)


def has_checkpoint(run_dir: str | Path) -> bool:
    """Whether ``run_dir`` holds a tracker checkpoint (either layout)."""
    run_dir = Path(run_dir)
    return bool(checkpoint.list_checkpoints(run_dir / CHECKPOINTS)) or (run_dir / LEGACY_CHECKPOINT).is_file()


def save(
    run_dir: str | Path, snapshot, settings: dict, curve: list, elapsed_s: float, epochs: int, keep: int = 2
) -> Path:
    """Write ``snapshot`` and the run's JSON state as ``OUT/checkpoints/ckpt_<epochs>`` (atomically).

    Args:
      run_dir: the run directory.
      snapshot: a ``CaTPPOSnapshot`` or ``HostSnapshot`` (its arrays are copied to the host).
      settings: the run's settings.
      curve: the learning curve so far.
      elapsed_s: the run's wall time so far.
      epochs: the epochs done (names the checkpoint; saving the same epoch again replaces it).
      keep: how many checkpoints to keep.

    Returns:
      The checkpoint's path.
    """
    env_steps = int(snapshot.env_steps)
    cfg = config_of(settings)
    sgd_steps = env_steps // cfg.env_steps_per_training_step * cfg.num_updates_per_batch * cfg.num_minibatches
    progress = checkpoint.Progress(iteration=int(epochs), updates=sgd_steps, wall_seconds=float(elapsed_s))
    extra = {
        "kind": KIND,
        "snapshot": type(snapshot).__name__,
        "env_steps": env_steps,
        "epochs": int(epochs),
        "elapsed_s": float(elapsed_s),
        "settings": settings,
        "curve": curve,
    }
    # as JAX arrays hold them: a Python scalar leaf (e.g. a fresh normalizer's std_eps) in JAX's default dtype
    arrays = jax.tree_util.tree_map(lambda x: np.asarray(jnp.asarray(x)), jax.device_get(tuple(snapshot[:3])))
    return checkpoint.save(Path(run_dir) / CHECKPOINTS, arrays, progress, keep=keep, extra=extra)


class _LegacyUnpickler(pickle.Unpickler):
    # the learner's classes moved from baselines.cat to cacto_algo.cat
    def find_class(self, module, name):
        if module == "baselines.cat" or module.startswith("baselines.cat."):
            module = "cacto_algo.cat" + module[len("baselines.cat") :]
        return super().find_class(module, name)


def _read_legacy(path: Path) -> SavedRun:
    with open(path, "rb") as f:
        saved = _LegacyUnpickler(f).load()
    return SavedRun(saved["snapshot"], saved["settings"], saved["curve"], saved["elapsed_s"], saved["epochs"], path)


def read(run_dir: str | Path) -> SavedRun:
    """The newest good checkpoint of a tracker run directory (or a legacy ``checkpoint.pkl`` file's content).

    Raises:
      FileNotFoundError: no checkpoint there.
      cacto_algo.checkpoint.CheckpointError: no checkpoint verifies.
    """
    run_dir = Path(run_dir)
    if run_dir.is_file():
        return _read_legacy(run_dir)
    directory = run_dir / CHECKPOINTS
    found = checkpoint.list_checkpoints(directory)
    if not found:
        if (run_dir / LEGACY_CHECKPOINT).is_file():
            return _read_legacy(run_dir / LEGACY_CHECKPOINT)
        raise FileNotFoundError(
            f"no tracker checkpoint in {run_dir} (train one with python -m benchmarks.aliengo_tracking --out DIR)"
        )
    # every checkpoint of a run has its settings (a resume must match them): the newest readable manifest's
    settings = None
    for path in reversed(found):
        try:
            settings = checkpoint.read_manifest(path)["extra"]["settings"]
            break
        except (checkpoint.CheckpointError, KeyError):
            continue
    if settings is None:
        raise checkpoint.CheckpointError(f"no readable tracker checkpoint manifest in {directory}")
    template = snapshot_template(settings)
    arrays, _, extra, path = checkpoint.load_latest(directory, tuple(template[:3]))
    snapshot = type(template)(*arrays, int(extra["env_steps"]))
    return SavedRun(snapshot, extra["settings"], extra["curve"], extra["elapsed_s"], extra["epochs"], path)


def load_policy(run: str | Path):
    """The deterministic tracking policy of a tracker run (its directory, or a legacy ``checkpoint.pkl``).

    Returns:
      ``tracking_policy(observation [69]) -> action [12]`` (numpy in, numpy out; jitted), for
      CactoAlienGoTracking-v0 and the hierarchy CactoAlienGo-v0 (``gym.make("CactoAlienGo-v0",
      tracking_policy=...)``); its attribute ``env_steps`` is the env steps it was trained for.

    Raises:
      FileNotFoundError: no checkpoint there.
    """
    saved = read(run)
    ts = saved.snapshot.training_state
    policy = make_policy_fn(config_of(saved.settings))((ts.normalizer_params, ts.params.policy), deterministic=True)
    key = jax.random.PRNGKey(0)  # (a deterministic policy ignores it)
    act = jax.jit(lambda obs: policy(obs, key)[0])

    def tracking_policy(observation):
        return np.asarray(act(jnp.asarray(observation, jnp.float32)))

    tracking_policy.env_steps = int(saved.snapshot.env_steps)
    return tracking_policy


__all__ = [
    "CHECKPOINTS",
    "KIND",
    "LEGACY_CHECKPOINT",
    "SavedRun",
    "has_checkpoint",
    "load_policy",
    "read",
    "save",
    "snapshot_template",
]
