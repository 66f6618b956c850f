"""The critic (value network) and the actor (policy network) as (init, apply) pairs of pure functions.

Parameters are plain pytrees: a list of layers ``{"w": [fan_in, fan_out], "b": [fan_out]}``. Every apply function
is UNBATCHED (one observation); batch with ``jax.vmap``. Both networks see ``task.observation(x)``, normalized
INSIDE the network by a per-task :class:`InputNormalizer` (a constant of the run, never trained):
obs_n = (obs - center) / half_range, so each input lies in about [-1, 1] (time included: t in [0, T dt] maps to
[-1, 1]).

Critic V(obs): hidden layers of ``critic_widths``, then one linear output.
  * "siren": h' = sin(omega_0 (W h + b)); kernels ~ U(+-sqrt(c / fan_in) / omega_0) (Sitzmann et al. 2020,
    with omega_0 = 1 and c = 6 as in CACTO-SL); biases ~ U(+-1 / sqrt(fan_in)).
  * "relu", "elu": He-uniform kernels, zero biases.
Actor mu(obs): hidden layers of ``actor_widths`` with leaky ReLU (slope 0.3), then tanh: the Gymnasium action in
[-1, 1]^m; ``functional.action_to_control`` maps it linearly to the physical bounds (tanh * u_max when the
bounds are symmetric, the reference's form).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp

from cacto_algo.config import NetworkConfig
from cacto_envs.task import Params, Task

Layers = list  # [{"w": [i, o], "b": [o]}, ...]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class InputNormalizer:
    """obs_n = (obs - center) / half_range (arrays [obs_dim])."""

    center: jax.Array
    half_range: jax.Array

    def __call__(self, obs: jax.Array) -> jax.Array:
        return (obs - self.center) / self.half_range


def input_normalizer(task: Task, params: Params, n_samples: int = 4096, seed: int = 0) -> InputNormalizer:
    """The per-task input scale, derived from the task's hooks only (so a third-party task gets one too).

    Observations of ``n_samples`` start states from ``task.sample_initial_state`` whose time component (the last
    state entry, by the Task contract) is redrawn uniformly in [0, T dt]; each observation component is mapped from
    its [min, max] over those samples to [-1, 1]. A component that is constant over them (half-range below 1e-6,
    e.g. a velocity that always starts at rest) is only centred (half-range 1).
    """
    k_states, k_time = jax.random.split(jax.random.PRNGKey(seed))
    x0s = jax.vmap(lambda k: task.sample_initial_state(k, params))(jax.random.split(k_states, n_samples))
    t = jax.random.uniform(k_time, (n_samples,), x0s.dtype, 0.0, task.horizon * task.dt)
    xs = x0s.at[:, -1].set(t)
    xs = xs.at[0, -1].set(0.0).at[1, -1].set(task.horizon * task.dt)  # the exact time range
    obs = jax.vmap(lambda x: task.observation(x, params))(xs)
    low, high = jnp.min(obs, axis=0), jnp.max(obs, axis=0)
    half = 0.5 * (high - low)
    return InputNormalizer(center=0.5 * (high + low), half_range=jnp.where(half > 1e-6, half, 1.0))


# ---- a fast sine for SIREN -------------------------------------------------------------------------------
# XLA's CPU sin/cos cost about 10 ns per float32 (measured: 8-10 ms for a [2048, 384] array, 18x an add of the
# same size): in the Sobolev update they were most of the step. ``sine`` / ``cosine`` reduce the argument by
# k = round(z / pi) with a three-part (Cody-Waite) pi, then evaluate the Taylor polynomials of degree 11 / 12 on
# [-pi/2, pi/2] (truncation error < 6e-10), all plain multiply-adds that XLA fuses and vectorizes: max abs error
# 1.7e-7 against float64 on |z| <= 300 (jnp.sin: 3e-8), 18x faster on this CPU. Their derivatives are each
# other (custom_jvp), so any order of differentiation stays on the fast path.

_PI_A = 3.140625  # pi = _PI_A + _PI_B + _PI_C; _PI_A has few mantissa bits, so k * _PI_A is exact for |k| < 2^13
_PI_B = float(math.pi - 3.140625)
_PI_C = float(math.pi - 3.140625 - _PI_B)


def _reduce(z: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(r, s) with z = k pi + r, |r| <= pi/2, s = (-1)^k, so sin z = s sin r and cos z = s cos r."""
    k = jnp.round(z * (1.0 / math.pi))
    r = ((z - k * _PI_A) - k * _PI_B) - k * _PI_C
    s = 1.0 - 2.0 * (k.astype(jnp.int32) & 1).astype(z.dtype)
    return r, s


