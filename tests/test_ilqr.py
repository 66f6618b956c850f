"""Batched iLQR: exactness on a linear-quadratic problem, value gradients, batching, masking and failures.

References are independent of the solver: the discrete Riccati recursion written here in numpy (LQ), central
finite differences of re-solved optimal costs (value gradient), cacto_envs.functional's rollout/objective, and
solves of the same problems one at a time or with the solver's speed-ups switched off.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_algo.config import ILQRConfig
from cacto_algo.trajopt import ILQRSolution, ilqr, solve, solve_batch
from cacto_envs import functional
from cacto_envs.task import Task

# ---- a linear-quadratic task (time-augmented, as the Task contract requires) -----------------------------

_RNG = np.random.default_rng(7)
LQ_A = np.eye(3) + 0.1 * _RNG.normal(size=(3, 3))
LQ_B = 0.2 * _RNG.normal(size=(3, 2))
LQ_Q = np.diag([1.0, 2.0, 0.5])
LQ_R = np.array([[0.3, 0.05], [0.05, 0.2]])
LQ_QF = np.diag([5.0, 1.0, 2.0])
LQ_OFFSET = np.array([0.1, -0.2, 0.05])  # an affine term: x' = A x + B u + c


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LQParams:
    a: jax.Array
    b: jax.Array
    c: jax.Array
    q: jax.Array
    r: jax.Array
    qf: jax.Array


@dataclasses.dataclass(frozen=True)
class LinearQuadratic(Task):
    """x = (z, t), z in R^3: z' = A z + B u + c, l = z'Qz/2 + u'Ru/2, l_T = z'Q_f z/2."""

    id: str = "TestLQ-v0"
    state_dim: int = 4
    control_dim: int = 2
    horizon: int = 30
    dt: float = 0.1

    def default_params(self):
        return LQParams(*(jnp.asarray(a) for a in (LQ_A, LQ_B, LQ_OFFSET, LQ_Q, LQ_R, LQ_QF)))

    def dynamics(self, x, u, p):
        return jnp.concatenate([p.a @ x[:3] + p.b @ u + p.c, x[3:] + self.dt])

    def running_cost(self, x, u, p):
        return 0.5 * x[:3] @ p.q @ x[:3] + 0.5 * u @ p.r @ u

    def terminal_cost(self, x, p):
        return 0.5 * x[:3] @ p.qf @ x[:3]

    def sample_initial_state(self, key, p):
        return jnp.concatenate([jax.random.normal(key, (3,)), jnp.zeros((1,))])

    def control_bounds(self, p):
        return -jnp.ones(2), jnp.ones(2)


def riccati(z0: np.ndarray, horizon: int):
    """The closed-form optimum of the affine LQ problem: us, zs, the value V(z0) and dV/dz_k along it.

    V_k(z) = z'P_k z/2 + s_k'z + const;  u_k = K_k z + d_k.
    """
    p, s = LQ_QF, np.zeros(3)
    gains = []
    for _ in range(horizon):
        h = LQ_R + LQ_B.T @ p @ LQ_B
        big_k = -np.linalg.solve(h, LQ_B.T @ p @ LQ_A)
        d = -np.linalg.solve(h, LQ_B.T @ (p @ LQ_OFFSET + s))
        a_cl = LQ_A + LQ_B @ big_k
        s = a_cl.T @ (p @ (LQ_B @ d + LQ_OFFSET) + s) + big_k.T @ LQ_R @ d
        p = LQ_Q + big_k.T @ LQ_R @ big_k + a_cl.T @ p @ a_cl
        gains.append((big_k, d, p, s))
    gains = gains[::-1]  # gains[k] holds K_k, d_k and (P_k, s_k) of V_k
    zs, us = [z0], []
    for k in range(horizon):
        us.append(gains[k][0] @ zs[-1] + gains[k][1])
        zs.append(LQ_A @ zs[-1] + LQ_B @ us[-1] + LQ_OFFSET)
    zs, us = np.array(zs), np.array(us)
    cost = sum(0.5 * z @ LQ_Q @ z + 0.5 * u @ LQ_R @ u for z, u in zip(zs[:-1], us)) + 0.5 * zs[-1] @ LQ_QF @ zs[-1]
    value_grad = [g[2] @ z + g[3] for g, z in zip(gains, zs[:-1])] + [LQ_QF @ zs[-1]]
    return us, zs, cost, np.array(value_grad)


@pytest.fixture(scope="module")
def lq_solutions():
    """iLQR after exactly one iteration from zero controls, float64, sparse and dense derivatives."""
    task = LinearQuadratic()
    x0s = np.array([[1.0, -2.0, 0.5, 0.0], [-0.3, 0.7, 2.0, 0.0]])
    out = {}
    with jax.enable_x64(True):
        for sparse in (True, False):
            config = ILQRConfig(max_iter=1, compact=False, exploit_sparsity=sparse, hessian_eps=1e-6)
            out[sparse] = solve_batch(task, jnp.asarray(x0s), config=config)
    return task, x0s, out


@pytest.mark.parametrize("sparse", [True, False])
def test_one_iteration_solves_lq_exactly(lq_solutions, sparse):
    task, x0s, out = lq_solutions
    sol = out[sparse]
    assert sol.xs.dtype == jnp.float64
    for b, x0 in enumerate(x0s):
        us, zs, cost, value_grad = riccati(x0[:3], task.horizon)
        np.testing.assert_allclose(sol.us[b], us, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(sol.xs[b, :, :3], zs, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(sol.cost[b], cost, rtol=1e-12)
        np.testing.assert_allclose(sol.value_grad[b, :, :3], value_grad, rtol=1e-9, atol=1e-10)
        np.testing.assert_array_equal(sol.value_grad[b, :, 3], 0.0)  # the cost does not depend on t
    assert np.all(np.asarray(sol.iterations) == 1)


def test_lq_converges_after_the_exact_step():
    task = LinearQuadratic()
    with jax.enable_x64(True):
        sol = solve(task, jnp.asarray([1.0, -2.0, 0.5, 0.0]), config=ILQRConfig(max_iter=20, hessian_eps=1e-6))
    assert bool(sol.converged) and bool(sol.success)
    assert int(sol.iterations) <= 3  # the exact step, then a check that nothing improves
    us, _, cost, _ = riccati(np.array([1.0, -2.0, 0.5]), task.horizon)
    np.testing.assert_allclose(sol.us, us, rtol=1e-9, atol=1e-11)


# ---- the point mass (float32, the benchmark setting) -----------------------------------------------------

POINT_MASS = "CactoPointMass-v0"
HORIZON = 80  # shortened: the tests need the maths, not the full 10 s episodes
CONFIG = ILQRConfig(max_iter=150, compact=False)


def _starts(task, n, seed=0):
    keys = jax.random.split(jax.random.key(seed), n)
    return jax.vmap(task.sample_initial_state, in_axes=(0, None))(keys, task.default_params())


@pytest.fixture(scope="module")
def point_mass():
    task = cacto_envs.make_task(POINT_MASS, horizon=HORIZON)
    x0s = _starts(task, 6)
    return task, x0s, solve_batch(task, x0s, config=CONFIG)


def test_solution_fields_and_shapes(point_mass):
    task, x0s, sol = point_mass
    b, t, n, m = x0s.shape[0], task.horizon, task.state_dim, task.control_dim
    assert isinstance(sol, ILQRSolution)
    assert sol.xs.shape == (b, t + 1, n) and sol.us.shape == (b, t, m) and sol.value_grad.shape == (b, t + 1, n)
    assert sol.cost.shape == sol.iterations.shape == sol.converged.shape == sol.success.shape == (b,)
    assert sol.cost_history.shape == (b, CONFIG.max_iter + 1)
    assert sol.xs.dtype == jnp.float32
    assert np.all(np.asarray(sol.success))


def test_cost_and_states_agree_with_the_episode_semantics(point_mass):
    task, x0s, sol = point_mass
    params = task.default_params()
    for b in range(x0s.shape[0]):
        xs = functional.rollout(task, params, x0s[b], sol.us[b])
        np.testing.assert_allclose(sol.xs[b], xs, rtol=1e-5, atol=1e-4)
        np.testing.assert_allclose(sol.cost[b], functional.objective(task, params, x0s[b], sol.us[b]), rtol=1e-5)
    zero_cost = jax.vmap(lambda x0: functional.objective(task, params, x0, jnp.zeros((task.horizon, 2))))(x0s)
    np.testing.assert_allclose(sol.cost_history[:, 0], zero_cost, rtol=1e-5)  # row 0: the naive warm start


def test_cost_decreases_monotonically(point_mass):
    _, _, sol = point_mass
    history = np.asarray(sol.cost_history)
    assert np.all(np.diff(history, axis=1) <= 0.0)
    assert np.all(history[:, -1] == np.asarray(sol.cost))
    assert np.all(history[:, 0] - history[:, -1] > 1.0)  # and it did decrease


CONFIG64 = ILQRConfig(max_iter=300, compact=False, cost_rtol=1e-12, grad_tol=1e-9)


@pytest.fixture(scope="module")
def point_mass64():
    """The same problems in float64, solved tightly: equivalences hold to ~1e-8 there (float32 rounding
    differs with the batch size, so float32 solutions agree only to the convergence tolerance)."""
    task = cacto_envs.make_task(POINT_MASS, horizon=HORIZON)
    with jax.enable_x64(True):
        x0s = jnp.asarray(np.asarray(_starts(task, 4)), jnp.float64)
        return task, x0s, solve_batch(task, x0s, config=CONFIG64)


def _assert_same_solutions(a, b, rtol=1e-7):
    np.testing.assert_allclose(a.cost, b.cost, rtol=rtol)
    np.testing.assert_allclose(a.us, b.us, rtol=0, atol=rtol * 100)
    np.testing.assert_allclose(a.value_grad, b.value_grad, rtol=rtol * 100, atol=rtol * 100)
    assert np.all(np.asarray(a.converged) == np.asarray(b.converged))


def test_batched_equals_one_at_a_time(point_mass64):
    task, x0s, sol = point_mass64
    assert np.all(np.asarray(sol.converged))
    with jax.enable_x64(True):
        singles = [solve(task, x0s[b], config=CONFIG64) for b in range(x0s.shape[0])]
    looped = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *singles)
    _assert_same_solutions(looped, sol)


def test_a_small_batch_runs_the_min_bucket_program_and_the_same_solutions(point_mass64):
    """3 problems are padded to min_bucket (16) like the fixture's 4: no new compilation, the same solutions."""
    task, x0s, sol = point_mass64
    assert CONFIG64.min_bucket == 16
    with jax.enable_x64(True):
        compiled = (ilqr._init._cache_size(), ilqr._run._cache_size())
        three = solve_batch(task, x0s[:3], config=CONFIG64)
        assert (ilqr._init._cache_size(), ilqr._run._cache_size()) == compiled
    assert three.cost.shape == (3,) and three.xs.shape == (3, *sol.xs.shape[1:])
    _assert_same_solutions(three, jax.tree_util.tree_map(lambda a: a[:3], sol))


