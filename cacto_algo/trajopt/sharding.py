"""Spreading a batch of TO problems over all local devices with ``jax.sharding``.

The solver's arrays carry the batch axis last; the batch is padded to a multiple of the device count (by
repeating the last problem, which then stops exactly when its original does, so padding never lengthens the
batch loop) and laid out with a ``NamedSharding`` over a one-axis ``Mesh`` named "batch". jit propagates the
sharding through the solve; the only cross-device traffic is the "is any problem still running" reduction of
the while loop (and the host round trip when the solver compacts its batch). One device: nothing moves.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

BATCH_AXIS = "batch"


def device_count() -> int:
    """The number of local devices the batch is spread over."""
    return jax.local_device_count()


def batch_mesh() -> Mesh | None:
    """A one-axis mesh over every local device, or None with a single device."""
    devices = jax.local_devices()
    if len(devices) < 2:
        return None
    return Mesh(np.asarray(devices), (BATCH_AXIS,))


def padded_size(n_batch: int, n_devices: int) -> int:
    """The smallest multiple of ``n_devices`` that is >= n_batch (and >= n_devices)."""
    return max(n_devices, -(-n_batch // n_devices) * n_devices)


def placer(mesh: Mesh | None) -> Callable[[jax.Array], jax.Array]:
    """A function putting a batch-last array on the devices: sharded on its last axis, scalars replicated."""
    if mesh is None:
        return lambda a: a

    def place(a):
        spec = PartitionSpec() if a.ndim == 0 else PartitionSpec(*([None] * (a.ndim - 1)), BATCH_AXIS)
        return jax.device_put(a, NamedSharding(mesh, spec))

    return place


def to_batch_last(x0s: jax.Array, us_init: jax.Array):
    """Batch-first inputs -> (x0s [n, B'], us [T, m, B'], place), sharded on the batch with several devices.

    Args:
      x0s: [B, n]; us_init: [B, T, m].

    Returns:
      The batch-last arrays, padded to B' = a multiple of the local device count by repeating the last
      problem, and the ``placer`` that lays out further batch-last arrays the same way.
    """
    x_last = jnp.moveaxis(x0s, 0, -1)
    u_last = jnp.moveaxis(us_init, 0, -1)
    mesh = batch_mesh()
    place = placer(mesh)
    if mesh is None:
        return x_last, u_last, place
    n_pad = padded_size(x0s.shape[0], mesh.size) - x0s.shape[0]
    if n_pad:
        pad = lambda a: jnp.concatenate([a, jnp.repeat(a[..., -1:], n_pad, axis=-1)], axis=-1)  # noqa: E731
        x_last, u_last = pad(x_last), pad(u_last)
    return place(x_last), place(u_last), place
