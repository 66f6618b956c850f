"""The update phase: the training state and K gradient steps as one compiled ``lax.scan``.

One gradient step (docs/algorithm.md, "The loop", step 3), on one uniformly sampled batch:
  1. critic step   (losses.critic_loss, AdamW),
  2. actor step    (losses.actor_loss with the JUST-UPDATED critic, AdamW),
  3. target update V' <- V' + tau (V - V').
``run_updates`` scans ``steps`` of them inside one jit; the buffer is an argument, not a carry (it does not
change during the phase), so it is never copied. ``run_std_updates`` is the std-critic phase of CACTO-BIC
(after the actor-critic phase, as many steps on fresh batches): AdamW steps of ``losses.std_critic_loss`` with
the critic and the target critic held fixed.

Every function here reads its settings from an ``UpdateConfig`` (``CactoConfig.update``), the only static
argument of the compiled ``run_updates`` / ``run_std_updates``: configs that differ elsewhere (a budget, the TO
phase) share one compiled update. (A whole CactoConfig also works, through its flat view, but then every field of
it is part of the compile key.)
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import optax

from cacto_algo import buffer as replay
from cacto_algo import losses, networks
from cacto_algo.config import UpdateConfig
from cacto_envs.task import Params, Task


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Networks:
    """The trained weights: critic V, target critic V', actor mu, their optimizer states, the input scale, and
    (``UpdateConfig.std_critic`` only; else None) the std-critic s and its optimizer state."""

    critic: list
    target_critic: list
    actor: list
    critic_opt: optax.OptState
    actor_opt: optax.OptState
    normalizer: networks.InputNormalizer
    std_critic: list | None = None
    std_opt: optax.OptState | None = None


def optimizers(config: UpdateConfig) -> tuple[optax.GradientTransformation, optax.GradientTransformation]:
    """(critic, actor) AdamW optimizers with the config's learning rates and decoupled weight decays."""
    critic = optax.adamw(config.critic_lr, weight_decay=config.critic_weight_decay)
    actor = optax.adamw(config.actor_lr, weight_decay=config.actor_weight_decay)
    return critic, actor


def std_optimizer(config: UpdateConfig) -> optax.GradientTransformation:
    """The std-critic's AdamW."""
    return optax.adamw(config.std_critic_lr, weight_decay=config.std_critic_weight_decay)


def init_networks(key: jax.Array, config: UpdateConfig, task: Task, params: Params) -> Networks:
    """Fresh weights (the target critic starts equal to the critic) and optimizer states."""
    k_critic, k_actor = jax.random.split(key)
    obs_dim = task.observation_dim
    critic = networks.critic_init(k_critic, config.network, obs_dim)
    actor = networks.actor_init(k_actor, config.network, obs_dim, task.control_dim)
    tx_critic, tx_actor = optimizers(config)
    std_critic = std_opt = None
    if config.std_critic:  # its own key (folded in), so the other networks' init does not depend on the flag
        std_critic = networks.critic_init(jax.random.fold_in(key, 1), config.network, obs_dim)
        std_opt = std_optimizer(config).init(std_critic)
    return Networks(
        critic=critic,
        target_critic=jax.tree_util.tree_map(jnp.copy, critic),
        actor=actor,
        critic_opt=tx_critic.init(critic),
        actor_opt=tx_actor.init(actor),
        normalizer=networks.input_normalizer(task, params),
        std_critic=std_critic,
        std_opt=std_opt,
    )


