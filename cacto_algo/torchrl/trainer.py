"""CACTO-BIC (or CACTO / CACTO-SL) trained from TorchRL components, composed as TorchRL's example scripts do.

    from cacto_algo.torchrl import train
    result = train("CactoPointMass-v0", CactoConfig.for_task("CactoPointMass-v0", "cacto-bic"), seed=0,
                   run_dir="runs/pm-torchrl")
    python -m cacto_algo.torchrl.trainer CactoPointMass-v0 --minutes 5 --run-dir runs/pm-torchrl

The loop (the same algorithm as ``cacto_algo.training``, whose docstring is the spec; the benchmark runner's
algorithm ``cacto-bic-torchrl``):

    collector (TrajOptCollector) -> ReplayBuffer(LazyTensorStorage) -> CactoLoss / StdCriticLoss
      -> torch.optim.AdamW -> SoftUpdate(target critic)

  each item of the collector (one TO phase) extends the replay buffer; then K_i gradient steps, each on one
  uniformly sampled batch: a critic step (``CactoLoss.loss_critic``), an actor step with the just-updated critic
  (``CactoLoss.loss_actor``), a soft update of the target critic (``SoftUpdate``, tau = ``target_rate``); then,
  with a std-critic, as many std-critic steps (``StdCriticLoss``) on fresh batches (drawn from every replay row with
  its TD error, computed once per phase since the critics are fixed in it: ``std_phase``); then the evaluation (the
  actor's weights exported to the JAX actor, so the protocol's evaluation is the very code the JAX path uses), a
  metrics row and an atomic checkpoint (``run_dir/checkpoints/ckpt_NNNNNN/``, ``cacto_algo.checkpoint``'s format:
  the loss modules with the networks and the target critic, the optimizers, the replay buffer, the collector's key
  and the RNG of the batches; ``cacto_algo.torchrl.checkpoints``). The run directory, the resume rule and the
  budgets are ``cacto_algo.run``'s, as for the JAX loop.

Differences from the JAX path, by construction: the batches come from a torch generator (seeded by ``seed``),
the initial weights from torch's (the same distributions), the actor's rollouts for the warm starts call the torch
policy once per step (``cacto_algo.evaluate.policy_rollout`` with a host policy), and the SIREN uses ``torch.sin``
(the JAX path a fast polynomial sine, within 2e-7). The loss maths is the same (tests/test_torchrl_components.py
checks it against the JAX losses).
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import jax
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.objectives import SoftUpdate

import cacto_envs
from cacto_algo import checkpoint, networks, run, training
from cacto_algo import phase as to_phase
from cacto_algo.config import CactoConfig
from cacto_algo.torchrl import checkpoints
from cacto_algo.torchrl.collector import TrajOptCollector
from cacto_algo.torchrl.losses import SOBOLEV, VALUE, CactoLoss, StdCriticLoss
from cacto_algo.torchrl.modules import CactoActor, CactoCritic, actor_module, critic_module
from cacto_envs.adapters.torch import TorchTask

ALGORITHM = "cacto-bic-torchrl"


@dataclasses.dataclass
class TorchRLComponents:
    """The composed pieces of one run (what a TorchRL user would build by hand)."""

    torch_task: TorchTask
    actor: CactoActor
    critic: CactoCritic
    std_critic: CactoCritic | None
    loss: CactoLoss
    std_loss: StdCriticLoss | None
    target_updater: SoftUpdate
    critic_opt: torch.optim.Optimizer
    actor_opt: torch.optim.Optimizer
    std_opt: torch.optim.Optimizer | None
    buffer: ReplayBuffer
    collector: TrajOptCollector
    generator: torch.Generator


@dataclasses.dataclass(frozen=True)
class TorchRLTrainResult:
    """What :func:`train` returns: the trained components, one metrics row per iteration (the JAX path's format,
    also in ``run_dir/metrics.jsonl``), the last evaluation, where it was written."""

    task_id: str
    seed: int
    config: CactoConfig
    components: TorchRLComponents
    metrics: list
    final_eval: dict
    run_dir: Path | None

    def policy(self) -> jax.tree_util.Partial:
        """The actor as the JAX path's batched policy pytree (the same weights)."""
        actor = self.components.actor
        return networks.make_policy(self.config.network, actor.jax_layers(), actor.jax_normalizer())


