"""The CACTO losses as TorchRL ``LossModule``s: :class:`CactoLoss` (critic and actor) and :class:`StdCriticLoss`.

The maths is ``cacto_algo.losses`` (its module docstring is the spec), on TorchRL's conventions: networks are
``TensorDictModule``s made functional by ``LossModule.convert_to_functional`` (the target critic is
``target_value_network_params``, which ``torchrl.objectives.SoftUpdate(loss, tau=...)`` updates), keys are
configurable with ``set_keys``, and ``forward(tensordict)`` returns a TensorDict of ``loss_*`` entries and metrics.

A batch (what :class:`~cacto_algo.torchrl.collector.TrajOptCollector` yields and a TorchRL ``ReplayBuffer``
samples) holds, per sample (default key names, all float32 unless said):

  ==========================  ==================  ===========================================================
  key                          shape               meaning
  ==========================  ==================  ===========================================================
  ``state``                    [S, n]              x_k (time last)
  ``observation``              [S, obs_dim]        task.observation(x_k)
  ``observation_jacobian``     [S, obs_dim, n]     d observation / d x at x_k
  ``cost_to_go``               [S, 1]              Vbar_k, the partial cost-to-go over n steps
  ``bootstrap_observation``    [S, obs_dim]        task.observation(x_{k+n}) (unused where done)
  ``done``                     [S, 1] bool         the window reached the horizon: y = Vbar_k
  ``value_gradient``           [S, n]              V_x at x_k from the iLQR backward pass (the Sobolev target)
  ``terminal``                 [S, 1] bool         k = T: no control is chosen there (the actor skips it)
  ==========================  ==================  ===========================================================

Critic: y = Vbar + (1 - done) V'(bootstrap observation) (no gradient); value loss mean (y - V)^2, Sobolev loss
plus ``gradient_weight`` * mean |logsym(Vbar_x) - logsym(S_x dV/dx)|^2 with dV/dx = J^T dV/dobs (J the
observation Jacobian: torch differentiates it again with no call back into JAX), S_x dropping the time entry.
dV/dobs comes from the critic module's ``value_and_gradient`` where it has one (``CactoCritic``: in closed form
for the SIREN), else from ``torch.autograd.grad(..., create_graph=True)``.
Actor: mean over non-terminal samples of Q = l(x, u) + V(observation(f(x, u))), u = action_to_control(mu(obs)),
through the task's own f and l (``cacto_envs.adapters.torch.TorchTask``), with the critic's weights detached.
Std-critic: mean [s + e^2 exp(-s)], e = y - V(observation) with no gradient into the critic or y.

The JAX path does a critic step, then an actor step with the just-updated critic: :meth:`CactoLoss.loss_critic`
and :meth:`CactoLoss.loss_actor` are separate so a training loop can do the same (``forward`` computes both with
the current weights, as TorchRL's DDPG loss does).
"""

from __future__ import annotations

import dataclasses

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule
from torchrl.objectives import LossModule

from cacto_algo.config import ACTOR_TANH_GRADIENTS
from cacto_algo.losses import SATURATION_Z
from cacto_envs.adapters.torch import TorchTask

SOBOLEV, VALUE = "sobolev", "value"


def logsym(z: torch.Tensor) -> torch.Tensor:
    """sign(z) log(1 + |z|), as ``cacto_algo.losses.logsym``."""
    return torch.sign(z) * torch.log1p(torch.abs(z))


def _check_batch(td: TensorDictBase, keys: list, where: str) -> None:
    missing = [k for k in keys if k not in td.keys(include_nested=True)]
    if missing:
        raise KeyError(f"{where}: the batch lacks {missing} (it has {sorted(map(str, td.keys()))})")


class _TanhInward(torch.autograd.Function):
    """tanh, whose gradient passes undamped where descent moves z toward 0 (``cacto_algo.losses.tanh_inward``)."""

    @staticmethod
    def forward(ctx, z):
        y = torch.tanh(z)
        ctx.save_for_backward(z, y)
        return y

    @staticmethod
    def backward(ctx, g):
        z, y = ctx.saved_tensors
        return torch.where(g * z > 0, g, g * (1.0 - y * y))


