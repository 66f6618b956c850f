"""The CasADi adapter computes what the task's JAX hooks compute: values and Jacobians, registry-wide.

The reference is always JAX itself in float64 (the one definition); CasADi's derivatives come from its own
symbolic differentiation of the interpreted expression, so agreement checks the interpreter independently.
"""

from __future__ import annotations

import dataclasses

import casadi
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

import cacto_envs
from cacto_envs.adapters.casadi import CasadiTask, casadi_functions, to_casadi
from cacto_envs.tasks.toy1d import Toy1D
from tests.conftest import registry_params

N_POINTS = 20
RTOL, ATOL = 1e-10, 1e-12


@pytest.fixture(scope="module", params=registry_params(cacto_envs.list_tasks()))
def case(request):
    """(task, CasADi functions, states [N, n], controls [N, m]) for one registered task."""
    task = cacto_envs.make_task(request.param)
    functions = casadi_functions(task)
    with jax.enable_x64(True):
        params = functions.params
        key = jax.random.key(0)
        key, k_start, k_noise, k_u = jax.random.split(key, 4)
        starts = jax.vmap(task.sample_initial_state, in_axes=(0, None))(jax.random.split(k_start, N_POINTS), params)
        xs = starts + 0.3 * jax.random.normal(k_noise, starts.shape, jnp.float64)
        low, high = task.control_bounds(params)
        us = jax.random.uniform(k_u, (N_POINTS, task.control_dim), jnp.float64, low, high)
    return task, functions, np.asarray(xs), np.asarray(us)


def _batched(fn: casadi.Function, *args: np.ndarray) -> np.ndarray:
    """fn evaluated at each row of the args: [N, out]."""
    return np.asarray(fn.map(args[0].shape[0])(*(a.T for a in args))).T


def test_casadi_task_fields(case):
    task, functions, _, _ = case
    assert isinstance(functions, CasadiTask)
    assert functions.task == task
    assert functions.dynamics.size_in(0) == (task.state_dim, 1)
    assert functions.dynamics.size_in(1) == (task.control_dim, 1)
    assert functions.running_cost.size_out(0) == (1, 1)
    assert functions.terminal_cost.n_in() == 1
    leaves = jax.tree_util.tree_leaves(functions.params)
    assert all(np.asarray(leaf).dtype != np.float32 for leaf in leaves)


