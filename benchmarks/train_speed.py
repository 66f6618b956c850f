"""Speed of the CACTO update phase and TO phase at the reference sizes, next to this machine's matmul floor.

    python -m benchmarks.train_speed [--task CactoPointMass-v0] [--batch-sizes 2048 256] [--steps 200]

One update = a critic step (Sobolev or plain), an actor step and a target update (cacto_algo.update); the
reference sizes are batch 2048, SIREN critic 64-64-128-128, actor 256-256 (reference/algorithm.md). Reported:
  * matmul_gflops: the float32 peak of this machine, a 2048^3 matmul (best of 10);
  * per variant and batch: compile seconds (first call of the scanned update phase), milliseconds per update
    (the best and the median of 5 calls of ``--steps`` updates each, after compilation), the FLOPs XLA counts in
    one update and the floor they imply at the matmul peak;
  * the TO phase: ``solve_batch`` of N start states from the naive warm start and from an (untrained) actor's
    rollout, with the calibrated budgets, compile time apart (first call) from the run time (second call on
    fresh start states).
Variants: cacto-sl (SIREN + Sobolev, the fast sine), cacto-sl with XLA's sin (the straightforward version), and
cacto (ReLU + plain value loss). All in one process, so the ratios are measured under the same load (recorded).
Writes benchmarks/results/train_speed_<backend>.json.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import cacto_envs
from cacto_algo import buffer as replay
from cacto_algo import evaluate, networks, update
from cacto_algo.config import CactoConfig, ILQRConfig
from cacto_algo.provenance import provenance
from cacto_algo.run import write_json
from cacto_algo.trajopt import solve_batch

RESULTS = Path(__file__).parent / "results"


def matmul_gflops(n: int = 2048, repeats: int = 10) -> float:
    """The float32 matmul rate of the default device (best of ``repeats``)."""
    a = jax.random.normal(jax.random.PRNGKey(0), (n, n), jnp.float32)
    mm = jax.jit(lambda a, b: a @ b)
    jax.block_until_ready(mm(a, a))
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(mm(a, a))
        best = min(best, time.perf_counter() - t)
    return 2.0 * n**3 / best / 1e9


def _filled_buffer(task, params, config: CactoConfig) -> replay.ReplayBuffer:
    """A full buffer of plausible samples (states from the start distribution, random times and targets)."""
    cap = config.buffer_size
    keys = jax.random.split(jax.random.PRNGKey(1), 4)
    x = jax.vmap(lambda k: task.sample_initial_state(k, params))(jax.random.split(keys[0], cap))
    x = x.at[:, -1].set(jax.random.uniform(keys[1], (cap,), maxval=task.horizon * task.dt))
    data = replay.Batch(
        x=x,
        cost_to_go=jax.random.normal(keys[2], (cap,)) * 10.0,
        x_boot=x,
        done=jax.random.uniform(keys[3], (cap,)) < 0.3,
        value_grad=jax.random.normal(keys[3], x.shape),
        terminal=jnp.zeros((cap,), bool),
    )
    return replay.ReplayBuffer(data=data, ptr=jnp.zeros((), jnp.int32), size=jnp.asarray(cap, jnp.int32))


def bench_updates(task, params, config: CactoConfig, steps: int, repeats: int = 5) -> dict:
    """Compile time and time per update of ``run_updates`` (scans of ``steps``), and XLA's FLOP count."""
    nets = update.init_networks(jax.random.PRNGKey(0), config.update, task, params)
    buf = _filled_buffer(task, params, config)
    key = jax.random.PRNGKey(2)
    t = time.perf_counter()
    nets, m = update.run_updates(nets, buf, key, params, config=config.update, task=task, steps=steps)
    jax.block_until_ready(m)
    compile_s = time.perf_counter() - t
    times = []
    for i in range(repeats):
        t = time.perf_counter()
        nets, m = update.run_updates(
            nets, buf, jax.random.fold_in(key, i), params, config=config.update, task=task, steps=steps
        )
        jax.block_until_ready(m)
        times.append((time.perf_counter() - t) / steps)
    batch = replay.sample(buf, key, config.batch_size)
    step = jax.jit(lambda n, b: update.gradient_step(n, b, config=config.update, task=task, params=params))
    cost = step.lower(nets, batch).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    return {
        "compile_seconds_incl_first_run": compile_s,
        "ms_per_update_best": 1e3 * min(times),
        "ms_per_update_median": 1e3 * float(np.median(times)),
        "flops_per_update": float(cost.get("flops", float("nan"))),
        "finite_metrics": bool(all(np.isfinite(float(v)) for v in m.values())),
    }


