"""The run shell shared by every training loop: plain JSON, atomic writes, the seed rule.

A training loop (``cacto_algo.training``, ``cacto_algo.torchrl.trainer``) computes; this module holds what a
run does around the computation the same way whatever computes it.
"""

from __future__ import annotations

import json
import math
import numbers
import os
from pathlib import Path

import numpy as np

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


__all__ = ["SEED_LIMIT", "check_seed", "json_safe", "write_json"]
