"""The CACTO networks as torch modules: the SIREN / ReLU / ELU critic and the tanh-bounded actor.

The same architectures, input scale and initializations as ``cacto_algo.networks`` (the JAX path; its module
docstring is the spec), so that weights move between the two paths unchanged (:meth:`load_jax`, :meth:`jax_layers`):

  * input: obs_n = (obs - center) / half_range, the task's :class:`~cacto_algo.networks.InputNormalizer`, held
    as buffers (a constant of the run, never trained);
  * critic V(obs): hidden ``critic_widths`` layers, then a linear output of width 1;
    - "siren": h' = sin(omega_0 (W h + b)), kernels ~ U(+-sqrt(c / fan_in) / omega_0), biases ~ U(+-1/sqrt(fan_in));
    - "relu", "elu": He-uniform kernels U(+-sqrt(6 / fan_in)), zero biases;
    - the output layer: kernel ~ U(+-sqrt(1 / fan_in)), zero bias;
  * actor mu(obs) in [-1, 1]^m: hidden ``actor_widths`` layers with leaky ReLU (slope ``actor_leaky_slope``,
    He-uniform kernels, zero biases), then tanh of a small output layer (kernel ~ U(+-0.1 / sqrt(fan_in)), zero
    bias), so tanh starts unsaturated.

Kernels are stored as torch ``Linear`` weights [fan_out, fan_in] (the JAX layers hold [fan_in, fan_out]).
The std-critic of CACTO-BIC is a :class:`CactoCritic` read as a log-variance. Both modules map observations
[..., obs_dim] to [..., 1] (critic) or [..., m] (actor); wrap them in ``tensordict.nn.TensorDictModule`` to use
them with TorchRL (:func:`critic_module`, :func:`actor_module`).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn

from cacto_algo.config import NetworkConfig


class _SinCos(torch.autograd.Function):
    """(sin z, cos z), whose backward reuses both (no sine or cosine is recomputed): dz = g_s cos z - g_c sin z."""

    @staticmethod
    def forward(ctx, z):
        s, c = torch.sin(z), torch.cos(z)
        ctx.save_for_backward(s, c)
        return s, c

    @staticmethod
    def backward(ctx, g_s, g_c):
        s, c = ctx.saved_tensors
        if g_c is None:
            return g_s * c
        if g_s is None:
            return -g_c * s
        return torch.addcmul(g_s * c, g_c, s, value=-1.0)


def _normalizer_buffers(module: nn.Module, obs_dim: int, normalizer) -> None:
    center = torch.zeros(obs_dim) if normalizer is None else torch.from_numpy(np.array(normalizer.center))
    half = torch.ones(obs_dim) if normalizer is None else torch.from_numpy(np.array(normalizer.half_range))
    if center.shape != (obs_dim,) or half.shape != (obs_dim,):
        raise ValueError(f"the normalizer has shape {tuple(center.shape)}, expected ({obs_dim},)")
    module.register_buffer("center", center.to(torch.float32).clone())
    module.register_buffer("half_range", half.to(torch.float32).clone())


def _uniform_(t: torch.Tensor, bound: float, generator: torch.Generator | None) -> None:
    with torch.no_grad():
        t.uniform_(-bound, bound, generator=generator) if bound > 0 else t.zero_()


def _linear_stack(sizes: list[int]) -> nn.ModuleList:
    return nn.ModuleList(nn.Linear(i, o) for i, o in zip(sizes[:-1], sizes[1:]))


def _load_layers(linears: nn.ModuleList, layers: list) -> None:
    if len(layers) != len(linears):
        raise ValueError(f"expected {len(linears)} layers, got {len(layers)}")
    with torch.no_grad():
        for lin, layer in zip(linears, layers):
            w, b = np.array(layer["w"]), np.array(layer["b"])
            if w.shape != (lin.in_features, lin.out_features) or b.shape != (lin.out_features,):
                raise ValueError(
                    f"layer shapes {w.shape}, {b.shape} do not match ({lin.in_features}, {lin.out_features})"
                )
            lin.weight.copy_(torch.from_numpy(np.ascontiguousarray(w.T)))
            lin.bias.copy_(torch.from_numpy(b))


def _export_layers(linears: nn.ModuleList) -> list:
    import jax.numpy as jnp

    return [
        {"w": jnp.asarray(lin.weight.detach().cpu().numpy().T), "b": jnp.asarray(lin.bias.detach().cpu().numpy())}
        for lin in linears
    ]


class _Normalized(nn.Module):
    """Shared plumbing: the input scale buffers and the JAX weight exchange."""

    layers: nn.ModuleList

    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        if obs.shape[-1] != self.obs_dim:
            raise ValueError(f"{type(self).__name__}: expected observations [..., {self.obs_dim}], got {obs.shape}")
        return (obs - self.center) / self.half_range

    def load_jax(self, layers: list, normalizer=None) -> _Normalized:
        """Copy the weights of the JAX networks' layers (and the input scale, if given) into this module."""
        _load_layers(self.layers, layers)
        if normalizer is not None:
            _normalizer_buffers(self, self.obs_dim, normalizer)
        return self

    def jax_layers(self) -> list:
        """These weights as the JAX layers of ``cacto_algo.networks`` ([{"w": [in, out], "b": [out]}, ...])."""
        return _export_layers(self.layers)

    def jax_normalizer(self):
        """The input scale as a ``cacto_algo.networks.InputNormalizer``."""
        import jax.numpy as jnp

        from cacto_algo.networks import InputNormalizer

        return InputNormalizer(
            center=jnp.asarray(self.center.cpu().numpy()), half_range=jnp.asarray(self.half_range.cpu().numpy())
        )


