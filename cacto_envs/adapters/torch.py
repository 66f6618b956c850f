"""Torch views of a Task's hooks: batched ``dynamics``, ``running_cost``, ``terminal_cost``, ``observation`` and
``action_to_control`` that torch autograd differentiates, computed by the task's own JAX functions through DLPack.

No maths here: the JAX hook is the only definition. The forward pass calls the jitted, vmapped hook; the backward
pass calls its jitted VJP (``jax.vjp``); tensors cross between torch and JAX through DLPack.

API::

    from cacto_envs.adapters.torch import TorchTask

    tt = TorchTask("CactoPointMass-v0")     # or TorchTask(task), TorchTask(task, params), TorchTask(id, horizon=50)
    x_next = tt.dynamics(x, u)              # x [B, n], u [B, m] -> [B, n]
    l = tt.running_cost(x, u)               # [B]
    l_T = tt.terminal_cost(x)               # [B]
    obs = tt.observation(x)                 # [B, obs_dim]   (and tt.observation_jacobian(x): [B, obs_dim, n])
    u = tt.action_to_control(a)             # Gymnasium actions [B, m] in [-1, 1] -> physical controls
    l, obs_next = tt.action_step(x, a)      # running_cost(x, u) and observation(dynamics(x, u)) in one call
    (l.sum() + l_T.sum()).backward()        # x.grad, u.grad from jax.vjp

Inputs are 2-D torch tensors, float32 or float64 (both arguments of one call the same dtype and device), physical
controls (not the Gymnasium [-1, 1] actions); outputs have the inputs' dtype and device. Gradients flow to ``x`` and
``u``; the params are constants (the task's default params unless given). Double backward (a gradient of a gradient)
is not supported: ``backward(create_graph=True)`` works for first derivatives, but differentiating the hooks'
gradients again raises a RuntimeError (rather than silently treating them as constants).

Bad input raises, as the rest of cacto does: a wrong shape (ValueError naming the expected ``[B, n]`` / ``[B, m]``),
a dtype other than float32/float64 (ValueError), NaN or inf entries (ValueError), tensors on a device JAX cannot
see (ValueError), something other than a torch tensor (TypeError). Non-contiguous tensors are made contiguous.

Copies (measured on CPU with jax 0.9.2 and torch 2.15.0; tests/test_adapter_torch.py checks the first three):
  - inputs: ``jnp.from_dlpack`` wraps the torch memory, no copy, when the tensor is contiguous and its data
    pointer is 64-byte aligned -- every tensor torch allocates itself, and slices starting at a multiple of
    64 bytes. A view starting elsewhere (e.g. ``x[1:]`` of a float32 [B, 3] tensor) is copied once by JAX, which
    needs the alignment; a non-contiguous tensor is copied once by ``.contiguous()``.
  - outputs: the forward's output tensor and the gradients are the JAX result buffers (``torch.from_dlpack``),
    no copy. They are writable in torch; writing into them is safe, since nothing in JAX keeps them.
  - the backward's incoming gradient: used in place when contiguous. The gradient of ``loss.sum()`` is an expanded
    (stride-0) tensor, which JAX cannot wrap, so ``.contiguous()`` materialises it: one [B] or [B, n] copy.
  - the params are converted once per (dtype, device) and cached.
On a GPU the same DLPack calls apply (torch's and JAX's streams are synchronised by the DLPack stream protocol),
so the same zero-copy claims should hold there; this was not measured (no GPU was available when this was written).

float64: JAX computes in float64 only with ``jax_enable_x64``. This adapter never changes the global flag: each
call runs inside a scoped ``jax.enable_x64(True)`` for float64 inputs and ``jax.enable_x64(False)`` for float32
inputs, so its results do not depend on the global setting and the setting is the same after the call. With
default params, float64 uses ``task.default_params()`` built in float64 (as the CasADi adapter does); floating
param leaves are cast to the inputs' dtype in every case.

Devices: the computation runs on the JAX device that holds the input tensors, so no transfer is needed and the
outputs and gradients live where torch autograd expects them: a CPU tensor runs on JAX's CPU device (always
present, whatever JAX's default backend), a ``cuda:k`` tensor on the JAX GPU with that hardware id (which needs a
CUDA build of jaxlib). A tensor on a device JAX cannot see (CUDA with a CPU-only jaxlib, MPS, meta) raises a
ValueError naming the devices JAX has.

Compilation: the jitted functions are built once per task (tasks are frozen and hashable) and shared by every
TorchTask of that task; ``jax.jit`` compiles them once per (dtype, batch size) and reuses the compilation.

Cost and limits: a call costs about 0.2 ms of Python and DLPack overhead on CPU (point mass, B = 3: forward 0.17 ms,
forward + backward 0.5 ms, against 8 us for the jitted JAX function alone), so batch the calls. The NaN check
reads one flag back to the host per input (a device synchronisation on GPU). The hooks are classic
``torch.autograd.Function``s: ``torch.func`` transforms (``vmap``, ``grad``, ``jacrev``) are not supported, and
``torch.compile`` treats a call as a graph break.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import torch

from cacto_envs import functional
from cacto_envs.registry import make_task
from cacto_envs.task import Params, Task

#: torch dtypes the hooks accept, and whether each needs JAX's x64 mode
_X64 = {torch.float32: False, torch.float64: True}
_JAX_DTYPES = {torch.float32: jnp.float32, torch.float64: jnp.float64}
#: DLPack device types (torch's ``__dlpack_device__``) -> JAX platform names
_PLATFORMS = {1: "cpu", 2: "cuda", 10: "rocm"}


class _Hook(NamedTuple):
    """One task hook, batched and jitted: ``value(params, *args) -> out`` and ``vjp(params, *args, g) -> grads``."""

    value: Callable[..., jax.Array]
    vjp: Callable[..., tuple[jax.Array, ...]]


def _batched(hook: Callable[..., jax.Array]) -> _Hook:
    """The hook ``hook(*args, params)`` vmapped over a leading batch axis of every arg, and its VJP, jitted.

    The output is cast to the dtype of the first argument, so a task that builds a constant in another float
    dtype still returns the inputs' dtype (and the cotangent of the VJP then has the dtype torch gives it).
    """

    def value(params: Params, *args: jax.Array) -> jax.Array:
        out = jax.vmap(lambda *a: hook(*a, params))(*args)
        return out.astype(args[0].dtype)

    def vjp(params: Params, *args_and_cotangent: jax.Array) -> tuple[jax.Array, ...]:
        *args, cotangent = args_and_cotangent
        _, pullback = jax.vjp(lambda *a: value(params, *a), *args)
        return pullback(cotangent)

    return _Hook(value=jax.jit(value), vjp=jax.jit(vjp))


@functools.cache
def _task_hooks(task: Task) -> dict[str, _Hook]:
    """The batched hooks of one task, built once per task (tasks are frozen and hashable)."""
    return {
        "dynamics": _batched(task.dynamics),
        "running_cost": _batched(task.running_cost),
        "terminal_cost": _batched(task.terminal_cost),
        "observation": _batched(task.observation),
        "observation_jacobian": _batched(lambda x, params: jax.jacfwd(task.observation)(x, params)),
        "action_to_control": _batched(lambda a, params: functional.action_to_control(task, params, a)),
        "action_step": _batched(lambda x, a, params: _action_step(task, x, a, params)),
    }


def _action_step(task: Task, x: jax.Array, action: jax.Array, params: Params) -> jax.Array:
    """[l(x, u), observation(f(x, u))] with u = action_to_control(action): one model step of an actor's loss."""
    u = functional.action_to_control(task, params, action)
    cost = task.running_cost(x, u, params)
    return jnp.concatenate([jnp.reshape(cost, (1,)), task.observation(task.dynamics(x, u, params), params)])


