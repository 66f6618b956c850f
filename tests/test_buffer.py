"""The replay buffer and its TD(n) targets (cacto_algo/buffer.py), against hand computations on a tiny task."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_algo import buffer as replay

HORIZON, DT = 5, 0.1


@dataclasses.dataclass(frozen=True)
class Integrator1D(cacto_envs.Task):
    """x' = x + dt u, t' = t + dt; l = x^2 + u^2, l_T = 10 x^2; 5 steps. Not registered: a test-only task."""

    id: str = "TestIntegrator1D-v0"
    state_dim: int = 2
    control_dim: int = 1
    horizon: int = HORIZON
    dt: float = DT

    def default_params(self):
        return {"w_terminal": jnp.asarray(10.0)}

    def dynamics(self, x, u, params):
        return jnp.stack([x[0] + self.dt * u[0], x[1] + self.dt])

    def running_cost(self, x, u, params):
        return x[0] ** 2 + jnp.sum(u**2)

    def terminal_cost(self, x, params):
        return params["w_terminal"] * x[0] ** 2

    def sample_initial_state(self, key, params):
        return jnp.stack([jax.random.uniform(key, (), minval=-1.0, maxval=1.0), jnp.zeros(())])

    def control_bounds(self, params):
        return -jnp.ones(1), jnp.ones(1)


TASK = Integrator1D()
PARAMS = TASK.default_params()


def _trajectory(x0, us):
    """xs [T+1, 2] of the integrator from x0 under us [T] (numpy, float32 like the library)."""
    xs = [np.asarray([x0, 0.0], np.float32)]
    for u in us:
        x, t = xs[-1]
        xs.append(np.asarray([x + np.float32(DT) * np.float32(u), t + np.float32(DT)], np.float32))
    return np.stack(xs), np.asarray(us, np.float32)[:, None]


def _hand_targets(xs, us, n):
    """The TD(n) rows of one trajectory by plain loops: (cost_to_go, x_boot, done, terminal)."""
    T = us.shape[0]
    x = xs[:, 0].astype(float)
    running = [x[j] ** 2 + float(us[j, 0]) ** 2 for j in range(T)]
    terminal_cost = 10.0 * x[T] ** 2
    ctg, boot, done, term = [], [], [], []
    for k in range(T + 1):
        if k + n >= T:  # the window reaches the horizon: all remaining running costs and the terminal cost
            ctg.append(sum(running[k:T]) + terminal_cost)
            boot.append(xs[T])
            done.append(True)
        else:
            ctg.append(sum(running[k : k + n]))
            boot.append(xs[k + n])
            done.append(False)
        term.append(k == T)
    return np.asarray(ctg), np.stack(boot), np.asarray(done), np.asarray(term)


def _value_grads(xs, seed):
    return np.random.default_rng(seed).normal(size=xs.shape).astype(np.float32)


US = [0.5, -1.0, 0.25, 0.75, -0.5]


@pytest.mark.parametrize("n", [1, 2, 4, 5, 7])
def test_td_targets_match_hand_computation(n):
    xs, us = _trajectory(0.8, US)
    vg = _value_grads(xs, 0)
    rows = replay.td_targets(TASK, PARAMS, jnp.asarray(xs), jnp.asarray(us), jnp.asarray(vg), n)
    ctg, boot, done, term = _hand_targets(xs, us, n)
    np.testing.assert_allclose(np.asarray(rows.cost_to_go), ctg, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(rows.x_boot), boot)
    np.testing.assert_array_equal(np.asarray(rows.done), done)
    np.testing.assert_array_equal(np.asarray(rows.terminal), term)
    np.testing.assert_array_equal(np.asarray(rows.x), xs)
    np.testing.assert_array_equal(np.asarray(rows.value_grad), vg)
    assert rows.done.dtype == jnp.bool_ and rows.terminal.dtype == jnp.bool_


def test_td_targets_explicit_values_n2():
    """n = 2 written out for one trajectory (x: 1, 2, 3, ... chosen directly; targets do not need f)."""
    xs = np.asarray([[1.0, 0.0], [2.0, 0.1], [3.0, 0.2], [4.0, 0.3], [5.0, 0.4], [6.0, 0.5]], np.float32)
    us = np.asarray([[1.0], [0.0], [2.0], [0.0], [1.0]], np.float32)
    rows = replay.td_targets(TASK, PARAMS, jnp.asarray(xs), jnp.asarray(us), jnp.zeros_like(xs), 2)
    # l_j = x_j^2 + u_j^2: 2, 4, 13, 16, 26; l_T = 10 * 36 = 360
    np.testing.assert_allclose(np.asarray(rows.cost_to_go), [6, 17, 29, 42 + 360, 26 + 360, 360], rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(rows.done), [False, False, False, True, True, True])
    np.testing.assert_array_equal(np.asarray(rows.x_boot)[:, 0], [3, 4, 5, 6, 6, 6])
    np.testing.assert_array_equal(np.asarray(rows.terminal), [False] * 5 + [True])


# ---- the ring ----------------------------------------------------------------------------------------------


def _solutions(ids):
    """A TO batch whose problem i starts at x0 = 10 i (every row identifiable), with per-problem V_x."""
    xs, us, vg = [], [], []
    for i in ids:
        x, u = _trajectory(10.0 * i, US[i % 5 :] + US[: i % 5])
        xs.append(x)
        us.append(u)
        vg.append(_value_grads(x, 100 + i))
    return np.stack(xs), np.stack(us), np.stack(vg)


class RingModel:
    """The reference semantics: the kept rows written one at a time at ptr, ptr advancing modulo capacity."""

    def __init__(self, capacity):
        self.capacity = capacity
        self.rows = [None] * capacity
        self.ptr = 0
        self.size = 0

    def insert(self, xs, us, vg, keep, n):
        for b in range(xs.shape[0]):
            if not keep[b]:
                continue
            ctg, boot, done, term = _hand_targets(xs[b], us[b], n)
            for k in range(xs.shape[1]):
                self.rows[self.ptr] = (xs[b, k], ctg[k], boot[k], done[k], vg[b, k], term[k])
                self.ptr = (self.ptr + 1) % self.capacity
                self.size = min(self.size + 1, self.capacity)

    def check(self, buf):
        assert int(buf.ptr) == self.ptr and int(buf.size) == self.size
        assert buf.ptr.dtype == jnp.int32 and buf.size.dtype == jnp.int32
        d = buf.data
        for i, row in enumerate(self.rows):
            if row is None:  # never written: still the empty buffer's zeros
                assert float(d.cost_to_go[i]) == 0 and not bool(d.done[i]) and np.all(np.asarray(d.x[i]) == 0)
                continue
            x, ctg, boot, done, vg, term = row
            np.testing.assert_array_equal(np.asarray(d.x[i]), x, err_msg=f"row {i}")
            np.testing.assert_allclose(float(d.cost_to_go[i]), ctg, rtol=1e-5, err_msg=f"row {i}")
            np.testing.assert_array_equal(np.asarray(d.x_boot[i]), boot, err_msg=f"row {i}")
            np.testing.assert_array_equal(np.asarray(d.value_grad[i]), vg, err_msg=f"row {i}")
            assert bool(d.done[i]) == done and bool(d.terminal[i]) == term, f"row {i}"


def _add(buf, sols, keep, n):
    xs, us, vg = sols
    return replay.add_solutions(
        buf, TASK, PARAMS, jnp.asarray(xs), jnp.asarray(us), jnp.asarray(vg), jnp.asarray(keep), n=n
    )


def test_add_solutions_ring_wraps_and_drops_masked():
    capacity, n = 10, 2  # 6 rows per solution: the capacity is not a multiple of T + 1
    buf = replay.empty_buffer(capacity, TASK.state_dim)
    assert buf.capacity == capacity and int(buf.size) == 0 and int(buf.ptr) == 0
    model = RingModel(capacity)
    inserts = [
        ([1, 2], [True, False]),  # 6 rows: ptr 6
        ([3, 4], [False, True]),  # 6 rows: wraps, ptr 2, full
        ([5, 6], [False, False]),  # nothing kept: no change
        ([7, 8], [True, True]),  # 12 rows > capacity: the last 10 land, ptr 4
        ([9, 1], [True, False]),  # 6 rows: ptr 0
    ]
    for ids, keep in inserts:
        sols = _solutions(ids)
        buf = _add(buf, sols, keep, n)
        model.insert(*sols, np.asarray(keep), n)
        model.check(buf)
    # no row of a dropped problem (x0 = 20, 30, 50, 60, 10 from the last insert) is anywhere in the buffer
    starts = set(np.round(np.asarray(buf.data.x[:, 0]) / 10).astype(int).tolist())
    assert not starts & {2, 3, 5, 6}


def test_insert_larger_than_capacity_keeps_the_last_rows():
    capacity, n = 7, 2
    buf = replay.empty_buffer(capacity, TASK.state_dim)
    sols = _solutions([1, 2, 3, 4])
    keep = np.asarray([True, False, True, True])  # 18 kept rows into 7
    buf = _add(buf, sols, keep, n)
    model = RingModel(capacity)
    model.insert(*sols, keep, n)
    model.check(buf)
    assert int(buf.ptr) == 18 % 7 and int(buf.size) == 7
    # explicitly: kept row r (0..17) sits at r % 7 for r >= 11; rows 11..17 are problem 3's last row and problem 4's
    kept_xs = np.concatenate([sols[0][1], sols[0][2], sols[0][3]])
    for r in range(11, 18):
        np.testing.assert_array_equal(np.asarray(buf.data.x[r % 7]), kept_xs[r])


def test_sample_draws_only_from_the_filled_part():
    buf = replay.empty_buffer(50, TASK.state_dim)
    sols = _solutions([3])
    buf = _add(buf, sols, [True], 2)
    batch = replay.sample(buf, jax.random.PRNGKey(0), 600)
    assert batch.x.shape == (600, 2) and batch.cost_to_go.shape == (600,) and batch.done.shape == (600,)
    rows = {tuple(r) for r in np.asarray(sols[0][0]).tolist()}
    drawn = [tuple(r) for r in np.asarray(batch.x).tolist()]
    assert set(drawn) == rows  # only the 6 filled rows, each of them drawn
    # fields of a sample stay together (row i's target with row i's state)
    ctg, _, done, _ = _hand_targets(sols[0][0], sols[1][0], 2)
    index = np.rint(np.asarray(batch.x)[:, 1] / DT).astype(int)  # the step k, from the time component
    np.testing.assert_allclose(np.asarray(batch.cost_to_go), ctg[index], rtol=1e-5)
    np.testing.assert_array_equal(np.asarray(batch.done), done[index])
    counts = np.bincount(index, minlength=6)
    assert counts.min() > 600 / 6 * 0.6  # roughly uniform


def test_sample_covers_the_whole_ring_once_full():
    buf = replay.empty_buffer(10, TASK.state_dim)
    for ids in ([1, 2], [3, 4]):  # 24 rows into 10: full, wrapped
        buf = _add(buf, _solutions(ids), [True, True], 2)
    assert int(buf.size) == 10
    batch = replay.sample(buf, jax.random.PRNGKey(1), 500)
    drawn = {tuple(r) for r in np.asarray(batch.x).tolist()}
    assert drawn == {tuple(r) for r in np.asarray(buf.data.x).tolist()}
