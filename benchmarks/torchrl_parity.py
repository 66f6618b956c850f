"""The TorchRL CACTO-BIC against the JAX one at the same updates and seeds.

    taskset -c 0 python -m benchmarks.torchrl_parity [--task CactoPointMass-v0] [--seeds 0 1 2 3 4 5]
        [--updates 5000]

Each (seed, path) trains the task's CACTO-BIC config with an update budget of ``--updates`` and no time limit
(``cacto_algo.train`` for "jax", ``cacto_algo.torchrl.train`` for "torchrl"), then evaluates the actor on the
task's evaluation set with the protocol's code (``training.evaluate_actor``: for the point mass, policy-warm-started
iLQR on the Hard Region grid scored against the committed reference optimum). With the default schedule, 5000
updates are the first two iterations (1000 + 4000 updates, N then N' = N / 4 TO problems), the point where the
leaderboard's 5-minute cells all evaluate both paths, so seeds 0-2 here must repeat those cells' 5000-update rows
(the runs are deterministic; a time budget stops a run only after it).

Each finished (seed, path) is stored in ``out/torchrl_parity/`` (an interrupted benchmark resumes there); the
result, ``benchmarks/results/torchrl_parity_cpu.json``, holds every run's best-basin rate R, gap closed G, mean TO
cost and wall time, and per path the median and quartiles over the seeds, with the differences of the medians.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from benchmarks import cells
from cacto_algo.config import CactoConfig
from cacto_algo.provenance import provenance

RESULTS = Path(__file__).resolve().parent / "results" / "torchrl_parity_cpu.json"
WORK = Path("out/torchrl_parity")
PATHS = ("jax", "torchrl")


def run_one(task_id: str, path: str, seed: int, updates: int) -> dict:
    """Train one path for ``updates`` updates and score its actor (see the module docstring)."""
    from cacto_algo import training

    config = CactoConfig.for_task(task_id, "cacto-bic", total_updates=updates, max_minutes=None)
    start = time.perf_counter()
    if path == "jax":
        result = training.train(task_id, config, seed=seed, progress=False)
    else:
        from cacto_algo.torchrl import trainer

        result = trainer.train(task_id, config, seed=seed, progress=False)
    policy = result.final_eval["policy"]
    return {
        "path": path,
        "seed": seed,
        "updates": int(result.metrics[-1]["updates"]),
        "best_basin_rate": policy.get("best_basin_rate"),
        "gap_closed": policy.get("gap_closed"),
        "mean_cost": policy["mean_cost"],
        "policy_alone_cost": policy["policy_alone_cost"],
        "seconds": time.perf_counter() - start,
    }


def _stats(values: list[float]) -> dict:
    q1, med, q3 = np.percentile(np.asarray(values, float), [25, 50, 75])
    return {"median": float(med), "quartiles": [float(q1), float(q3)], "values": [float(v) for v in values]}


def main(task_id: str, seeds: list[int], updates: int, out: Path = RESULTS) -> dict:
    runs = []
    for seed in seeds:
        for path in PATHS:
            cache = WORK / f"{task_id}__{path}__s{seed}__{updates}.json"
            if cache.is_file():
                row = json.loads(cache.read_text())
            else:
                row = run_one(task_id, path, seed, updates)
                cells.write_json(cache, row)
            runs.append(row)
            print(
                f"{path:8s} seed {seed}: R {row['best_basin_rate']:.3f}, G {row['gap_closed']:.3f}, TO cost "
                f"{row['mean_cost']:.2f} after {row['updates']} updates ({row['seconds']:.0f} s)",
                flush=True,
            )
    summary = {
        path: {k: _stats([r[k] for r in runs if r["path"] == path]) for k in ("best_basin_rate", "gap_closed")}
        for path in PATHS
    }
    diff = {k: summary["jax"][k]["median"] - summary["torchrl"][k]["median"] for k in ("best_basin_rate", "gap_closed")}
    result = {
        "task": task_id,
        "updates": updates,
        "seeds": seeds,
        "runs": runs,
        "summary": summary,
        "jax_minus_torchrl_median": diff,
        "provenance": provenance(),
    }
    cells.write_json(out, result)
    print(
        f"{task_id}, {updates} updates, seeds {seeds}: R median JAX {summary['jax']['best_basin_rate']['median']:.3f}"
        f" vs TorchRL {summary['torchrl']['best_basin_rate']['median']:.3f} (diff {diff['best_basin_rate']:.3f}); "
        f"G {summary['jax']['gap_closed']['median']:.3f} vs {summary['torchrl']['gap_closed']['median']:.3f} -> {out}"
    )
    return result


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="CactoPointMass-v0")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    p.add_argument("--updates", type=int, default=5000)
    p.add_argument("--out", type=Path, default=RESULTS)
    a = p.parse_args()
    main(a.task, a.seeds, a.updates, a.out)
