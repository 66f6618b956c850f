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
  actor's weights exported to the JAX actor, so the protocol's evaluation is the very code the JAX path uses) and
  an atomic checkpoint (``run_dir/checkpoints/ckpt_NNNNNN.pt``: the networks, the loss modules with the target
  critic, the optimizers, the replay buffer, the collector's key and the RNG of the batches).

Differences from the JAX path, by construction: the batches come from a torch generator (seeded by ``seed``),
the initial weights from torch's (the same distributions), the actor's rollouts for the warm starts run through
``TorchTask`` one step at a time, and the SIREN uses ``torch.sin`` (the JAX path a fast polynomial sine, within
2e-7). The loss maths is the same (tests/test_torchrl_components.py checks it against the JAX losses).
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

from cacto_algo import networks, training
from cacto_algo.config import CactoConfig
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
    """Fresh components of a run (see the module docstring for how they fit together)."""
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


# ---- checkpoints ----------------------------------------------------------------------------------------------


def _state(c: TorchRLComponents, progress: dict) -> dict:
    opt = {"critic": c.critic_opt.state_dict(), "actor": c.actor_opt.state_dict()}
    state = {
        "loss": c.loss.state_dict(),
        "optimizers": opt,
        "buffer": c.buffer.state_dict(),
        "buffer_rng": c.buffer._rng.get_state(),
        "collector": c.collector.state_dict(),
        "progress": progress,
    }
    if c.std_loss is not None:
        state["std_loss"] = c.std_loss.state_dict()
        opt["std"] = c.std_opt.state_dict()
    return state


def _restore(c: TorchRLComponents, state: dict) -> dict:
    c.loss.load_state_dict(state["loss"])
    c.critic_opt.load_state_dict(state["optimizers"]["critic"])
    c.actor_opt.load_state_dict(state["optimizers"]["actor"])
    c.buffer.load_state_dict(state["buffer"])
    c.buffer._rng.set_state(state["buffer_rng"])
    c.collector.load_state_dict(state["collector"])
    if c.std_loss is not None:
        c.std_loss.load_state_dict(state["std_loss"])
        c.std_opt.load_state_dict(state["optimizers"]["std"])
    return state["progress"]


def save_checkpoint(directory: Path, c: TorchRLComponents, progress: dict, keep: int) -> Path:
    """Write ``ckpt_<iteration>.pt`` atomically (a temporary file, then a rename); keep the newest ``keep``."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"ckpt_{progress['iteration']:06d}.pt"
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(_state(c, progress), tmp)
    os.replace(tmp, path)
    for old in sorted(directory.glob("ckpt_*.pt"))[:-keep]:
        old.unlink()
    return path


def _latest(directory: Path) -> Path | None:
    found = sorted(directory.glob("ckpt_*.pt")) if directory.is_dir() else []
    return found[-1] if found else None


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
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    if resume and run_dir is None:
        raise ValueError("resume=True needs a run_dir")
    c = build(task_id, config, seed)
    task, params = c.torch_task.task, c.torch_task.params
    run_dir = None if run_dir is None else Path(run_dir)
    prog = {"iteration": 0, "updates": 0, "to_problems": 0, "to_failed": 0, "wall_seconds": 0.0}
    metrics: list = []
    if run_dir is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
        latest = _latest(run_dir / "checkpoints")
        if latest is not None and not resume:
            raise FileExistsError(f"{run_dir} already holds a run; pass resume=True or another run_dir")
        saved = {"task": task_id, "seed": seed, "algorithm": ALGORITHM, "config": config.to_dict()}
        if latest is not None:
            old = json.loads((run_dir / "config.json").read_text())
            budget = ("total_updates", "max_minutes")
            strip = lambda d: {k: v for k, v in d["config"].items() if k not in budget}  # noqa: E731
            if (old["task"], old["seed"]) != (task_id, seed) or strip(old) != strip(json.loads(json.dumps(saved))):
                raise ValueError(f"{run_dir} holds another run (task, seed or config differ)")
            prog = _restore(c, torch.load(latest, weights_only=False))
            metrics = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line]
            metrics = [m for m in metrics if m["iteration"] < prog["iteration"]]
        (run_dir / "config.json").write_text(json.dumps(saved, indent=1))
        (run_dir / "metrics.jsonl").write_text("".join(json.dumps(training._json_safe(m)) + "\n" for m in metrics))
    evalset = training.evaluation_set(task, params)
    final_eval = metrics[-1].get("eval", {}) if metrics else {}
    from tqdm import tqdm

    bar = tqdm(total=config.total_updates, initial=prog["updates"], unit="upd", desc="updates (torchrl)",
               file=sys.stderr, disable=not progress, dynamic_ncols=True, mininterval=1.0)  # fmt: skip
    t_start = time.perf_counter() - prog["wall_seconds"]
    try:
        while prog["updates"] < config.total_updates:
            i = prog["iteration"]
            data = c.collector.next()
            if data.batch_size[0] > 0:  # a phase whose every solve failed adds nothing
                c.buffer.extend(data)
            if len(c.buffer) == 0:
                raise RuntimeError(
                    f"{task_id}: no TO solve has succeeded yet (phase {i}: 0 of {c.collector.last_phase['to_batch']}),"
                    " so there is nothing to train on; raise the iLQR budget or check the task's cost bound"
                )
            phase = c.collector.last_phase
            k_i = min(config.updates_at(i), config.total_updates - prog["updates"])
            t_upd, rows, stopped = time.perf_counter(), [], False
            for step in range(k_i):
                rows.append(gradient_step(c))
                if (step + 1) % config.chunk == 0 or step + 1 == k_i:
                    bar.update((step % config.chunk) + 1)
                    minutes = (time.perf_counter() - t_start) / 60.0
                    if config.max_minutes is not None and minutes >= config.max_minutes:
                        stopped = True
                        break
            done_steps = len(rows)
            t_upd = time.perf_counter() - t_upd
            t_std, std_metrics = time.perf_counter(), []
            if c.std_loss is not None:  # its batches: a generator of (seed, iteration), so a resume redraws them
                std_metrics = std_phase(c, done_steps, torch.Generator().manual_seed(_std_seed(seed, i)))
            t_std = time.perf_counter() - t_std
            prog = {
                "iteration": i + 1,
                "updates": prog["updates"] + done_steps,
                "to_problems": prog["to_problems"] + phase["to_batch"] + phase.get("to_explored", 0),
                "to_failed": prog["to_failed"] + phase["to_batch"] - phase["to_kept"],
                "wall_seconds": time.perf_counter() - t_start,
            }
            last = stopped or prog["updates"] >= config.total_updates
            row = {
                "iteration": i,
                "updates": prog["updates"],
                "to_problems": prog["to_problems"],
                "to_failed": prog["to_failed"],
                **{k: v for k, v in phase.items() if k not in ("phase", "to_kept")},
                "update_seconds": t_upd,
                "std_seconds": t_std,
                "buffer_size": len(c.buffer),
                **_mean_metrics(rows),
                **_mean_metrics(std_metrics),
            }
            if (i + 1) % config.eval_every == 0 or last:
                policy = networks.make_policy(config.network, c.actor.jax_layers(), c.actor.jax_normalizer())
                final_eval, _ = training.evaluate_actor(task, params, config, policy, evalset)
                row["eval"] = final_eval
                pol = final_eval["policy"]
                bar.set_postfix(it=i, R=f"{pol['best_basin_rate']:.2f}", G=f"{pol['gap_closed']:.2f}", refresh=True)
            prog["wall_seconds"] = time.perf_counter() - t_start
            row["wall_seconds"] = prog["wall_seconds"]
            metrics.append(row)
            if run_dir is not None:
                with open(run_dir / "metrics.jsonl", "a") as f:
                    f.write(json.dumps(training._json_safe(row)) + "\n")
                save_checkpoint(run_dir / "checkpoints", c, prog, config.keep_checkpoints)
            if callback is not None and callback(row, c):
                break
            if last:
                break
    finally:
        bar.close()
    return TorchRLTrainResult(task_id, seed, config, c, metrics, final_eval, run_dir)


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
