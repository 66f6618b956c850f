"""The torch adapter: values and gradients equal JAX's for every registered task, float64 gradcheck, no copies on
CPU, clear errors, one compilation per shape, and the global JAX x64 flag left alone."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import torch

import cacto_envs
from cacto_envs.adapters.torch import TorchTask, _Hook
from tests.conftest import THIRD_PARTY_ID, registry_params
from tests.thirdparty.pendulum import DampedPendulum

TASK_IDS = cacto_envs.list_tasks()
B = 3


def _points(task, params, seed: int, batch: int = B) -> tuple[np.ndarray, np.ndarray]:
    """States (t last, inside the horizon) and controls inside the bounds, float32 NumPy.

    Drawn with NumPy rather than ``task.sample_initial_state``: these tests need any point, and sampling start
    states op by op (rejection loops) would cost seconds per task.
    """
    rng = np.random.default_rng(seed)
    x = rng.normal(scale=0.7, size=(batch, task.state_dim))
    x[:, -1] = rng.uniform(0.0, task.horizon * task.dt, size=batch)
    low, high = (np.asarray(b, np.float64) for b in task.control_bounds(params))
    u = low + (high - low) * rng.uniform(0.05, 0.95, size=(batch, task.control_dim))
    return x.astype(np.float32), u.astype(np.float32)


def _jax_reference(task, params, x, u, weights):
    """JAX's own values and gradients (``jax.value_and_grad`` of the weighted sums) of the three hooks, in one
    compiled call: {hook: (value, (d/dx, d/du))}."""
    hooks = {
        "dynamics": lambda x, u: jax.vmap(task.dynamics, in_axes=(0, 0, None))(x, u, params),
        "running_cost": lambda x, u: jax.vmap(task.running_cost, in_axes=(0, 0, None))(x, u, params),
        "terminal_cost": lambda x, u: jax.vmap(task.terminal_cost, in_axes=(0, None))(x, params),
    }

    def value_and_grads(fn, w, x, u):
        (_, value), grads = jax.value_and_grad(lambda x, u: (jnp.sum(w * fn(x, u)), fn(x, u)), (0, 1), has_aux=True)(
            x, u
        )
        return value, grads

    reference = jax.jit(lambda x, u: {k: value_and_grads(fn, weights[k], x, u) for k, fn in hooks.items()})
    return jax.device_get(reference(x, u))


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_values_and_gradients_match_jax(task_id):
    tt = TorchTask(task_id)
    task, params = tt.task, tt.params
    x_np, u_np = _points(task, params, seed=0)
    rng = np.random.default_rng(0)
    weights = {
        "dynamics": rng.normal(size=(B, task.state_dim)).astype(np.float32),
        "running_cost": rng.normal(size=B).astype(np.float32),
        "terminal_cost": rng.normal(size=B).astype(np.float32),
    }
    ref = _jax_reference(task, params, x_np, u_np, weights)
    for name, w in weights.items():
        x = torch.tensor(x_np, requires_grad=True)
        u = torch.tensor(u_np, requires_grad=True)
        out = tt.terminal_cost(x) if name == "terminal_cost" else getattr(tt, name)(x, u)
        value, (gx, gu) = ref[name]
        assert out.dtype == torch.float32 and out.shape == value.shape, f"{task_id} {name}"
        scale = 1.0 + float(np.max(np.abs(value)))
        np.testing.assert_allclose(out.detach().numpy(), value, rtol=1e-5, atol=1e-5 * scale, err_msg=name)
        (out * torch.from_numpy(w)).sum().backward()
        for got, want, arg in ((x.grad, gx, "x"), (u.grad, gu, "u")):
            if name == "terminal_cost" and arg == "u":
                assert got is None
                continue
            scale = 1.0 + float(np.max(np.abs(want)))
            np.testing.assert_allclose(got.numpy(), want, rtol=1e-4, atol=1e-5 * scale, err_msg=f"{name} d/d{arg}")


@pytest.mark.parametrize("task_id", registry_params(TASK_IDS))
def test_observation_and_action_hooks_match_jax(task_id):
    """observation (value, VJP), its Jacobian and action_to_control equal JAX's own functions."""
    from cacto_envs import functional

    tt = TorchTask(task_id)
    task, params = tt.task, tt.params
    x_np, _ = _points(task, params, seed=2)
    a_np = np.random.default_rng(2).uniform(-0.95, 0.95, size=(B, task.control_dim)).astype(np.float32)
    w = np.random.default_rng(3).normal(size=(B, task.observation_dim)).astype(np.float32)

    def jax_ref(x, a):
        obs_fn = lambda x: jax.vmap(task.observation, in_axes=(0, None))(x, params)  # noqa: E731
        ctrl_fn = lambda a: jax.vmap(lambda a: functional.action_to_control(task, params, a))(a)  # noqa: E731
        return (
            obs_fn(x),
            jax.grad(lambda x: jnp.sum(w * obs_fn(x)))(x),
            jax.vmap(jax.jacfwd(task.observation), in_axes=(0, None))(x, params),
            ctrl_fn(a),
            jax.grad(lambda a: jnp.sum(ctrl_fn(a) ** 2))(a),
        )

    obs_ref, gx_ref, jac_ref, u_ref, ga_ref = jax.device_get(jax.jit(jax_ref)(x_np, a_np))
    x = torch.tensor(x_np, requires_grad=True)
    obs = tt.observation(x)
    assert obs.shape == (B, task.observation_dim) and obs.dtype == torch.float32
    np.testing.assert_allclose(obs.detach().numpy(), obs_ref, rtol=1e-5, atol=1e-5)
    (obs * torch.from_numpy(w)).sum().backward()
    np.testing.assert_allclose(x.grad.numpy(), gx_ref, rtol=1e-4, atol=1e-5)
    jac = tt.observation_jacobian(x)
    assert jac.shape == (B, task.observation_dim, task.state_dim) and not jac.requires_grad
    np.testing.assert_allclose(jac.numpy(), jac_ref, rtol=1e-5, atol=1e-6)
    # the Jacobian is the VJP's matrix: J^T w equals the gradient above
    np.testing.assert_allclose(torch.einsum("bon,bo->bn", jac, torch.from_numpy(w)).numpy(), gx_ref, atol=1e-5)
    a = torch.tensor(a_np, requires_grad=True)
    u = tt.action_to_control(a)
    np.testing.assert_allclose(u.detach().numpy(), u_ref, rtol=1e-6, atol=1e-6)
    (u**2).sum().backward()
    np.testing.assert_allclose(a.grad.numpy(), ga_ref, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match=r"\[B, " + str(task.control_dim) + r"\]"):
        tt.action_to_control(torch.zeros(B, task.control_dim + 1))
    # action_step: the running cost and the next observation in one call, as the hooks above compose them
    wl = torch.linspace(0.5, 1.5, B)
    grads = []
    for fused in (True, False):
        x, a = torch.tensor(x_np, requires_grad=True), torch.tensor(a_np, requires_grad=True)
        if fused:
            cost, obs_next = tt.action_step(x, a)
        else:
            u = tt.action_to_control(a)
            cost, obs_next = tt.running_cost(x, u), tt.observation(tt.dynamics(x, u))
        ((wl * cost).sum() + (obs_next * torch.from_numpy(w)).sum()).backward()
        grads.append((cost.detach(), obs_next.detach(), x.grad, a.grad))
    for got, want in zip(*grads):
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5 * (1.0 + float(want.abs().max())))
    with pytest.raises(ValueError, match="action"):
        tt.action_step(torch.zeros(B, task.state_dim), torch.zeros(B + 1, task.control_dim))


