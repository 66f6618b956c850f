"""Does ``torch.compile`` make the TorchRL CACTO-BIC update as cheap as the JAX path's? Timed in one process.

    taskset -c 1 python -m benchmarks.torchrl_compile [--task CactoPointMass-v0] [--rounds 8] [--steps 20]

On the replay rows of one naive TO phase (as ``benchmarks.torchrl_speed``), the same components are timed in
interleaved rounds (so that a noisy machine moves every variant alike): each round runs the JAX path's compiled
``lax.scan`` of ``--steps`` updates and ``--steps`` std-critic updates, then, for each torch variant, ``--steps``
updates (``trainer.gradient_step``) and ``--steps`` std-critic steps (``trainer.std_step`` on ``trainer.std_rows``).
The torch variants:

  * ``eager``: the library as it is;
  * ``compiled_critic``: ``torch.compile`` (inductor) of ``CactoLoss.loss_critic`` and ``StdCriticLoss.forward``;
  * ``compiled_all``: also ``CactoLoss.loss_actor``, with the JAX model step (``TorchTask.action_step``) left to
    eager torch (``torch.compiler.disable``: dynamo cannot trace a DLPack call into JAX).

Compilation runs with inductor's on-disk caches disabled (a cold compile, what a fresh run pays); its seconds (the
first three updates and std-critic steps of a variant, which compile it) are reported apart (``compiled_all``'s are
those of the actor loss only: dynamo keeps the critic losses' compiled code
of the variant before, per code object). Also timed: the torch update at batch 8 (what a step costs besides its
arithmetic: Python, TensorDict and autograd bookkeeping). Reported: the median over rounds of each variant's ms per
update and per std-critic step; ``TorchTask.action_step`` is wrapped in ``torch.compiler.disable`` for every
variant (an eager no-op).
Writes ``benchmarks/results/torchrl_compile_cpu.json``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import jax
import torch

from benchmarks import cells
from benchmarks.torchrl_speed import jax_buffer
from cacto_algo import update
from cacto_algo.config import CactoConfig
from cacto_algo.provenance import provenance
from cacto_algo.torchrl import trainer

OUT = Path(__file__).resolve().parent / "results" / "torchrl_compile_cpu.json"
VARIANTS = ("eager", "compiled_critic", "compiled_all")


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def _compile(c: trainer.TorchRLComponents, actor: bool) -> dict:
    """Compiled versions of ``c``'s loss methods (not installed; the first calls compile them)."""
    import torch._inductor.config as inductor

    inductor.force_disable_caches = True
    methods = {"loss_critic": torch.compile(c.loss.loss_critic), "std_forward": torch.compile(c.std_loss.forward)}
    if actor:
        methods["loss_actor"] = torch.compile(c.loss.loss_actor)
    return methods


def _install(c: trainer.TorchRLComponents, methods: dict) -> None:
    c.loss.loss_critic = methods["loss_critic"]
    c.loss.loss_actor = methods["loss_actor"]
    c.std_loss.forward = methods["std_forward"]