@pytest.mark.slow  # 20 s of compiles (each batch size and the sparse path); speed knobs: the default run keeps its time
def test_compaction_and_sparsity_change_speed_not_results(point_mass64):
    task, x0s, sol = point_mass64
    with jax.enable_x64(True):
        compacted = solve_batch(
            task, x0s, config=dataclasses.replace(CONFIG64, compact=True, compact_every=2, min_bucket=1)
        )
        dense = solve_batch(task, x0s, config=dataclasses.replace(CONFIG64, exploit_sparsity=False))
    _assert_same_solutions(compacted, sol)
    _assert_same_solutions(dense, sol)


def test_a_nan_start_fails_alone(point_mass):
    task, x0s, sol = point_mass
    poisoned = x0s.at[2, 1].set(jnp.nan)
    out = solve_batch(task, poisoned, config=CONFIG)
    ok = np.arange(x0s.shape[0]) != 2
    assert not bool(out.success[2]) and not bool(out.converged[2])
    np.testing.assert_array_equal(out.success[ok], sol.success[ok])
    np.testing.assert_array_equal(out.us[ok], sol.us[ok])  # bit-for-bit: nothing leaked
    np.testing.assert_array_equal(out.iterations[ok], sol.iterations[ok])


def test_the_cap_is_not_convergence(point_mass):
    task, x0s, _ = point_mass
    capped = dataclasses.replace(CONFIG, max_iter=3)  # the fixture's batch and config but the cap: no recompile
    out = solve_batch(task, x0s, config=capped)
    assert not np.any(np.asarray(out.converged)) and not np.any(np.asarray(out.success))
    assert np.all(np.asarray(out.iterations) == 3)
    lax = solve_batch(task, x0s, config=dataclasses.replace(capped, require_convergence=False))
    assert np.all(np.asarray(lax.success))
    bounded = solve_batch(task, x0s, config=dataclasses.replace(capped, require_convergence=False, cost_bound=-1e9))
    assert not np.any(np.asarray(bounded.success))