@pytest.mark.parametrize("task_id", ["CactoPointMass-v0", THIRD_PARTY_ID])
def test_gradcheck_float64(task_id):
    x64_before = jax.config.jax_enable_x64
    tt = TorchTask(task_id)
    x_np, u_np = _points(tt.task, tt.params, seed=1)
    x = torch.tensor(x_np, dtype=torch.float64, requires_grad=True)
    u = torch.tensor(u_np, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(tt.dynamics, (x, u))
    assert torch.autograd.gradcheck(tt.running_cost, (x, u))
    assert torch.autograd.gradcheck(tt.terminal_cost, (x,))
    assert torch.autograd.gradcheck(tt.observation, (x,))
    a = torch.tensor(np.random.default_rng(1).uniform(-0.9, 0.9, size=u_np.shape), requires_grad=True)
    assert torch.autograd.gradcheck(tt.action_to_control, (a,))
    # float64 for real: the values equal JAX's float64 values (x64 scoped here too), not float32 ones
    out = tt.dynamics(x, u)
    assert out.dtype == torch.float64
    with jax.enable_x64(True):
        p64 = tt.task.default_params()
        x64, u64 = jnp.asarray(x_np, jnp.float64), jnp.asarray(u_np, jnp.float64)
        want = jax.vmap(tt.task.dynamics, in_axes=(0, 0, None))(x64, u64, p64)
    np.testing.assert_allclose(out.detach().numpy(), want, rtol=1e-12, atol=1e-12)
    assert jax.config.jax_enable_x64 == x64_before


def _spy(fn, log: list):
    """Wrap a jitted hook function to record the buffer addresses of its array inputs and outputs."""

    def spied(params, *args):
        result = fn(params, *args)
        outs = result if isinstance(result, tuple) else (result,)
        log.append(([a.unsafe_buffer_pointer() for a in args], [o.unsafe_buffer_pointer() for o in outs]))
        return result

    return spied


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_no_copies_on_cpu(dtype):
    tt = TorchTask("CactoPointMass-v0")
    logs = {"value": [], "vjp": []}
    hook = tt._hooks["dynamics"]
    tt._hooks = {**tt._hooks, "dynamics": _Hook(_spy(hook.value, logs["value"]), _spy(hook.vjp, logs["vjp"]))}
    x_np, u_np = _points(tt.task, tt.params, seed=2)
    x = torch.tensor(x_np, dtype=dtype, requires_grad=True)
    u = torch.tensor(u_np, dtype=dtype, requires_grad=True)
    out = tt.dynamics(x, u)
    [(inputs, outputs)] = logs["value"]
    assert inputs == [x.data_ptr(), u.data_ptr()]  # JAX read the torch memory itself
    assert outputs == [out.data_ptr()]  # the torch output is the JAX result buffer
    g = torch.randn(B, tt.state_dim, dtype=dtype)  # a contiguous incoming gradient is passed as is
    out.backward(g)
    [(inputs, outputs)] = logs["vjp"]
    assert inputs == [x.data_ptr(), u.data_ptr(), g.data_ptr()]
    # AccumulateGrad keeps the returned gradient tensors themselves as .grad (no copy either)
    assert outputs == [x.grad.data_ptr(), u.grad.data_ptr()]


def test_views_non_contiguous_and_misaligned_inputs_work():
    tt = TorchTask("CactoPointMass-v0")
    n, m = tt.state_dim, tt.control_dim
    x_np, u_np = _points(tt.task, tt.params, seed=3, batch=B + 1)
    want_next = np.asarray(tt.dynamics(torch.tensor(x_np[1:]), torch.tensor(u_np[1:])))
    wide = torch.zeros(B + 1, 2 * n)
    wide[:, ::2] = torch.tensor(x_np)
    x_strided = wide[1:, ::2]  # non-contiguous
    u_offset = torch.tensor(u_np).reshape(-1)[m:].reshape(B, m)  # contiguous, starts 8 bytes into its storage
    assert not x_strided.is_contiguous() and u_offset.data_ptr() % 64 != 0
    wide.requires_grad_(True)
    out = tt.dynamics(wide[1:, ::2], u_offset)
    np.testing.assert_allclose(out.detach().numpy(), want_next, rtol=1e-6, atol=1e-6)
    out.sum().backward()  # the gradient reaches the strided base tensor through the view
    assert wide.grad[0].abs().sum() == 0 and wide.grad[1:, 1::2].abs().sum() == 0
    assert wide.grad[1:, ::2].abs().sum() > 0


def test_bad_input_is_a_clear_error():
    tt = TorchTask("CactoPointMass-v0")
    n, m = tt.state_dim, tt.control_dim
    x, u = torch.zeros(B, n), torch.zeros(B, m)
    with pytest.raises(ValueError, match=rf"expected x of shape \[B, {n}\].*got shape \({n},\)"):
        tt.dynamics(torch.zeros(n), u)
    with pytest.raises(ValueError, match=rf"expected u of shape \[B, {m}\].*got shape \({B}, {m + 1}\)"):
        tt.running_cost(x, torch.zeros(B, m + 1))
    with pytest.raises(ValueError, match="batch size 2 but x has 3"):
        tt.dynamics(x, torch.zeros(2, m))
    with pytest.raises(ValueError, match="float32 or float64, got torch.int64"):
        tt.terminal_cost(torch.zeros(B, n, dtype=torch.int64))
    with pytest.raises(ValueError, match="float32 or float64, got torch.float16"):
        tt.terminal_cost(torch.zeros(B, n, dtype=torch.float16))
    with pytest.raises(ValueError, match="use one dtype"):
        tt.dynamics(x, u.double())
    for bad in (float("nan"), float("inf")):
        u_bad = u.clone()
        u_bad[1, 0] = bad
        with pytest.raises(ValueError, match="u contains NaN or inf"):
            tt.dynamics(x, u_bad)
    with pytest.raises(TypeError, match="must be a torch.Tensor"):
        tt.terminal_cost(np.zeros((B, n), np.float32))
    with pytest.raises(ValueError, match="JAX cannot see"):
        tt.terminal_cost(torch.zeros(B, n, device="meta"))


@dataclasses.dataclass(frozen=True)
class _CostOfShapeOne(DampedPendulum):
    """A task breaking the contract: its running cost has shape [1], not a scalar (never registered)."""

    id: str = "CostOfShapeOne-v0"

    def running_cost(self, x, u, params):
        return jnp.reshape(super().running_cost(x, u, params), (1,))


def test_a_task_breaking_the_contract_is_named():
    tt = TorchTask(_CostOfShapeOne())
    with pytest.raises(ValueError, match=r"task.running_cost returns shape \(1,\) per row, expected \(\)"):
        tt.running_cost(torch.zeros(B, tt.state_dim), torch.zeros(B, tt.control_dim))


def test_double_backward_is_refused_not_silently_wrong():
    tt = TorchTask(THIRD_PARTY_ID)
    x_np, u_np = _points(tt.task, tt.params, seed=5)
    x = torch.tensor(x_np, requires_grad=True)
    (want,) = torch.autograd.grad(tt.terminal_cost(x).sum(), x)
    (gx,) = torch.autograd.grad(tt.terminal_cost(x).sum(), x, create_graph=True)
    torch.testing.assert_close(gx, want)  # first derivatives still work with create_graph=True
    with pytest.raises(RuntimeError, match="double backward is not supported"):
        (gx.sum() + x.square().sum()).backward()  # once_differentiable would drop the Hessian term silently
    v = torch.ones(B, requires_grad=True)  # a cotangent that itself requires grad (e.g. a critic's output)
    (gx,) = torch.autograd.grad(tt.terminal_cost(x), x, grad_outputs=v, create_graph=True)
    with pytest.raises(RuntimeError, match="double backward is not supported"):
        gx.sum().backward()


def test_compiles_once_per_dtype_and_batch_shape():
    tt = TorchTask(THIRD_PARTY_ID)
    hook = tt._hooks["running_cost"]
    assert TorchTask(THIRD_PARTY_ID)._hooks["running_cost"] is hook  # shared by every TorchTask of the task
    n, m = tt.state_dim, tt.control_dim
    batch = 5  # a batch size no other test uses
    before = hook.value._cache_size()
    for _ in range(3):
        tt.running_cost(torch.rand(batch, n), torch.rand(batch, m))
    assert hook.value._cache_size() == before + 1
    tt.running_cost(torch.rand(batch, n, dtype=torch.float64), torch.rand(batch, m, dtype=torch.float64))
    assert hook.value._cache_size() == before + 2
    tt.running_cost(torch.rand(batch + 1, n), torch.rand(batch + 1, m))
    assert hook.value._cache_size() == before + 3


def test_given_params_and_task_kwargs():
    base = TorchTask(THIRD_PARTY_ID)
    params = {**base.params, "g_over_l": np.float64(1.0)}  # a float64 NumPy leaf: cast to the inputs' dtype
    tt = TorchTask(base.task, params)
    x_np, u_np = _points(tt.task, tt.params, seed=4)
    x, u = torch.tensor(x_np), torch.tensor(u_np)
    want = jax.vmap(tt.task.dynamics, in_axes=(0, 0, None))(x_np, u_np, params)
    got = tt.dynamics(x, u)
    assert got.dtype == torch.float32
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-6, atol=1e-6)
    assert not np.allclose(got.numpy(), base.dynamics(x, u).numpy())
    assert TorchTask(THIRD_PARTY_ID, horizon=7).task.horizon == 7
    with pytest.raises(TypeError, match="unexpected keyword"):
        TorchTask(base.task, horizon=7)


