"""What a training iteration learns, measured on data it has not trained on yet: the TO phase's fresh solutions.

Each TO phase hands the loop new solutions before their samples enter the replay buffer, so they are held out
from every update so far. On the kept ones (``keep``), with the current networks (:func:`fresh_solutions`):
  critic_fresh_rmse     sqrt mean_k (V(x_k) - Vbar_k)^2 over the states k < T, Vbar_k the solution's own
                        cost-to-go from x_k (running costs to T plus the terminal cost: TD(T), no bootstrap);
  critic_fresh_rel      critic_fresh_rmse / std_k(Vbar_k): 1 is no better than a constant, 0 exact;
  critic_fresh_rmse_x0  the same at the start states alone (k = 0: what TO's warm start is judged by);
  actor_fresh_gap       mean_k sum_j (mu_j(x_k) - a_j,k)^2 over k < T, a_k the solution's control as an action
                        clipped to [-1, 1] (``buffer.solution_actions``): how far the actor is from the controls
                        TO found.
Together with the phase's own counts (``Phase.metrics``: capped and dropped solves, the share of actor warm
starts that beat the naive one) they say which part of the loop is the weak one.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from cacto_algo import buffer as replay
from cacto_algo import networks
from cacto_algo.config import NetworkConfig
from cacto_envs.task import Params, Task


@functools.partial(jax.jit, static_argnames=("net", "task"))
def _fresh(net: NetworkConfig, task: Task, params: Params, critic, actor, normalizer, xs, us, value_grad, keep):
    horizon = us.shape[1]
    rows = jax.vmap(replay.td_targets, in_axes=(None, None, 0, 0, 0, None))(task, params, xs, us, value_grad, horizon)
    target = rows.cost_to_go[:, :-1]  # [B, T]
    states = xs[:, :-1]
    value = jax.vmap(jax.vmap(lambda x: networks.state_value(net, critic, normalizer, task, params, x)))(states)
    policy = networks.make_policy(net, actor, normalizer)
    obs = jax.vmap(jax.vmap(lambda x: task.observation(x, params)))(states)
    action = policy(obs.reshape(-1, obs.shape[-1])).reshape(*obs.shape[:2], -1)
    target_action = jax.vmap(replay.solution_actions, in_axes=(None, None, 0))(task, params, us)[:, :-1]
    mask = jnp.broadcast_to(keep[:, None], target.shape)
    count = jnp.maximum(jnp.sum(mask), 1)

    def masked_mean(a, m=mask, n=count):  # dropped solutions may hold non-finite values: select, never multiply
        return jnp.sum(jnp.where(m, a, 0.0)) / n

    mean = masked_mean(target)
    std = jnp.sqrt(masked_mean((target - mean) ** 2))
    rmse = jnp.sqrt(masked_mean((value - target) ** 2))
    rmse0 = jnp.sqrt(masked_mean((value[:, 0] - target[:, 0]) ** 2, keep, jnp.maximum(jnp.sum(keep), 1)))
    gap = masked_mean(jnp.sum((action - target_action) ** 2, axis=-1))
    return rmse, rmse / jnp.maximum(std, 1e-12), rmse0, gap


def fresh_solutions(task: Task, params: Params, net: NetworkConfig, nets, solution, keep) -> dict:
    """The held-out measures of the module docstring on a TO phase's solutions (``nets``: ``update.Networks``).

    Args:
      task, params: the task.
      net: the network architectures (``config.network``).
      nets: the networks before they see these solutions.
      solution: the phase's ILQRSolution [B] (xs [B, T+1, n], us [B, T, m]).
      keep: [B] bool, the solutions whose samples the loop keeps.

    Returns:
      {"critic_fresh_rmse", "critic_fresh_rel", "critic_fresh_rmse_x0", "actor_fresh_gap"} as floats, or {} when
      no solution is kept.
    """
    keep = np.asarray(keep, bool)
    if not keep.any():
        return {}
    out = _fresh(
        net,
        task,
        params,
        nets.critic,
        nets.actor,
        nets.normalizer,
        jnp.asarray(solution.xs),
        jnp.asarray(solution.us),
        jnp.asarray(solution.value_grad),
        jnp.asarray(keep),
    )
    names = ("critic_fresh_rmse", "critic_fresh_rel", "critic_fresh_rmse_x0", "actor_fresh_gap")
    return {name: float(v) for name, v in zip(names, out, strict=True)}


__all__ = ["fresh_solutions"]