class CactoLoss(LossModule):
    """The CACTO critic (value or Sobolev, TD(n) targets with a target critic) and model-based actor losses.

    Args:
      actor_network: observation -> action in [-1, 1]^m (e.g. ``modules.actor_module(CactoActor(...))``).
      value_network: observation -> state value (e.g. ``modules.critic_module(CactoCritic(...))``).
      task: the :class:`~cacto_envs.adapters.torch.TorchTask` (or a task id) whose dynamics and cost the actor
        loss differentiates through.
      critic_loss: "sobolev" (CACTO-SL, CACTO-BIC) or "value" (CACTO).
      gradient_weight: k_s of the Sobolev term.
      saturation_weight: w of the actor's saturation penalty on its pre-tanh outputs z (the JAX path's
        ``cacto_algo.losses.actor_loss``): w mean sum_i max(|z_i| - SATURATION_Z, 0)^2; > 0 needs an actor module
        with ``preactivation`` (``CactoActor``).
      tanh_gradient: "exact", or "inward" (the JAX path's ``cacto_algo.losses.tanh_inward``: where a descent step
        would move a pre-activation toward 0 the gradient passes undamped by tanh'); "inward" needs a
        ``preactivation`` too. The default here is the exact gradient of the loss; the training entry
        (``cacto_algo.torchrl.trainer``) passes ``CactoConfig.actor_tanh_gradient``, "inward" by default.
    """

    @dataclasses.dataclass
    class _AcceptedKeys:
        """The configurable tensordict keys (``set_keys``); see the module docstring for what each holds."""

        state: str = "state"
        observation: str = "observation"
        observation_jacobian: str = "observation_jacobian"
        cost_to_go: str = "cost_to_go"
        bootstrap_observation: str = "bootstrap_observation"
        done: str = "done"
        value_gradient: str = "value_gradient"
        terminal: str = "terminal"
        value: str = "state_value"
        action: str = "action"
        priority_weight: str = "priority_weight"

    default_keys = _AcceptedKeys
    out_keys = ["loss_critic", "loss_actor", "value_error", "gradient_error"]

    actor_network: TensorDictModule
    value_network: TensorDictModule
    actor_network_params: TensorDictParams
    value_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams
    target_value_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: TensorDictModule,
        value_network: TensorDictModule,
        task: TorchTask | str,
        *,
        critic_loss: str = SOBOLEV,
        gradient_weight: float = 1000.0,
        saturation_weight: float = 0.0,
        tanh_gradient: str = "exact",
    ):
        super().__init__()
        if tanh_gradient not in ACTOR_TANH_GRADIENTS:
            raise ValueError(f"tanh_gradient must be one of {ACTOR_TANH_GRADIENTS}, got {tanh_gradient!r}")
        if critic_loss not in (SOBOLEV, VALUE):
            raise ValueError(f"critic_loss must be {SOBOLEV!r} or {VALUE!r}, got {critic_loss!r}")
        if not gradient_weight >= 0:
            raise ValueError(f"gradient_weight must be >= 0, got {gradient_weight}")
        if not saturation_weight >= 0:
            raise ValueError(f"saturation_weight must be >= 0, got {saturation_weight}")
        if (saturation_weight or tanh_gradient == "inward") and not hasattr(
            getattr(actor_network, "module", None), "preactivation"
        ):
            raise ValueError(
                "saturation_weight > 0 and tanh_gradient='inward' need an actor module with a preactivation(obs) "
                "method (CactoActor)"
            )
        self.saturation_weight = float(saturation_weight)
        self.tanh_gradient = tanh_gradient
        self.task = task if isinstance(task, TorchTask) else TorchTask(task)
        self.critic_loss_type = critic_loss
        self.gradient_weight = float(gradient_weight)
        self.use_prioritized_weights = False
        self.convert_to_functional(actor_network, "actor_network")
        self.convert_to_functional(value_network, "value_network", create_target_params=True)

    def _forward_value_estimator_keys(self, **kwargs) -> None:  # no value estimator: the targets are TO's
        pass

    @property
    def in_keys(self) -> list:
        k = self.tensor_keys
        keys = [k.state, k.observation, k.cost_to_go, k.bootstrap_observation, k.done, k.terminal]
        if self.critic_loss_type == SOBOLEV:
            keys += [k.observation_jacobian, k.value_gradient]
        return keys

    # ---- pieces ----------------------------------------------------------------------------------------
    def _value(self, params, obs: torch.Tensor) -> torch.Tensor:
        """V(obs) [S] with the given parameters of the value network."""
        k = self.tensor_keys
        td = TensorDict({self.value_network.in_keys[0]: obs}, batch_size=obs.shape[:1])
        with params.to_module(self.value_network):
            out = self.value_network(td)
        return out.get(k.value).squeeze(-1)

    def _value_fixed_weights(self, obs: torch.Tensor) -> torch.Tensor:
        """V(obs) [S] with the critic's current weights as constants: the gradient flows to ``obs`` only.

        (``TensorDictParams.detach().to_module`` would not do: it puts the tensors back as Parameters that require
        grad, and the backward pass computed every critic weight's gradient for nothing.)
        """
        k = self.tensor_keys
        weights = {name: w.detach() for name, w in self.value_network_params.flatten_keys(".").items()}
        td = TensorDict({self.value_network.in_keys[0]: obs}, batch_size=obs.shape[:1])
        return torch.func.functional_call(self.value_network, weights, (td,)).get(k.value).squeeze(-1)

    def td_target(self, tensordict: TensorDictBase) -> torch.Tensor:
        """y = Vbar + (1 - done) V'(bootstrap observation), [S], without gradient."""
        k = self.tensor_keys
        with torch.no_grad():
            v_boot = self._value(self.target_value_network_params, tensordict.get(k.bootstrap_observation))
            done = tensordict.get(k.done).reshape(-1)
            return tensordict.get(k.cost_to_go).reshape(-1) + torch.where(done, torch.zeros_like(v_boot), v_boot)

    def loss_critic(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        """(the critic loss, {"value_error", "gradient_error"}) on a batch (see the module docstring)."""
        k = self.tensor_keys
        _check_batch(tensordict, self.in_keys, "CactoLoss")
        y = self.td_target(tensordict)
        obs = tensordict.get(k.observation).detach()
        closed_form = getattr(self.value_network.module, "value_and_gradient", None)
        if self.critic_loss_type == SOBOLEV and closed_form is not None:
            with self.value_network_params.to_module(self.value_network):
                v, dv_dobs = closed_form(obs)  # CactoCritic: the input gradient as part of the graph
            v = v.squeeze(-1)
        elif self.critic_loss_type == SOBOLEV:
            obs = obs.requires_grad_(True)
            v = self._value(self.value_network_params, obs)
            (dv_dobs,) = torch.autograd.grad(v.sum(), obs, create_graph=True)
        else:
            v = self._value(self.value_network_params, obs)
        value_error = torch.mean((y - v) ** 2)
        if self.critic_loss_type == SOBOLEV:
            dv_dx = torch.einsum("son,so->sn", tensordict.get(k.observation_jacobian), dv_dobs)
            diff = logsym(tensordict.get(k.value_gradient)[:, :-1]) - logsym(dv_dx[:, :-1])
            gradient_error = torch.mean(torch.sum(diff**2, dim=-1))
            loss = value_error + self.gradient_weight * gradient_error
        else:
            loss, gradient_error = value_error, torch.full_like(value_error, float("nan"))
        return loss, {"value_error": value_error.detach(), "gradient_error": gradient_error.detach()}

    def loss_actor(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        """(mean Q(x, mu(x)) over the non-terminal samples (+ the saturation penalty), {}) with the critic's current
        weights, detached."""
        k = self.tensor_keys
        _check_batch(tensordict, [k.state, k.observation, k.terminal], "CactoLoss.loss_actor")
        x = tensordict.get(k.state).detach()
        td = TensorDict({self.actor_network.in_keys[0]: tensordict.get(k.observation).detach()}, batch_size=x.shape[:1])
        with self.actor_network_params.to_module(self.actor_network):
            if self.saturation_weight or self.tanh_gradient == "inward":
                z = self.actor_network.module.preactivation(td.get(self.actor_network.in_keys[0]))
                action = _TanhInward.apply(z) if self.tanh_gradient == "inward" else torch.tanh(z)
            else:
                action = self.actor_network(td).get(k.action)
        cost, obs_next = self.task.action_step(x, action)  # l(x, u), observation(f(x, u)): one JAX call
        q = cost + self._value_fixed_weights(obs_next)
        weight = (~tensordict.get(k.terminal).reshape(-1)).to(q.dtype)
        total = torch.clamp(torch.sum(weight), min=1.0)
        loss = torch.sum(weight * q) / total
        if self.saturation_weight:
            penalty = torch.sum(torch.clamp(z.abs() - SATURATION_Z, min=0.0) ** 2, dim=-1)
            loss = loss + self.saturation_weight * torch.sum(weight * penalty) / total
        return loss, {}

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """{"loss_critic", "loss_actor", "value_error", "gradient_error"} with the current weights."""
        loss_critic, metrics = self.loss_critic(tensordict)
        loss_actor, _ = self.loss_actor(tensordict)
        return TensorDict({"loss_critic": loss_critic, "loss_actor": loss_actor, **metrics}, batch_size=[])


class StdCriticLoss(LossModule):
    """The std-critic's Gaussian NLL on the TD error of a :class:`CactoLoss`'s critic (CACTO-BIC).

    Args:
      std_network: observation -> log-variance s (e.g. ``critic_module(CactoCritic(...), out_key="log_variance")``).
      cacto_loss: the CactoLoss whose critic and target critic define the TD error (both held fixed here).

    A batch that holds the TD errors already (key ``td_error``, [S] or [S, 1]: :meth:`td_errors` of the same
    critics) is trained on them as they are; else they are computed from the batch's CactoLoss keys. The std-critic
    phase holds the critics fixed, so the training loop computes every buffer row's error once per phase and
    samples (observation, td_error) rows from then on (``cacto_algo.torchrl.trainer.std_phase``).
    """

    @dataclasses.dataclass
    class _AcceptedKeys:
        """The configurable tensordict keys (``set_keys``)."""

        observation: str = "observation"
        log_variance: str = "log_variance"
        td_error: str = "td_error"
        priority_weight: str = "priority_weight"

    default_keys = _AcceptedKeys
    out_keys = ["loss_std", "std_log_variance", "td_error_sq"]

    std_network: TensorDictModule
    std_network_params: TensorDictParams
    target_std_network_params: TensorDictParams

    def __init__(self, std_network: TensorDictModule, cacto_loss: CactoLoss):
        super().__init__()
        self.use_prioritized_weights = False
        self.convert_to_functional(std_network, "std_network")
        self.__dict__["cacto_loss"] = cacto_loss  # not a submodule: its parameters are not this loss's

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self) -> list:
        return [self.tensor_keys.observation, *self.cacto_loss.in_keys]

    def td_errors(self, tensordict: TensorDictBase, chunk: int = 8192) -> torch.Tensor:
        """e = y - V(observation) [S] of every row (no gradient), in chunks of ``chunk`` rows."""
        critic = self.cacto_loss
        k = critic.tensor_keys
        needed = [self.tensor_keys.observation, k.cost_to_go, k.bootstrap_observation, k.done]
        _check_batch(tensordict, needed, "StdCriticLoss.td_errors")
        out = []
        with torch.no_grad():
            for start in range(0, tensordict.batch_size[0], chunk):
                part = tensordict[start : start + chunk]
                obs = part.get(self.tensor_keys.observation)
                out.append(critic.td_target(part) - critic._value(critic.value_network_params, obs))
        return torch.cat(out) if out else torch.zeros(0)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """{"loss_std", "std_log_variance", "td_error_sq"}: the NLL and the batch means of s and e^2."""
        critic = self.cacto_loss
        obs = tensordict.get(self.tensor_keys.observation).detach()
        if self.tensor_keys.td_error in tensordict.keys():
            error = tensordict.get(self.tensor_keys.td_error).detach().reshape(-1)
        else:
            with torch.no_grad():
                error = critic.td_target(tensordict) - critic._value(critic.value_network_params, obs)
        td = TensorDict({self.std_network.in_keys[0]: obs}, batch_size=obs.shape[:1])
        with self.std_network_params.to_module(self.std_network):
            s = self.std_network(td).get(self.tensor_keys.log_variance).squeeze(-1)
        loss = torch.mean(s + error**2 * torch.exp(-s))
        return TensorDict(
            {"loss_std": loss, "std_log_variance": s.mean().detach(), "td_error_sq": (error**2).mean()}, batch_size=[]
        )


__all__ = ["CactoLoss", "StdCriticLoss", "logsym"]