def test_global_x64_flag_is_left_alone():
    before = jax.config.jax_enable_x64  # False in this suite; the test holds for either setting
    tt = TorchTask(THIRD_PARTY_ID)
    n, m = tt.state_dim, tt.control_dim
    x32, u32 = torch.ones(B, n), torch.ones(B, m)
    want32 = tt.dynamics(x32, u32)
    want64 = tt.dynamics(x32.double(), u32.double())
    assert jax.config.jax_enable_x64 == before
    assert jnp.zeros(()).dtype == (jnp.float64 if before else jnp.float32)
    with pytest.raises(ValueError):  # an error raised on the way leaves it alone too
        tt.terminal_cost(torch.full((B, n), float("nan"), dtype=torch.float64))
    assert jax.config.jax_enable_x64 == before
    # under the opposite setting (a user's scope), the results are the same and the setting is kept
    with jax.enable_x64(not before):
        got32 = tt.dynamics(x32, u32)
        got64 = tt.dynamics(x32.double(), u32.double())
        assert jax.config.jax_enable_x64 == (not before)
    assert got32.dtype == torch.float32 and got64.dtype == torch.float64
    torch.testing.assert_close(got32, want32, rtol=0, atol=0)
    torch.testing.assert_close(got64, want64, rtol=0, atol=0)
    assert jax.config.jax_enable_x64 == before
