"""How a tracker (a CaT-PPO policy of CactoAlienGoTracking-v0) is evaluated: during training, and after it.

The training evaluations run the deterministic policy for one episode on each of ``n_envs`` fresh random plans
(no auto-reset, up to the longest plan, :func:`cacto_algo.aliengo.tracker.plan_steps`) and report:

* ``eval_reward``: the mean per-step task reward (in [0, 1]; 1 is perfect tracking) until each episode ends;
* ``eval_episode_length``: control steps until the episode ends (the plan's end or a hard violation), and
  ``eval_plan_length`` the steps the plans last; ``eval_fell``: the share ended by a hard violation or divergence;
* ``eval_foot_error``: the foot-placement error (m): |foothold of the phase - foot xy| over the feet that should
  stand (the observation's ``foot_errors`` where ``stance`` is 1), averaged over alive steps.

:func:`make_evaluator` runs it in MJX (one jitted call), :func:`make_mujoco_evaluator` in MuJoCo (C).
:func:`foot_placement` measures a trained policy's touch-downs in MuJoCo.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from cacto_algo.aliengo.tracker import FOOT_ERRORS, STANCE, make_policy_fn, plan_steps
from cacto_algo.cat.brax_ppo import CaTPPOConfig
from cacto_envs.tasks.aliengo import tracking, tracking_env
from cacto_envs.tasks.aliengo.tracking_vector import AlienGoTrackingVectorEnv


def make_evaluator(env: tracking_env.AlienGoTrackingBraxEnv, cfg: CaTPPOConfig, n_envs: int):
    """A jitted ``evaluate(normalizer_params, policy_params, key) -> dict`` of the deterministic policy in MJX (the
    module docstring's metrics), one episode per env on fresh random plans drawn from ``key``."""
    make_policy = make_policy_fn(cfg)
    reset, step = jax.vmap(env.reset), jax.vmap(env.step)
    steps = plan_steps(env.config)

    @jax.jit
    def evaluate(normalizer_params, policy_params, key):
        policy = make_policy((normalizer_params, policy_params), deterministic=True)
        state = reset(jax.random.split(key, n_envs))

        def body(carry, key):
            state, alive, ever_done = carry
            action, _ = policy(state.obs, key)
            state = step(state, action)
            stance = state.obs[:, STANCE]
            errors = jnp.linalg.norm(state.obs[:, FOOT_ERRORS].reshape(-1, 4, 2), axis=-1)
            foot_error = jnp.sum(errors * stance, axis=-1) / jnp.maximum(jnp.sum(stance, axis=-1), 1.0)
            fell = (
                state.metrics["trunk_or_thigh_contact"] + state.metrics["upside_down"] + state.metrics["diverged"]
            ) > 0
            row = {"alive": alive, "reward": state.reward * alive, "foot_error": foot_error * alive}
            done = state.done > 0
            new_alive = alive * (1.0 - done)
            fell_now = alive * done * fell
            return (state, new_alive, ever_done + fell_now), row

        alive = jnp.ones(n_envs)
        (state, _, fell), rows = jax.lax.scan(body, (state, alive, jnp.zeros(n_envs)), jax.random.split(key, steps))
        length = jnp.sum(rows["alive"], axis=0)  # [n_envs] control steps until the episode ended
        plan_length = jnp.ceil(jax.vmap(lambda p: p.total_duration())(state.pipeline_state.plan) / env.control_dt)
        return {
            "eval_reward": jnp.mean(jnp.sum(rows["reward"], axis=0) / length),
            "eval_episode_length": jnp.mean(length),
            "eval_plan_length": jnp.mean(plan_length),
            "eval_fell": jnp.mean(fell),
            "eval_foot_error": jnp.sum(rows["foot_error"]) / jnp.sum(rows["alive"]),
        }

    return evaluate


def make_mujoco_evaluator(cfg: CaTPPOConfig, n_envs: int, seed: int, config: tracking.TrackingConfig | None = None):
    """:func:`make_evaluator`'s evaluation in MuJoCo (C) instead of MJX: the deterministic policy, one episode on
    each of ``n_envs`` random plans (the same plans at every call: the vector env is reset with ``seed``), the same
    metrics; ``evaluate(normalizer_params, policy_params, key)`` returns host floats."""
    make_policy = make_policy_fn(cfg)
    env = AlienGoTrackingVectorEnv(n_envs, config)
    steps = plan_steps(env.config)
    act = jax.jit(
        lambda normalizer, policy, obs, key: make_policy((normalizer, policy), deterministic=True)(obs, key)[0]
    )

    def evaluate(normalizer_params, policy_params, key):
        obs, _ = env.reset(seed=seed)
        plan_length = np.ceil(np.sum(env.plans.durations, axis=-1) / env.control_dt)
        alive, fell = np.ones(n_envs, bool), np.zeros(n_envs, bool)
        length, reward, error_sum = np.zeros(n_envs), np.zeros(n_envs), 0.0
        for _ in range(steps):
            action = np.asarray(act(normalizer_params, policy_params, jnp.asarray(obs), key))
            obs, r, terminated, truncated, info = env.step(action)
            seen = np.where(info["_final_obs"][:, None], info["final_obs"], obs)  # this episode's observation
            stance = seen[:, STANCE]
            errors = np.linalg.norm(seen[:, FOOT_ERRORS].reshape(-1, 4, 2), axis=-1)
            foot_error = np.sum(errors * stance, axis=-1) / np.maximum(np.sum(stance, axis=-1), 1.0)
            length += alive
            reward += r * alive
            error_sum += float(np.sum(foot_error * alive))
            done = terminated | truncated
            hard = info["trunk_or_thigh_contact"] | info["upside_down"] | info["diverged"]
            fell |= alive & done & hard
            alive &= ~done
            if not alive.any():
                break
        return {
            "eval_reward": float(np.mean(reward / length)),
            "eval_episode_length": float(np.mean(length)),
            "eval_plan_length": float(np.mean(plan_length)),
            "eval_fell": float(np.mean(fell)),
            "eval_foot_error": error_sum / float(np.sum(length)),
        }

    return evaluate


def foot_placement(training_state, env_steps: int, cfg: CaTPPOConfig, episodes: int, seed: int) -> dict:
    """The trained (deterministic) policy in MuJoCo (``AlienGoTrackingEnv``) on ``episodes`` random plans.

    Args:
      training_state: the learner's state (``cacto_algo.cat.brax_ppo.TrainingState``).
      env_steps: the env steps it was trained for (reported).
      cfg: its CaT-PPO config.
      episodes: how many episodes (plans), seeded ``seed``, ``seed + 1``, ...
      seed: the first episode's seed.

    Returns:
      The foot-placement error of every touch-down (|foothold of the phase - foot xy| of a foot whose contact
      begins, from the observation's ``foot_errors``): its quantiles, mean, share under 5 cm and a histogram (2 cm
      bins); the mean stance-foot error; the mean episode and plan lengths; the share of episodes that fell.
    """
    ts = training_state
    policy = jax.jit(make_policy_fn(cfg)((ts.normalizer_params, ts.params.policy), deterministic=True))
    env = tracking_env.AlienGoTrackingEnv()
    key = jax.random.PRNGKey(0)
    touchdowns, lengths, plan_lengths, fell, stance_errors = [], [], [], 0, []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        contact = np.ones(4, bool)
        plan_lengths.append(float(np.ceil(float(np.sum(env.plan.durations)) / env.control_dt)))
        length = 0
        while length < plan_steps(env.config):
            length += 1
            action, _ = policy(jnp.asarray(obs), key)
            obs, _, terminated, truncated, info = env.step(np.asarray(action))
            now = np.asarray(tracking.readings_from_mujoco(env.ids, env.data).foot_contact, bool)
            errors = np.linalg.norm(obs[FOOT_ERRORS].reshape(4, 2), axis=-1)
            touchdowns.extend(errors[now & ~contact].tolist())
            stance = obs[STANCE] > 0.5
            if stance.any():
                stance_errors.append(float(errors[stance].mean()))
            contact = now
            if terminated or truncated:
                fell += int(info["trunk_or_thigh_contact"] or info["upside_down"] or info["diverged"])
                break
        lengths.append(length)
    errors = np.asarray(touchdowns)
    quantiles = (0.1, 0.25, 0.5, 0.75, 0.9)
    return {
        "what": "trained policy (deterministic) in MuJoCo on random plans: foot-placement error at touch-down (m)",
        "episodes": episodes,
        "seeds": [seed, seed + episodes - 1],
        "env_steps_trained": int(env_steps),
        "touchdowns": int(errors.size),
        "touchdown_error_quantiles": {str(q): float(np.quantile(errors, q)) for q in quantiles} if errors.size else {},
        "touchdown_error_mean": float(errors.mean()) if errors.size else None,
        "touchdown_fraction_under_5cm": float(np.mean(errors < 0.05)) if errors.size else None,
        "touchdown_histogram_cm": np.histogram(errors * 100, bins=np.arange(0, 32, 2))[0].tolist()
        if errors.size
        else [],
        "histogram_bins_cm": np.arange(0, 32, 2).tolist(),
        "stance_foot_error_mean": float(np.mean(stance_errors)) if stance_errors else None,
        "episode_length_mean": float(np.mean(lengths)),
        "plan_length_mean": float(np.mean(plan_lengths)),
        "fell_fraction": fell / episodes,
    }


__all__ = ["foot_placement", "make_evaluator", "make_mujoco_evaluator"]
