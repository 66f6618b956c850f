"""TO throughput: batched iLQR against IPOPT (one problem at a time), the CACTO-BIC Fig. 5 protocol.

    python -m benchmarks.trajopt [--tasks CactoPointMass-v0 ...] [--batch-sizes 10 50 100 ...]
                                 [--ipopt-problems 30] [--max-cpu-batch 1000] [--seed 0] [--control-limited]

For each task: draw the largest batch of start states once (``task.sample_initial_state``), naive warm starts
(zero controls), iLQR with ``ILQRConfig.for_task(task.id)`` (the calibrated budget) in float32. For each batch
size b (the first b of those states): one warm-up call (compilation + run), then a timed call; compile time
is the difference. IPOPT (float64, exact Hessian, tol 1e-10) solves the first ``--ipopt-problems`` of the same
states one at a time in the same run; the ratio is iLQR's problems/s over IPOPT's. Costs of both are
re-evaluated in float64 (``functional.objective``) so they compare on the same footing, and the paired mean
over the IPOPT subset is reported too.

``--control-limited`` runs box-constrained iLQR against IPOPT with the same hard control bounds instead.

On CPU the sizes above ``--max-cpu-batch`` are skipped by default (2 cores: minutes each); the JSON lists
them under ``skipped_batch_sizes``. The same command runs unchanged on a GPU (IPOPT always runs on the CPU).
Writes benchmarks/results/trajopt_<backend>[_box].json and .png. The 1-minute load average of the machine is
recorded with every timing (the CPUs here are shared).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import cacto_envs
from cacto_algo.config import ILQRConfig
from cacto_algo.provenance import provenance
from cacto_algo.trajopt import solve_batch
from cacto_envs import functional

RESULTS = Path(__file__).parent / "results"
FIG5_BATCH_SIZES = (10, 50, 100, 250, 500, 1000, 5000, 10000)


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """What to run (see the module docstring)."""

    tasks: tuple[str, ...] = ()  # empty: every registered task
    batch_sizes: tuple[int, ...] = FIG5_BATCH_SIZES
    max_cpu_batch: int = 1000
    ipopt_problems: int = 30
    seed: int = 0
    control_limited: bool = False
    out: str = ""  # empty: benchmarks/results/trajopt_<backend>.json
    plot: bool = True
    isolate: bool = True  # one process per task (see _bench_task_in_subprocess)


def _start_states(task, n: int, seed: int) -> jax.Array:
    params = task.default_params()
    keys = jax.random.split(jax.random.key(seed), n)
    return jax.vmap(task.sample_initial_state, in_axes=(0, None))(keys, params).astype(jnp.float32)


def _costs64(task, x0s: np.ndarray, us: np.ndarray) -> np.ndarray:
    """J(x0, us) of each problem in float64."""
    with jax.enable_x64(True):
        params = jax.tree_util.tree_map(
            lambda a: jnp.asarray(np.asarray(a), jnp.float64) if np.issubdtype(np.asarray(a).dtype, np.floating) else a,
            task.default_params(),
        )
        obj = jax.jit(jax.vmap(lambda x0, u: functional.objective(task, params, x0, u)))
        return np.asarray(obj(jnp.asarray(x0s, jnp.float64), jnp.asarray(us, jnp.float64)))


def _timed(fn):
    load = os.getloadavg()[0]
    start = time.perf_counter()
    out = fn()
    jax.block_until_ready(out)
    return out, time.perf_counter() - start, load


def bench_ipopt(task, x0s: np.ndarray, hard_bounds: bool = False) -> dict:
    """IPOPT, one problem at a time, on x0s [K, n]: time per problem, costs (float64), success."""
    from cacto_algo.trajopt.ipopt import ipopt_problem, solve_ipopt

    ipopt_problem(task, hard_bounds=hard_bounds)  # build (and memoise) the NLP outside the timing
    times, costs, success, us_all, iters, statuses = [], [], [], [], [], []
    load = os.getloadavg()[0]
    for x0 in np.asarray(x0s, np.float64):
        start = time.perf_counter()
        sol = solve_ipopt(task, x0, hard_bounds=hard_bounds)
        times.append(time.perf_counter() - start)
        costs.append(sol.cost)
        success.append(sol.success)
        us_all.append(sol.us)
        iters.append(sol.iterations)
        statuses.append(sol.status)
    costs64 = _costs64(task, x0s, np.stack(us_all))
    return {
        "problems": len(times),
        "seconds_per_problem": float(np.mean(times)),
        "problems_per_second": float(len(times) / np.sum(times)),
        "success_rate": float(np.mean(success)),
        "mean_iterations": float(np.mean(iters)),
        "mean_cost": float(np.mean(costs64)),
        "costs": [float(c) for c in costs64],
        # per problem: IPOPT's status ("Solved_To_Acceptable_Level" also counts as success; a runaway solve can end
        # there, see docs/trajopt.md), its iterations and seconds
        "statuses": statuses,
        "iterations": [int(i) for i in iters],
        "seconds": [float(t) for t in times],
        "load_average_1min": load,
    }


def bench_ilqr(task, x0s: jax.Array, config: ILQRConfig) -> dict:
    """iLQR on the batch x0s [b, n]: warm-up (compile + run), then one timed run."""
    _, first_s, _ = _timed(lambda: solve_batch(task, x0s, config=config))
    sol, run_s, load = _timed(lambda: solve_batch(task, x0s, config=config))
    b = int(x0s.shape[0])
    costs64 = _costs64(task, np.asarray(x0s), np.asarray(sol.us))
    return {
        "batch": b,
        "run_seconds": run_s,
        "compile_seconds": max(first_s - run_s, 0.0),
        "problems_per_second": b / run_s,
        "mean_iterations": float(np.mean(sol.iterations)),
        "max_iterations": int(np.max(sol.iterations)),
        "success_rate": float(np.mean(sol.success)),
        "converged_rate": float(np.mean(sol.converged)),
        "mean_cost": float(np.nanmean(costs64)),
        "costs": costs64,
        "load_average_1min": load,
    }


def bench_task(task_id: str, cfg: BenchConfig, sizes: list[int]) -> dict:
    task = cacto_envs.make_task(task_id)
    config = ILQRConfig.for_task(task_id, control_limited=cfg.control_limited)
    x_all = _start_states(task, max(max(sizes), cfg.ipopt_problems), cfg.seed)
    print(
        f"== {task_id}: T={task.horizon} n={task.state_dim} m={task.control_dim} max_iter={config.max_iter}"
        + (" (control-limited)" if cfg.control_limited else "")
    )
    ipopt = None
    if cfg.ipopt_problems:
        ipopt = bench_ipopt(task, np.asarray(x_all[: cfg.ipopt_problems]), hard_bounds=cfg.control_limited)
    if ipopt:
        print(
            f"   IPOPT: {ipopt['seconds_per_problem']:.3f} s/problem, success {ipopt['success_rate']:.2f}, "
            f"mean cost {ipopt['mean_cost']:.4f} ({ipopt['problems']} problems)"
        )
    rows = []
    for b in sizes:
        row = bench_ilqr(task, x_all[:b], config)
        costs = row.pop("costs")
        if ipopt:
            k = min(b, ipopt["problems"])
            row["ipopt_ratio"] = row["problems_per_second"] / ipopt["problems_per_second"]
            row["paired_problems"] = k
            row["paired_mean_cost_ilqr"] = float(np.mean(costs[:k]))
            row["paired_mean_cost_ipopt"] = float(np.mean(ipopt["costs"][:k]))
        rows.append(row)
        print(
            f"   b={b:6d}  {row['problems_per_second']:9.1f} problems/s  run {row['run_seconds']:7.2f} s  "
            f"compile {row['compile_seconds']:6.1f} s  iters {row['mean_iterations']:6.1f}  "
            f"success {row['success_rate']:.3f}  cost {row['mean_cost']:.4f}  "
            + (f"x{row['ipopt_ratio']:.1f} IPOPT" if ipopt else "")
            + f"  (load {row['load_average_1min']:.1f})"
        )
    return {"task": task_id, "config": dataclasses.asdict(config), "ipopt": ipopt, "ilqr": rows}


def _bench_task_in_subprocess(task_id: str, cfg: BenchConfig, out: Path) -> dict:
    """bench_task in a fresh process (IPOPT and iLQR of a task still share one process, hence one load).

    Why: a 6-task run keeps ~100 compiled programs (one per task, bucket size and function); once, LLVM's JIT
    ran out of memory mappings and a later run died in compilation. A process per task frees them all.
    """
    part = out.with_name(f".{out.stem}.{task_id}.json")
    args = [
        sys.executable,
        "-m",
        "benchmarks.trajopt",
        "--tasks",
        task_id,
        "--out",
        str(part),
        "--no-plot",
        "--batch-sizes",
        *map(str, cfg.batch_sizes),
        "--max-cpu-batch",
        str(cfg.max_cpu_batch),
        "--ipopt-problems",
        str(cfg.ipopt_problems),
        "--seed",
        str(cfg.seed),
    ]
    if cfg.control_limited:
        args.append("--control-limited")
    subprocess.run(args, check=True, cwd=Path(__file__).resolve().parent.parent)
    task_result = json.loads(part.read_text())["tasks"][0]
    part.unlink()
    return task_result


def _plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for i, res in enumerate(results["tasks"]):
        color = f"C{i}"
        b = [r["batch"] for r in res["ilqr"]]
        ax.loglog(b, [r["problems_per_second"] for r in res["ilqr"]], "o-", color=color, label=f"{res['task']} iLQR")
        if res["ipopt"]:
            ax.axhline(res["ipopt"]["problems_per_second"], color=color, ls="--", lw=1)
    ax.set_xlabel("batch size (problems solved together)")
    ax.set_ylabel("problems per second")
    box = " control-limited" if results["bench_config"]["control_limited"] else ""
    ax.set_title(f"TO throughput{box}, {results['provenance']['jax_backend']} (dashed: IPOPT, one at a time)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(cfg: BenchConfig) -> dict:
    """Run the benchmark, write JSON (+ PNG), return the results."""
    backend = jax.default_backend()
    tasks = list(cfg.tasks) or cacto_envs.list_tasks()
    sizes = sorted(set(cfg.batch_sizes))
    skipped = []
    if backend == "cpu":
        skipped = [b for b in sizes if b > cfg.max_cpu_batch]
        sizes = [b for b in sizes if b <= cfg.max_cpu_batch]
    if skipped:
        print(f"CPU run: batch sizes {skipped} skipped (above --max-cpu-batch {cfg.max_cpu_batch})")
    results = {
        "benchmark": "trajopt",
        "bench_config": dataclasses.asdict(cfg),
        "provenance": provenance(),
        "skipped_batch_sizes": skipped,
        "skipped_note": (
            f"CPU run: batch sizes {skipped} skipped (2 shared cores); pass --max-cpu-batch to run them"
            if skipped
            else ""
        ),
        "dtype": "float32",
        "local_devices": jax.local_device_count(),
        "tasks": [],
    }
    suffix = "_box" if cfg.control_limited else ""
    out = Path(cfg.out) if cfg.out else RESULTS / f"trajopt_{backend}{suffix}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    for task_id in tasks:
        if cfg.isolate and len(tasks) > 1:
            results["tasks"].append(_bench_task_in_subprocess(task_id, cfg, out))
        else:
            results["tasks"].append(bench_task(task_id, cfg, sizes))
        out.write_text(json.dumps(results, indent=1))  # partial results survive an interruption
    results["provenance"]["load_average_end"] = os.getloadavg()
    out.write_text(json.dumps(results, indent=1))
    if cfg.plot:
        _plot(results, out.with_suffix(".png"))
    print(f"wrote {out}")
    return results


def _parse() -> BenchConfig:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", nargs="*", default=[])
    p.add_argument("--batch-sizes", nargs="*", type=int, default=list(FIG5_BATCH_SIZES))
    p.add_argument("--max-cpu-batch", type=int, default=1000)
    p.add_argument("--ipopt-problems", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="")
    p.add_argument("--no-plot", action="store_true")
    p.add_argument("--control-limited", action="store_true", help="box iLQR vs IPOPT with hard bounds")
    p.add_argument("--in-process", action="store_true", help="run every task in this process")
    a = p.parse_args()
    return BenchConfig(
        tasks=tuple(a.tasks),
        batch_sizes=tuple(a.batch_sizes),
        max_cpu_batch=a.max_cpu_batch,
        ipopt_problems=a.ipopt_problems,
        seed=a.seed,
        out=a.out,
        plot=not a.no_plot,
        control_limited=a.control_limited,
        isolate=not a.in_process,
    )


if __name__ == "__main__":
    main(_parse())
