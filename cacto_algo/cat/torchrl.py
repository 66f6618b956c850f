"""CaT as TorchRL components: a Transform that writes delta and shapes the reward, and a GAE that discounts with it.

    from cacto_algo.cat.core import CaTSpec
    from cacto_algo.cat.torchrl import CaTTransform, CaTGAE

    spec = CaTSpec.create({"joint_torque": "soft", "trunk_contact": "hard"})
    env = TransformedEnv(base_env, CaTTransform(spec))      # base_env emits "constraint_violations" [*B, K]
    loss = ClipPPOLoss(actor, critic, ...)
    use_cat_gae(loss, gamma=0.99, lmbda=0.95)                # loss.value_estimator is now a CaTGAE
    ...
    for data in Collector(env, actor, ...):
        data = loss.value_estimator(data)                      # reads ("next", "cat_delta")
        loss(batch)

Note: ``loss.value_estimator = CaTGAE(...)`` does NOT install it: a TorchRL loss is an ``nn.Module``, whose
``__setattr__`` files the module under ``_modules["value_estimator"]`` and bypasses the property's setter, so the
loss silently builds its default GAE on first use. :func:`use_cat_gae` assigns ``loss._value_estimator`` as
TorchRL's own ``make_value_estimator`` does.

The definitions (running maximum, hard constraints, delta, the shaped reward, the discount gamma (1 - delta_t))
are those of :mod:`cacto_algo.cat.core`; :func:`update_maxima` is its torch twin (tested against it).

Keys. The violations are read from ``("next", in_key)`` at each env step: either one tensor [*B, K] in
``spec.names`` order, or a composite whose entries are the names ([*B] or [*B, 1] each). The transform writes
``cat_delta`` [*B, 1] (float32 in [0, 1]) as an observation-spec entry, like an info key: 0 at reset, the step's
delta in ``("next", "cat_delta")``. It replaces ``("next", "reward")`` by max(r (1 - delta), 0); put a
``RewardSum`` before it to also track the unshaped return. ``terminated``/``done`` are left as they are (delta is
never a termination flag), so the done specs are unchanged.

Running maxima: the transform's buffers ``c_max`` [K] and ``count`` (in its ``state_dict``), updated once per
``env.step`` from the whole env batch of that step. The transform acts only inside an env (``_step``/``_reset``);
applying it to stored data (``forward``) raises, since that would either update the maxima out of order or not.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Composite
from torchrl.envs import Transform
from torchrl.objectives.value import GAE

from cacto_algo.cat.core import CaTSpec


def update_maxima(
    spec: CaTSpec, c_max: torch.Tensor, count: int | torch.Tensor, violations: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The torch twin of :func:`cacto_algo.cat.core.update`: (new c_max [K], delta [...]) for violations [..., K].

    ``count`` (an int or a 0-d tensor, so that a device-side counter needs no host sync) is the number of updates
    before this one (0: initialize). Eager torch, so NaN always raises.

    Raises:
      ValueError: a wrong shape, NaN violations.
    """
    v = torch.as_tensor(violations)
    if v.ndim < 1 or v.shape[-1] != spec.size:
        raise ValueError(
            f"violations must have shape [..., {spec.size}] (constraints {list(spec.names)}), got {tuple(v.shape)}"
        )
    v = v.to(torch.float32)
    if torch.isnan(v).any():
        bad = [n for n, col in zip(spec.names, torch.isnan(v).reshape(-1, spec.size).any(0).tolist()) if col]
        raise ValueError(f"NaN constraint violations for {bad}")
    finite = torch.where(torch.isfinite(v), v.clamp(min=0.0), torch.zeros_like(v)).reshape(-1, spec.size)
    batch_max = finite.max(dim=0).values.clamp(min=spec.floor)
    blended = spec.decay * c_max.to(v) + (1.0 - spec.decay) * batch_max
    c_max = torch.where(torch.as_tensor(count, device=v.device) == 0, batch_max, blended)
    max_p = torch.tensor(spec.max_p, dtype=v.dtype, device=v.device)
    hard = torch.as_tensor(spec.hard_mask, device=v.device)
    c = torch.where(v == torch.inf, torch.zeros_like(v), v.clamp(min=0.0))
    soft_p = max_p * (c / c_max).clamp(0.0, 1.0)
    hard_p = torch.where(c > 0.0, max_p, torch.zeros_like(c))
    p = torch.where(hard, hard_p, soft_p)
    p = torch.where(v == torch.inf, max_p.expand_as(p), p)
    return c_max, p.max(dim=-1).values