# ---- value gradient by finite differences (float64, full horizon) ----------------------------------------


def test_value_gradient_matches_finite_differences():
    """dV*/dx0 by central differences of re-solved optima (warm-started at the base optimum: same basin)."""
    task = cacto_envs.make_task(POINT_MASS)
    config = ILQRConfig(max_iter=400, cost_rtol=1e-14, grad_tol=1e-10, compact=False)
    x0 = np.array([[9.0, 4.0, -1.0, 0.5, 0.0], [5.0, -10.0, 0.0, 0.0, 0.0]])
    h = 1e-4
    with jax.enable_x64(True):
        base = solve_batch(task, jnp.asarray(x0), config=config)
        assert np.all(np.asarray(base.converged))
        n = task.state_dim
        shifts = np.concatenate([np.eye(n), -np.eye(n)]) * h  # [2n, n]
        costs = []
        for i in range(x0.shape[0]):  # 2n = 10 problems per solve: the base solve's compiled program (min_bucket)
            warm = np.repeat(np.asarray(base.us)[i : i + 1], 2 * n, axis=0)
            moved = solve_batch(task, jnp.asarray(x0[i] + shifts), us_init=jnp.asarray(warm), config=config)
            assert np.all(np.asarray(moved.converged))
            costs.append(np.asarray(moved.cost).reshape(2, n))
        costs = np.stack(costs)
        fd = (costs[:, 0] - costs[:, 1]) / (2 * h)
    np.testing.assert_allclose(np.asarray(base.value_grad)[:, 0], fd, rtol=1e-5, atol=1e-7)
    assert np.all(np.abs(fd[:, :4]) > 0.1)  # a real gradient, not a trivially zero one