def test_values_match_jax(case):
    task, functions, xs, us = case
    params = functions.params
    with jax.enable_x64(True):
        f_jax = np.asarray(jax.vmap(task.dynamics, in_axes=(0, 0, None))(xs, us, params))
        l_jax = np.asarray(jax.vmap(task.running_cost, in_axes=(0, 0, None))(xs, us, params))
        lt_jax = np.asarray(jax.vmap(task.terminal_cost, in_axes=(0, None))(xs, params))
    np.testing.assert_allclose(_batched(functions.dynamics, xs, us), f_jax, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(_batched(functions.running_cost, xs, us)[:, 0], l_jax, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(_batched(functions.terminal_cost, xs)[:, 0], lt_jax, rtol=RTOL, atol=ATOL)


def test_jacobians_match_jax(case):
    task, functions, xs, us = case
    params = functions.params
    x, u = casadi.SX.sym("x", task.state_dim), casadi.SX.sym("u", task.control_dim)
    f, l, lt = functions.dynamics(x, u), functions.running_cost(x, u), functions.terminal_cost(x)
    jac = casadi.Function(
        "jacobians",
        [x, u],
        [
            casadi.jacobian(f, x),
            casadi.jacobian(f, u),
            casadi.jacobian(l, x),
            casadi.jacobian(l, u),
            casadi.jacobian(lt, x),
        ],
    )
    with jax.enable_x64(True):
        want_all = jax.jit(
            jax.vmap(
                lambda x, u: (
                    *jax.jacobian(task.dynamics, argnums=(0, 1))(x, u, params),
                    *(g[None] for g in jax.grad(task.running_cost, argnums=(0, 1))(x, u, params)),
                    jax.grad(task.terminal_cost)(x, params)[None],
                )
            )
        )(xs[:5], us[:5])
    for k in range(5):
        got = [np.asarray(a) for a in jac(xs[k], us[k])]
        for g, w in zip(got, want_all):
            np.testing.assert_allclose(g, np.asarray(w[k]), rtol=1e-8, atol=1e-10)


# ---- primitives the upcoming tasks need, beyond those of the registered ones -------------------------------
def _mass_matrix(q):
    c = jnp.cos(q)
    return jnp.array([[3.0 + c[1], 1.0 + c[2], 0.1], [1.0 + c[2], 2.0, 0.3 * c[0]], [0.1, 0.3 * c[0], 1.5]])


FUNCTIONS = {
    "trig_and_special": lambda x: jnp.concatenate(
        [
            jnp.sin(x),
            jnp.cos(x),
            jnp.tan(x),
            jnp.arctan2(x, x[::-1] + 2.0),
            jnp.tanh(x),
            jnp.exp(x),
            jnp.log1p(x**2),
            jnp.expm1(x),
            jnp.sqrt(x**2 + 1.0),
            lax.rsqrt(x**2 + 1.0),
            jnp.abs(x) * jnp.sign(x),
            jnp.power(jnp.abs(x) + 1.0, x),
            jax.nn.sigmoid(x),
            jax.nn.softplus(x),
            jnp.square(x),
            jnp.arcsinh(x),
            jnp.log(x**2 + 0.5),
        ]
    ),
    "manipulator_linalg": lambda x: jnp.concatenate(
        [
            jnp.linalg.solve(_mass_matrix(x), jnp.sin(x) - x[::-1]),
            (jnp.linalg.inv(_mass_matrix(x)) @ x),
            jnp.linalg.det(_mass_matrix(x))[None],
            jnp.linalg.cholesky(_mass_matrix(x)).ravel(),
            jax.scipy.linalg.solve_triangular(jnp.linalg.cholesky(_mass_matrix(x)), x, lower=True),
            jax.scipy.linalg.solve_triangular(jnp.linalg.cholesky(_mass_matrix(x)).T, x, lower=False, trans=1),
        ]
    ),
    "indexing": lambda x: jnp.concatenate(
        [
            x[jnp.array([2, 0, 2])],
            x.at[1].set(x[0] * x[2]),
            x.at[0].add(3.0 * x[1]),
            x.at[jnp.array([0, 0])].add(x[1]),
            lax.dynamic_slice(x, (1,), (2,)),
            lax.dynamic_update_slice(x, x[:2] ** 2, (1,)),
            jnp.pad(x, (1, 2)),
            jnp.flip(x),
            jnp.roll(x, 1),
            x[::2],
            jnp.split(x, [1])[1],
            jnp.tile(x, 2),
        ]
    ),
    "select_and_reduce": lambda x: jnp.concatenate(
        [
            jnp.where(x > 0.1, x, -(x**2)),
            jnp.clip(x, -0.5, 0.5),
            jnp.maximum(x, 0.2),
            jnp.minimum(x, x[::-1]),
            jnp.stack([jnp.max(x), jnp.min(x), jnp.prod(x), jnp.sum(x), jnp.mean(x), jnp.linalg.norm(x)]),
            jnp.cumsum(x),
            jnp.cumprod(x),
            jnp.where((x > 0) & (x < 1) | ~(x > -1), 1.0, 2.0) * x,
            jnp.where(jnp.isfinite(x), x, 0.0),
            jnp.where(x > 0, 1, 0).astype(jnp.float64) * x,
            jax.nn.logsumexp(x)[None],
            jax.nn.relu(x),
            jnp.where(jnp.all(x > -5.0), x, 0.0),
        ]
    ),
    "contractions": lambda x: jnp.concatenate(
        [
            (jnp.outer(x, x) @ x),
            jnp.einsum("bij,bj->bi", jnp.stack([jnp.outer(x, x), jnp.diag(x)]), jnp.stack([x, x])).ravel(),
            jnp.dot(x, x)[None],
            (jnp.arange(3.0)[:, None] * x[None, :]).T.ravel(),
            jnp.kron(x[:2], x),
        ]
    ),
}


@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_to_casadi_primitives(name):
    fn = FUNCTIONS[name]
    rng = np.random.default_rng(1)
    f_ca = to_casadi(fn, np.zeros(3), name=name)
    x = casadi.SX.sym("x", 3)
    jac = casadi.Function("jacobians", [x], [casadi.jacobian(f_ca(x), x)])
    with jax.enable_x64(True):
        zs = jnp.asarray(rng.uniform(-0.9, 0.9, size=(5, 3)))
        values, jacobians = jax.jit(jax.vmap(lambda z: (fn(z), jax.jacobian(fn)(z))))(zs)
    for z, value, jacobian in zip(np.asarray(zs), values, jacobians):
        np.testing.assert_allclose(np.asarray(f_ca(z)).ravel(), np.asarray(value), rtol=RTOL, atol=ATOL)
        np.testing.assert_allclose(np.asarray(jac(z)), np.asarray(jacobian), rtol=1e-8, atol=1e-10)


def test_to_casadi_shapes_and_several_outputs():
    fn = lambda a, b: (a @ b, jnp.sum(a))  # noqa: E731
    a, b = np.arange(6.0).reshape(2, 3), np.arange(3.0)
    f = to_casadi(fn, a, b, name="two", input_names=["a", "b"], output_names=["ab", "s"])
    assert f.size_in(0) == (6, 1) and f.size_out(0) == (2, 1) and f.name_out() == ["ab", "s"]
    ab, s = f(a.ravel(), b)
    np.testing.assert_allclose(np.asarray(ab).ravel(), a @ b)
    assert float(s) == 15.0


# ---- unsupported primitives fail loudly ---------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class _ScanToy(Toy1D):
    """Toy1D whose running cost sums the landscape over a lax.scan (not registered)."""

    id: str = "CactoScanToy-v0"

    def running_cost(self, x, u, params):
        def body(acc, r):
            return acc * (x[0] - r), None

        prod, _ = lax.scan(body, jnp.ones_like(x[0]), params.roots)
        return params.w_x * prod + params.w_u * jnp.sum(u**2)


def test_scan_in_a_task_is_a_clear_error():
    with pytest.raises(NotImplementedError, match=r"'scan'.*CactoScanToy-v0 running_cost"):
        casadi_functions(_ScanToy())


@pytest.mark.parametrize(
    "primitive, fn",
    [
        ("while", lambda x: lax.while_loop(lambda c: c[0] < 3.0, lambda c: c * 2.0, x)),
        ("cond", lambda x: lax.cond(x[0] > 0, jnp.sin, jnp.cos, x)),
        ("argmax", lambda x: x[jnp.argmax(x)][None]),
    ],
)
def test_unsupported_primitive_names_itself(primitive, fn):
    with pytest.raises(NotImplementedError, match=rf"'{primitive}'.*my_fn"):
        to_casadi(fn, np.ones(2), name="my_fn")
