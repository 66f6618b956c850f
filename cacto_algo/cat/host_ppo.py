"""CaT-PPO on a host-side Gymnasium vector env (MuJoCo's C physics on the CPU): Brax PPO's learner, host rollouts.

    from cacto_algo.cat.host_ppo import train
    result = train(AlienGoTrackingVectorEnv(32), spec, CaTPPOConfig(num_envs=32, ...), seed=0)

The same algorithm as :func:`cacto_algo.cat.brax_ppo.train` -- the same ``Learner`` (Brax's PPO networks, the
normalizer, :func:`cacto_algo.cat.brax_ppo.cat_ppo_loss` with CaT's discount, the SGD passes), the same
training-step shape (``batch_size * num_minibatches / num_envs`` unrolls of ``unroll_length`` steps from all envs,
then ``learner.learn``) -- but the rollouts run on the host: a jitted stochastic policy step, then the vector env's
``step``. Transitions are built as Brax's ``acting.generate_unroll`` builds them over an auto-resetting env:
``discount = 1 - done``, ``next_observation`` the observation the env returns (the next episode's first one after
an end, as Brax's AutoResetWrapper gives), ``truncation`` 1 where the episode was cut without a termination.

CaT on the host: after every env step the [N, K] ``info["constraint_violations"]`` fold into the running maxima
(:func:`cacto_algo.cat.core.update`, once per step over the batch, as :class:`CaTBraxWrapper` does), delta [N]
rides in the transition's ``cat_delta`` and the reward becomes max(r (1 - delta), 0).

The env contract: a ``gymnasium.vector.VectorEnv`` with SAME_STEP autoreset, ``num_envs == config.num_envs``,
Box actions in [-1, 1] and ``info["constraint_violations"]`` [N, K] in ``spec.names`` order at every step
(cacto_envs.tasks.aliengo.tracking_vector.AlienGoTrackingVectorEnv). Resuming restores the learner, the running
maxima, the PRNG key and the step count; the env's episodes start afresh (its MuJoCo states are not saved).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from brax.training import types as brax_types

from cacto_algo.cat import core
from cacto_algo.cat.brax_ppo import CaTPPOConfig, CaTPPOResult, Learner, TrainingState
from cacto_algo.run import check_seed


class HostSnapshot(NamedTuple):
    """What :func:`train` needs to go on (``train(..., resume=snapshot)``): the learner, the running maxima, the
    PRNG key after the epoch, the env-step count."""

    training_state: TrainingState
    cat: core.CaTState
    key: jax.Array
    env_steps: int


def snapshot_template(
    observation_size: int, action_size: int, spec: core.CaTSpec, config: CaTPPOConfig
) -> HostSnapshot:
    """A snapshot with the structure, shapes and dtypes of :func:`train`'s snapshots for an env of these sizes,
    its arrays zero and ``env_steps`` 0: the template a saved snapshot's arrays load into
    (``cacto_algo.checkpoint.load(path, tuple(template[:3]))``). Traced, not run: nothing is compiled."""
    learner = Learner(config, observation_size, action_size)

    def initial(key):
        key, _, key_policy, key_value = jax.random.split(key, 4)
        return learner.init(key_policy, key_value), core.init(spec), key

    shapes = jax.eval_shape(initial, jax.random.PRNGKey(0))
    training_state, cat, key = jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), shapes)
    return HostSnapshot(training_state, cat, key, 0)


def _check_env(env, spec: core.CaTSpec, cfg: CaTPPOConfig) -> None:
    if getattr(env, "num_envs", None) != cfg.num_envs:
        raise ValueError(f"the env has {getattr(env, 'num_envs', None)} envs, the config num_envs={cfg.num_envs}")
    mode = getattr(env, "metadata", {}).get("autoreset_mode")
    if getattr(mode, "value", mode) != "SameStep":
        raise ValueError(f"host CaT-PPO needs a SAME_STEP autoreset vector env, got autoreset_mode={mode!r}")


def train(
    env,
    spec: core.CaTSpec,
    config: CaTPPOConfig,
    seed: int = 0,
    resume: HostSnapshot | None = None,
    snapshot_fn: Callable[[HostSnapshot, dict], bool | None] | None = None,
    steps_per_epoch: int = 1,
) -> CaTPPOResult:
    """Train CaT-PPO on a host vector env (module docstring).

    Args:
      env: the vector env (``num_envs == config.num_envs``).
      spec: its constraints.
      config: hyperparameters (``num_timesteps``, the budget in env steps, rounded up to whole epochs).
      seed: the PRNG seed (the env is reset with it too).
      resume: a snapshot of an earlier call with the same env, spec, config and seed.
      snapshot_fn: called after every epoch as ``snapshot_fn(snapshot, metrics)``; True stops training there.
      steps_per_epoch: training steps between ``snapshot_fn`` calls.

    Returns:
      A ``CaTPPOResult`` (``env_state``: the final :class:`core.CaTState`).
    """
    seed = check_seed(seed)
    if steps_per_epoch < 1:
        raise ValueError(f"steps_per_epoch must be positive, got {steps_per_epoch}")
    cfg = config
    _check_env(env, spec, cfg)
    obs_size = env.single_observation_space.shape[0]
    act_size = env.single_action_space.shape[0]
    learner = Learner(cfg, obs_size, act_size)
    key = jax.random.PRNGKey(int(seed))
    key, _, key_policy, key_value = jax.random.split(key, 4)  # the Brax loop's split (its env key unused here)
    training_state, cat, env_steps = learner.init(key_policy, key_value), core.init(spec), 0
    if resume is not None:
        training_state, cat, key, env_steps = resume.training_state, resume.cat, resume.key, int(resume.env_steps)
    initial = (training_state.normalizer_params, training_state.params.policy, training_state.params.value)

    @jax.jit
    def act(training_state, obs, key):
        policy = learner.make_policy((training_state.normalizer_params, training_state.params.policy))
        return policy(obs, key)

    @jax.jit
    def shape(cat, reward, violations):
        cat, delta = core.update(cat, violations)
        return cat, delta.astype(jnp.float32), core.shaped_reward(reward, delta).astype(jnp.float32)

    learn = jax.jit(learner.learn)
    unrolls = cfg.batch_size * cfg.num_minibatches // cfg.num_envs
    obs, _ = env.reset(seed=int(seed))
    obs = np.asarray(obs, np.float32)
    metrics: dict = {}
    total_steps = cfg.num_timesteps
    while env_steps < total_steps:
        start = time.perf_counter()
        epoch_metrics = []
        for _ in range(steps_per_epoch):
            key, key_sgd, key_unroll = jax.random.split(key, 3)
            rows = []
            for _ in range(unrolls * cfg.unroll_length):
                key_unroll, key_step = jax.random.split(key_unroll)
                actions, extras = act(training_state, obs, key_step)
                next_obs, reward, terminated, truncated, info = env.step(np.asarray(actions))
                cat, delta, shaped = shape(cat, reward, info["constraint_violations"])
                done = np.logical_or(terminated, truncated)
                rows.append(
                    brax_types.Transition(
                        observation=obs,
                        action=np.asarray(actions, np.float32),
                        reward=shaped,
                        discount=(1.0 - done).astype(np.float32),
                        next_observation=np.asarray(next_obs, np.float32),
                        extras={
                            "policy_extras": extras,
                            "state_extras": {
                                "truncation": (truncated & ~terminated).astype(np.float32),
                                "cat_delta": delta,
                            },
                        },
                    )
                )
                obs = np.asarray(next_obs, np.float32)
            # [unrolls * T, envs, ...] -> [unrolls, T, envs, ...] -> [unrolls * envs, T, ...]
            data = jax.tree.map(lambda *xs: jnp.stack(xs), *rows)
            data = jax.tree.map(lambda x: x.reshape((unrolls, cfg.unroll_length) + x.shape[1:]), data)
            data = jax.tree.map(lambda x: jnp.swapaxes(x, 1, 2).reshape((-1, cfg.unroll_length) + x.shape[3:]), data)
            training_state, step_metrics = learn(training_state, data, key_sgd)
            epoch_metrics.append(jax.tree.map(jnp.mean, step_metrics))
            env_steps += cfg.env_steps_per_training_step
        means = jax.device_get(jax.tree.map(lambda *xs: jnp.mean(jnp.stack(xs)), *epoch_metrics))
        metrics = {f"training/{k}": float(v) for k, v in means.items()}
        metrics["training/epoch_seconds"] = time.perf_counter() - start
        if snapshot_fn is not None and snapshot_fn(HostSnapshot(training_state, cat, key, env_steps), metrics):
            break
    params = (training_state.normalizer_params, training_state.params.policy, training_state.params.value)
    return CaTPPOResult(learner.make_policy, params, metrics, cat, env_steps, initial)


__all__ = ["HostSnapshot", "snapshot_template", "train"]
