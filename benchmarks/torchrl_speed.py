"""Time per update: CACTO-BIC from the TorchRL components (``cacto_algo.torchrl``) against the JAX path.

    taskset -c 1 python -m benchmarks.torchrl_speed [--task CactoPointMass-v0] [--jax-steps 500] [--torch-steps 100]

Both paths train on the same replay data (the targets of one naive TO phase of ``to_problems`` problems, from the
TorchRL collector) with the task's CACTO-BIC config (batch, widths, Sobolev loss). One update = a critic step, an
actor step, a target update; the std-critic step is timed apart (the TorchRL one on the rows of
``trainer.std_rows``, as its training loop does: their TD errors, computed once per std phase, are timed apart). The
JAX path runs its compiled ``lax.scan`` of ``--jax-steps`` updates (compilation excluded: one warm-up call first);
the torch path a Python loop of ``--torch-steps`` updates after 5 warm-up updates. Each is timed ``--repeats``
times; the minimum is reported.
Writes ``benchmarks/results/torchrl_speed_cpu.json`` (with the cores the process may use and torch's threads).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import torch

from benchmarks import cells
from cacto_algo import buffer as replay
from cacto_algo import update
from cacto_algo.config import CactoConfig
from cacto_algo.provenance import provenance
from cacto_algo.torchrl import trainer

OUT = Path(__file__).resolve().parent / "results" / "torchrl_speed_cpu.json"


def jax_buffer(data) -> replay.ReplayBuffer:
    """The collector's rows as a full JAX replay buffer (capacity = the rows)."""
    get = lambda k: jnp.asarray(data[k].numpy())  # noqa: E731
    batch = replay.Batch(
        x=get("state"),
        cost_to_go=get("cost_to_go")[:, 0],
        x_boot=get("bootstrap_state"),
        done=get("done")[:, 0],
        value_grad=get("value_gradient"),
        terminal=get("terminal")[:, 0],
    )
    n = int(batch.cost_to_go.shape[0])
    return replay.ReplayBuffer(data=batch, ptr=jnp.asarray(0, jnp.int32), size=jnp.asarray(n, jnp.int32))


def _best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main(task_id: str, jax_steps: int, torch_steps: int, repeats: int, out: Path = OUT) -> dict:
    config = CactoConfig.for_task(task_id, "cacto-bic")
    c = trainer.build(task_id, config, seed=0)
    data = c.collector.next()  # one naive TO phase: the same rows for both paths
    c.buffer.extend(data)
    task, params = c.torch_task.task, c.torch_task.params
    buf = jax_buffer(data)
    nets = update.init_networks(jax.random.PRNGKey(0), config.update, task, params)
    key = jax.random.PRNGKey(1)

    def jax_run(run, steps):
        nonlocal nets
        nets, m = run(nets, buf, key, params, config=config.update, task=task, steps=steps)
        jax.block_until_ready(m)

    jax_run(update.run_updates, jax_steps)  # compile
    jax_run(update.run_std_updates, jax_steps)
    jax_update = _best(lambda: jax_run(update.run_updates, jax_steps), repeats) / jax_steps
    jax_std = _best(lambda: jax_run(update.run_std_updates, jax_steps), repeats) / jax_steps

    generator = torch.Generator().manual_seed(0)
    rows = trainer.std_rows(c, generator)
    for _ in range(5):
        trainer.gradient_step(c)
        trainer.std_step(c, rows)
    torch_update = _best(lambda: [trainer.gradient_step(c) for _ in range(torch_steps)], repeats) / torch_steps
    torch_std = _best(lambda: [trainer.std_step(c, rows) for _ in range(torch_steps)], repeats) / torch_steps
    std_rows_seconds = _best(lambda: trainer.std_rows(c, generator), repeats)
    result = {
        "task": task_id,
        "config": {
            "batch_size": config.batch_size,
            "network": config.to_dict()["update"]["network"],
            "critic_loss": "sobolev",
        },
        "replay_rows": int(data.batch_size[0]),
        "jax_steps": jax_steps,
        "torch_steps": torch_steps,
        "repeats": repeats,
        "seconds_per_update": {"jax": jax_update, "torchrl": torch_update},
        "seconds_per_std_update": {"jax": jax_std, "torchrl": torch_std},
        "ratio_update_torchrl_over_jax": torch_update / jax_update,
        "ratio_std_torchrl_over_jax": torch_std / jax_std,
        "torchrl_std_rows_seconds": std_rows_seconds,
        "torch_threads": torch.get_num_threads(),
        "cores": len(cells.available_cores()),
        "provenance": provenance(),
    }
    cells.write_json(out, result)
    print(
        f"{task_id}, batch {config.batch_size}, {len(cells.available_cores())} core(s): per update JAX "
        f"{1e3 * jax_update:.2f} ms, TorchRL {1e3 * torch_update:.2f} ms ({torch_update / jax_update:.2f}x); "
        f"std-critic step JAX {1e3 * jax_std:.2f} ms, TorchRL {1e3 * torch_std:.2f} ms "
        f"({torch_std / jax_std:.2f}x; plus {1e3 * std_rows_seconds:.0f} ms once per phase for the rows' TD errors) "
        f"-> {out}"
    )
    return result


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="CactoPointMass-v0")
    p.add_argument("--jax-steps", type=int, default=500)
    p.add_argument("--torch-steps", type=int, default=100)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", type=Path, default=OUT)
    a = p.parse_args()
    np.set_printoptions(precision=3)
    main(a.task, a.jax_steps, a.torch_steps, a.repeats, a.out)