class CactoCritic(_Normalized):
    """The critic V(obs) (or the std-critic s(obs)): observations [..., obs_dim] -> [..., 1].

    Args:
      config: the network config (``critic_widths``, ``critic_activation``, ``siren_omega0``, ``siren_c``).
      obs_dim: the observation size.
      normalizer: the task's ``InputNormalizer`` (None: identity until :meth:`load_jax` gives one).
      generator: the torch generator of the initialization (None: torch's default one).
    """

    def __init__(self, config: NetworkConfig, obs_dim: int, normalizer=None, generator: torch.Generator | None = None):
        super().__init__()
        self.obs_dim, self.activation, self.omega0 = int(obs_dim), config.critic_activation, config.siren_omega0
        sizes = [self.obs_dim, *config.critic_widths, 1]
        self.layers = _linear_stack(sizes)
        _normalizer_buffers(self, self.obs_dim, normalizer)
        for k, lin in enumerate(self.layers):
            fan_in, last = lin.in_features, k == len(self.layers) - 1
            if last:
                _uniform_(lin.weight, math.sqrt(1.0 / fan_in), generator)
                _uniform_(lin.bias, 0.0, generator)
            elif self.activation == "siren":
                _uniform_(lin.weight, math.sqrt(config.siren_c / fan_in) / config.siren_omega0, generator)
                _uniform_(lin.bias, 1.0 / math.sqrt(fan_in), generator)
            else:
                _uniform_(lin.weight, math.sqrt(6.0 / fan_in), generator)
                _uniform_(lin.bias, 0.0, generator)

    def _act(self, z: torch.Tensor) -> torch.Tensor:
        if self.activation == "siren":
            return torch.sin(z if self.omega0 == 1.0 else self.omega0 * z)
        return torch.relu(z) if self.activation == "relu" else nn.functional.elu(z)

    def _siren_preactivation(self, lin: nn.Linear, h: torch.Tensor) -> torch.Tensor:
        """omega_0 (W h + b) in one BLAS call where h is a matrix."""
        if h.ndim == 2:
            return torch.addmm(lin.bias, h, lin.weight.t(), beta=self.omega0, alpha=self.omega0)
        return self.omega0 * lin(h)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        h = self.normalize(observation)
        for lin in self.layers[:-1]:
            h = torch.sin(self._siren_preactivation(lin, h)) if self.activation == "siren" else self._act(lin(h))
        return self.layers[-1](h)

    def value_and_gradient(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(V(obs) [B, 1], dV/dobs [B, obs_dim]) for observations [B, obs_dim], both differentiable.

        The Sobolev loss needs the input gradient as part of its graph. For the SIREN it is computed here in
        closed form beside the forward pass (with c_l = cos(omega_0 (W_l h + b_l)), dV/dh_{l-1} = omega_0 W_l^T
        (c_l * dV/dh_l)), so that the loss's backward is a first-order one through plain matmuls and the sines
        and cosines of :class:`_SinCos`, which is several milliseconds cheaper per step on a CPU than
        ``torch.autograd.grad(..., create_graph=True)`` (the value of the latter, which the ReLU and ELU critics
        use, and which tests/test_torchrl_components.py checks this against).
        """
        if observation.ndim != 2:
            raise ValueError(f"value_and_gradient: expected observations [B, {self.obs_dim}], got {observation.shape}")
        if self.activation != "siren":
            obs = observation if observation.requires_grad else observation.detach().requires_grad_(True)
            v = self(obs)
            (grad,) = torch.autograd.grad(v.sum(), obs, create_graph=True)
            return v, grad
        h, cosines = self.normalize(observation), []
        for lin in self.layers[:-1]:
            h, c = _SinCos.apply(self._siren_preactivation(lin, h))
            cosines.append(c)
        out = self.layers[-1]
        v = torch.addmm(out.bias, h, out.weight.t())
        g = cosines[-1] * out.weight  # [B, w_L]: dV/dz_L / omega_0
        for lin, c in zip(reversed(self.layers[1:-1]), reversed(cosines[:-1])):
            g = c * torch.mm(g, lin.weight)
        g = torch.mm(g, self.layers[0].weight)
        return v, g * (self.omega0 ** len(cosines) / self.half_range)


class CactoActor(_Normalized):
    """The actor mu(obs): observations [..., obs_dim] -> actions [..., m] in [-1, 1] (the Gymnasium action space).

    Args:
      config: the network config (``actor_widths``, ``actor_leaky_slope``).
      obs_dim, action_dim: the sizes.
      normalizer, generator: as for :class:`CactoCritic`.
    """

    def __init__(
        self,
        config: NetworkConfig,
        obs_dim: int,
        action_dim: int,
        normalizer=None,
        generator: torch.Generator | None = None,
    ):
        super().__init__()
        self.obs_dim, self.action_dim, self.slope = int(obs_dim), int(action_dim), config.actor_leaky_slope
        self.layers = _linear_stack([self.obs_dim, *config.actor_widths, self.action_dim])
        _normalizer_buffers(self, self.obs_dim, normalizer)
        for k, lin in enumerate(self.layers):
            fan_in, last = lin.in_features, k == len(self.layers) - 1
            _uniform_(lin.weight, (0.1 / math.sqrt(fan_in)) if last else math.sqrt(6.0 / fan_in), generator)
            _uniform_(lin.bias, 0.0, generator)

    def preactivation(self, observation: torch.Tensor) -> torch.Tensor:
        """z(obs), the output before the tanh (mu = tanh z; the actor loss's saturation penalty reads it)."""
        h = self.normalize(observation)
        for lin in self.layers[:-1]:
            h = nn.functional.leaky_relu(lin(h), negative_slope=self.slope)
        return self.layers[-1](h)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.preactivation(observation))


def critic_module(critic: CactoCritic, in_key="observation", out_key="state_value") -> TensorDictModule:
    """The critic as a TensorDictModule (``in_key`` -> ``out_key``; the std-critic: ``out_key="log_variance"``)."""
    return TensorDictModule(critic, in_keys=[in_key], out_keys=[out_key])


def actor_module(actor: CactoActor, in_key="observation", out_key="action") -> TensorDictModule:
    """The actor as a TensorDictModule (``in_key`` -> ``out_key``), a TorchRL policy."""
    return TensorDictModule(actor, in_keys=[in_key], out_keys=[out_key])


__all__ = ["CactoCritic", "CactoActor", "critic_module", "actor_module"]
