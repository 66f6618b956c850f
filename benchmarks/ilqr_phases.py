"""Where one iLQR iteration spends its time: the linearization, the backward pass and the line search, apart.

    python -m benchmarks.ilqr_phases [--tasks CactoManipulator-v0 CactoPointMass-v0] [--batch 1000] [--repeats 5]
                                     [--out benchmarks/results/ilqr_phases_cpu.json]

Per task: ``--batch`` start states (``task.sample_initial_state``, seed 0, float32), small random controls
(N(0, 0.1^2), seed 1) rolled out once; then each phase of ``cacto_algo.trajopt.ilqr``'s iteration is jitted on its
own at that trajectory and timed (one warm-up call, then the mean of ``--repeats`` calls): the linearization
(``derivatives.linearize``: the dynamics Jacobians and the clipped cost Hessians), the backward pass
(``lqr.backward_pass``), the line search (``rollout.line_search``: every step size's rollout and the winner's) and,
for scale, one rollout. Inside the solver the phases are fused in one loop, so their sum is an estimate of an
iteration at that batch, not a measurement of it (``benchmarks.trajopt`` times whole solves). Run it pinned to one
core (``taskset -c 0``) on a quiet machine. To time another commit, run this file from a checkout of it (``python
/path/to/benchmarks/ilqr_phases.py`` with that checkout as the working directory imports its library).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp

import cacto_envs
from cacto_algo.config import ILQRConfig
from cacto_algo.provenance import provenance
from cacto_algo.trajopt import derivatives, lqr
from cacto_algo.trajopt.rollout import line_search, rollout

RESULTS = Path(__file__).resolve().parent / "results"


def _seconds(fn, *args, repeats: int) -> float:
    jax.block_until_ready(fn(*args))
    start = time.perf_counter()
    for _ in range(repeats):
        jax.block_until_ready(fn(*args))
    return (time.perf_counter() - start) / repeats


def phases(task_id: str, batch: int, repeats: int) -> dict:
    """The seconds of each phase of one iteration at ``batch`` problems (see the module docstring)."""
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    config = ILQRConfig.for_task(task_id)
    keys = jax.random.split(jax.random.key(0), batch)
    x0 = jax.vmap(task.sample_initial_state, in_axes=(0, None))(keys, params).astype(jnp.float32).T  # [n, B]
    us = 0.1 * jax.random.normal(jax.random.key(1), (task.horizon, task.control_dim, batch), jnp.float32)
    structure = derivatives.cost_structure(task, params)
    roll = jax.jit(lambda x0, us: rollout(task, params, x0, us))
    ref = roll(x0, us)
    lin_f = jax.jit(lambda xs, us: derivatives.linearize(task, params, xs, us, config.hessian_eps, structure))
    lin = lin_f(ref.xs, ref.us)
    bw_f = jax.jit(lambda lin, us: lqr.backward_pass(lin, us, config.hessian_eps, None, config.box_qp_iters))
    bw = bw_f(lin, ref.us)
    ls_f = jax.jit(lambda r, big_k, k: line_search(task, params, r, big_k, k, config.step_sizes, None))
    out = {
        "linearize": _seconds(lin_f, ref.xs, ref.us, repeats=repeats),
        "backward_pass": _seconds(bw_f, lin, ref.us, repeats=repeats),
        "line_search": _seconds(ls_f, ref, bw.K, bw.k, repeats=repeats),
        "rollout": _seconds(roll, x0, us, repeats=repeats),
    }
    return {"task": task_id, "batch": batch, "seconds": out, "load_average_1min": os.getloadavg()[0]}


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", nargs="+", default=["CactoManipulator-v0", "CactoPointMass-v0"])
    p.add_argument("--batch", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--out", default=str(RESULTS / "ilqr_phases_cpu.json"))
    a = p.parse_args(argv)
    if a.batch < 1 or a.repeats < 1:
        p.error("--batch and --repeats must be positive")
    results = {"benchmark": "ilqr_phases", "provenance": provenance(), "tasks": []}
    for task_id in a.tasks:
        r = phases(task_id, a.batch, a.repeats)
        results["tasks"].append(r)
        print(task_id, " ".join(f"{k} {v * 1e3:.1f} ms" for k, v in r["seconds"].items()), flush=True)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(results, indent=1))
    os.replace(tmp, out)
    print(f"wrote {out}")
    return results


if __name__ == "__main__":
    main()