def _cast_floats(params: Params, dtype: Any) -> Params:
    """``params`` with every floating leaf converted to ``dtype`` (integer and boolean leaves kept)."""

    def cast(leaf):
        leaf = jnp.asarray(leaf)
        return leaf.astype(dtype) if jnp.issubdtype(leaf.dtype, jnp.floating) else leaf

    return jax.tree_util.tree_map(cast, params)


def _jax_device(t: torch.Tensor) -> jax.Device:
    """The JAX device holding the memory of torch tensor ``t`` (a ValueError if JAX has none)."""
    try:
        dl_type, dl_id = t.__dlpack_device__()
    except (ValueError, RuntimeError, BufferError):  # e.g. meta tensors have no DLPack device
        dl_type, dl_id = None, None
    platform = _PLATFORMS.get(int(dl_type)) if dl_type is not None else None
    if platform is not None:
        try:
            devices = jax.devices(platform)
        except RuntimeError:  # "Unknown backend": this jaxlib has no such platform
            devices = []
        for device in devices:
            if device.local_hardware_id == dl_id:
                return device
    raise ValueError(
        f"the tensor is on torch device {t.device}, which JAX cannot see (JAX devices: {jax.devices()}); "
        "move it to a device JAX has (e.g. with .cpu()) or install a jaxlib built for that device"
    )


