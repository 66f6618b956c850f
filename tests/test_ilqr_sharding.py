"""solve_batch sharded over several devices gives the one-device results.

Four CPU devices come from ``XLA_FLAGS=--xla_force_host_platform_device_count=4`` in a subprocess (the flag must
be set before jax starts); the one-device reference runs in a second subprocess with the same script, so both
see the same compiler and only the device count differs. The batch (6) is not a multiple of 4: it is padded.

What "identical" means here: the discrete outcomes (iterations, converged, success) are equal and the arrays
agree to float64 rounding. Bitwise equality is not a property XLA's CPU kernels have across shapes -- a shard
of 2 problems and a batch of 6 are vectorized differently (vector body vs scalar tail, FMA contraction), and
in float32 these last-bit differences grow over 80 iterations to the size of the stopping tolerance.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

SCRIPT = textwrap.dedent(
    """
    import sys
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np
    import cacto_envs
    from cacto_algo.config import ILQRConfig
    from cacto_algo.trajopt import sharding, solve_batch

    task = cacto_envs.make_task("CactoPointMass-v0", horizon=40)
    params = task.default_params()
    keys = jax.random.split(jax.random.key(0), 6)
    x0s = jax.vmap(task.sample_initial_state, in_axes=(0, None))(keys, params)
    out = {"devices": len(jax.devices()), "mesh": sharding.batch_mesh() is not None}
    for compact in (False, True):  # compaction moves problems between buckets: sharded buckets, too
        config = ILQRConfig(max_iter=200, cost_rtol=1e-13, grad_tol=1e-9, compact=compact, compact_every=2,
                            min_bucket=1)
        sol = solve_batch(task, x0s, config=config)
        out.update({f"{k}_{compact}": np.asarray(v) for k, v in vars(sol).items()})
    np.savez(sys.argv[1], **out)
    """
)


def _run_all(tmp_path, device_counts) -> list[dict]:
    """Run the script once per device count, the processes side by side (each compiles its own programs)."""
    procs, outs = [], []
    for devices in device_counts:
        out = tmp_path / f"sol_{devices}.npz"
        env = dict(os.environ)
        env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
        env["JAX_PLATFORMS"] = "cpu"
        procs.append(
            subprocess.Popen(
                [sys.executable, "-c", SCRIPT, str(out)],
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
        )
        outs.append(out)
    for proc in procs:
        _, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err[-4000:]
    return [dict(np.load(out)) for out in outs]


@pytest.mark.slow  # ~35 s (two subprocesses, each compiling iLQR): keeps the default run well under 10 minutes
def test_sharded_equals_one_device(tmp_path):
    one, four = _run_all(tmp_path, (1, 4))
    assert int(one["devices"]) == 1 and not bool(one["mesh"])
    assert int(four["devices"]) == 4 and bool(four["mesh"])
    for compact in (False, True):
        for name in ("iterations", "converged", "success"):
            key = f"{name}_{compact}"
            np.testing.assert_array_equal(four[key], one[key], err_msg=key)
        for name in ("xs", "us", "cost", "value_grad", "cost_history"):
            key = f"{name}_{compact}"
            assert one[key].shape == four[key].shape and one[key].dtype == np.float64, key
            np.testing.assert_allclose(four[key], one[key], rtol=1e-9, atol=1e-9, err_msg=key)
        assert one[f"success_{compact}"].all()
