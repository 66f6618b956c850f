"""Atomic, verified checkpoints of a training run: everything needed to resume bit-for-bit.

A checkpoint is a directory ``<run>/checkpoints/ckpt_<iteration:06d>/`` with
  state.npz      every array leaf of the state (networks, optimizer states, replay buffer, RNG key),
  manifest.json  the counters (iteration, updates, TO problems, wall time), the leaves' shapes and dtypes, the
                 state's structure, and the SHA-256 of state.npz.
The state is either a JAX pytree (the JAX loop's TrainState: every leaf an array, its structure checked against
a template on load) or a :class:`HostState`, a tree of plain containers whose array leaves are numpy arrays and
whose other leaves are JSON scalars (the TorchRL loop's state_dicts, tensors as numpy arrays): its structure,
scalars included, is written into the manifest and rebuilt on load.
It is written into a temporary sibling directory, flushed to disk, then renamed in one step, so a reader sees
either the whole checkpoint or none of it; older ones beyond ``keep`` are removed only after the new one is in
place. Loading re-hashes state.npz and checks every leaf against a freshly built template of the same config, so
a truncated or corrupt file fails with a :class:`CheckpointError` naming it, and :func:`load_latest` then falls
back to the previous good checkpoint.

Why not Orbax (installed with Flax): its asynchronous, multi-host checkpointer and directory protocol solve a
problem this state (about 10-20 MB on one host) does not have, and it does not verify content on load; a flat
.npz of the leaves plus a hashed manifest is dependency-free, fast, and lets us name the corruption exactly.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import warnings
import zipfile
from pathlib import Path

import jax
import numpy as np

PREFIX = "ckpt_"


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used (missing, truncated, corrupt, or from another configuration)."""


@dataclasses.dataclass(frozen=True)
class HostState:
    """A state that is not a JAX pytree: nested dicts, lists and tuples of numpy arrays and JSON scalars.

    Dict keys may be str or int (a torch optimizer's state is keyed by parameter index); the scalars are None,
    bool, int, float or str. Tuples come back as tuples, lists as lists, every array as a numpy array of its
    dtype and shape.

    Attributes:
      tree: the nested containers.
    """

    tree: object


@dataclasses.dataclass(frozen=True)
class Progress:
    """The host-side counters of a run (JSON in the manifest).

    Attributes:
      iteration: completed iterations (TO phase + update phase).
      updates: completed gradient steps.
      to_problems: TO problems solved so far (all, kept or not).
      to_failed: those dropped as unsuccessful.
      wall_seconds: wall time of the run so far (compilation included), across resumes.
    """

    iteration: int = 0
    updates: int = 0
    to_problems: int = 0
    to_failed: int = 0
    wall_seconds: float = 0.0


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover (platforms without directory fds)
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _encode(tree, arrays: list) -> object:
    """The JSON structure of a HostState tree; its arrays are appended to ``arrays`` (the leaves' order)."""
    if isinstance(tree, np.ndarray):
        arrays.append(tree)
        return {"leaf": len(arrays) - 1}
    if isinstance(tree, dict):
        for k in tree:
            if not isinstance(k, (str, int)) or isinstance(k, bool):
                raise TypeError(f"a HostState dict key must be a str or an int, got {k!r}")
        return {"dict": [[k, _encode(v, arrays)] for k, v in tree.items()]}
    if isinstance(tree, (list, tuple)):
        return {"tuple" if isinstance(tree, tuple) else "list": [_encode(v, arrays) for v in tree]}
    if tree is None or isinstance(tree, (bool, int, float, str)):
        return {"value": tree}
    raise TypeError(f"a HostState holds numpy arrays, containers and JSON scalars, not {type(tree).__name__}")


def _decode(structure, arrays: list) -> object:
    ((kind, body),) = structure.items()
    if kind == "leaf":
        return arrays[body]
    if kind == "dict":
        return {k: _decode(v, arrays) for k, v in body}
    if kind in ("list", "tuple"):
        items = [_decode(v, arrays) for v in body]
        return tuple(items) if kind == "tuple" else items
    return body


def save(
    directory: str | os.PathLike,
    state,
    progress: Progress,
    keep: int = 2,
    extra: dict | None = None,
    compress: bool = False,
) -> Path:
    """Write ``state`` and ``progress`` as ``ckpt_<iteration>`` atomically.

    Args:
      directory: the checkpoints directory (created if missing).
      state: a JAX pytree of arrays (the TrainState) or a :class:`HostState`.
      progress: the counters; ``progress.iteration`` names the checkpoint.
      keep: how many checkpoints to keep (the newest).
      extra: JSON-ready metadata stored in the manifest (e.g. the resolved config).
      compress: write state.npz deflated (``np.savez_compressed``: slower, for snapshots whose emptied buffer
        compresses to nothing); :func:`load` reads either.

    Returns:
      The checkpoint's path.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    structure = None
    if isinstance(state, HostState):
        leaves = []
        structure, treedef = _encode(state.tree, leaves), "host"
    else:
        leaves, treedef = jax.tree_util.tree_flatten(state)
    arrays = {f"leaf_{i:05d}": np.asarray(leaf) for i, leaf in enumerate(leaves)}
    final = directory / f"{PREFIX}{progress.iteration:06d}"
    tmp = directory / f".{final.name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    with open(tmp / "state.npz", "wb") as f:
        (np.savez_compressed if compress else np.savez)(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    manifest = {
        "format": 1,
        "progress": dataclasses.asdict(progress),
        "treedef": str(treedef),
        "leaves": [{"shape": list(a.shape), "dtype": str(a.dtype)} for a in arrays.values()],
        "sha256": _sha256(tmp / "state.npz"),
        "extra": extra or {},
    }
    if structure is not None:
        manifest["structure"] = structure
    with open(tmp / "manifest.json", "w") as f:
        json.dump(manifest, f, indent=1)
        f.flush()
        os.fsync(f.fileno())
    if final.exists():  # a re-run of the same iteration (after a resume): replace it
        shutil.rmtree(final)
    os.replace(tmp, final)
    _fsync_dir(directory)
    for old in list_checkpoints(directory)[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def list_checkpoints(directory: str | os.PathLike) -> list[Path]:
    """The complete checkpoints in ``directory``, oldest first (temporary directories are ignored)."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    found = [p for p in directory.iterdir() if p.is_dir() and p.name.startswith(PREFIX) and p.name[5:].isdigit()]
    return sorted(found, key=lambda p: int(p.name[len(PREFIX) :]))