def _to_jax(t: torch.Tensor) -> jax.Array:
    """A JAX view of ``t`` (no copy if contiguous and 64-byte aligned; see the module docstring)."""
    return jnp.from_dlpack(t.detach().contiguous())


def _to_torch(a: jax.Array) -> torch.Tensor:
    """A torch view of the JAX buffer ``a`` (no copy)."""
    return torch.from_dlpack(a)


class _Call(NamedTuple):
    """One hook call, bound to its params and dtype mode (what the autograd Function needs besides tensors)."""

    hook: _Hook
    params: Params
    x64: bool


class _HookFunction(torch.autograd.Function):
    """A task hook as a torch autograd Function: forward = the jitted vmapped hook, backward = its jitted VJP."""

    @staticmethod
    def forward(ctx, call: _Call, *tensors: torch.Tensor) -> torch.Tensor:
        ctx.call = call
        ctx.save_for_backward(*tensors)
        with jax.enable_x64(call.x64):
            out = call.hook.value(call.params, *(_to_jax(t) for t in tensors))
        return _to_torch(out)

    @staticmethod
    def backward(ctx, grad_out: torch.Tensor):
        call: _Call = ctx.call
        tensors = ctx.saved_tensors
        with torch.no_grad(), jax.enable_x64(call.x64):
            grads = call.hook.vjp(call.params, *(_to_jax(t) for t in tensors), _to_jax(grad_out))
        grads = [_to_torch(g) for g in grads]
        anchors = [t for t in (*tensors, grad_out) if t.requires_grad]
        if torch.is_grad_enabled() and anchors:  # backward(create_graph=True): make a second derivative fail loudly
            grads = [_FirstOrderOnly.apply(g, *anchors) for g in grads]
        return (None, *(g if need else None for g, need in zip(grads, ctx.needs_input_grad[1:])))


class _FirstOrderOnly(torch.autograd.Function):
    """The identity on a hook's gradient, whose own backward raises: the VJP is JAX's, and torch cannot see into it.

    The tensors that required grad in the first pass are extra inputs, so that the returned gradient is part of
    the graph when ``create_graph=True`` and a second backward reaches this error instead of silently treating the
    gradient as a constant (what ``torch.autograd.function.once_differentiable`` does when the incoming gradient
    itself does not require grad).
    """

    @staticmethod
    def forward(ctx, grad: torch.Tensor, *anchors: torch.Tensor) -> torch.Tensor:
        return grad.view_as(grad)

    @staticmethod
    def backward(ctx, *grad_outputs):
        raise RuntimeError(
            "cacto_envs.adapters.torch: the gradients of TorchTask hooks cannot be differentiated again "
            "(double backward is not supported)"
        )


