"""CaT-PPO on Brax: a Brax env wrapper that computes delta, and a PPO loop on Brax's building blocks.

    from cacto_algo.cat.brax_ppo import CaTPPOConfig, train
    result = train(env, spec, CaTPPOConfig(num_timesteps=1_000_000), seed=0)   # env: an unbatched brax Env
    actions, _ = result.make_policy(result.params, deterministic=True)(obs, key)

Why a loop of our own: ``brax.training.agents.ppo.train`` takes one scalar ``discounting`` and reads terminations
from ``done``; CaT needs the per-step discount gamma (1 - delta_t) with delta kept OUT of ``done`` (a float done
would also trigger Brax's auto-reset). So this module assembles Brax's own pieces -- ``ppo.networks`` (networks,
inference function), ``acting.generate_unroll`` (rollouts), ``gradients.gradient_update_fn`` (the SGD step),
``acme.running_statistics`` (observation normalization), ``envs.training.wrap`` (vmap, episode limit, auto-reset)
-- into Brax PPO's training-step structure, with :func:`cacto_algo.cat.core.cat_gae` in place of ``compute_gae``.
With delta = 0 the loss is Brax's ``compute_ppo_loss`` (tested to 1e-6), so CaT-PPO differs from Brax PPO only
by the CaT terms. Everything is pure JAX under ``jit`` (one compiled call per epoch): it runs unchanged on GPU.

The env contract: the (unbatched) env writes ``state.info['constraint_violations']`` [K] at reset (zeros) and at
every step, in ``spec.names`` order. :class:`CaTBraxWrapper` (outermost, over the batched env) folds the step's
[B, K] violations into the running maxima (:func:`cacto_algo.cat.core.update`, once per env step over the batch),
writes ``state.info['cat_delta']`` [B] and replaces the reward by max(r (1 - delta), 0); ``done`` is untouched.
The running maxima ride in ``state.info['cat_c_max']`` [B, K] and ``state.info['cat_count']`` [B], replicated
across the batch so that every leaf of the state keeps the env axis first (what vmap and Brax's tools expect).

Training step (as Brax PPO's): ``batch_size * num_minibatches / num_envs`` unrolls of ``unroll_length`` steps from
all envs, the observation normalizer updated on them, then ``num_updates_per_batch`` passes over the data in
``num_minibatches`` shuffled minibatches of ``batch_size`` unrolls, each an Adam step on the PPO loss. One device
(as every cacto baseline); the running maxima are per device if someone shards the env batch.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax import envs as brax_envs
from brax.training import acting, gradients
from brax.training import networks as brax_networks
from brax.training import types as brax_types
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks

from cacto_algo.cat import core
from cacto_algo.run import check_seed

VIOLATIONS_KEY = "constraint_violations"


# ---- the env wrapper -------------------------------------------------------------------------------------------


class CaTBraxWrapper(brax_envs.Wrapper):
    """CaT over a BATCHED Brax env (put it outside ``brax.envs.training.wrap``), see the module docstring.

    Args:
      env: a batched env whose states carry ``info[violations_key]`` [B, K].
      spec: the constraints.
      violations_key: the info key of the violations.
    """

    def __init__(self, env: brax_envs.Env, spec: core.CaTSpec, violations_key: str = VIOLATIONS_KEY):
        super().__init__(env)
        if not isinstance(spec, core.CaTSpec):
            raise TypeError(f"CaTBraxWrapper expects a CaTSpec, got {type(spec).__name__}")
        self.spec, self.violations_key = spec, violations_key

    def _violations(self, state: brax_envs.State) -> jax.Array:
        if self.violations_key not in state.info:
            raise KeyError(
                f"CaTBraxWrapper: the env's state.info has no {self.violations_key!r} (keys: {sorted(state.info)})"
            )
        v = state.info[self.violations_key]
        if v.ndim != 2 or v.shape != (state.reward.shape[0], self.spec.size):
            raise ValueError(
                f"CaTBraxWrapper: info[{self.violations_key!r}] has shape {v.shape}, expected "
                f"[num_envs, {self.spec.size}] over a batched env ({list(self.spec.names)})"
            )
        return v

    def reset(self, rng: jax.Array) -> brax_envs.State:
        state = self.env.reset(rng)
        self._violations(state)
        if state.reward.ndim != 1:
            raise ValueError("CaTBraxWrapper wraps a batched env (rewards [num_envs]); put it outside the vmap")
        batch = state.reward.shape[0]
        fresh = core.init(self.spec)
        state.info["cat_c_max"] = jnp.broadcast_to(fresh.c_max, (batch, self.spec.size))
        state.info["cat_count"] = jnp.broadcast_to(fresh.count, (batch,))
        state.info["cat_delta"] = jnp.zeros((batch,), jnp.float32)
        return state

    def step(self, state: brax_envs.State, action: jax.Array) -> brax_envs.State:
        # rows are identical: the running maxima are one state for the whole batch
        cat = core.CaTState(spec=self.spec, c_max=state.info["cat_c_max"][0], count=state.info["cat_count"][0])
        state = self.env.step(state, action)
        cat, delta = core.update(cat, self._violations(state))
        batch = state.reward.shape[0]
        state.info["cat_c_max"] = jnp.broadcast_to(cat.c_max, (batch, self.spec.size))
        state.info["cat_count"] = jnp.broadcast_to(cat.count, (batch,))
        state.info["cat_delta"] = delta.astype(jnp.float32)
        return state.replace(reward=core.shaped_reward(state.reward, delta).astype(state.reward.dtype))


# ---- the loss --------------------------------------------------------------------------------------------------


def cat_ppo_loss(
    params: ppo_losses.PPONetworkParams,
    normalizer_params: Any,
    data: brax_types.Transition,
    rng: jax.Array,
    ppo_network: ppo_networks.PPONetworks,
    entropy_cost: float,
    discounting: float,
    reward_scaling: float,
    gae_lambda: float,
    clipping_epsilon: float,
    normalize_advantage: bool = True,
    vf_coefficient: float = 0.5,
) -> tuple[jax.Array, dict]:
    """The PPO loss of Brax PPO with the CaT discount: advantages and value targets from :func:`core.cat_gae`.

    ``data`` is a Transition with leading [batch, T] axes and ``extras['state_extras']`` holding ``truncation``
    and ``cat_delta``, ``extras['policy_extras']`` the behaviour policy's ``raw_action`` and ``log_prob`` (what
    ``acting.generate_unroll`` collects). Terminations are ``1 - discount`` outside truncations (Brax's reading).

    loss = -mean(min(rho A, clip(rho, 1 - eps, 1 + eps) A))          (A normalized when normalize_advantage)
           + vf_coefficient * 0.5 * mean((vs - V)^2) - entropy_cost * mean(entropy)

    Returns:
      (loss, metrics) with the three terms and the mean delta the estimate saw.
    """
    dist = ppo_network.parametric_action_distribution
    data = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), data)  # time first: [T, batch]
    logits = ppo_network.policy_network.apply(normalizer_params, params.policy, data.observation)
    values = ppo_network.value_network.apply(normalizer_params, params.value, data.observation)
    last_next_obs = jax.tree_util.tree_map(lambda x: x[-1], data.next_observation)
    bootstrap = ppo_network.value_network.apply(normalizer_params, params.value, last_next_obs)

    truncated = data.extras["state_extras"]["truncation"]
    terminated = (1.0 - data.discount) * (1.0 - truncated)
    delta = data.extras["state_extras"]["cat_delta"]
    vs, advantages = core.cat_gae(
        data.reward * reward_scaling, values, bootstrap, delta, terminated, truncated, discounting, gae_lambda
    )
    if normalize_advantage:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)

    log_prob = dist.log_prob(logits, data.extras["policy_extras"]["raw_action"])
    ratio = jnp.exp(log_prob - data.extras["policy_extras"]["log_prob"])
    clipped = jnp.clip(ratio, 1.0 - clipping_epsilon, 1.0 + clipping_epsilon)
    policy_loss = -jnp.mean(jnp.minimum(ratio * advantages, clipped * advantages))
    value_loss = vf_coefficient * 0.5 * jnp.mean((vs - values) ** 2)
    entropy_loss = -entropy_cost * jnp.mean(dist.entropy(logits, rng))
    total = policy_loss + value_loss + entropy_loss
    return total, {
        "total_loss": total,
        "policy_loss": policy_loss,
        "v_loss": value_loss,
        "entropy_loss": entropy_loss,
        "mean_delta": jnp.mean(delta),
    }


# ---- training --------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class CaTPPOConfig:
    """CaT-PPO hyperparameters; the names and defaults are ``brax.training.agents.ppo.train``'s where it has them
    (``policy_hidden_layer_sizes``/``value_hidden_layer_sizes``/``activation`` are ``make_ppo_networks``').

    ``num_evals`` (as in Brax) splits training into ``num_evals - 1`` jitted epochs with a ``progress_fn`` call
    after each (and one before training). Each training step does
    ``batch_size * num_minibatches * unroll_length`` env steps; ``num_timesteps`` is rounded up to whole epochs.
    """

    num_timesteps: int = 1_000_000
    episode_length: int = 1000
    num_envs: int = 2048
    batch_size: int = 1024
    num_minibatches: int = 32
    unroll_length: int = 5
    num_updates_per_batch: int = 4
    learning_rate: float = 3e-4
    entropy_cost: float = 1e-2
    discounting: float = 0.97
    gae_lambda: float = 0.95
    clipping_epsilon: float = 0.3
    max_grad_norm: float | None = None
    reward_scaling: float = 1.0
    normalize_observations: bool = True
    normalize_advantage: bool = True
    vf_coefficient: float = 0.5
    num_evals: int = 2
    policy_hidden_layer_sizes: Sequence[int] = (32, 32, 32, 32)
    value_hidden_layer_sizes: Sequence[int] = (256, 256, 256, 256, 256)
    activation: str = "swish"

    def __post_init__(self):
        positive = ("num_timesteps", "episode_length", "num_envs", "batch_size", "num_minibatches", "unroll_length")
        for name in (*positive, "num_updates_per_batch"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if (self.batch_size * self.num_minibatches) % self.num_envs:
            raise ValueError("batch_size * num_minibatches must be divisible by num_envs")
        if not isinstance(self.num_evals, int) or self.num_evals < 2:
            raise ValueError(f"num_evals must be an int >= 2 (one epoch at least), got {self.num_evals!r}")
        if not 0.0 <= self.discounting <= 1.0 or not 0.0 <= self.gae_lambda <= 1.0:
            raise ValueError("discounting and gae_lambda must lie in [0, 1]")
        if self.activation not in brax_networks.ACTIVATION:
            raise ValueError(f"unknown activation {self.activation!r}; one of {sorted(brax_networks.ACTIVATION)}")

    @property
    def env_steps_per_training_step(self) -> int:
        return self.batch_size * self.num_minibatches * self.unroll_length


class TrainingState(NamedTuple):
    """The learner's state (a pytree)."""

    params: ppo_losses.PPONetworkParams
    optimizer_state: optax.OptState
    normalizer_params: running_statistics.RunningStatisticsState


class CaTPPOSnapshot(NamedTuple):
    """Everything :func:`train` needs to go on where it stopped (``train(..., resume=snapshot)``): a pytree
    plus the env-step counter; ``key`` is the loop's PRNG key after the epoch (so a resumed run draws what an
    uninterrupted one would)."""

    training_state: TrainingState
    env_state: brax_envs.State
    key: jax.Array
    env_steps: int


class CaTPPOResult(NamedTuple):
    """What :func:`train` returns.

    Attributes:
      make_policy: Brax's ``make_policy(params, deterministic=False) -> policy(obs, key) -> (actions, extras)``.
      params: ``(normalizer_params, policy_params, value_params)``.
      metrics: the last epoch's metrics (host floats).
      env_state: the batched env state after training (its ``info`` holds the running maxima).
      env_steps: env steps done.
      initial_params: ``params`` before training (same layout).
    """

    make_policy: Callable
    params: tuple
    metrics: dict
    env_state: brax_envs.State
    env_steps: int
    initial_params: tuple


def make_networks(cfg: CaTPPOConfig, observation_size: int, action_size: int):
    """Brax's PPO networks (policy and value) of ``cfg``: what :func:`train` builds, so a caller can rebuild its
    policy from saved parameters (``ppo_networks.make_inference_fn(make_networks(...))``)."""
    normalize = (
        running_statistics.normalize if cfg.normalize_observations else brax_types.identity_observation_preprocessor
    )
    return ppo_networks.make_ppo_networks(
        observation_size,
        action_size,
        preprocess_observations_fn=normalize,
        policy_hidden_layer_sizes=tuple(cfg.policy_hidden_layer_sizes),
        value_hidden_layer_sizes=tuple(cfg.value_hidden_layer_sizes),
        activation=brax_networks.ACTIVATION[cfg.activation],
    )


class Learner:
    """The PPO learner of CaT-PPO: Brax's PPO networks, Adam, and one training step's learning from collected data.

    Shared by :func:`train` (data from a jitted Brax rollout) and ``cacto_algo.cat.host_ppo`` (data from a host-side
    vector env): both hand :meth:`learn` a Transition of [unrolls, T, ...] rows, so both learn alike.
    """

    def __init__(self, cfg: CaTPPOConfig, observation_size: int, action_size: int):
        self.cfg, self.observation_size = cfg, observation_size
        self.network = network = make_networks(cfg, observation_size, action_size)
        self.make_policy = ppo_networks.make_inference_fn(network)
        optimizer = optax.adam(cfg.learning_rate)
        if cfg.max_grad_norm is not None:
            optimizer = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optimizer)
        self.optimizer = optimizer
        loss_fn = functools.partial(
            cat_ppo_loss,
            ppo_network=network,
            entropy_cost=cfg.entropy_cost,
            discounting=cfg.discounting,
            reward_scaling=cfg.reward_scaling,
            gae_lambda=cfg.gae_lambda,
            clipping_epsilon=cfg.clipping_epsilon,
            normalize_advantage=cfg.normalize_advantage,
            vf_coefficient=cfg.vf_coefficient,
        )
        self._gradient_update = gradients.gradient_update_fn(loss_fn, optimizer, pmap_axis_name=None, has_aux=True)

    def init(self, key_policy: jax.Array, key_value: jax.Array) -> TrainingState:
        """Fresh parameters, optimizer state and observation normalizer."""
        network = self.network
        params = ppo_losses.PPONetworkParams(
            policy=network.policy_network.init(key_policy), value=network.value_network.init(key_value)
        )
        obs_spec = specs.Array((self.observation_size,), jnp.dtype("float32"))
        return TrainingState(
            params=params,
            optimizer_state=self.optimizer.init(params),
            normalizer_params=running_statistics.init_state(obs_spec),
        )

    def learn(self, training_state: TrainingState, data: brax_types.Transition, key: jax.Array):
        """Update the normalizer on ``data.observation``, then ``num_updates_per_batch`` passes of
        ``num_minibatches`` shuffled minibatches, an Adam step on :func:`cat_ppo_loss` each (pure; jit it).

        Args:
          data: [unrolls, T, ...] rows (one unroll of one env each) with the extras :func:`cat_ppo_loss` reads.

        Returns:
          (training_state, metrics [num_updates_per_batch, num_minibatches] of the loss terms, plus
          ``shaped_reward``, the data's mean reward).
        """
        cfg = self.cfg

        def minibatch_step(carry, minibatch, normalizer_params):
            optimizer_state, params, key = carry
            key, key_loss = jax.random.split(key)
            (_, metrics), params, optimizer_state = self._gradient_update(
                params, normalizer_params, minibatch, key_loss, optimizer_state=optimizer_state
            )
            return (optimizer_state, params, key), metrics

        def sgd_pass(carry, _, normalizer_params):
            optimizer_state, params, key = carry
            key, key_perm, key_grad = jax.random.split(key, 3)

            def to_minibatches(x):
                x = jax.random.permutation(key_perm, x)
                return x.reshape((cfg.num_minibatches, -1) + x.shape[1:])

            (optimizer_state, params, _), metrics = jax.lax.scan(
                functools.partial(minibatch_step, normalizer_params=normalizer_params),
                (optimizer_state, params, key_grad),
                jax.tree_util.tree_map(to_minibatches, data),
            )
            return (optimizer_state, params, key), metrics

        normalizer_params = running_statistics.update(training_state.normalizer_params, data.observation)
        (optimizer_state, params, _), metrics = jax.lax.scan(
            functools.partial(sgd_pass, normalizer_params=normalizer_params),
            (training_state.optimizer_state, training_state.params, key),
            (),
            length=cfg.num_updates_per_batch,
        )
        metrics = {**metrics, "shaped_reward": jnp.mean(data.reward)}
        return TrainingState(
            params=params, optimizer_state=optimizer_state, normalizer_params=normalizer_params
        ), metrics


def wrap_env(env: brax_envs.Env, spec: core.CaTSpec, config: CaTPPOConfig) -> CaTBraxWrapper:
    """The batched env :func:`train` steps: ``brax.envs.training.wrap`` (vmap, ``episode_length``, auto-reset)
    under :class:`CaTBraxWrapper`."""
    return CaTBraxWrapper(brax_envs.training.wrap(env, episode_length=config.episode_length), spec)


def snapshot_template(env: brax_envs.Env, spec: core.CaTSpec, config: CaTPPOConfig) -> CaTPPOSnapshot:
    """A snapshot with the structure, shapes and dtypes of :func:`train`'s snapshots under (env, spec, config),
    its arrays zero and ``env_steps`` 0: the template a saved snapshot's arrays load into
    (``cacto_algo.checkpoint.load(path, tuple(template[:3]))``). Traced, not run: nothing is compiled."""
    learner = Learner(config, env.observation_size, env.action_size)
    wrapped = wrap_env(env, spec, config)

    def initial(key):
        key, key_env, key_policy, key_value = jax.random.split(key, 4)
        return learner.init(key_policy, key_value), wrapped.reset(jax.random.split(key_env, config.num_envs)), key

    shapes = jax.eval_shape(initial, jax.random.PRNGKey(0))
    training_state, env_state, key = jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), shapes)
    return CaTPPOSnapshot(training_state, env_state, key, 0)