def build(task_id: str, config: CactoConfig, seed: int, device: str = "cpu") -> TorchRLComponents:
    """Fresh components of a run (see the module docstring for how they fit together).

    Raises:
      NotImplementedError: ``config.actor_imitation_weight`` > 0 (the imitation term is the JAX loop's only).
    """
    if config.actor_imitation_weight > 0:
        raise NotImplementedError(
            "actor_imitation_weight > 0 is implemented in the JAX loop (cacto_algo.train) only; set it to 0 here"
        )
    tt = TorchTask(task_id)
    task, params = tt.task, tt.params
    generator = torch.Generator().manual_seed(seed)
    normalizer = networks.input_normalizer(task, params)
    net = config.network
    actor = CactoActor(net, task.observation_dim, task.control_dim, normalizer, generator)
    critic = CactoCritic(net, task.observation_dim, normalizer, generator)
    loss = CactoLoss(
        actor_module(actor),
        critic_module(critic),
        tt,
        critic_loss=SOBOLEV if config.critic_loss == "sobolev" else VALUE,
        gradient_weight=config.gradient_weight,
        saturation_weight=config.actor_saturation_weight,
        tanh_gradient=config.actor_tanh_gradient,
    )
    std_critic = std_loss = std_opt = None
    if config.std_critic:
        std_critic = CactoCritic(net, task.observation_dim, normalizer, generator)
        std_loss = StdCriticLoss(critic_module(std_critic, out_key="log_variance"), loss)
        std_opt = torch.optim.AdamW(
            std_loss.std_network_params.values(True, True),
            lr=config.std_critic_lr,
            weight_decay=config.std_critic_weight_decay,
            fused=True,
        )
    critic_opt = torch.optim.AdamW(
        loss.value_network_params.values(True, True),
        lr=config.critic_lr,
        weight_decay=config.critic_weight_decay,
        fused=True,
    )
    actor_opt = torch.optim.AdamW(
        loss.actor_network_params.values(True, True),
        lr=config.actor_lr,
        weight_decay=config.actor_weight_decay,
        fused=True,
    )
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(config.buffer_size, device=device),
        batch_size=config.batch_size,
        generator=torch.Generator().manual_seed(seed + 1),
    )
    std_module = None if std_critic is None else critic_module(std_critic, out_key="log_variance")
    collector = TrajOptCollector(tt, actor_module(actor), config, std_critic=std_module, seed=seed, device=device)
    return TorchRLComponents(
        torch_task=tt,
        actor=actor,
        critic=critic,
        std_critic=std_critic,
        loss=loss,
        std_loss=std_loss,
        target_updater=SoftUpdate(loss, tau=config.target_rate),
        critic_opt=critic_opt,
        actor_opt=actor_opt,
        std_opt=std_opt,
        buffer=buffer,
        collector=collector,
        generator=generator,
    )


def gradient_step(c: TorchRLComponents) -> dict:
    """One critic step, one actor step (with the just-updated critic), one target update, on one batch."""
    batch = c.buffer.sample()
    loss_critic, metrics = c.loss.loss_critic(batch)
    c.critic_opt.zero_grad(set_to_none=True)
    loss_critic.backward()
    c.critic_opt.step()
    loss_actor, _ = c.loss.loss_actor(batch)
    c.actor_opt.zero_grad(set_to_none=True)
    loss_actor.backward()
    c.actor_opt.step()
    c.target_updater.step()
    return {"critic_loss": loss_critic.detach(), "actor_loss": loss_actor.detach(), **metrics}


