"""CACTO-BIC's parts: the std-critic's Gaussian NLL (it recovers a known variance), the biased start-state sampler
(exactly the highest-variance feasible candidates, never an infeasible one, deterministic under a key) and the
std-critic phase of the update. The end-to-end run (checkpoint, bit-for-bit resume, evaluation) is
tests/test_train.py's tiny run, whose configuration is cacto-bic."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from cacto_algo import buffer as replay
from cacto_algo import losses, networks, phase, sampling, update
from cacto_algo.config import CactoConfig, NetworkConfig
from tests.thirdparty.pendulum import DampedPendulum


@dataclasses.dataclass(frozen=True)
class RightHalfPendulum(DampedPendulum):
    """The third-party pendulum whose admissible states are theta > 0 only (its sampler ignores that)."""

    id: str = "RightHalfPendulum-test"

    def is_feasible(self, x, params):
        return x[0] > 0.0


@dataclasses.dataclass(frozen=True)
class NowherePendulum(DampedPendulum):
    id: str = "NowherePendulum-test"

    def is_feasible(self, x, params):
        return jnp.asarray(False)


@pytest.mark.slow
def test_gaussian_nll_recovers_a_known_variance():
    """Errors e ~ N(0, sigma(x)^2) with sigma(x) = 0.2 + 0.8 x^2 on x in [-1, 1]: a SIREN std-critic trained on the
    NLL alone predicts exp(s(x)) ~ sigma(x)^2 (a 17x range) within 30% across the interval."""
    net = NetworkConfig(critic_widths=(32, 32))
    layers = networks.critic_init(jax.random.PRNGKey(0), net, 1)
    identity = networks.InputNormalizer(center=jnp.zeros(1), half_range=jnp.ones(1))
    sigma = lambda x: 0.2 + 0.8 * x**2  # noqa: E731
    tx = optax.adam(3e-3)

    def loss(layers, x, e):
        s = jax.vmap(lambda xi: networks.critic_apply(net, layers, identity, xi))(x)
        return losses.gaussian_nll(s, e)

    @jax.jit
    def train(layers, key):
        def step(carry, k):
            layers, opt = carry
            kx, ke = jax.random.split(k)
            x = jax.random.uniform(kx, (512, 1), minval=-1.0, maxval=1.0)
            e = sigma(x[:, 0]) * jax.random.normal(ke, (512,))
            grads = jax.grad(loss)(layers, x, e)
            updates, opt = tx.update(grads, opt, layers)
            return (optax.apply_updates(layers, updates), opt), None

        (layers, _), _ = jax.lax.scan(step, (layers, tx.init(layers)), jax.random.split(key, 3000))
        return layers

    layers = train(layers, jax.random.PRNGKey(1))
    grid = jnp.linspace(-0.95, 0.95, 39)[:, None]
    predicted = np.exp(np.asarray(jax.vmap(lambda xi: networks.critic_apply(net, layers, identity, xi))(grid)))
    truth = np.asarray(sigma(grid[:, 0]) ** 2)
    np.testing.assert_allclose(predicted, truth, rtol=0.3)
    # the pointwise minimizer of s + e^2 exp(-s) is s = log e^2
    s = jnp.linspace(-3.0, 3.0, 6001)
    assert float(s[jnp.argmin(jax.vmap(lambda si: losses.gaussian_nll(si, jnp.asarray(2.0)))(s))]) == pytest.approx(
        np.log(4.0), abs=1e-3
    )


def _scores_by_theta(sign: float):
    return lambda xs: sign * xs[:, 0]


def test_sampler_keeps_exactly_the_highest_variance_feasible_candidates():
    task = RightHalfPendulum()
    params = task.default_params()
    # a score that prefers the INFEASIBLE side (theta < 0): the sampler must still return feasible states only
    pick = sampling.biased_start_states(task, params, jax.random.PRNGKey(3), 25, 10, _scores_by_theta(-1.0))
    assert pick.selected.shape == (25, 3) and pick.candidates.shape[0] >= 250
    assert np.all(pick.selected[:, 0] > 0)
    feasible = pick.candidates[:, 0] > 0
    np.testing.assert_array_equal(pick.feasible, feasible)
    # brute force: the 25 feasible candidates of highest score, highest first
    ranked = sorted(np.flatnonzero(feasible), key=lambda i: pick.candidates[i, 0])[:25]
    np.testing.assert_array_equal(pick.selected, pick.candidates[ranked])
    np.testing.assert_array_equal(pick.selected_log_variance, -pick.candidates[ranked, 0])
    assert np.all(np.diff(pick.selected_log_variance) <= 0)
    assert np.all(np.isneginf(pick.log_variance[~feasible]))
    # every kept score is at least every dropped feasible score
    dropped = np.setdiff1d(np.flatnonzero(feasible), ranked)
    assert pick.selected_log_variance.min() >= pick.log_variance[dropped].max()


def test_sampler_is_deterministic_under_a_key():
    task = DampedPendulum()
    params = task.default_params()
    a = sampling.biased_start_states(task, params, jax.random.PRNGKey(7), 8, 10, _scores_by_theta(1.0))
    b = sampling.biased_start_states(task, params, jax.random.PRNGKey(7), 8, 10, _scores_by_theta(1.0))
    c = sampling.biased_start_states(task, params, jax.random.PRNGKey(8), 8, 10, _scores_by_theta(1.0))
    np.testing.assert_array_equal(a.selected, b.selected)
    np.testing.assert_array_equal(a.candidates, b.candidates)
    assert not np.array_equal(a.selected, c.selected)
    # all feasible: one round of exactly oversampling * n candidates, and the top 8 by theta
    assert a.candidates.shape[0] == 80 and a.feasible.all()
    np.testing.assert_array_equal(a.selected[:, 0], np.sort(a.candidates[:, 0])[::-1][:8])
    u1 = sampling.uniform_start_states(task, params, jax.random.PRNGKey(7), 5)
    u2 = sampling.uniform_start_states(task, params, jax.random.PRNGKey(7), 5)
    np.testing.assert_array_equal(u1, u2)


def test_sampler_errors():
    task = NowherePendulum()
    params = task.default_params()
    with pytest.raises(ValueError, match="feasible"):
        sampling.biased_start_states(task, params, jax.random.PRNGKey(0), 2, 2, _scores_by_theta(1.0))
    with pytest.raises(ValueError, match="oversampling"):
        sampling.biased_start_states(DampedPendulum(), params, jax.random.PRNGKey(0), 2, 0, _scores_by_theta(1.0))
    candidates = np.zeros((3, 3))
    with pytest.raises(FloatingPointError, match="non-finite"):
        sampling.select_highest(candidates, np.array([1.0, np.nan, 0.0]), np.ones(3, bool), 2)
    with pytest.raises(ValueError, match="feasible"):
        sampling.select_highest(candidates, np.zeros(3), np.array([True, False, False]), 2)
    with pytest.raises(ValueError, match="must be"):
        sampling.select_highest(candidates, np.zeros(2), np.ones(2, bool), 1)


@pytest.mark.slow
def test_std_critic_phase_trains_the_std_critic_only():
    """run_std_updates lowers the NLL on the buffer and leaves the critic, target critic and actor untouched."""
    task = DampedPendulum()
    params = task.default_params()
    net = NetworkConfig(critic_widths=(16, 16), actor_widths=(16, 16))
    config = CactoConfig.for_task(task.id, batch_size=64, network=net, td_n=5, std_critic_lr=3e-3)
    nets = update.init_networks(jax.random.PRNGKey(0), config, task, params)
    assert nets.std_critic is not None
    keys = jax.random.split(jax.random.PRNGKey(1), 8)
    x0s = jax.vmap(lambda k: task.sample_initial_state(k, params))(keys)
    us = 0.5 * jax.random.normal(jax.random.PRNGKey(2), (8, task.horizon, 1))
    xs = jax.vmap(lambda x0, u: jax.lax.scan(lambda x, ui: (task.dynamics(x, ui, params),) * 2, x0, u)[1])(x0s, us)
    xs = jnp.concatenate([x0s[:, None], xs], axis=1)
    buf = replay.add_solutions(
        replay.empty_buffer(4096, 3), task, params, xs, us, jnp.zeros_like(xs), jnp.ones(8, bool), n=5
    )
    batch = replay.sample(buf, jax.random.PRNGKey(9), 512)

    def nll(n):
        loss, _ = losses.std_critic_loss(
            n.std_critic, n.critic, n.target_critic, n.normalizer, batch, net=net, task=task, params=params
        )
        return float(loss)

    before = nll(nets)
    frozen = jax.tree_util.tree_map(np.array, (nets.critic, nets.target_critic, nets.actor))
    nets, metrics = update.run_std_updates(
        nets, buf, jax.random.PRNGKey(4), params, config=config, task=task, steps=200
    )
    assert set(metrics) == {"std_loss", "std_log_variance", "td_error_sq"}
    assert nll(nets) < 0.5 * before
    for a, b in zip(
        jax.tree_util.tree_leaves(frozen), jax.tree_util.tree_leaves((nets.critic, nets.target_critic, nets.actor))
    ):
        np.testing.assert_array_equal(a, np.asarray(b))
    no_std = config.replace(std_critic=False, start_sampling="uniform")
    plain = update.init_networks(jax.random.PRNGKey(0), no_std, task, params)
    assert plain.std_critic is None and plain.std_opt is None
    with pytest.raises(ValueError, match="no std-critic"):
        update.run_std_updates(plain, buf, jax.random.PRNGKey(4), params, config=no_std, task=task, steps=1)
    # the flag changes no other network's initialization
    same = jax.tree_util.tree_map(np.asarray, (plain.critic, plain.actor))
    for a, b in zip(jax.tree_util.tree_leaves(same), jax.tree_util.tree_leaves(frozen[::2])):
        np.testing.assert_array_equal(a, b)


# ---- candidates from the actor's rollouts (start_source="actor") -------------------------------------------


def _constant_controls(task, value: float):
    """An 'actor' whose rollout applies the same control at every step."""
    return lambda x0s: jnp.full((x0s.shape[0], task.horizon, task.control_dim), value, x0s.dtype)


def test_start_box_bounds_the_start_distribution_and_leaves_time_and_constants_free():
    task, params = DampedPendulum(), DampedPendulum().default_params()
    low, high = sampling.start_box(task, params, n_samples=512)
    x0s = np.asarray(sampling.uniform_start_states(task, params, jax.random.PRNGKey(1), 512))
    assert np.all((x0s >= low) & (x0s <= high))
    # theta ~ U(-pi, pi), omega ~ U(-1, 1): twice the ranges around their centres
    np.testing.assert_allclose(high[:2], [2 * np.pi, 2.0], rtol=0.02)
    np.testing.assert_allclose(low[:2], [-2 * np.pi, -2.0], rtol=0.02)
    assert low[-1] == -np.inf and high[-1] == np.inf  # time: every start state has t = 0, and it is reset anyway


def test_actor_candidates_are_the_visited_states_restarted_at_time_zero():
    """With count = R (T + 1) the candidates are exactly the states of the R rollouts (permuted), time set to 0;
    the ones outside the box are not admissible."""
    task, params = DampedPendulum(), DampedPendulum().default_params()
    controls = _constant_controls(task, 2.0)  # a constant torque that swings the pendulum over
    box = (np.array([-np.pi, -1.5, -np.inf]), np.array([np.pi, 1.5, np.inf]))
    draw = sampling.actor_visited_states(task, params, controls, box=box)
    key = jax.random.PRNGKey(4)
    xs, ok = draw(key, 3 * (task.horizon + 1))
    x0s = sampling.uniform_start_states(task, params, jax.random.split(key)[0], 3)
    from cacto_envs import functional

    expected = np.concatenate([np.asarray(functional.rollout(task, params, x0, controls(x0s)[0])) for x0 in x0s])
    expected[:, -1] = 0.0
    order = lambda a: a[np.lexsort(a[:, :2].T)]  # noqa: E731
    np.testing.assert_allclose(order(np.asarray(xs)), order(expected), rtol=1e-5, atol=1e-6)
    inside = np.all((xs >= box[0]) & (xs <= box[1]), axis=-1)
    np.testing.assert_array_equal(ok, inside)
    assert 0 < ok.sum() < len(ok)  # the swing leaves the box: some states are dropped, not all


def test_phase_start_states_from_the_actor():
    task, params = RightHalfPendulum(), RightHalfPendulum().default_params()
    config = CactoConfig().replace(start_source="actor", start_sampling="uniform", std_critic=False, to_problems=40)
    controls = _constant_controls(task, 0.5)
    x0s, pick = phase.start_states(task, params, config, 1, jax.random.PRNGKey(0), None, controls)
    assert x0s.shape == (10, 3) and pick is None
    assert np.all(np.asarray(x0s)[:, 0] > 0) and np.all(np.asarray(x0s)[:, -1] == 0)  # feasible, restarted
    biased = config.replace(start_sampling="biased", std_critic=True, oversampling=2)
    x0s, pick = phase.start_states(task, params, biased, 1, jax.random.PRNGKey(0), _scores_by_theta(1.0), controls)
    assert np.all(np.asarray(x0s)[:, 0] > 0) and pick.candidates.shape[0] >= 20
    # the highest theta among the admissible visited states
    np.testing.assert_allclose(np.sort(pick.selected[:, 0]), np.sort(pick.candidates[pick.feasible, 0])[-10:])
    # the first phase draws from the distribution; a later one needs the actor
    first, _ = phase.start_states(task, params, config, 0, jax.random.PRNGKey(0), None, None)
    assert first.shape == (40, 3)
    with pytest.raises(ValueError, match="actor_controls"):
        phase.start_states(task, params, config, 1, jax.random.PRNGKey(0), None, None)
    with pytest.raises(ValueError, match="start_source"):
        CactoConfig().replace(start_source="replay")


@pytest.mark.slow  # ~10 s each; the default run is at its 10-minute limit
def test_rest_mixture_puts_the_chosen_share_at_rest_at_the_same_points():
    """fraction 0 is the identity; otherwise each state is, with probability f, the state at rest at its point
    (zero velocities, t = 0, the car's heading redrawn), the others untouched; deterministic under a key."""
    import gymnasium as gym

    import cacto_envs  # noqa: F401

    env = gym.make("CactoDubinsCar-v0").unwrapped
    task, params = env.task, env.params
    xs = np.asarray(sampling.uniform_start_states(task, params, jax.random.PRNGKey(0), 1000))
    key = jax.random.PRNGKey(1)
    np.testing.assert_array_equal(np.asarray(sampling.rest_mixture(task, params, key, xs, 0.0)), xs)
    ys = np.asarray(sampling.rest_mixture(task, params, key, xs, 0.3))
    np.testing.assert_array_equal(ys, np.asarray(sampling.rest_mixture(task, params, key, xs, 0.3)))
    rest = np.all(ys[:, 3:] == 0.0, axis=1)
    assert 0.25 < rest.mean() < 0.35  # 300 expected of 1000 (binomial sd ~14.5)
    np.testing.assert_array_equal(ys[:, :2], xs[:, :2])  # same points
    np.testing.assert_array_equal(ys[~rest], xs[~rest])
    assert np.all(np.abs(ys[rest, 2]) <= np.pi) and not np.allclose(ys[rest, 2], xs[rest, 2])
    assert np.all(np.asarray(jax.vmap(lambda x: task.is_feasible(x, params))(ys)))
    everything = np.asarray(sampling.rest_mixture(task, params, key, xs, 1.0))
    assert np.all(everything[:, 3:] == 0.0)


def test_rest_mixture_keeps_a_state_it_cannot_place_and_refuses_tasks_without_rest_states():
    import gymnasium as gym

    import cacto_envs  # noqa: F401

    base = gym.make("CactoPointMass-v0").unwrapped.task

    @dataclasses.dataclass(frozen=True)
    class Misplacing(type(base)):
        id: str = "Misplacing-test"

        def rest_state_at(self, p, key, params):  # lands 1 m off the point: not placed there
            return super().rest_state_at(p + 1.0, key, params)

    task = Misplacing()
    params = task.default_params()
    xs = np.asarray(sampling.uniform_start_states(task, params, jax.random.PRNGKey(0), 50))
    np.testing.assert_array_equal(np.asarray(sampling.rest_mixture(task, params, jax.random.PRNGKey(1), xs, 1.0)), xs)
    pendulum = DampedPendulum()
    with pytest.raises(ValueError, match="rest_state_at"):
        sampling.rest_mixture(pendulum, pendulum.default_params(), jax.random.PRNGKey(0), np.zeros((3, 3)), 0.5)
    with pytest.raises(ValueError, match="fraction"):
        sampling.rest_mixture(task, params, jax.random.PRNGKey(0), xs, 1.5)
    for bad in (-0.1, 1.1, True):
        with pytest.raises(ValueError, match="start_rest_fraction"):
            CactoConfig().replace(start_rest_fraction=bad)


@pytest.mark.slow  # ~10 s each; the default run is at its 10-minute limit
def test_phase_start_states_at_rest_in_every_phase_and_for_the_biased_draw():
    import gymnasium as gym

    import cacto_envs  # noqa: F401

    env = gym.make("CactoPointMass-v0").unwrapped
    task, params = env.task, env.params
    config = CactoConfig.for_task(task.id, start_rest_fraction=1.0, to_problems=40, oversampling=2)
    first, _ = phase.start_states(task, params, config, 0, jax.random.PRNGKey(0), None, None)
    assert first.shape == (40, 5) and np.all(np.asarray(first)[:, 2:] == 0.0)
    scores = lambda xs: -jnp.abs(xs[:, 0])  # noqa: E731  (the candidates nearest x = 0)
    x0s, pick = phase.start_states(task, params, config, 1, jax.random.PRNGKey(0), scores, None)
    assert np.all(pick.candidates[:, 2:] == 0.0) and np.all(np.asarray(x0s)[:, 2:] == 0.0)
    # the base draw keeps its key: the points are those of the run without the mixture
    plain, _ = phase.start_states(task, params, config.replace(start_rest_fraction=0.0), 0, jax.random.PRNGKey(0), None)
    np.testing.assert_array_equal(np.asarray(first)[:, :2], np.asarray(plain)[:, :2])