class TorchTask:
    """A cacto Task's hooks (``dynamics``, ``running_cost``, ``terminal_cost``, ``observation``, ``action_to_control``)
    as batched, differentiable torch functions.

    Args:
      task: a registered id or a Task instance.
      params: the task's parameter pytree (default: ``task.default_params()``, built in float64 for float64 calls).
        Its floating leaves are cast to the inputs' dtype; gradients do not flow to it.
      **task_kwargs: passed to the task's factory when ``task`` is an id (e.g. ``horizon=50``).

    Attributes:
      task: the Task.
      params: the params as given (or the default params, as ``task.default_params()`` builds them).
      state_dim: n (time t included, last).
      control_dim: m.

    See the module docstring for shapes, dtypes, devices and what is copied.
    """

    def __init__(self, task: Task | str, params: Params | None = None, **task_kwargs: Any):
        if isinstance(task, Task):
            if task_kwargs:
                raise TypeError(f"unexpected keyword arguments {sorted(task_kwargs)} for an explicit task")
        else:
            task = make_task(task, **task_kwargs)
        self.task = task
        self._default_params = params is None
        self.params = task.default_params() if params is None else params
        self._hooks = _task_hooks(task)
        obs_dim = task.observation_dim  # a property that traces the hook: read once, not per call
        self._per_row = {
            "dynamics": (task.state_dim,),
            "observation": (obs_dim,),
            "observation_jacobian": (obs_dim, task.state_dim),
            "action_to_control": (task.control_dim,),
            "action_step": (1 + obs_dim,),
        }
        self._converted: dict[tuple[torch.dtype, jax.Device], Params] = {}

    @property
    def state_dim(self) -> int:
        return self.task.state_dim

    @property
    def control_dim(self) -> int:
        return self.task.control_dim

    def __repr__(self) -> str:
        return f"TorchTask({self.task.id!r})"

    # ---- the hooks -------------------------------------------------------------------------------------
    def dynamics(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """The next states, ``task.dynamics`` row by row.

        Args:
          x: states [B, n], float32 or float64.
          u: physical controls [B, m], the same dtype and device as ``x``.

        Returns:
          x_next [B, n], differentiable with respect to ``x`` and ``u``.
        """
        return self._apply("dynamics", x=(x, self.task.state_dim), u=(u, self.task.control_dim))

    def running_cost(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """The running costs l(x, u), ``task.running_cost`` row by row.

        Args:
          x: states [B, n], float32 or float64.
          u: physical controls [B, m], the same dtype and device as ``x``.

        Returns:
          l [B], differentiable with respect to ``x`` and ``u``.
        """
        return self._apply("running_cost", x=(x, self.task.state_dim), u=(u, self.task.control_dim))

    def terminal_cost(self, x: torch.Tensor) -> torch.Tensor:
        """The terminal costs l_T(x), ``task.terminal_cost`` row by row.

        Args:
          x: states [B, n], float32 or float64.

        Returns:
          l_T [B], differentiable with respect to ``x``.
        """
        return self._apply("terminal_cost", x=(x, self.task.state_dim))

    def observation(self, x: torch.Tensor) -> torch.Tensor:
        """The observations the policy and the critic see, ``task.observation`` row by row.

        Args:
          x: states [B, n], float32 or float64.

        Returns:
          obs [B, obs_dim], differentiable with respect to ``x``.
        """
        return self._apply("observation", x=(x, self.task.state_dim))

    def observation_jacobian(self, x: torch.Tensor) -> torch.Tensor:
        """d observation / d x row by row (``jax.jacfwd`` of ``task.observation``), a constant for torch autograd.

        With it, the gradient of a function of the observation with respect to the state is
        ``J^T grad_obs`` in torch alone, which torch can differentiate again (the Sobolev critic loss does).

        Args:
          x: states [B, n], float32 or float64.

        Returns:
          J [B, obs_dim, n] (no gradient flows through it).
        """
        with torch.no_grad():
            return self._apply("observation_jacobian", x=(x, self.task.state_dim))

    def action_to_control(self, action: torch.Tensor) -> torch.Tensor:
        """Gymnasium actions in [-1, 1]^m (clipped) to physical controls, ``functional.action_to_control``.

        Args:
          action: [B, m], float32 or float64.

        Returns:
          u [B, m], differentiable with respect to ``action`` (zero gradient where the action was clipped).
        """
        return self._apply("action_to_control", action=(action, self.task.control_dim))

    def action_step(self, x: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One model step from a Gymnasium action, in one JAX call: u = action_to_control(action), then
        (l(x, u), observation(f(x, u))).

        The same values and gradients as ``running_cost(x, u)`` and ``observation(dynamics(x, u))`` called one by
        one, for one DLPack round trip and one VJP instead of four (what an actor loss through the model needs).

        Args:
          x: states [B, n], float32 or float64.
          action: actions [B, m] in [-1, 1] (clipped), the same dtype and device as ``x``.

        Returns:
          (l [B], obs_next [B, obs_dim]), differentiable with respect to ``x`` and ``action``.
        """
        out = self._apply("action_step", x=(x, self.task.state_dim), action=(action, self.task.control_dim))
        return out[:, 0], out[:, 1:]

    # ---- plumbing --------------------------------------------------------------------------------------
    def _apply(self, hook: str, **named: tuple[torch.Tensor, int]) -> torch.Tensor:
        tensors, device = self._check(hook, named)
        dtype = tensors[0].dtype
        call = _Call(self._hooks[hook], self._params_for(dtype, device), _X64[dtype])
        out = _HookFunction.apply(call, *tensors)
        per_row = self._per_row.get(hook, ())
        if tuple(out.shape[1:]) != per_row:  # a task breaking the contract; say so here, not in a later broadcast
            raise ValueError(
                f"TorchTask({self.task.id!r}).{hook}: task.{hook} returns shape {tuple(out.shape[1:])} per row, "
                f"expected {per_row}"
            )
        return out

    def _check(self, hook: str, named: dict[str, tuple[torch.Tensor, int]]) -> tuple[list[torch.Tensor], jax.Device]:
        """Validate the inputs of one hook call (types, shapes, dtypes, devices, finiteness); find their JAX device."""
        where = f"TorchTask({self.task.id!r}).{hook}"
        (first_name, (first, _)), *_ = named.items()
        for name, (t, dim) in named.items():
            if not isinstance(t, torch.Tensor):
                raise TypeError(f"{where}: {name} must be a torch.Tensor, got {type(t).__name__}")
            if t.ndim != 2 or t.shape[1] != dim:
                raise ValueError(
                    f"{where}: expected {name} of shape [B, {dim}] (B = batch size), got shape {tuple(t.shape)}"
                )
            if t.dtype not in _X64:
                raise ValueError(f"{where}: {name} must be float32 or float64, got {t.dtype}")
            if t.shape[0] != first.shape[0]:
                raise ValueError(f"{where}: {name} has batch size {t.shape[0]} but {first_name} has {first.shape[0]}")
            if t.dtype != first.dtype:
                raise ValueError(f"{where}: {name} is {t.dtype} but {first_name} is {first.dtype}; use one dtype")
            if t.device != first.device:
                raise ValueError(f"{where}: {name} is on {t.device} but {first_name} is on {first.device}")
        device = _jax_device(first)
        for name, (t, _) in named.items():
            if not bool(torch.isfinite(t).all()):
                raise ValueError(f"{where}: {name} contains NaN or inf")
        return [t for t, _ in named.values()], device

    def _params_for(self, dtype: torch.dtype, device: jax.Device) -> Params:
        """The params in ``dtype`` on ``device``, converted once and cached."""
        key = (dtype, device)
        if key not in self._converted:
            with jax.enable_x64(_X64[dtype]):
                params = self.task.default_params() if self._default_params else self.params
                self._converted[key] = jax.device_put(_cast_floats(params, _JAX_DTYPES[dtype]), device)
        return self._converted[key]