@jax.custom_jvp
def sine(z: jax.Array) -> jax.Array:
    """sin(z), elementwise (see the comment above: fast, |error| < 2e-7 in float32 for |z| <= 300)."""
    r, s = _reduce(z)
    r2 = r * r
    p = ((((-1.0 / 39916800.0) * r2 + 1.0 / 362880.0) * r2 - 1.0 / 5040.0) * r2 + 1.0 / 120.0) * r2 - 1.0 / 6.0
    return s * (r + r * r2 * p)


@jax.custom_jvp
def cosine(z: jax.Array) -> jax.Array:
    """cos(z), elementwise, the companion of :func:`sine`."""
    r, s = _reduce(z)
    r2 = r * r
    p = (
        ((((1.0 / 479001600.0) * r2 - 1.0 / 3628800.0) * r2 + 1.0 / 40320.0) * r2 - 1.0 / 720.0) * r2 + 1.0 / 24.0
    ) * r2 - 0.5
    return s * (1.0 + r2 * p)


@sine.defjvp
def _sine_jvp(primals, tangents):
    (z,), (dz,) = primals, tangents
    return sine(z), cosine(z) * dz


@cosine.defjvp
def _cosine_jvp(primals, tangents):
    (z,), (dz,) = primals, tangents
    return cosine(z), -sine(z) * dz


# ---- layers ----------------------------------------------------------------------------------------------


def _uniform(key, shape, bound):
    return jax.random.uniform(key, shape, jnp.float32, -bound, bound)


def _init_layers(key: jax.Array, sizes: list[int], kernel_bound, bias_bound) -> Layers:
    layers = []
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
        key, kw, kb = jax.random.split(key, 3)
        b_bound = bias_bound(fan_in)
        bias = _uniform(kb, (fan_out,), b_bound) if b_bound > 0 else jnp.zeros((fan_out,), jnp.float32)
        layers.append({"w": _uniform(kw, (fan_in, fan_out), kernel_bound(fan_in)), "b": bias})
    return layers


def _he_bound(fan_in: int) -> float:
    return math.sqrt(6.0 / fan_in)


#: Layers with at most this many outputs are computed one output column at a time by :func:`linear`; 0 turns
#: that off (every layer one matmul: the straightforward formulation that tests/test_networks.py and
#: ``benchmarks/train_speed.py --phases`` compare against). Read when a function is traced.
NARROW_OUTPUT = 4


def linear(h: jax.Array, layer: dict) -> jax.Array:
    """h @ w + b for h [..., fan_in]; a layer with at most :data:`NARROW_OUTPUT` outputs (the actor's m controls,
    the critic's one value) as one matrix-vector product per output column: the same sums, so the same values
    and gradients up to float32 rounding.

    Why: XLA:CPU runs a matmul with 2-4 output columns far below its speed in the two products its gradient
    needs over a batch, the weight gradient h^T g ([256, B] x [B, 2]) and the input gradient g w^T
    ([B, 2] x [2, 256]): 2.2 ms for the actor's output layer at batch 2048, 0.5 ms as matrix-vector products,
    about 1.5 ms of an actor step of ~17 ms (docs/algorithm.md, "Update speed").
    """
    w, b = layer["w"], layer["b"]
    if w.shape[-1] > NARROW_OUTPUT:
        return h @ w + b
    return jnp.stack([h @ w[:, j] for j in range(w.shape[-1])], axis=-1) + b


# ---- critic ----------------------------------------------------------------------------------------------


def critic_init(key: jax.Array, config: NetworkConfig, obs_dim: int) -> Layers:
    """Critic parameters for inputs of size ``obs_dim`` (see the module docstring for the initializations)."""
    sizes = [obs_dim, *config.critic_widths]
    k_hidden, k_out = jax.random.split(key)
    if config.critic_activation == "siren":
        bound = lambda fan_in: math.sqrt(config.siren_c / fan_in) / config.siren_omega0  # noqa: E731
        hidden = _init_layers(k_hidden, sizes, bound, lambda fan_in: 1.0 / math.sqrt(fan_in))
    else:
        hidden = _init_layers(k_hidden, sizes, _he_bound, lambda fan_in: 0.0)
    out = _init_layers(k_out, [sizes[-1], 1], lambda fan_in: math.sqrt(1.0 / fan_in), lambda fan_in: 0.0)
    return hidden + out


