"""CaT, Constraints as Terminations: the spec and the maths, once, as pure JAX functions.

    spec = CaTSpec.create({"joint_torque": "soft", "trunk_contact": "hard"})
    state = init(spec)
    state, delta = update(state, violations)          # violations [..., K], once per env step over the env batch
    reward = shaped_reward(reward, delta)              # max(r (1 - delta), 0)
    vs, advantages = cat_gae(rewards, values, bootstrap, delta, terminated, truncated, gamma, lambda_)

Notation (index i over the K constraints in ``spec.names`` order, t over time, b over envs):
  c[b, i]        the violation of constraint i in env b at this step; c > 0 is violated, c <= 0 satisfied
  c_max[i]       the running maximum of constraint i's violations (state)
  p[b, i]        the termination probability from constraint i
  delta[b]       max_i p[b, i], in [0, 1]: the probability that the episode "ends" at this step
  gamma_t        gamma (1 - delta_t): the effective discount of transition t

Definitions (decided here; the TorchRL and Brax components follow them):

- Running maximum with decay tau (default 0.95), per constraint, updated ONCE PER ENV STEP from the batch of envs
  of that step. Let m[i] = max(max_b c[b, i]^+, floor), c^+ = max(c, 0), floor = 1e-6. Then
      first update:  c_max[i] = m[i]
      later:         c_max[i] <- tau c_max[i] + (1 - tau) m[i]
  This is the CaT paper's definition ("an exponential moving average of the maximum constraint violation" with
  decay 0.95) as its authors' code implements it (the Polyak average of the per-step batch maximum, clamped at
  1e-6, initialized with the first batch maximum). It is NOT c_max <- max(tau c_max, m): that would be a decaying
  peak detector, which reacts to a new large violation at once but lets one outlier set the scale for ~1/(1-tau)
  steps; the EMA follows the typical size of the worst violation and lets p saturate (p = max_p) for violations
  above it, which is what the paper relies on to keep pressure on violations as they shrink.
  Why the floor: c_max is never 0, so p = c / c_max is always defined. When no env has violated constraint i yet,
  c_max[i] = floor and p = 0 (nothing is violated). A first small violation after a quiet period finds c_max near
  the floor and saturates (p = max_p): by definition it is large relative to recent history.
- The probabilities use the UPDATED maxima (the step's own batch is part of the normalization):
      soft:  p[b, i] = max_p[i] clip(c[b, i] / c_max[i], 0, 1)        (max_p 0.25 by default)
      hard:  p[b, i] = max_p[i] 1[c[b, i] > 0]                        (max_p 1.0 by default)
  so a hard violation gives p = 1 directly, not normalized, as in the paper; c <= 0 gives p = 0 for both kinds.
- delta[b] = max_i p[b, i]. The shaped reward is max(r (1 - delta), 0). CaT assumes a non-negative task reward (the
  paper's locomotion rewards are positive, with a survival bonus); a negative r becomes 0 here by definition.
- delta lives in the env's info (``state.info['cat_delta']`` in Brax, ``("next", "cat_delta")`` in TorchRL), never
  in ``terminated``: the episode continues; only the return treats it as a termination with probability delta.
- The advantage estimate discounts transition t with gamma (1 - delta_t) in place of gamma, both for the bootstrap
  and for the GAE trace (as CaT's float "dones" do in its PPO): see :func:`cat_gae`.
- Non-finite violations: concrete inputs (outside ``jit``) with NaN raise ValueError. Under ``jit`` nothing can
  raise, so a NaN or +inf violation counts as a full violation (p = max_p) and is left out of the running maximum
  (which stays finite); -inf is a perfectly satisfied constraint (p = 0).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

#: The default maximum termination probability of each kind (the CaT paper's values).
DEFAULT_MAX_P = {"soft": 0.25, "hard": 1.0}
#: The decay of the running maximum (the paper's tau).
DEFAULT_DECAY = 0.95
#: The floor of the running maximum (the paper's code clamps the batch maximum at 1e-6).
DEFAULT_FLOOR = 1e-6


@dataclasses.dataclass(frozen=True)
class CaTSpec:
    """Which constraints there are and how each one turns into a termination probability (framework-neutral).

    Attributes:
      names: the K constraint names, in the order of the last axis of every violations array.
      kinds: "soft" (normalized by the running maximum) or "hard" (p = max_p whenever violated), one per name.
      max_p: the maximum termination probability of each constraint, in (0, 1].
      decay: tau of the running maximum, in [0, 1).
      floor: the smallest running maximum, > 0.

    Raises:
      ValueError: empty or duplicate names, an unknown kind, max_p outside (0, 1], decay outside [0, 1), floor <= 0,
        or lengths that do not match.
    """

    names: tuple[str, ...]
    kinds: tuple[str, ...]
    max_p: tuple[float, ...]
    decay: float = DEFAULT_DECAY
    floor: float = DEFAULT_FLOOR

    def __post_init__(self):
        names, kinds, max_p = tuple(self.names), tuple(self.kinds), tuple(float(p) for p in self.max_p)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "kinds", kinds)
        object.__setattr__(self, "max_p", max_p)
        if not names:
            raise ValueError("a CaTSpec needs at least one constraint")
        if not all(isinstance(n, str) and n for n in names):
            raise ValueError(f"constraint names must be non-empty strings, got {names!r}")
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"duplicate constraint names {duplicates}")
        if not len(kinds) == len(max_p) == len(names):
            raise ValueError(f"{len(names)} names but {len(kinds)} kinds and {len(max_p)} max_p values")
        bad = [(n, k) for n, k in zip(names, kinds, strict=True) if k not in DEFAULT_MAX_P]
        if bad:
            raise ValueError(f"unknown constraint kinds {bad}; a kind is 'soft' or 'hard'")
        bad = [(n, p) for n, p in zip(names, max_p, strict=True) if not 0.0 < p <= 1.0]
        if bad:
            raise ValueError(f"max_p must be in (0, 1], got {bad}")
        if not (isinstance(self.decay, (int, float)) and 0.0 <= self.decay < 1.0):
            raise ValueError(f"decay must be in [0, 1), got {self.decay!r}")
        if not (isinstance(self.floor, (int, float)) and self.floor > 0.0 and np.isfinite(self.floor)):
            raise ValueError(f"floor must be a finite number > 0, got {self.floor!r}")

    @classmethod
    def create(
        cls,
        constraints: Mapping[str, str],
        max_p: Mapping[str, float] | None = None,
        decay: float = DEFAULT_DECAY,
        floor: float = DEFAULT_FLOOR,
    ) -> CaTSpec:
        """A spec from ``{name: kind}`` (in order); ``max_p`` overrides the kind's default for some names.

        Raises:
          ValueError: see the class; also a ``max_p`` name that is not a constraint.
        """
        max_p = dict(max_p or {})
        unknown = sorted(set(max_p) - set(constraints))
        if unknown:
            raise ValueError(f"max_p given for unknown constraints {unknown}; constraints: {list(constraints)}")
        names = tuple(constraints)
        kinds = tuple(constraints[n] for n in names)
        return cls(
            names, kinds, tuple(max_p.get(n, DEFAULT_MAX_P.get(k, 1.0)) for n, k in zip(names, kinds)), decay, floor
        )

    @property
    def size(self) -> int:
        """K, the number of constraints."""
        return len(self.names)

    @property
    def hard_mask(self) -> np.ndarray:
        """[K] bool: which constraints are hard."""
        return np.array([k == "hard" for k in self.kinds])

    def stack(self, violations: Mapping[str, object]):
        """The mapping ``{name: array [...]}`` stacked on a last axis in ``names`` order, [..., K] (numpy/JAX/torch
        arrays alike: uses the arrays' own ``stack``).

        Raises:
          ValueError: missing or unknown names.
        """
        missing = [n for n in self.names if n not in violations]
        unknown = sorted(set(violations) - set(self.names))
        if missing or unknown:
            raise ValueError(f"violations: missing constraints {missing}, unknown constraints {unknown}")
        values = [violations[n] for n in self.names]
        first = values[0]
        if type(first).__module__.startswith("torch"):
            import torch

            return torch.stack(values, dim=-1)
        return jnp.stack([jnp.asarray(v) for v in values], axis=-1)


@struct.dataclass
class CaTState:
    """The running maxima (a pytree; the spec rides along as static data).

    Attributes:
      spec: the constraints (static).
      c_max: [K] float32, the running maximum of each constraint's violation (``spec.floor`` before any update).
      count: int32 scalar, the number of updates so far (0: the next update initializes ``c_max``).
    """

    spec: CaTSpec = struct.field(pytree_node=False)
    c_max: jax.Array
    count: jax.Array


def init(spec: CaTSpec) -> CaTState:
    """The state before any env step (no violation seen)."""
    if not isinstance(spec, CaTSpec):
        raise TypeError(f"init expects a CaTSpec, got {type(spec).__name__}")
    return CaTState(spec=spec, c_max=jnp.full((spec.size,), spec.floor, jnp.float32), count=jnp.zeros((), jnp.int32))


def _check_violations(spec: CaTSpec, violations) -> jax.Array:
    v = jnp.asarray(violations)
    if v.ndim < 1 or v.shape[-1] != spec.size:
        raise ValueError(
            f"violations must have shape [..., {spec.size}] (constraints {list(spec.names)}), got shape {v.shape}"
        )
    if not jnp.issubdtype(v.dtype, jnp.floating):
        v = v.astype(jnp.float32)
    if not isinstance(v, jax.core.Tracer) and bool(jnp.any(jnp.isnan(v))):
        bad = [n for n, col in zip(spec.names, np.asarray(jnp.isnan(v)).reshape(-1, spec.size).T) if col.any()]
        raise ValueError(f"NaN constraint violations for {bad}")
    return v


def termination_probabilities(state: CaTState, violations) -> jax.Array:
    """p [..., K] for ``violations`` [..., K] with the running maxima of ``state`` (no update; see the module).

    Raises:
      ValueError: a wrong shape; NaN in concrete (not traced) violations.
    """
    return _probabilities(state, _check_violations(state.spec, violations))


def update(state: CaTState, violations) -> tuple[CaTState, jax.Array]:
    """One env step: fold the batch ``violations`` [..., K] into the running maxima, then delta [...] from them.

    All leading axes are the env batch of this step (none: one env). Pure and jittable (the checks run on the
    Python side; the arithmetic is one jitted kernel, inlined when the caller is jitted itself).

    Returns:
      (the new state, delta [...] in [0, 1]).

    Raises:
      ValueError: a wrong shape; NaN in concrete (not traced) violations.
    """
    return _update(state, _check_violations(state.spec, violations))


@jax.jit
def _probabilities(state: CaTState, v: jax.Array) -> jax.Array:
    spec = state.spec
    max_p = jnp.asarray(spec.max_p, v.dtype)
    broken = jnp.isnan(v) | (v == jnp.inf)  # only reachable under jit: a full violation
    c = jnp.where(broken, 0.0, jnp.maximum(v, 0.0))
    soft = max_p * jnp.clip(c / state.c_max.astype(v.dtype), 0.0, 1.0)
    hard = jnp.where(c > 0.0, max_p, 0.0)
    p = jnp.where(jnp.asarray(spec.hard_mask), hard, soft)
    return jnp.where(broken, max_p, p)


@jax.jit
def _update(state: CaTState, v: jax.Array) -> tuple[CaTState, jax.Array]:
    spec = state.spec
    finite = jnp.where(jnp.isfinite(v), jnp.maximum(v, 0.0), 0.0).reshape(-1, spec.size)
    batch_max = jnp.maximum(jnp.max(finite, axis=0), spec.floor).astype(jnp.float32)
    blended = spec.decay * state.c_max + (1.0 - spec.decay) * batch_max
    c_max = jnp.where(state.count == 0, batch_max, blended)
    state = state.replace(c_max=c_max, count=state.count + 1)
    return state, jnp.max(_probabilities(state, v), axis=-1)


def shaped_reward(reward, delta) -> jax.Array:
    """max(r (1 - delta), 0), elementwise (same shapes, or broadcastable)."""
    return jnp.maximum(jnp.asarray(reward) * (1.0 - jnp.asarray(delta)), 0.0)


class GAEResult(NamedTuple):
    """What :func:`cat_gae` returns (Brax's two outputs of ``compute_gae``, by name).

    Attributes:
      value_targets: vs [T, B], the lambda-returns, the value network's regression target.
      advantages: [T, B], Brax PPO's policy-gradient advantages r_t + gamma_t vs_{t+1} - V_t (0 at truncations).
    """

    value_targets: jax.Array
    advantages: jax.Array


def cat_gae(rewards, values, bootstrap, delta, terminated, truncated, gamma: float, lambda_: float) -> GAEResult:
    """GAE with the CaT discount gamma_t = gamma (1 - delta_t), in Brax's layout and definitions.

    Arrays are time-major: [T, B] (or [T]); ``bootstrap`` [B] is V at the next observation of the last step.
    With c_t = gamma (1 - delta_t)(1 - terminated_t) and k_t = 1 - truncated_t:

        V'_t   = V_{t+1} (t < T - 1),  bootstrap (t = T - 1)
        d_t    = (r_t + c_t V'_t - V_t) k_t
        A_t    = d_t + c_t k_t lambda A_{t+1},   A_T = 0            (backwards)
        vs_t   = A_t + V_t                                          (value targets)
        adv_t  = (r_t + c_t vs'_t - V_t) k_t,    vs'_t = vs_{t+1} or bootstrap at t = T - 1

    With delta = 0 this is ``brax.training.agents.ppo.losses.compute_gae`` (its truncated steps drop out, since
    Brax's auto-reset puts the next episode's first observation in V_{t+1}). Note that Brax's advantage is the
    one-step advantage on the lambda-return, not vs_t - V_t (TorchRL's GAE advantage); both share vs.
    The outputs carry no gradient.

    Raises:
      ValueError: mismatched shapes, or delta outside [0, 1] (concrete inputs).
    """
    rewards, values, delta = jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(delta)
    terminated, truncated = jnp.asarray(terminated), jnp.asarray(truncated)
    bootstrap = jnp.asarray(bootstrap)
    shapes = {a.shape for a in (rewards, values, delta, terminated, truncated)}
    if len(shapes) != 1 or rewards.ndim < 1 or bootstrap.shape != rewards.shape[1:]:
        raise ValueError(
            "cat_gae needs rewards, values, delta, terminated, truncated of one shape [T, ...] and bootstrap "
            f"[...]: got {[a.shape for a in (rewards, values, delta, terminated, truncated)]} and {bootstrap.shape}"
        )
    if not isinstance(delta, jax.core.Tracer) and bool(jnp.any((delta < 0) | (delta > 1) | jnp.isnan(delta))):
        raise ValueError("delta must lie in [0, 1]")
    return _cat_gae(rewards, values, bootstrap, delta, terminated, truncated, gamma, lambda_)


@jax.jit
def _cat_gae(rewards, values, bootstrap, delta, terminated, truncated, gamma, lambda_) -> GAEResult:
    dtype = values.dtype
    discount = gamma * (1.0 - delta.astype(dtype)) * (1.0 - terminated.astype(dtype))
    keep = 1.0 - truncated.astype(dtype)
    next_values = jnp.concatenate([values[1:], bootstrap[None]], axis=0)
    td = (rewards + discount * next_values - values) * keep

    def backwards(acc, step):
        td_t, discount_t, keep_t = step
        acc = td_t + discount_t * keep_t * lambda_ * acc
        return acc, acc

    _, acc = jax.lax.scan(backwards, jnp.zeros_like(bootstrap, dtype), (td, discount, keep), reverse=True)
    vs = acc + values
    next_vs = jnp.concatenate([vs[1:], bootstrap[None]], axis=0)
    advantages = (rewards + discount * next_vs - values) * keep
    return GAEResult(jax.lax.stop_gradient(vs), jax.lax.stop_gradient(advantages))


__all__ = [
    "DEFAULT_DECAY",
    "DEFAULT_FLOOR",
    "DEFAULT_MAX_P",
    "CaTSpec",
    "CaTState",
    "GAEResult",
    "cat_gae",
    "init",
    "shaped_reward",
    "termination_probabilities",
    "update",
]