# ---- every registered task ---------------------------------------------------------------------------------


# The slowest compiles (one loaded run of the default set, pytest --durations, ~4x an idle machine): Reacher
# 188 s, manipulator 148 s, planner v1 ~40 s idle. The test solves 3 starts for 8 iterations: the time is the
# compile. The manipulator's iLQR also runs in the default set in test_evaluate; the Reacher's hooks in the
# conformance suites (the iLQR code is the same for every task); the planner v0's (28 s idle) in the slow set
# with v1's and the planners' iLQR-vs-IPOPT test. Slow, so the default run fits its budget.
_SLOW_TO_COMPILE = {
    "CactoAlienGoPlanner-v0",
    "CactoAlienGoPlanner-v1",
    "CactoAlienGoPlanner-v2",
    "CactoReacher-v0",
    "CactoManipulator-v0",
    "CactoDubinsCar-v0",  # 16 s
    "CactoSingleIntegrator-v0",  # 13 s
    "CactoPointMass-v0",  # 7 s (Toy1D's and the third-party pendulum's cases run the same solver)
}


@pytest.mark.parametrize(
    "task_id",
    [pytest.param(t, marks=pytest.mark.slow) if t in _SLOW_TO_COMPILE else t for t in cacto_envs.list_tasks()],
)
def test_every_registered_task_solves(task_id):
    task = cacto_envs.make_task(task_id)
    x0s = _starts(task, 3, seed=1)
    sol = solve_batch(task, x0s, config=ILQRConfig(max_iter=8, compact=False, require_convergence=False))
    assert np.all(np.isfinite(np.asarray(sol.cost))) and np.all(np.isfinite(np.asarray(sol.value_grad)))
    assert np.all(np.asarray(sol.cost) <= np.asarray(sol.cost_history)[:, 0])


# ---- inputs and configs -----------------------------------------------------------------------------------


def test_bad_inputs_are_clear_errors():
    task = cacto_envs.make_task(POINT_MASS, horizon=HORIZON)
    with pytest.raises(ValueError, match=r"\[B, 5\]"):
        solve_batch(task, jnp.zeros((3, 4)))
    with pytest.raises(ValueError, match="us_init"):
        solve_batch(task, jnp.zeros((3, 5)), us_init=jnp.zeros((3, HORIZON, 3)))
    with pytest.raises(ValueError):
        ILQRConfig(step_sizes=())
    with pytest.raises(ValueError):
        ILQRConfig.for_task(POINT_MASS, warm_start="bogus")


def test_config_for_task_reads_the_calibrated_table():
    from cacto_algo import trajopt_defaults

    for task_id, budget in trajopt_defaults.ILQR_ITERATION_BUDGETS.items():
        assert ILQRConfig.for_task(task_id).max_iter == budget.naive
        assert ILQRConfig.for_task(task_id, warm_start="actor").max_iter == budget.actor
        assert budget.actor <= budget.naive
    assert ILQRConfig.for_task("NotATask-v0").max_iter == ILQRConfig().max_iter
    assert ILQRConfig.for_task(POINT_MASS, max_iter=7).max_iter == 7
