"""Why CACTO-BIC's actor does not learn the AlienGO planner's gait (yet): one fixed TO dataset, three learners.

On the TO solutions (naive warm start, the calibrated p99 budget) of ``rooms`` start states (and those of 20%
more, held out, to score the critic's values):
  1. behaviour cloning: an actor of the same architecture regressed onto TO's controls (the Gymnasium actions),
     2000 Adam steps;
  2. CACTO's update (``cacto_algo.update.run_updates``, the cacto-bic config of the task: Sobolev SIREN critic,
     model-based actor) for ``updates`` steps on the same samples, with the papers' Sobolev weight 1e3 and with
     the task's default (10), each scored by the held-out value RMSE;
  3. on the states of 200 of the solutions, the (default-weight) critic's own greedy action: 300 projected
     gradient steps on Q(x, u) = l(x, u) + V(f(x, u)) from TO's control, from the actor's and from zero.
Each actor is rolled out in closed loop on the 64 first evaluation rooms (``outcomes.evaluation_rooms``): the share
of rollouts whose cost stays finite and below 1e3 (a LIPM that is not stabilized falls: its speed grows by
cosh(w dt) ~ 2.7 per phase and its cost leaves float32) (:func:`rollout_scores`).
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

import cacto_envs
from cacto_algo import buffer as replay
from cacto_algo import evaluate, networks, update
from cacto_algo.config import CactoConfig, ILQRConfig
from cacto_algo.trajopt import solve_batch
from cacto_envs import functional
from cacto_envs.tasks.aliengo import outcomes

#: The task the diagnosis ran on (the numbers of docs/aliengo.md).
TASK = "CactoAlienGoPlanner-v0"


def rollout_scores(task, params, policy, x0s) -> dict:
    """The policy's closed-loop rollouts from x0s [B, n]: the share whose cost is finite and below 1e3
    (``stable_share``) and their median cost (None when one is not finite)."""
    us = evaluate.policy_rollout(task, policy, x0s, params)
    costs = np.asarray(jax.vmap(lambda x0, u: functional.objective(task, params, x0, u))(x0s, us))
    finite = np.isfinite(costs)
    return {
        "stable_share": float(np.mean(finite & (costs < 1e3))),
        "median_cost": float(np.median(costs)) if finite.all() else None,
    }


def diagnose(rooms: int = 1000, updates: int = 15000, task_id: str = TASK) -> dict:
    """The three learners of the module docstring on one TO dataset of ``rooms`` start states.

    Returns:
      The report: task, rooms, updates, to_success_rate, held_out_cost_to_go_std, behaviour_cloning_2000_steps,
      cacto_update (per Sobolev weight: the rollout scores, the update's metrics, held_out_value_rmse,
      actor_vs_to_control_error_over_u_max), critic_greedy (per starting control) and seconds.
    """
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    report = {"task": task_id, "rooms": rooms, "updates": updates}
    start = time.perf_counter()
    held_out = max(1, rooms // 5)
    keys = jax.random.split(jax.random.PRNGKey(5), rooms + held_out)
    x0s = jax.vmap(lambda k: task.sample_initial_state(k, params))(keys)
    both = solve_batch(task, x0s, None, params=params, config=ILQRConfig.for_task(task_id, warm_start="naive"))
    sol = jax.tree_util.tree_map(lambda a: a[:rooms], both)
    rest = jax.tree_util.tree_map(lambda a: np.asarray(a[rooms:]), both)
    test = jax.vmap(replay.td_targets, in_axes=(None, None, 0, 0, 0, None))(
        task, params, *(jnp.asarray(a[rest.success]) for a in (rest.xs, rest.us, rest.value_grad)), task.horizon
    )
    test_x, test_v = test.x.reshape(-1, task.state_dim), test.cost_to_go.reshape(-1)
    report["to_success_rate"] = float(np.mean(sol.success))
    report["held_out_cost_to_go_std"] = float(jnp.std(test_v))
    ok = np.asarray(sol.success)
    xs = jnp.asarray(np.asarray(sol.xs)[ok][:, :-1]).reshape(-1, task.state_dim)
    us = jnp.asarray(np.asarray(sol.us)[ok]).reshape(-1, task.control_dim)
    x_eval = jnp.asarray(outcomes.evaluation_rooms(task, params, 64))
    config = CactoConfig.for_task(task_id, "cacto-bic")
    net = config.network
    observe = jax.vmap(task.observation, in_axes=(0, None))
    to_control = jax.vmap(lambda a: functional.action_to_control(task, params, a))
    u_max = np.asarray(params.u_max)

    # 1. behaviour cloning on TO's controls
    normalizer = networks.input_normalizer(task, params)
    obs = observe(xs, params)
    targets = jnp.clip(jax.vmap(lambda u: functional.control_to_action(task, params, u))(us), -0.999, 0.999)
    layers = networks.actor_init(jax.random.PRNGKey(0), net, obs.shape[1], task.control_dim)
    opt = optax.adam(1e-3)
    opt_state = opt.init(layers)

    def bc_loss(layers, o, a):
        return jnp.mean((jax.vmap(lambda oi: networks.actor_apply(net, layers, normalizer, oi))(o) - a) ** 2)

    @jax.jit
    def bc_step(layers, opt_state, key):
        i = jax.random.randint(key, (512,), 0, obs.shape[0])
        grads = jax.grad(bc_loss)(layers, obs[i], targets[i])
        updates, opt_state = opt.update(grads, opt_state)
        return optax.apply_updates(layers, updates), opt_state

    key = jax.random.PRNGKey(1)
    for _ in range(2000):
        key, k = jax.random.split(key)
        layers, opt_state = bc_step(layers, opt_state, k)
    report["behaviour_cloning_2000_steps"] = rollout_scores(
        task, params, networks.make_policy(net, layers, normalizer), x_eval
    )

    # 2. CACTO's update on the same samples, at two Sobolev weights (the last is the task's default)
    buf = replay.add_solutions(
        replay.empty_buffer(config.buffer_size, task.state_dim),
        task,
        params,
        jnp.asarray(sol.xs),
        jnp.asarray(sol.us),
        jnp.asarray(sol.value_grad),
        jnp.asarray(sol.success),
        n=config.td_n,
    )
    report["cacto_update"] = {}
    for weight in (1e3, config.gradient_weight):
        run_config = config.replace(gradient_weight=weight).update
        nets = update.init_networks(jax.random.PRNGKey(0), run_config, task, params)
        nets, metrics = update.run_updates(
            nets, buf, jax.random.PRNGKey(2), params, config=run_config, task=task, steps=updates
        )
        values = jax.vmap(lambda x, n=nets: networks.state_value(net, n.critic, n.normalizer, task, params, x))(test_x)
        policy = networks.make_policy(net, nets.actor, nets.normalizer)
        report["cacto_update"][f"gradient_weight {weight:g}"] = {
            **rollout_scores(task, params, policy, x_eval),
            **{k: float(v) for k, v in metrics.items()},
            "held_out_value_rmse": float(jnp.sqrt(jnp.mean((values - test_v) ** 2))),
            "actor_vs_to_control_error_over_u_max": np.round(
                np.asarray(jnp.mean(jnp.abs(to_control(policy(obs)) - us), axis=0)) / u_max, 3
            ).tolist(),
        }

    # 3. the critic's greedy actions on 200 solutions' non-terminal states
    n_states = min(200 * task.horizon, xs.shape[0])
    xq, u_to = xs[:n_states], us[:n_states]

    def q(x, u):
        return task.running_cost(x, u, params) + networks.state_value(
            net, nets.critic, nets.normalizer, task, params, task.dynamics(x, u, params)
        )

    q_batch, q_grad = jax.jit(jax.vmap(q)), jax.jit(jax.vmap(jax.grad(q, argnums=1)))
    step = 0.02 * jnp.asarray(u_max) ** 2
    q_to = q_batch(xq, u_to)
    greedy = {}
    for name, u in (
        ("from TO's control", u_to),
        ("from the actor's", to_control(policy(observe(xq, params)))),
        ("from zero", jnp.zeros_like(u_to)),
    ):
        for _ in range(300):
            u = jnp.clip(u - step * q_grad(xq, u), -u_max, u_max)
        greedy[name] = {
            "mean_q": float(jnp.mean(q_batch(xq, u))),
            "share_rated_better_than_to": float(jnp.mean(q_batch(xq, u) < q_to)),
            "distance_to_to_control_over_u_max": np.round(
                np.asarray(jnp.mean(jnp.abs(u - u_to), axis=0)) / u_max, 3
            ).tolist(),
        }
    report["critic_greedy"] = {"mean_q_at_to_control": float(jnp.mean(q_to)), **greedy}
    report["seconds"] = time.perf_counter() - start
    return report


__all__ = ["TASK", "diagnose", "rollout_scores"]
