"""Speed of the CACTO update phase and TO phase at the reference sizes, next to this machine's matmul floor.

    python -m benchmarks.train_speed [--task CactoPointMass-v0] [--batch-sizes 2048 256] [--steps 200]
    taskset -c 0 python -m benchmarks.train_speed --phases [--tasks ...] [--batch-sizes 2048 1024 512]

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

``--phases`` (:func:`main_phases`): the CACTO-BIC update phases of each task (default: the car and the point mass)
at its default batch and at ``--batch-sizes``: milliseconds per step of ``update.run_updates`` (critic step, actor
step, target update) and of ``update.run_std_updates``, and the pieces jitted alone (critic loss + gradient, actor
loss + gradient, std-critic loss + gradient), each for the library as it is ("after") and for the straightforward
formulation ("before": every layer one matmul, ``networks.NARROW_OUTPUT = 0``, and the target critic run on every
batch, ``losses.SKIP_UNUSED_BOOTSTRAP = False``), interleaved call by call in one process. Each time is the median
over ``--repeats`` calls of wall time and of the process's CPU time (all its threads): under other users' load on
the same core the CPU time stays close to the unloaded wall time, the wall time does not. The buffer's ``done``
flags are the task's TD(n) ones (all samples with the point mass's Monte-Carlo targets).
At the default batch it also times two formulations that are not in the library, for the record: the critic loss
with dV/dx by forward mode (one jvp per state direction; reverse-over-forward for the weight gradient), and the
std-critic phase with the TD errors e = y - V(x) computed once for the whole buffer (the critic and the target
are fixed during that phase) instead of per batch, checked against ``run_std_updates`` (an update.py change).
Writes benchmarks/results/train_speed_phases_<backend>.json.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

import cacto_envs
from cacto_algo import buffer as replay
from cacto_algo import evaluate, losses, networks, update
from cacto_algo.config import CactoConfig, ILQRConfig, PhaseConfig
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


def _filled_buffer(task, params, config: CactoConfig, td_done: bool = False) -> replay.ReplayBuffer:
    """A full buffer of plausible samples (states from the start distribution, random times and targets).

    ``done`` is random (30%), or with ``td_done`` what TD(n) gives a sample at step k: done iff k + n >= T (all
    samples with Monte-Carlo targets, n >= T).
    """
    cap = config.buffer_size
    keys = jax.random.split(jax.random.PRNGKey(1), 4)
    x = jax.vmap(lambda k: task.sample_initial_state(k, params))(jax.random.split(keys[0], cap))
    x = x.at[:, -1].set(jax.random.uniform(keys[1], (cap,), maxval=task.horizon * task.dt))
    if td_done:
        done = jnp.floor(x[:, -1] / task.dt) + config.td_n >= task.horizon
    else:
        done = jax.random.uniform(keys[3], (cap,)) < 0.3
    data = replay.Batch(
        x=x,
        cost_to_go=jax.random.normal(keys[2], (cap,)) * 10.0,
        x_boot=x,
        done=done,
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


# ---- the update phases: before / after, the pieces, two candidate formulations -------------------------------

PHASE_TASKS = ("CactoDubinsCar-v0", "CactoPointMass-v0")
FORMULATIONS = ("before", "after")


@contextlib.contextmanager
def formulation(name: str):
    """Trace under ``name``: "after" the library as it is; "before" the straightforward formulation, every layer
    one matmul (``networks.NARROW_OUTPUT = 0``) and the target critic run on every batch
    (``losses.SKIP_UNUSED_BOOTSTRAP = False``). Only functions traced inside the block see it (JAX caches traces
    by function: trace a new one)."""
    if name not in FORMULATIONS:
        raise ValueError(f"formulation must be one of {FORMULATIONS}, got {name!r}")
    saved = networks.NARROW_OUTPUT, losses.SKIP_UNUSED_BOOTSTRAP
    if name == "before":
        networks.NARROW_OUTPUT, losses.SKIP_UNUSED_BOOTSTRAP = 0, False
    try:
        yield
    finally:
        networks.NARROW_OUTPUT, losses.SKIP_UNUSED_BOOTSTRAP = saved


def _timed(call, count: int) -> tuple[float, float]:
    """(wall ms, process CPU ms) per unit of one ``call()`` that does ``count`` units, to block_until_ready."""
    c, t = time.process_time(), time.perf_counter()
    jax.block_until_ready(call())
    return 1e3 * (time.perf_counter() - t) / count, 1e3 * (time.process_time() - c) / count


def _summary(samples: list[tuple[float, float]]) -> dict:
    wall, cpu = np.asarray(samples).T
    return {
        "wall_ms_median": float(np.median(wall)),
        "wall_ms_min": float(np.min(wall)),
        "cpu_ms_median": float(np.median(cpu)),
        "cpu_ms_min": float(np.min(cpu)),
        "calls": len(samples),
    }


def _interleaved(calls: dict, count: int, repeats: int) -> dict:
    """Each of ``calls`` (name -> a function of no argument, compiled already) ``repeats`` times, taking turns."""
    samples = {name: [] for name in calls}
    for _ in range(repeats):
        for name, call in calls.items():
            samples[name].append(_timed(call, count))
    return {name: _summary(s) for name, s in samples.items()}


def _with_ratio(before_after: dict) -> dict:
    b, a = before_after["before"], before_after["after"]
    return {
        **before_after,
        "speedup_cpu": b["cpu_ms_median"] / a["cpu_ms_median"],
        "speedup_wall": b["wall_ms_median"] / a["wall_ms_median"],
    }


def _critic_loss_forward_mode(layers, target_layers, normalizer, batch, *, net, task, params, gradient_weight):
    """losses.critic_loss (Sobolev) with dV/dx by forward mode: one jvp per state direction (time left out, as the
    loss leaves it out), so the weight gradient of the gradient term is reverse-over-forward. A candidate only."""
    y = losses.td_target(net, target_layers, normalizer, task, params, batch)
    n = batch.x.shape[-1]

    def value_and_gradient(x):
        value = lambda x: networks.state_value(net, layers, normalizer, task, params, x)  # noqa: E731
        directions = jnp.eye(n, dtype=x.dtype)[: n - 1]
        return jax.vmap(lambda e: jax.jvp(value, (x,), (e,)), out_axes=(None, 0))(directions)

    v, dv_dx = jax.vmap(value_and_gradient)(batch.x)
    value_error = jnp.mean((y - v) ** 2)
    gradient_error = jnp.mean(jnp.sum((losses.logsym(batch.value_grad[:, :-1]) - losses.logsym(dv_dx)) ** 2, -1))
    loss = value_error + gradient_weight * gradient_error
    return loss, {"critic_loss": loss, "value_error": value_error, "gradient_error": gradient_error}


def _td_errors(nets: update.Networks, data: replay.Batch, *, net, task, params, chunk: int = 4096) -> jax.Array:
    """e = y - V(x) for every buffer row (the critic and the target as they are), ``chunk`` rows at a time."""

    def errors(rows: replay.Batch) -> jax.Array:
        v = jax.vmap(lambda x: networks.state_value(net, nets.critic, nets.normalizer, task, params, x))(rows.x)
        return losses.td_target(net, nets.target_critic, nets.normalizer, task, params, rows) - v

    n = data.cost_to_go.shape[0]
    if n % chunk:
        return errors(data)
    chunks = jax.tree_util.tree_map(lambda a: a.reshape((n // chunk, chunk, *a.shape[1:])), data)
    return jax.lax.map(errors, chunks).reshape(n)


def _std_phase_with_errors(nets, errors, buffer, key, params, *, config, task, steps: int):
    """update.run_std_updates given the TD errors of every buffer row (``_td_errors``: the critic and the target
    are fixed in that phase), gathered per batch instead of two critic forward passes per step. A candidate for
    update.py: the same batches (the same keys and index draws), so the same steps up to float32 rounding."""
    net = config.network
    tx = update.std_optimizer(config)

    def body(carry, step_key):
        std, opt = carry
        index = jax.random.randint(step_key, (config.batch_size,), 0, jnp.maximum(buffer.size, 1))
        x, e = buffer.data.x[index], errors[index]

        def loss(s):
            log_var = jax.vmap(lambda x: networks.state_value(net, s, nets.normalizer, task, params, x))(x)
            return losses.gaussian_nll(log_var, e)

        grads = jax.grad(loss)(std)
        updates, opt = tx.update(grads, opt, std)
        return (optax.apply_updates(std, updates), opt), None

    (std, opt), _ = jax.lax.scan(body, (nets.std_critic, nets.std_opt), jax.random.split(key, steps))
    return std, opt


def bench_phases(task_id: str, batch: int, repeats: int, candidates: bool) -> dict:
    """Per-step times of the two update phases and of their pieces at ``batch``, before and after (one process)."""
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    config = CactoConfig.for_task(task_id, "cacto-bic", batch_size=batch)
    uc = config.update
    net = uc.network
    steps = max(5, round(20 * 2048 / batch))
    init = jax.jit(update.init_networks, static_argnums=(1, 2))
    buf = jax.jit(_filled_buffer, static_argnums=(0, 2, 3))(task, params, config, True)
    batch_rows = replay.sample(buf, jax.random.PRNGKey(3), batch)
    keys = iter(jax.random.split(jax.random.PRNGKey(2), 10_000))
    out = {"batch_size": batch, "steps_per_call": steps, "td_n": config.td_n, "done_share": float(buf.data.done.mean())}

    # the scanned phases: each formulation has its own networks (donated and carried from call to call)
    for phase, fn in (("run_updates", update.run_updates), ("run_std_updates", update.run_std_updates)):
        state, calls = {}, {}
        for name in FORMULATIONS:
            with formulation(name):
                # a fresh jit of the unwrapped phase (a new function: its own trace under this formulation)
                jitted = jax.jit(
                    lambda n, b, k, p, fn=fn: fn.__wrapped__(n, b, k, p, config=uc, task=task, steps=steps),
                    donate_argnums=(0,),
                )
                state[name] = init(jax.random.PRNGKey(0), uc, task, params)
                t = time.perf_counter()
                state[name], m = jitted(state[name], buf, next(keys), params)
                jax.block_until_ready(m)
                out.setdefault("compile_seconds_incl_first_run", {})[f"{phase}/{name}"] = time.perf_counter() - t

            def call(name=name, jitted=jitted, state=state):
                state[name], m = jitted(state[name], buf, next(keys), params)
                return m

            calls[name] = call
        out[phase] = _with_ratio(_interleaved(calls, steps, repeats))

    # the pieces alone: loss + gradient, one batch
    nets = init(jax.random.PRNGKey(0), uc, task, params)
    kw = dict(net=net, task=task, params=params)
    pieces = {
        "critic_loss_grad": (
            functools.partial(losses.critic_loss, sobolev=True, gradient_weight=uc.gradient_weight, **kw),
            (nets.critic, nets.target_critic, nets.normalizer, batch_rows),
        ),
        "actor_loss_grad": (
            functools.partial(
                losses.actor_loss,
                saturation_weight=uc.actor_saturation_weight,
                tanh_gradient=uc.actor_tanh_gradient,
                **kw,
            ),
            (nets.actor, nets.critic, nets.normalizer, batch_rows),
        ),
        "std_loss_grad": (
            functools.partial(losses.std_critic_loss, **kw),
            (nets.std_critic, nets.critic, nets.target_critic, nets.normalizer, batch_rows),
        ),
    }
    if candidates:
        pieces["critic_loss_grad_forward_mode"] = (
            functools.partial(_critic_loss_forward_mode, gradient_weight=uc.gradient_weight, **kw),
            pieces["critic_loss_grad"][1],
        )
    inner = 5
    for piece, (loss_fn, args) in pieces.items():
        calls = {}
        for name in FORMULATIONS if piece != "critic_loss_grad_forward_mode" else ("after",):
            with formulation(name):
                jitted = jax.jit(jax.value_and_grad(lambda *a, f=loss_fn: f(*a), has_aux=True))
                jax.block_until_ready(jitted(*args))

            def call(jitted=jitted, args=args):
                for _ in range(inner):
                    r = jitted(*args)
                return r

            calls[name] = call
        timed = _interleaved(calls, inner, repeats)
        out[piece] = _with_ratio(timed) if "before" in timed else timed["after"]

    if candidates:
        out["std_phase_precomputed_td_errors"] = _bench_std_precomputed(task, params, uc, buf, steps, repeats, init)
    return out


def _bench_std_precomputed(task, params, config, buf, steps: int, repeats: int, init) -> dict:
    """The std-critic phase with the TD errors computed once per phase (``_std_phase_with_errors``) against
    run_std_updates on the same networks and keys: ms per step, the one-off cost of the errors, the per-step cost
    with that spread over the phase lengths of the default schedule, and the agreement of the weights."""
    nets = init(jax.random.PRNGKey(0), config, task, params)
    key = jax.random.PRNGKey(5)
    td_errors = jax.jit(functools.partial(_td_errors, net=config.network, task=task, params=params))
    with_errors = jax.jit(functools.partial(_std_phase_with_errors, config=config, task=task, steps=steps))
    errors = jax.block_until_ready(td_errors(nets, buf.data))
    std, _ = jax.block_until_ready(with_errors(nets, errors, buf, key, params))
    ref, _ = update.run_std_updates(
        jax.tree_util.tree_map(jnp.copy, nets), buf, key, params, config=config, task=task, steps=steps
    )
    leaves, ref_leaves = jax.tree_util.tree_leaves(std), jax.tree_util.tree_leaves(ref.std_critic)
    diff = max(float(jnp.max(jnp.abs(a - b))) for a, b in zip(leaves, ref_leaves))
    library = {"nets": jax.tree_util.tree_map(jnp.copy, nets)}

    def run_library():
        library["nets"], m = update.run_std_updates(
            library["nets"], buf, key, params, config=config, task=task, steps=steps
        )
        return m

    timed = _interleaved(
        {"run_std_updates": run_library, "with_errors": lambda: with_errors(nets, errors, buf, key, params)},
        steps,
        repeats,
    )
    once = _interleaved({"td_errors": lambda: td_errors(nets, buf.data)}, 1, repeats)["td_errors"]
    schedule = PhaseConfig().updates_schedule
    return {
        **timed,
        "td_errors_whole_buffer": once,
        "buffer_rows": buf.capacity,
        "amortized_cpu_ms_per_step": {
            str(k): timed["with_errors"]["cpu_ms_median"] + once["cpu_ms_median"] / k for k in sorted(set(schedule))
        },
        "max_abs_weight_difference_after_phase": diff,
        "max_abs_weight": max(float(jnp.max(jnp.abs(a))) for a in ref_leaves),
    }


def main_phases(task_ids, batch_sizes, repeats: int, out: str = "") -> dict:
    """The update-phase benchmark (the module docstring's ``--phases``); writes its JSON and returns it."""
    load_start = os.getloadavg()
    rows = {}
    for task_id in task_ids:
        default = CactoConfig.for_task(task_id, "cacto-bic").batch_size
        sizes = [default, *[b for b in batch_sizes if b != default]]
        rows[task_id] = {"default_batch_size": default, "batches": []}
        for batch in sizes:
            r = bench_phases(task_id, batch, repeats, candidates=batch == default)
            rows[task_id]["batches"].append(r)
            for key in ("run_updates", "run_std_updates", "critic_loss_grad", "actor_loss_grad", "std_loss_grad"):
                b, a = r[key]["before"], r[key]["after"]
                print(
                    f"{task_id:<20} batch {batch:>5} {key:<17}: before {b['cpu_ms_median']:6.2f} ms CPU "
                    f"({b['wall_ms_median']:6.2f} wall), after {a['cpu_ms_median']:6.2f} ms CPU "
                    f"({a['wall_ms_median']:6.2f} wall) per step: x{r[key]['speedup_cpu']:.3f}",
                    flush=True,
                )
            if "critic_loss_grad_forward_mode" in r:
                fm, sp = r["critic_loss_grad_forward_mode"], r["std_phase_precomputed_td_errors"]
                print(
                    f"{task_id:<20} batch {batch:>5} candidates: critic loss+grad by forward mode "
                    f"{fm['cpu_ms_median']:.2f} ms CPU; std phase with the TD errors computed once "
                    f"{sp['with_errors']['cpu_ms_median']:.2f} (+ {sp['td_errors_whole_buffer']['cpu_ms_median']:.0f}"
                    f" once) vs {sp['run_std_updates']['cpu_ms_median']:.2f} ms CPU per step (weights agree to "
                    f"{sp['max_abs_weight_difference_after_phase']:.1e})",
                    flush=True,
                )
    result = {
        "benchmark": "train_speed_phases",
        "algo": "cacto-bic",
        "formulations": {
            "before": "every layer one matmul (networks.NARROW_OUTPUT = 0), the target critic on every batch "
            "(losses.SKIP_UNUSED_BOOTSTRAP = False)",
            "after": f"the library: output layers of <= {networks.NARROW_OUTPUT} columns by matrix-vector products, "
            "the target critic only for batches where some sample bootstraps",
        },
        "timing": "ms per step, medians over interleaved calls; cpu = the process's CPU time (all threads)",
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
        "tasks": rows,
        "provenance": {**provenance(), "load_average_start": load_start, "load_average_end": os.getloadavg()},
    }
    path = Path(out) if out else RESULTS / f"train_speed_phases_{jax.default_backend()}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, result)
    print(f"wrote {path}")
    return result


def _parse():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="CactoPointMass-v0")
    p.add_argument("--batch-sizes", type=int, nargs="+", default=None, help="default: 2048 256 (--phases: 1024 512)")
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--out", default="")
    p.add_argument("--phases", action="store_true", help="the update-phase benchmark (before / after, the pieces)")
    p.add_argument("--tasks", nargs="+", default=list(PHASE_TASKS), help="--phases: the tasks")
    p.add_argument("--repeats", type=int, default=7, help="--phases: interleaved calls per measurement")
    return p.parse_args()


if __name__ == "__main__":
    a = _parse()
    if a.phases:
        main_phases(a.tasks, a.batch_sizes or [1024, 512], a.repeats, a.out)
    else:
        main(a.task, a.batch_sizes or [2048, 256], a.steps, a.out)