def train(
    env: brax_envs.Env,
    spec: core.CaTSpec,
    config: CaTPPOConfig,
    seed: int = 0,
    progress_fn: Callable[[int, dict], None] | None = None,
    resume: CaTPPOSnapshot | None = None,
    snapshot_fn: Callable[[CaTPPOSnapshot, dict], bool | None] | None = None,
) -> CaTPPOResult:
    """Train CaT-PPO on ``env`` (unbatched; it writes ``info['constraint_violations']``, see the module docstring).

    Args:
      env: the Brax env; wrapped here by ``brax.envs.training.wrap`` (vmap, ``episode_length``, auto-reset) and
        :class:`CaTBraxWrapper`.
      spec: its constraints.
      config: hyperparameters.
      seed: the PRNG seed.
      progress_fn: called on the host as ``progress_fn(env_steps, metrics)`` before training and after every epoch.
      resume: a snapshot of an earlier call with the same env, spec, config and seed: training goes on from it
        (its env steps count towards ``num_timesteps``; ``initial_params`` are then the snapshot's).
      snapshot_fn: called after every epoch (after ``progress_fn``) as ``snapshot_fn(snapshot, metrics)`` (to
        checkpoint); a True return stops training there (a wall-time budget).

    Returns:
      A :class:`CaTPPOResult`.

    Raises:
      ValueError: bad config or seed; an env without violations of the spec's shape.
    """
    seed = check_seed(seed)
    cfg = config
    wrapped = wrap_env(env, spec, cfg)
    key = jax.random.PRNGKey(int(seed))
    key, key_env, key_policy, key_value = jax.random.split(key, 4)
    env_state = jax.jit(wrapped.reset)(jax.random.split(key_env, cfg.num_envs))

    learner = Learner(cfg, env.observation_size, env.action_size)
    make_policy = learner.make_policy

    def training_step(carry, _):
        training_state, env_state, key = carry
        key_sgd, key_unroll, key_next = jax.random.split(key, 3)
        policy = make_policy((training_state.normalizer_params, training_state.params.policy))

        def unroll(carry, _):
            env_state, key = carry
            key, key_now = jax.random.split(key)
            env_state, data = acting.generate_unroll(
                wrapped, env_state, policy, key_now, cfg.unroll_length, extra_fields=("truncation", "cat_delta")
            )
            return (env_state, key), data

        (env_state, _), data = jax.lax.scan(
            unroll, (env_state, key_unroll), (), length=cfg.batch_size * cfg.num_minibatches // cfg.num_envs
        )
        # [unrolls, T, envs, ...] -> [unrolls * envs, T, ...]: one row per unroll of one env
        data = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 1, 2), data)
        data = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), data)
        training_state, metrics = learner.learn(training_state, data, key_sgd)
        return (training_state, env_state, key_next), metrics

    epochs = cfg.num_evals - 1
    steps_per_epoch = max(1, -(-cfg.num_timesteps // (epochs * cfg.env_steps_per_training_step)))

    @jax.jit
    def training_epoch(training_state, env_state, key):
        (training_state, env_state, _), metrics = jax.lax.scan(
            training_step, (training_state, env_state, key), (), length=steps_per_epoch
        )
        return training_state, env_state, jax.tree_util.tree_map(jnp.mean, metrics)

    training_state = learner.init(key_policy, key_value)
    env_steps = 0
    if resume is not None:
        training_state, env_state, key = jax.device_put((resume.training_state, resume.env_state, resume.key))
        env_steps = int(resume.env_steps)
    initial = (training_state.normalizer_params, training_state.params.policy, training_state.params.value)
    metrics: dict = {}
    if progress_fn is not None:
        progress_fn(env_steps, metrics)
    for _ in range(epochs - env_steps // (steps_per_epoch * cfg.env_steps_per_training_step)):
        start = time.perf_counter()
        key, key_epoch = jax.random.split(key)
        training_state, env_state, epoch_metrics = training_epoch(training_state, env_state, key_epoch)
        epoch_metrics = jax.device_get(epoch_metrics)
        env_steps += steps_per_epoch * cfg.env_steps_per_training_step
        metrics = {f"training/{k}": float(v) for k, v in epoch_metrics.items()}
        metrics["training/epoch_seconds"] = time.perf_counter() - start
        if progress_fn is not None:
            progress_fn(env_steps, metrics)
        if snapshot_fn is not None and snapshot_fn(CaTPPOSnapshot(training_state, env_state, key, env_steps), metrics):
            break
    params = (training_state.normalizer_params, training_state.params.policy, training_state.params.value)
    return CaTPPOResult(make_policy, params, metrics, env_state, env_steps, initial)


__all__ = [
    "VIOLATIONS_KEY",
    "CaTBraxWrapper",
    "CaTPPOConfig",
    "CaTPPOResult",
    "CaTPPOSnapshot",
    "Learner",
    "TrainingState",
    "cat_ppo_loss",
    "make_networks",
    "snapshot_template",
    "train",
    "wrap_env",
]