def gradient_step(
    nets: Networks, batch: replay.Batch, *, config: UpdateConfig, task: Task, params: Params
) -> tuple[Networks, dict]:
    """One critic step, one actor step, one target update (see the module docstring)."""
    tx_critic, tx_actor = optimizers(config)
    net = config.network
    critic_fn = functools.partial(
        losses.critic_loss,
        net=net,
        task=task,
        params=params,
        sobolev=config.critic_loss == "sobolev",
        gradient_weight=config.gradient_weight,
    )
    (_, c_metrics), c_grads = jax.value_and_grad(critic_fn, has_aux=True)(
        nets.critic, nets.target_critic, nets.normalizer, batch
    )
    c_updates, critic_opt = tx_critic.update(c_grads, nets.critic_opt, nets.critic)
    critic = optax.apply_updates(nets.critic, c_updates)

    actor_fn = functools.partial(
        losses.actor_loss,
        net=net,
        task=task,
        params=params,
        saturation_weight=config.actor_saturation_weight,
        tanh_gradient=config.actor_tanh_gradient,
        imitation_weight=config.actor_imitation_weight,
    )
    (_, a_metrics), a_grads = jax.value_and_grad(actor_fn, has_aux=True)(nets.actor, critic, nets.normalizer, batch)
    a_updates, actor_opt = tx_actor.update(a_grads, nets.actor_opt, nets.actor)
    actor = optax.apply_updates(nets.actor, a_updates)

    tau = config.target_rate
    target = jax.tree_util.tree_map(lambda t, c: t + tau * (c - t), nets.target_critic, critic)
    new = dataclasses.replace(
        nets, critic=critic, target_critic=target, actor=actor, critic_opt=critic_opt, actor_opt=actor_opt
    )
    return new, {**c_metrics, **a_metrics}


def std_step(nets: Networks, batch: replay.Batch, *, config: UpdateConfig, task: Task, params: Params):
    """One AdamW step of the std-critic (critic and target critic fixed)."""
    loss_fn = functools.partial(losses.std_critic_loss, net=config.network, task=task, params=params)
    (_, metrics), grads = jax.value_and_grad(loss_fn, has_aux=True)(
        nets.std_critic, nets.critic, nets.target_critic, nets.normalizer, batch
    )
    updates, std_opt = std_optimizer(config).update(grads, nets.std_opt, nets.std_critic)
    return dataclasses.replace(nets, std_critic=optax.apply_updates(nets.std_critic, updates), std_opt=std_opt), metrics


def _scan_steps(step, nets, buffer, key, params, config: UpdateConfig, task: Task, steps: int):
    """``steps`` applications of ``step`` (:func:`gradient_step` or :func:`std_step`) as one ``lax.scan``, each on
    a batch of ``config.batch_size`` rows drawn with its own key split from ``key``; the new networks and the
    means of the steps' metrics."""

    def body(carry, step_key):
        batch = replay.sample(buffer, step_key, config.batch_size)
        return step(carry, batch, config=config, task=task, params=params)

    nets, metrics = jax.lax.scan(body, nets, jax.random.split(key, steps))
    return nets, jax.tree_util.tree_map(jnp.mean, metrics)


@functools.partial(jax.jit, static_argnames=("config", "task", "steps"), donate_argnames=("nets",))
def run_updates(
    nets: Networks,
    buffer: replay.ReplayBuffer,
    key: jax.Array,
    params: Params,
    *,
    config: UpdateConfig,
    task: Task,
    steps: int,
) -> tuple[Networks, dict]:
    """``steps`` gradient steps as one ``lax.scan``; returns the new networks and the metrics' means.

    Compiled once per (``config``, ``task``, ``steps``, the shapes of the arrays): ``config`` is the update section.
    """

    return _scan_steps(gradient_step, nets, buffer, key, params, config, task, steps)


@functools.partial(jax.jit, static_argnames=("config", "task", "steps"), donate_argnames=("nets",))
def run_std_updates(
    nets: Networks,
    buffer: replay.ReplayBuffer,
    key: jax.Array,
    params: Params,
    *,
    config: UpdateConfig,
    task: Task,
    steps: int,
) -> tuple[Networks, dict]:
    """``steps`` std-critic steps (:func:`std_step`) as one ``lax.scan``, on batches drawn with ``key``."""
    if nets.std_critic is None:
        raise ValueError("these networks have no std-critic (config.std_critic is False)")

    return _scan_steps(std_step, nets, buffer, key, params, config, task, steps)


__all__ = [
    "Networks",
    "optimizers",
    "std_optimizer",
    "init_networks",
    "gradient_step",
    "std_step",
    "run_updates",
    "run_std_updates",
]
