"""Env throughput: the JAX vector env against Gymnasium's SyncVectorEnv of the single env.

    python -m benchmarks.envs [--task CactoPointMass-v0] [--sizes 1 64 1024 16384] [--seconds 2]

For each num_envs, both vector envs are reset, warmed up (compilation excluded) and stepped with random actions
for about ``--seconds`` each; the script prints env-steps per second of each and their ratio, all measured in
this one run, and writes benchmarks/results/envs_<task>.json. SyncVectorEnv is skipped above
``--max-sync-envs`` (it grows linearly; its per-env rate is flat, so the ratio there is extrapolated and marked).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import gymnasium as gym
import jax
import numpy as np

import cacto_envs  # noqa: F401  (registers the tasks)
from cacto_algo.provenance import provenance

RESULTS = Path(__file__).parent / "results"


def _steps_per_second(env, num_envs: int, seconds: float, seed: int = 0) -> tuple[float, int]:
    """Env-steps per second (num_envs x calls / time) of ``env.step`` with random actions."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    shape = env.action_space.shape
    actions = rng.uniform(-1, 1, size=(64, *shape)).astype(np.float32)
    for k in range(3):  # warm-up: compilation, caches
        env.step(actions[k])
    calls, start = 0, time.perf_counter()
    while True:
        env.step(actions[calls % 64])
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds and calls >= 5:
            return calls * num_envs / elapsed, calls


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="CactoPointMass-v0")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 16384])
    parser.add_argument("--seconds", type=float, default=2.0, help="time budget per measurement")
    parser.add_argument("--max-sync-envs", type=int, default=1024)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)

    rows = []
    print(f"{args.task} on {jax.default_backend()} ({platform.processor() or platform.machine()})")
    print(f"{'num_envs':>9} {'jax vector steps/s':>19} {'SyncVectorEnv steps/s':>22} {'ratio':>8}")
    sync_per_env_rate = None
    for n in args.sizes:
        jax_env = gym.make_vec(args.task, num_envs=n, vectorization_mode="vector_entry_point")
        jax_rate, jax_calls = _steps_per_second(jax_env, n, args.seconds)
        if n <= args.max_sync_envs:
            sync_env = gym.vector.SyncVectorEnv([lambda: gym.make(args.task)] * n)
            sync_rate, _ = _steps_per_second(sync_env, n, args.seconds)
            sync_env.close()
            sync_per_env_rate, extrapolated = sync_rate, False
        else:
            sync_rate, extrapolated = sync_per_env_rate, True
        ratio = jax_rate / sync_rate if sync_rate else float("nan")
        rows.append(
            {
                "num_envs": n,
                "jax_vector_steps_per_s": jax_rate,
                "jax_vector_calls": jax_calls,
                "sync_vector_steps_per_s": sync_rate,
                "sync_extrapolated": extrapolated,
                "ratio": ratio,
            }
        )
        mark = " (sync rate extrapolated from the largest measured size)" if extrapolated else ""
        print(f"{n:>9} {jax_rate:>19.0f} {sync_rate:>22.0f} {ratio:>7.1f}x{mark}")
    result = {"benchmark": "envs", "task": args.task, "rows": rows, "provenance": provenance()}
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"envs_{args.task}.json"
    path.write_text(json.dumps(result, indent=2))
    print(f"wrote {path}")
    return result


if __name__ == "__main__":
    main()