class CaTTransform(Transform):
    """Constraints as Terminations on a TorchRL env: writes ``cat_delta`` and the shaped reward (module docstring).

    Args:
      spec: the constraints.
      in_key: where the env puts the violations (a [*B, K] tensor or a composite of the names).
      delta_key: where delta goes.
      reward_key: the reward to shape.

    Raises (when attached to an env, from the specs):
      KeyError: the env has no ``in_key`` observation entry or no ``reward_key`` reward.
      ValueError: the violations' shape or names do not match ``spec``.
    """

    def __init__(
        self,
        spec: CaTSpec,
        in_key: NestedKey = "constraint_violations",
        delta_key: NestedKey = "cat_delta",
        reward_key: NestedKey = "reward",
    ):
        if not isinstance(spec, CaTSpec):
            raise TypeError(f"CaTTransform expects a CaTSpec, got {type(spec).__name__}")
        super().__init__(in_keys=[in_key], out_keys=[delta_key])
        self.spec = spec
        self.in_key, self.delta_key, self.reward_key = in_key, delta_key, reward_key
        self.register_buffer("c_max", torch.full((spec.size,), spec.floor, dtype=torch.float32))
        self.register_buffer("count", torch.zeros((), dtype=torch.int64))

    # ---- data ----------------------------------------------------------------------------------------------

    def _violations(self, next_tensordict: TensorDictBase) -> torch.Tensor:
        value = next_tensordict.get(self.in_key, None)
        if value is None:
            raise KeyError(f"CaTTransform: no {self.in_key!r} entry in the step's output")
        batch = tuple(next_tensordict.batch_size)
        if isinstance(value, TensorDictBase):
            value = self.spec.stack({k: value.get(k).reshape(batch) for k in value.keys()})
        if tuple(value.shape) != (*batch, self.spec.size):
            raise ValueError(
                f"CaTTransform: {self.in_key!r} has shape {tuple(value.shape)}, expected {(*batch, self.spec.size)}"
            )
        return value

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        violations = self._violations(next_tensordict)
        c_max, delta = update_maxima(self.spec, self.c_max, self.count, violations)
        self.c_max.copy_(c_max)
        self.count.add_(1)
        reward = next_tensordict.get(self.reward_key)
        delta = delta.to(reward.dtype).reshape(reward.shape)
        next_tensordict.set(self.reward_key, (reward * (1.0 - delta)).clamp(min=0.0))
        next_tensordict.set(self.delta_key, delta.to(torch.float32))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        zeros = torch.zeros((*tensordict_reset.batch_size, 1), dtype=torch.float32, device=tensordict_reset.device)
        tensordict_reset.set(self.delta_key, zeros)
        return tensordict_reset

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError("CaTTransform acts inside an env only (its running maxima advance once per env.step)")

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(
            "CaTTransform cannot be applied to stored data: it updates its running maxima once per env.step"
        )

    # ---- specs ---------------------------------------------------------------------------------------------

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        if self.in_key not in observation_spec.keys(True):
            raise KeyError(
                f"CaTTransform: the env has no {self.in_key!r} observation entry (its keys: "
                f"{sorted(map(str, observation_spec.keys(True, True)))})"
            )
        entry = observation_spec[self.in_key]
        batch = tuple(observation_spec.shape)
        if isinstance(entry, Composite):
            names = sorted(map(str, entry.keys()))
            if names != sorted(self.spec.names):
                raise ValueError(f"CaTTransform: {self.in_key!r} holds {names}, the spec has {list(self.spec.names)}")
        elif tuple(entry.shape) != (*batch, self.spec.size):
            raise ValueError(
                f"CaTTransform: {self.in_key!r} has shape {tuple(entry.shape)}, expected {(*batch, self.spec.size)}"
            )
        observation_spec[self.delta_key] = Bounded(
            low=0.0, high=1.0, shape=(*batch, 1), dtype=torch.float32, device=observation_spec.device
        )
        return observation_spec

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        # the shaped reward keeps the reward's spec (same shape and dtype; its values are >= 0)
        if self.reward_key not in reward_spec.keys(True):
            raise KeyError(f"CaTTransform: the env has no {self.reward_key!r} reward")
        return reward_spec


