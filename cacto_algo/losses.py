"""The CACTO losses as pure functions of (parameters, batch) returning (loss, metrics).

Notation: x the task state (t last), V(x) = critic(observation(x)) (networks.state_value), mu(x) the actor's
action in [-1, 1]^m, u = action_to_control(mu(x)) the physical control, f the dynamics, l the running cost.
A batch holds, per sample, Vbar (partial cost-to-go), x_boot, done, Vbar_x (iLQR's value gradient), terminal
(see buffer.py).

Critic (TD(n) with a target critic V'):
  y = Vbar + (1 - done) V'(x_boot)                                  (no gradient through y)
  value loss   (CACTO):     mean (y - V(x))^2
  Sobolev loss (CACTO-SL):  mean [ (y - V(x))^2 + k_s |logsym(Vbar_x) - logsym(S_x dV/dx)|^2 ]
  logsym(z) = sign(z) log(1 + |z|) compresses the gradients' range (they span orders of magnitude near the
  obstacles); S_x drops the time component: TO gives no dV/dt (its V_x[t] is not a costate of anything we train).
Actor (model-based: the gradient flows through the task's own f and l, not through samples):
  mean over non-terminal samples of Q(x, mu(x)) = l(x, u) + V(f(x, u)),  u = action_to_control(mu(x)).
  The authors' code linearized this Q around the current action (fixed dV and df/du); here the exact Q is
  differentiated, which is the same to first order and needs no second copy of the dynamics' Jacobian.
  With ``imitation_weight`` w > 0 (not in the papers; guided policy search's distillation), the actor also
  regresses on the TO solutions' own actions a_TO (``Batch.action``):  + w mean |mu(x) - a_TO|^2, so it
  reproduces the basin TO found from each start instead of only descending the critic's local gradient.
Std-critic s(x) (CACTO-BIC; the critic's architecture, read as the log-variance of the critic's TD error):
  e = y - V(x) (no gradient into the critic or y),  Gaussian NLL  mean [ s(x) + e^2 exp(-s(x)) ],
  minimized pointwise by s(x) = log E[e^2 | x]: exp(s) estimates the critic's squared error at x.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cacto_algo import networks
from cacto_algo.buffer import Batch
from cacto_algo.config import NetworkConfig
from cacto_envs import functional
from cacto_envs.task import Params, Task


def logsym(z: jax.Array) -> jax.Array:
    """sign(z) log(1 + |z|): odd, identity near 0, logarithmic in the tails."""
    return jnp.sign(z) * jnp.log1p(jnp.abs(z))


#: :func:`td_target` skips the target critic when no sample of the batch bootstraps; False always runs it (the
#: straightforward formulation that tests/test_losses.py and ``benchmarks/train_speed.py --phases`` compare
#: against). Read when a function is traced.
SKIP_UNUSED_BOOTSTRAP = True


def td_target(net: NetworkConfig, target_layers, normalizer, task: Task, params: Params, batch: Batch) -> jax.Array:
    """y = Vbar + (1 - done) V'(x_boot), [S], without gradient.

    The target critic runs only if some sample bootstraps (a run-time branch, ``lax.cond``): with Monte-Carlo
    targets (td_n >= T: the point mass's row, and the derived row of a task without one) every sample is done
    and y = Vbar: the target's forward pass (one of the two in a critic step's loss, of the three in a std-critic
    step's) would be thrown away (the measured gain: docs/algorithm.md, "Update speed").
    """

    def bootstrap(x_boot):
        return jax.vmap(lambda x: networks.state_value(net, target_layers, normalizer, task, params, x))(x_boot)

    if SKIP_UNUSED_BOOTSTRAP:
        out = jax.eval_shape(bootstrap, batch.x_boot)
        nothing = lambda x_boot: jnp.zeros(out.shape, out.dtype)  # noqa: E731
        v_boot = jax.lax.cond(jnp.all(batch.done), nothing, bootstrap, batch.x_boot)
    else:
        v_boot = bootstrap(batch.x_boot)
    y = batch.cost_to_go + jnp.where(batch.done, 0.0, v_boot)
    return jax.lax.stop_gradient(y)


def critic_loss(
    layers,
    target_layers,
    normalizer,
    batch: Batch,
    *,
    net: NetworkConfig,
    task: Task,
    params: Params,
    sobolev: bool,
    gradient_weight: float,
):
    """The critic loss (value or Sobolev, see the module docstring) and its metrics.

    Returns:
      (loss, {"critic_loss", "value_error", "gradient_error"}): value_error = mean (y - V)^2,
      gradient_error = mean |logsym(Vbar_x) - logsym(S_x dV/dx)|^2 (computed, and logged, for both losses).
    """
    y = td_target(net, target_layers, normalizer, task, params, batch)
    value_and_grad = jax.vmap(
        jax.value_and_grad(lambda x: networks.state_value(net, layers, normalizer, task, params, x))
    )
    v, dv_dx = value_and_grad(batch.x)
    value_error = jnp.mean((y - v) ** 2)
    diff = logsym(batch.value_grad[:, :-1]) - logsym(dv_dx[:, :-1])
    gradient_error = jnp.mean(jnp.sum(diff**2, axis=-1))
    if sobolev:
        loss = value_error + gradient_weight * gradient_error
    else:
        loss = value_error
        gradient_error = jax.lax.stop_gradient(gradient_error)
    return loss, {"critic_loss": loss, "value_error": value_error, "gradient_error": gradient_error}


#: |z| beyond which the actor's pre-activation z (mu = tanh z) counts as saturated: tanh(2) = 0.964, tanh'(2) = 0.07.
SATURATION_Z = 2.0


def _q_of_action(critic_layers, normalizer, x, action, *, net: NetworkConfig, task: Task, params: Params):
    u = functional.action_to_control(task, params, action)
    x_next = task.dynamics(x, u, params)
    return task.running_cost(x, u, params) + networks.state_value(net, critic_layers, normalizer, task, params, x_next)


def q_value(
    actor_layers, critic_layers, normalizer, x: jax.Array, *, net: NetworkConfig, task: Task, params: Params
) -> jax.Array:
    """Q(x, mu(x)) = l(x, u) + V(f(x, u)) for one state, u the actor's physical control."""
    action = networks.actor_apply(net, actor_layers, normalizer, task.observation(x, params))
    return _q_of_action(critic_layers, normalizer, x, action, net=net, task=task, params=params)


@jax.custom_vjp
def tanh_inward(z: jax.Array) -> jax.Array:
    """tanh(z), whose gradient passes undamped where descent moves z toward 0 (a one-sided straight-through tanh).

    Backward, for the cotangent g = dL/dtanh: dL/dz = g where g * z > 0 (a descent step shrinks |z|: the loss
    wants the action back from the bound), and g * tanh'(z) elsewhere (the exact gradient). A saturated actor
    (|z| >> 1, tanh' ~ 0) thus still hears a critic that asks it to leave the bound, and nothing changes where
    the critic asks for the bound or where tanh is not saturated (tanh' ~ 1 near 0). This is the "inverting
    gradients" idea for bounded actions (Hausknecht and Stone, 2016) in its tanh form.
    """
    return jnp.tanh(z)


def _tanh_inward_fwd(z):
    y = jnp.tanh(z)
    return y, (z, y)


def _tanh_inward_bwd(residuals, g):
    z, y = residuals
    return (jnp.where(g * z > 0, g, g * (1.0 - y * y)),)


tanh_inward.defvjp(_tanh_inward_fwd, _tanh_inward_bwd)


def saturation_penalty(z: jax.Array) -> jax.Array:
    """sum_i max(|z_i| - SATURATION_Z, 0)^2 over the last axis: zero while tanh(z) still responds."""
    return jnp.sum(jnp.maximum(jnp.abs(z) - SATURATION_Z, 0.0) ** 2, axis=-1)


#: The actor's tanh by its backward pass, one per ``config.ACTOR_TANH_GRADIENTS``.
_TANHS = {"exact": jnp.tanh, "inward": tanh_inward}


def actor_loss(
    actor_layers,
    critic_layers,
    normalizer,
    batch: Batch,
    *,
    net: NetworkConfig,
    task: Task,
    params: Params,
    saturation_weight: float = 0.0,
    tanh_gradient: str = "exact",
    imitation_weight: float = 0.0,
):
    """The actor loss over the non-terminal samples of the batch, and its metrics.

    loss = mean Q(x, mu(x)) + saturation_weight * mean saturation_penalty(z(x)), mu = tanh(z). The penalty keeps
    the pre-activations where tanh has a gradient: a saturated actor (|z| >> 1) gets no gradient from Q through
    tanh' ~ 0 and keeps its action whatever the critic learns later. ``tanh_gradient`` "inward" differentiates
    the tanh by :func:`tanh_inward` instead (the loss's value is the same; only its gradient changes). The
    default here is the exact gradient; training passes ``CactoConfig.actor_tanh_gradient`` ("inward").
    ``imitation_weight`` w adds w * mean_i sum_j (tanh(z_ij) - a_ij)^2 over the non-terminal samples, a the
    batch's TO actions (``Batch.action``; needed when w > 0), differentiated through the exact tanh.

    Returns:
      (loss, {"actor_loss": mean Q, "actor_saturated": the share of action components with |z| > SATURATION_Z,
      and with a batch that holds actions "actor_imitation": mean_i sum_j (tanh(z_ij) - a_ij)^2}).
    """
    z = jax.vmap(lambda x: networks.actor_preactivation(net, actor_layers, normalizer, task.observation(x, params)))(
        batch.x
    )
    q = jax.vmap(lambda x, a: _q_of_action(critic_layers, normalizer, x, a, net=net, task=task, params=params))(
        batch.x, _TANHS[tanh_gradient](z)
    )
    weight = (~batch.terminal).astype(q.dtype)
    total = jnp.maximum(jnp.sum(weight), 1.0)
    q_mean = jnp.sum(weight * q) / total
    loss = q_mean
    if saturation_weight:
        loss = loss + saturation_weight * jnp.sum(weight * saturation_penalty(z)) / total
    saturated = jnp.sum(weight[:, None] * (jnp.abs(z) > SATURATION_Z)) / (total * z.shape[-1])
    metrics = {"actor_loss": q_mean, "actor_saturated": saturated}
    if imitation_weight and batch.action is None:
        raise ValueError("imitation_weight > 0 needs a buffer with the TO actions (empty_buffer(..., action_dim=m))")
    if batch.action is not None:
        imitation = jnp.sum(weight * jnp.sum((jnp.tanh(z) - batch.action) ** 2, axis=-1)) / total
        metrics["actor_imitation"] = imitation
        if imitation_weight:
            loss = loss + imitation_weight * imitation
    return loss, metrics


def gaussian_nll(log_variance: jax.Array, error: jax.Array) -> jax.Array:
    """mean [s + e^2 exp(-s)]: the negative log-likelihood (up to 1/2 and a constant) of errors e ~ N(0, exp(s)).

    Its pointwise minimizer is s = log e^2, so a network trained on it estimates log E[e^2 | x].
    """
    return jnp.mean(log_variance + error**2 * jnp.exp(-log_variance))


def std_critic_loss(
    std_layers,
    critic_layers,
    target_layers,
    normalizer,
    batch: Batch,
    *,
    net: NetworkConfig,
    task: Task,
    params: Params,
):
    """The std-critic's Gaussian NLL on the critic's TD error (see the module docstring) and its metrics.

    Returns:
      (loss, {"std_loss", "std_log_variance", "td_error_sq"}): the means over the batch of the loss, of s(x)
      and of e^2 (what exp(s) should match on average).
    """
    y = td_target(net, target_layers, normalizer, task, params, batch)
    v = jax.vmap(lambda x: networks.state_value(net, critic_layers, normalizer, task, params, x))(batch.x)
    error = jax.lax.stop_gradient(y - v)
    s = jax.vmap(lambda x: networks.state_value(net, std_layers, normalizer, task, params, x))(batch.x)
    loss = gaussian_nll(s, error)
    return loss, {"std_loss": loss, "std_log_variance": jnp.mean(s), "td_error_sq": jnp.mean(error**2)}


__all__ = [
    "SATURATION_Z",
    "logsym",
    "td_target",
    "critic_loss",
    "q_value",
    "saturation_penalty",
    "actor_loss",
    "gaussian_nll",
    "std_critic_loss",
]