def main(task_id: str, rounds: int, steps: int, out: Path = OUT) -> dict:
    torch.set_num_threads(1)
    config = CactoConfig.for_task(task_id, "cacto-bic")
    c = trainer.build(task_id, config, seed=0)
    data = c.collector.next()  # one naive TO phase: the same rows for every variant
    c.buffer.extend(data)
    rows = trainer.std_rows(c, torch.Generator().manual_seed(0))
    task, params = c.torch_task.task, c.torch_task.params

    # the JAX path on the same rows
    buf = jax_buffer(data)
    nets = update.init_networks(jax.random.PRNGKey(0), config.update, task, params)
    key = jax.random.PRNGKey(1)

    def jax_run(run):
        nonlocal nets
        nets, m = run(nets, buf, key, params, config=config.update, task=task, steps=steps)
        jax.block_until_ready(m)

    jax_compile = _timed(lambda: (jax_run(update.run_updates), jax_run(update.run_std_updates)))

    # the torch variants: eager methods, then the two compiled sets (compiled once, cold)
    eager = {"loss_critic": c.loss.loss_critic, "loss_actor": c.loss.loss_actor, "std_forward": c.std_loss.forward}
    warm = lambda: [(trainer.gradient_step(c), trainer.std_step(c, rows)) for _ in range(3)]  # noqa: E731
    warm()
    methods, compile_seconds = {"eager": eager}, {}
    action_step = c.loss.task.action_step
    c.loss.task.action_step = torch.compiler.disable(action_step)
    for name, actor in (("compiled_critic", False), ("compiled_all", True)):
        compiled = {**eager, **_compile(c, actor)}
        _install(c, compiled)
        compile_seconds[name] = _timed(warm)  # the first calls compile (dynamo + inductor, caches off)
        methods[name] = compiled

    times = {name: {"update": [], "std": []} for name in ("jax", *VARIANTS)}
    for _ in range(rounds):
        times["jax"]["update"].append(_timed(lambda: jax_run(update.run_updates)) / steps)
        times["jax"]["std"].append(_timed(lambda: jax_run(update.run_std_updates)) / steps)
        for name in VARIANTS:
            _install(c, methods[name])
            trainer.gradient_step(c)
            times[name]["update"].append(_timed(lambda: [trainer.gradient_step(c) for _ in range(steps)]) / steps)
            times[name]["std"].append(_timed(lambda: [trainer.std_step(c, rows) for _ in range(steps)]) / steps)
    _install(c, eager)
    c.loss.task.action_step = action_step

    # what one update costs besides its arithmetic: the same loop at batch 8
    small = trainer.build(task_id, config.replace(batch_size=8), seed=0)
    small.buffer.extend(data)
    [trainer.gradient_step(small) for _ in range(5)]
    batch8 = statistics.median(
        _timed(lambda: [trainer.gradient_step(small) for _ in range(steps)]) / steps for _ in range(rounds)
    )

    med = {n: {k: statistics.median(v) for k, v in t.items()} for n, t in times.items()}
    result = {
        "task": task_id,
        "batch_size": config.batch_size,
        "rounds": rounds,
        "steps_per_round": steps,
        "seconds_per_update": {n: m["update"] for n, m in med.items()},
        "seconds_per_std_update": {n: m["std"] for n, m in med.items()},
        "ratio_update_over_jax": {n: med[n]["update"] / med["jax"]["update"] for n in VARIANTS},
        "ratio_update_plus_std_over_jax": {
            n: (med[n]["update"] + med[n]["std"]) / (med["jax"]["update"] + med["jax"]["std"]) for n in VARIANTS
        },
        "compile_seconds": {"jax": jax_compile, **compile_seconds},
        "torch_seconds_per_update_batch8": batch8,
        "per_round": times,
        "torch_threads": torch.get_num_threads(),
        "cores": len(cells.available_cores()),
        "provenance": provenance(),
    }
    cells.write_json(out, result)
    jax_ms = 1e3 * (med["jax"]["update"] + med["jax"]["std"])
    for name in VARIANTS:
        ms = 1e3 * (med[name]["update"] + med[name]["std"])
        print(
            f"{name:16s} update {1e3 * med[name]['update']:6.1f} ms + std {1e3 * med[name]['std']:5.1f} ms = "
            f"{ms:6.1f} ms ({ms / jax_ms:.2f}x JAX's {jax_ms:.1f} ms)"
            + (f"; compile {compile_seconds[name]:.1f} s" if name in compile_seconds else "")
        )
    print(f"torch update at batch 8: {1e3 * batch8:.1f} ms -> {out}")
    return result


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="CactoPointMass-v0")
    p.add_argument("--rounds", type=int, default=8)
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--out", type=Path, default=OUT)
    a = p.parse_args()
    main(a.task, a.rounds, a.steps, a.out)