def _next(key: NestedKey) -> tuple:
    return ("next", *key) if isinstance(key, tuple) else ("next", key)


class CaTGAE(GAE):
    """TorchRL's GAE with the CaT discount: transition t is discounted by gamma (1 - delta_t).

    delta_t is read from ``("next", cat_delta)`` (key set with ``set_keys(cat_delta=...)``), shaped like the
    reward. Everything else is TorchRL's :class:`~torchrl.objectives.value.GAE` (value-network calls, done and
    terminated handling, ``average_gae``, ...): for the call, the gamma buffer holds the per-step discounts
    gamma (1 - delta) [*B, T, 1], which TorchRL's GAE functionals accept; ``self.gamma`` is the scalar again after.
    With the TorchRL definitions (done = terminated or truncated):

        d_t = r_t + gamma_t (1 - terminated_t) V(s'_t) - V(s_t),   A_t = d_t + gamma_t lambda (1 - done_t) A_{t+1}
        value_target_t = A_t + V(s_t)

    With delta = 0 this is exactly ``GAE``. Put it in a loss with :func:`use_cat_gae`.

    Raises (on call):
      KeyError: no ``("next", cat_delta)`` entry.
      ValueError: delta outside [0, 1] or NaN.
    """

    @dataclass
    class _AcceptedKeys(GAE._AcceptedKeys):
        """GAE's keys plus ``cat_delta`` (read under "next")."""

        cat_delta: NestedKey = "cat_delta"

    default_keys = _AcceptedKeys

    @property
    def in_keys(self):
        keys = super().in_keys
        key = _next(self.tensor_keys.cat_delta)
        return keys if key in keys else [*keys, key]

    def forward(self, tensordict: TensorDictBase, *, params=None, target_params=None, time_dim=None):
        next_key = _next(self.tensor_keys.cat_delta)
        delta = tensordict.get(next_key, None)
        if delta is None:
            raise KeyError(f"CaTGAE: no {next_key!r} entry (is a CaTTransform on the env?)")
        reward = tensordict.get(("next", self.tensor_keys.reward))
        delta = delta.to(reward.dtype).reshape(reward.shape)
        if torch.isnan(delta).any() or (delta < 0).any() or (delta > 1).any():
            raise ValueError("CaTGAE: cat_delta must lie in [0, 1]")
        base = self.gamma
        self.gamma = base.to(reward.device) * (1.0 - delta)
        try:
            return super().forward(tensordict, params=params, target_params=target_params, time_dim=time_dim)
        finally:
            self.gamma = base


def use_cat_gae(loss, *, gamma: float, lmbda: float, **kwargs) -> CaTGAE:
    """Make :class:`CaTGAE` the value estimator of a TorchRL loss (e.g. ``ClipPPOLoss``); returns it.

    Like the loss's own ``make_value_estimator``: the estimator uses the loss's critic (``CaTGAE.for_loss``) and
    the loss's tensor keys (advantage, value_target, value, reward, done, terminated); ``kwargs`` go to
    :class:`CaTGAE` (``average_gae``, ``vectorized``, ...).
    """
    estimator = CaTGAE.for_loss(loss, gamma=gamma, lmbda=lmbda, **kwargs)
    names = ("advantage", "value_target", "value", "reward", "done", "terminated")
    estimator.set_keys(**{n: getattr(loss.tensor_keys, n) for n in names if hasattr(loss.tensor_keys, n)})
    loss._value_estimator = estimator
    return estimator


__all__ = ["CaTGAE", "CaTTransform", "update_maxima", "use_cat_gae"]