def std_step(c: TorchRLComponents, rows: ReplayBuffer | None = None) -> dict:
    """One AdamW step of the std-critic (critic and target critic fixed) on a fresh batch of ``rows`` (a replay
    buffer of (observation, td_error) rows, :func:`std_rows`; default: the replay buffer, errors computed)."""
    out = c.std_loss((c.buffer if rows is None else rows).sample())
    c.std_opt.zero_grad(set_to_none=True)
    out["loss_std"].backward()
    c.std_opt.step()
    return {"std_loss": out["loss_std"].detach(), **{k: out[k] for k in ("std_log_variance", "td_error_sq")}}


def std_rows(c: TorchRLComponents, generator: torch.Generator) -> ReplayBuffer:
    """Every replay row's observation and TD error under the current (fixed) critics, as a replay buffer that
    samples batches of the config's size with ``generator``: what a std-critic phase trains on."""
    rows = c.buffer[: len(c.buffer)]
    errors = c.std_loss.td_errors(rows)
    key = c.std_loss.tensor_keys
    data = TensorDict({key.observation: rows.get(key.observation), key.td_error: errors}, batch_size=errors.shape)
    out = ReplayBuffer(storage=LazyTensorStorage(len(errors)), batch_size=c.buffer.batch_size, generator=generator)
    out.extend(data)
    return out


def std_phase(c: TorchRLComponents, steps: int, generator: torch.Generator) -> list[dict]:
    """``steps`` std-critic steps after an update phase, each on a fresh uniform batch of the replay rows.

    The critics are fixed for the whole phase, so each row's TD error is computed once (:func:`std_rows`) instead
    of in every step (two critic passes per batch): the same loss on rows drawn the same way.
    """
    if steps <= 0:
        return []
    rows = std_rows(c, generator)
    return [std_step(c, rows) for _ in range(steps)]


def _std_seed(seed: int, iteration: int) -> int:
    """The seed of iteration ``iteration``'s std-critic batches (disjoint from the replay buffer's ``seed + 1``)."""
    return (seed + 1) * 1_000_003 + iteration


def _extra(task_id: str, seed: int) -> dict:
    return {"task": task_id, "seed": seed, "algorithm": ALGORITHM}


# ---- the loop ---------------------------------------------------------------------------------------------------


def _mean_metrics(rows: list[dict]) -> dict:
    if not rows:
        return {}
    return {k: float(torch.stack([r[k] for r in rows]).mean()) for k in rows[0]}