def read_manifest(path: str | os.PathLike) -> dict:
    """The manifest of a checkpoint; CheckpointError if it is missing or unreadable."""
    path = Path(path)
    try:
        return json.loads((path / "manifest.json").read_text())
    except (OSError, ValueError) as e:
        raise CheckpointError(f"checkpoint {path}: unreadable manifest.json ({e})") from e


def load(path: str | os.PathLike, template=None) -> tuple[object, Progress, dict]:
    """Load a checkpoint: a JAX pytree into the structure of ``template``, a HostState into its own.

    Args:
      path: the checkpoint directory.
      template: for a pytree checkpoint, a pytree built the same way as the saved state (its leaves' shapes and
        dtypes are checked; the state comes back as JAX arrays); None for a HostState checkpoint.

    Returns:
      (state, progress, extra).

    Raises:
      CheckpointError: missing files, a hash mismatch (truncated or corrupt), leaves that do not match the
        template (another configuration or task), or a template given for a HostState checkpoint (or none for a
        pytree checkpoint).
    """
    path = Path(path)
    manifest = read_manifest(path)
    npz = path / "state.npz"
    if not npz.is_file():
        raise CheckpointError(f"checkpoint {path}: state.npz is missing")
    if _sha256(npz) != manifest.get("sha256"):
        raise CheckpointError(
            f"checkpoint {path}: state.npz does not match its recorded SHA-256 (truncated or corrupt)"
        )
    host = "structure" in manifest
    if host != (template is None):
        what = "a host state: load it without a template" if host else "a pytree: loading it needs a template"
        raise CheckpointError(f"checkpoint {path}: its state is {what}")
    count = len(manifest["leaves"])
    if not host:
        t_leaves, t_treedef = jax.tree_util.tree_flatten(template)
        if str(t_treedef) != manifest["treedef"] or len(t_leaves) != count:
            raise CheckpointError(f"checkpoint {path}: its state has another structure than this configuration's")
    try:
        with np.load(npz) as data:
            leaves = [data[f"leaf_{i:05d}"] for i in range(count)]
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise CheckpointError(f"checkpoint {path}: unreadable state.npz ({e})") from e
    if host:
        for i, (leaf, meta) in enumerate(zip(leaves, manifest["leaves"])):
            if list(leaf.shape) != meta["shape"] or str(leaf.dtype) != meta["dtype"]:
                raise CheckpointError(f"checkpoint {path}: leaf {i} does not match its manifest entry")
        return HostState(_decode(manifest["structure"], leaves)), Progress(**manifest["progress"]), manifest["extra"]
    for i, (leaf, ref) in enumerate(zip(leaves, t_leaves)):
        ref = np.asarray(ref)
        if leaf.shape != ref.shape or leaf.dtype != ref.dtype:
            raise CheckpointError(
                f"checkpoint {path}: leaf {i} is {leaf.dtype}{list(leaf.shape)}, this configuration needs "
                f"{ref.dtype}{list(ref.shape)}"
            )
    state = jax.tree_util.tree_unflatten(t_treedef, [jax.numpy.asarray(leaf) for leaf in leaves])
    return state, Progress(**manifest["progress"]), manifest.get("extra", {})


def load_latest(directory: str | os.PathLike, template=None) -> tuple[object, Progress, dict, Path]:
    """Load the newest checkpoint that verifies (:func:`load`, the same ``template``); warn about (and skip)
    newer ones that do not.

    Raises:
      CheckpointError: no checkpoint in ``directory`` verifies.
    """
    found = list_checkpoints(directory)
    if not found:
        raise CheckpointError(f"no checkpoint in {directory}")
    errors = []
    for path in reversed(found):
        try:
            state, progress, extra = load(path, template)
        except CheckpointError as e:
            errors.append(str(e))
            warnings.warn(f"{e}; trying the previous checkpoint", RuntimeWarning, stacklevel=2)
            continue
        return state, progress, extra, path
    raise CheckpointError("no usable checkpoint: " + "; ".join(errors))


__all__ = [
    "CheckpointError",
    "HostState",
    "Progress",
    "save",
    "load",
    "load_latest",
    "list_checkpoints",
    "read_manifest",
]