def _critic_activation(config: NetworkConfig):
    if config.critic_activation == "siren":
        omega0 = config.siren_omega0
        sin = sine if config.fast_sine else jnp.sin
        return lambda z: sin(omega0 * z)
    return {"relu": jax.nn.relu, "elu": jax.nn.elu}[config.critic_activation]


def critic_apply(config: NetworkConfig, layers: Layers, normalizer: InputNormalizer, obs: jax.Array) -> jax.Array:
    """V(obs), a scalar, for one observation [obs_dim]."""
    act = _critic_activation(config)
    h = normalizer(obs)
    for layer in layers[:-1]:
        h = act(h @ layer["w"] + layer["b"])
    return linear(h, layers[-1])[0]


def state_value(
    config: NetworkConfig, layers: Layers, normalizer: InputNormalizer, task: Task, params: Params, x: jax.Array
) -> jax.Array:
    """V(x) = critic(observation(x)): the critic as a function of the task STATE (what TO's V_x refers to)."""
    return critic_apply(config, layers, normalizer, task.observation(x, params))


# ---- actor -----------------------------------------------------------------------------------------------


def actor_init(key: jax.Array, config: NetworkConfig, obs_dim: int, control_dim: int) -> Layers:
    """Actor parameters: He-uniform hidden kernels (leaky ReLU), a small output layer (tanh starts unsaturated)."""
    k_hidden, k_out = jax.random.split(key)
    hidden = _init_layers(k_hidden, [obs_dim, *config.actor_widths], _he_bound, lambda fan_in: 0.0)
    out = _init_layers(
        k_out, [config.actor_widths[-1], control_dim], lambda fan_in: 0.1 / math.sqrt(fan_in), lambda fan_in: 0.0
    )
    return hidden + out


def actor_preactivation(
    config: NetworkConfig, layers: Layers, normalizer: InputNormalizer, obs: jax.Array
) -> jax.Array:
    """z(obs) [m], the actor's output before the tanh: mu = tanh(z)."""
    h = normalizer(obs)
    for layer in layers[:-1]:
        h = jax.nn.leaky_relu(h @ layer["w"] + layer["b"], negative_slope=config.actor_leaky_slope)
    return linear(h, layers[-1])


def actor_apply(config: NetworkConfig, layers: Layers, normalizer: InputNormalizer, obs: jax.Array) -> jax.Array:
    """mu(obs): the action in [-1, 1]^m (the Gymnasium action space) for one observation [obs_dim]."""
    return jnp.tanh(actor_preactivation(config, layers, normalizer, obs))


def actor_policy(config: NetworkConfig, layers: Layers, normalizer: InputNormalizer, obs: jax.Array) -> jax.Array:
    """The actor over a batch of observations [B, obs_dim] -> actions [B, m] (the signature evaluation expects;
    wrap it as ``jax.tree_util.Partial(actor_policy, config, layers, normalizer)``)."""
    return jax.vmap(lambda o: actor_apply(config, layers, normalizer, o))(obs)


@functools.cache
def _policy_of(config: NetworkConfig):
    return functools.partial(actor_policy, config)


def make_policy(config: NetworkConfig, layers: Layers, normalizer: InputNormalizer) -> jax.tree_util.Partial:
    """The actor as a policy pytree: ``policy(obs [B, obs_dim]) -> actions [B, m]``.

    The function part is one object per config (cached), the weights are leaves: jitted code that takes the
    policy as an argument compiles once and is reused for every new set of weights of the same shapes.
    """
    return jax.tree_util.Partial(_policy_of(config), layers, normalizer)


__all__ = [
    "InputNormalizer",
    "NARROW_OUTPUT",
    "linear",
    "sine",
    "cosine",
    "input_normalizer",
    "critic_init",
    "critic_apply",
    "state_value",
    "actor_init",
    "actor_apply",
    "actor_preactivation",
    "actor_policy",
    "make_policy",
]