def train(
    task_id: str,
    config: CactoConfig | None = None,
    seed: int = 0,
    run_dir: str | os.PathLike | None = None,
    resume: bool = False,
    progress: bool = True,
    callback=None,
) -> TorchRLTrainResult:
    """Train CACTO-BIC (the config's algorithm) from the TorchRL components.

    Args and the budget (``config.total_updates``, ``config.max_minutes``) are those of ``cacto_algo.train``;
    ``callback(row, components)`` returning True stops training.
    """
    config = CactoConfig.for_task(task_id) if config is None else config
    seed = run.check_seed(seed)
    log = (lambda line: print(line, file=sys.stderr)) if progress else None  # noqa: E731
    bare = cacto_envs.make_task(task_id)
    config = to_phase.calibrated_config(bare, bare.default_params(), config, run.saved_config(run_dir, resume), log)
    rd = run.open_run(run_dir, task_id, seed, config, resume)
    c = build(task_id, config, seed)
    task, params = c.torch_task.task, c.torch_task.params
    prog = checkpoint.Progress()
    metrics: list = []
    if rd is not None:
        if rd.holds_run() or any(rd.checkpoints.glob("ckpt_*.pt")):
            prog = checkpoints.load_latest(rd.checkpoints, c)
            metrics = rd.read_metrics(prog.iteration)
        rd.start({"task": task_id, "seed": seed, "algorithm": ALGORITHM, "config": config.to_dict()}, metrics)
    evalset = training.evaluation_set(task, params)
    final_eval = metrics[-1].get("eval", {}) if metrics else {}
    bar = run.progress_bar(config.total_updates, prog.updates, progress, desc="updates (torchrl)")
    clock = run.Clock(prog.wall_seconds)
    try:
        while prog.updates < config.total_updates:
            i = prog.iteration
            data = c.collector.next()
            if data.batch_size[0] > 0:  # a phase whose every solve failed adds nothing
                c.buffer.extend(data)
            if len(c.buffer) == 0:
                raise RuntimeError(
                    f"{task_id}: no TO solve has succeeded yet (phase {i}: 0 of {c.collector.last_phase['to_batch']}),"
                    " so there is nothing to train on; raise the iLQR budget or check the task's cost bound"
                )
            phase, phase_row = c.collector.last_result, c.collector.last_phase
            k_i = run.iteration_updates(config, i, prog.updates)
            t_upd, rows, stopped = time.perf_counter(), [], False
            for step in range(k_i):
                rows.append(gradient_step(c))
                if (step + 1) % config.chunk == 0 or step + 1 == k_i:
                    bar.update((step % config.chunk) + 1)
                    if clock.out_of_time(config.max_minutes):
                        stopped = True
                        break
            done_steps = len(rows)
            t_upd = time.perf_counter() - t_upd
            t_std, std_metrics = time.perf_counter(), []
            if c.std_loss is not None:  # its batches: a generator of (seed, iteration), so a resume redraws them
                std_metrics = std_phase(c, done_steps, torch.Generator().manual_seed(_std_seed(seed, i)))
            t_std = time.perf_counter() - t_std
            prog, last = run.iteration_end(prog, i, phase, done_steps, clock, config.total_updates, stopped)
            row = run.iteration_row(
                i,
                prog,
                phase,
                seconds={"to_seconds": phase_row["to_seconds"], "update_seconds": t_upd, "std_seconds": t_std},
                buffer_size=len(c.buffer),
                means={**_mean_metrics(rows), **_mean_metrics(std_metrics)},
            )
            if run.evaluates(i, config.eval_every, last):
                policy = networks.make_policy(config.network, c.actor.jax_layers(), c.actor.jax_normalizer())
                final_eval, _ = training.evaluate_actor(task, params, config, policy, evalset)
                row["eval"] = final_eval
                pol = final_eval["policy"]
                bar.set_postfix(it=i, R=f"{pol['best_basin_rate']:.2f}", G=f"{pol['gap_closed']:.2f}", refresh=True)
            prog = run.record_iteration(
                row,
                prog,
                clock,
                metrics,
                rd,
                lambda p: checkpoints.save(rd.checkpoints, c, p, config.keep_checkpoints, extra=_extra(task_id, seed)),
            )
            if callback is not None and callback(row, c):
                break
            if last:
                break
    finally:
        bar.close()
    return TorchRLTrainResult(task_id, seed, config, c, metrics, final_eval, None if rd is None else rd.path)


def main(argv: list[str] | None = None) -> None:
    import argparse

    p = argparse.ArgumentParser(description="CACTO-BIC from TorchRL components")
    p.add_argument("task")
    p.add_argument("--algo", default="cacto-bic", choices=["cacto-bic", "cacto-sl", "cacto"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--minutes", type=float, default=None)
    p.add_argument("--updates", type=int, default=None)
    p.add_argument("--run-dir", default=None)
    p.add_argument("--resume", action="store_true")
    a = p.parse_args(argv)
    over = {"max_minutes": a.minutes} if a.minutes else {}
    if a.updates:
        over["total_updates"] = a.updates
    result = train(a.task, CactoConfig.for_task(a.task, a.algo, **over), a.seed, a.run_dir, a.resume)
    pol = result.final_eval.get("policy", {})
    print(json.dumps({k: pol.get(k) for k in ("mean_cost", "best_basin_rate", "gap_closed", "policy_alone_cost")}))


if __name__ == "__main__":
    main()


__all__ = [
    "ALGORITHM",
    "TorchRLComponents",
    "TorchRLTrainResult",
    "build",
    "gradient_step",
    "std_phase",
    "std_rows",
    "std_step",
    "train",
]