def bench_to_phase(task, params, config: CactoConfig) -> dict:
    """solve_batch of N problems from the naive and from an actor warm start: first call and second call."""
    nets = update.init_networks(jax.random.PRNGKey(0), config.update, task, params)
    policy = networks.make_policy(config.network, nets.actor, nets.normalizer)
    out = {}
    for warm in ("naive", "actor"):
        ilqr = ILQRConfig.for_task(task.id, warm_start=warm)
        calls = []
        for seed in (10, 11):
            keys = jax.random.split(jax.random.PRNGKey(seed), config.to_problems)
            x0s = jax.vmap(lambda k: task.sample_initial_state(k, params))(keys)
            t = time.perf_counter()
            us = None if warm == "naive" else evaluate.policy_rollout(task, policy, x0s, params)
            sol = jax.block_until_ready(solve_batch(task, x0s, us, params=params, config=ilqr))
            calls.append(
                {
                    "seconds": time.perf_counter() - t,
                    "success_rate": float(np.mean(sol.success)),
                    "median_iterations": float(np.median(sol.iterations)),
                }
            )
        out[warm] = {
            "max_iter": ilqr.max_iter,
            "problems": config.to_problems,
            "first_call": calls[0],
            "second_call": calls[1],
        }
    return out


VARIANTS = {
    "cacto-sl": ("cacto-sl", {}),
    "cacto-sl (XLA sin)": ("cacto-sl", {"fast_sine": False}),
    "cacto": ("cacto", {}),
}


def main(task_id: str, batch_sizes: list[int], steps: int, out: str = "") -> dict:
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    peak = matmul_gflops()
    rows = []
    for batch in batch_sizes:
        for name, (algo, net) in VARIANTS.items():
            config = CactoConfig.for_task(task_id, algo, batch_size=batch, network=dict(net))
            r = bench_updates(task, params, config, steps)
            r.update(variant=name, batch_size=batch, floor_ms=1e3 * r["flops_per_update"] / (peak * 1e9))
            print(
                f"{name:<20} batch {batch:>5}: {r['ms_per_update_best']:6.1f} ms/update (median "
                f"{r['ms_per_update_median']:.1f}; floor {r['floor_ms']:.1f} at {peak:.0f} GFLOP/s), compile "
                f"{r['compile_seconds_incl_first_run']:.1f} s",
                flush=True,
            )
            rows.append(r)
    config = CactoConfig.for_task(task_id, "cacto-sl")
    to = bench_to_phase(task, params, config)
    for warm, r in to.items():
        print(
            f"TO phase, {warm} warm start, N = {r['problems']}, max_iter {r['max_iter']}: first call "
            f"{r['first_call']['seconds']:.1f} s, then {r['second_call']['seconds']:.1f} s "
            f"(success {r['second_call']['success_rate']:.0%})",
            flush=True,
        )
    result = {
        "benchmark": "train_speed",
        "task": task_id,
        "steps_per_call": steps,
        "matmul_gflops": peak,
        "updates": rows,
        "to_phase": to,
        "config": config.to_dict(),
        "provenance": {**provenance(), "load_average_end": os.getloadavg()},
    }
    path = Path(out) if out else RESULTS / f"train_speed_{jax.default_backend()}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, result)
    print(f"wrote {path}")
    return result


def _parse():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="CactoPointMass-v0")
    p.add_argument("--batch-sizes", type=int, nargs="+", default=[2048, 256])
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--out", default="")
    return p.parse_args()


if __name__ == "__main__":
    a = _parse()
    main(a.task, a.batch_sizes, a.steps, a.out)
