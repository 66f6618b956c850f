"""Checkpoints of a TorchRL run through ``cacto_algo.checkpoint``: the same files, atomicity and keep-N rule as the
JAX loop's.

A TorchRL run's state is its components' ``state_dict``s (the loss modules with the critic, target critic, actor and
std-critic weights, the three AdamW optimizers, the replay buffer with its storage and sampler state), the replay
buffer's torch generator state and the collector's JAX key and phase counter. They are written as one
``checkpoint.HostState``: every tensor a numpy leaf of state.npz (same dtype and shape), every other value (step
counts, learning rates, flags) in the manifest's structure, so loading gives back the same tensors bit for bit
and the resumed run is the uninterrupted one.
"""

from __future__ import annotations

import collections
import os
from pathlib import Path

import numpy as np
import torch

from cacto_algo import checkpoint

#: The first item of the tuples that stand for torch objects other than tensors (sizes, devices, dtypes, the
#: ``_metadata`` of a state_dict) in a HostState: (TAG, kind, payload).
TAG = "cacto_algo.torchrl.checkpoints"


def _to_numpy(tree):
    """A torch state as a HostState tree: tensors as numpy arrays, torch objects as tagged tuples."""
    if isinstance(tree, torch.Tensor):
        return tree.detach().cpu().numpy()
    if isinstance(tree, torch.Size):
        return (TAG, "size", list(tree))
    if isinstance(tree, torch.device):
        return (TAG, "device", str(tree))
    if isinstance(tree, torch.dtype):
        return (TAG, "dtype", str(tree).removeprefix("torch."))
    if isinstance(tree, dict):
        items = {k: _to_numpy(v) for k, v in tree.items()}
        metadata = getattr(tree, "_metadata", None)  # a state_dict's versions, a TensorDict's batch size and device
        return items if metadata is None else (TAG, "state_dict", items, _to_numpy(dict(metadata)))
    if isinstance(tree, (list, tuple)):
        return type(tree)(_to_numpy(v) for v in tree)
    return tree


def _to_torch(tree):
    """The inverse of :func:`_to_numpy`."""
    if isinstance(tree, np.ndarray):
        return torch.from_numpy(tree)
    if isinstance(tree, dict):
        return {k: _to_torch(v) for k, v in tree.items()}
    if isinstance(tree, tuple) and tree and isinstance(tree[0], str) and tree[0] == TAG:
        kind = tree[1]
        if kind == "size":
            return torch.Size(tree[2])
        if kind == "device":
            return torch.device(tree[2])
        if kind == "dtype":
            return getattr(torch, tree[2])
        state = collections.OrderedDict(_to_torch(tree[2]))
        state._metadata = collections.OrderedDict(_to_torch(tree[3]))
        return state
    if isinstance(tree, (list, tuple)):
        return type(tree)(_to_torch(v) for v in tree)
    return tree


def components_state(c) -> checkpoint.HostState:
    """The state of a run's components (a ``trainer.TorchRLComponents``) as a HostState (see the module
    docstring)."""
    optimizers = {"critic": c.critic_opt.state_dict(), "actor": c.actor_opt.state_dict()}
    tensors = {
        "loss": c.loss.state_dict(),
        "optimizers": optimizers,
        "buffer": c.buffer.state_dict(),
        "buffer_rng": c.buffer._rng.get_state(),
    }
    if c.std_loss is not None:
        tensors["std_loss"] = c.std_loss.state_dict()
        optimizers["std"] = c.std_opt.state_dict()
    return checkpoint.HostState({"torch": _to_numpy(tensors), "collector": c.collector.state_dict()})


def restore_components(c, state: checkpoint.HostState) -> None:
    """Load a state written by :func:`components_state` into freshly built components of the same run."""
    tensors = _to_torch(state.tree["torch"])
    c.loss.load_state_dict(tensors["loss"])
    c.critic_opt.load_state_dict(tensors["optimizers"]["critic"])
    c.actor_opt.load_state_dict(tensors["optimizers"]["actor"])
    c.buffer.load_state_dict(tensors["buffer"])
    c.buffer._rng.set_state(tensors["buffer_rng"])
    c.collector.load_state_dict(state.tree["collector"])
    if c.std_loss is not None:
        c.std_loss.load_state_dict(tensors["std_loss"])
        c.std_opt.load_state_dict(tensors["optimizers"]["std"])


def save(directory: str | os.PathLike, c, progress: checkpoint.Progress, keep: int, extra: dict | None = None) -> Path:
    """``checkpoint.save`` of the components' state: ``ckpt_<iteration>`` written atomically, the newest ``keep``
    kept."""
    return checkpoint.save(directory, components_state(c), progress, keep=keep, extra=extra)


def load_latest(directory: str | os.PathLike, c) -> checkpoint.Progress:
    """Restore the components from the newest checkpoint that verifies (``checkpoint.load_latest``); returns its
    counters.

    Raises:
      CheckpointError: no checkpoint in ``directory`` verifies, or ``directory`` holds only the ``.pt``
        checkpoints of earlier versions (which this version does not read).
    """
    directory = Path(directory)
    if not checkpoint.list_checkpoints(directory) and any(directory.glob("ckpt_*.pt")):
        raise checkpoint.CheckpointError(
            f"{directory} holds .pt checkpoints of an earlier cacto version, which this one does not read"
        )
    state, progress, _, _ = checkpoint.load_latest(directory)
    restore_components(c, state)
    return progress


__all__ = ["components_state", "restore_components", "save", "load_latest"]
