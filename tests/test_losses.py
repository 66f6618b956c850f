"""The CACTO losses (cacto_algo/losses.py) on a tiny network and a 3-sample batch, against a forward and backward
pass written out in numpy, and their gradients against central finite differences in float64."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from jax.flatten_util import ravel_pytree

import cacto_envs
from cacto_algo import losses, networks, update
from cacto_algo.buffer import Batch
from cacto_algo.config import ACTOR_TANH_GRADIENTS, CactoConfig, NetworkConfig

DT = 0.1
U_MAX = 2.0


@dataclasses.dataclass(frozen=True)
class Cart1D(cacto_envs.Task):
    """x = (p, v, t): p' = p + dt v, v' = v + dt u, t' = t + dt; l = p^2 + 0.1 v^2 + 0.5 u^2, l_T = 10 p^2;
    u in [-2, 2]. The observation is (p, v, p^2, t), so dV/dx goes through a non-trivial observation map."""

    id: str = "TestCart1D-v0"
    state_dim: int = 3
    control_dim: int = 1
    horizon: int = 8
    dt: float = DT

    def default_params(self):
        return {"u_max": jnp.asarray(U_MAX)}

    def dynamics(self, x, u, params):
        p, v, t = x
        return jnp.stack([p + self.dt * v, v + self.dt * u[0], t + self.dt])

    def running_cost(self, x, u, params):
        return x[0] ** 2 + 0.1 * x[1] ** 2 + 0.5 * jnp.sum(u**2)

    def terminal_cost(self, x, params):
        return 10.0 * x[0] ** 2

    def sample_initial_state(self, key, params):
        return jnp.concatenate([jax.random.uniform(key, (2,), minval=-1.0, maxval=1.0), jnp.zeros(1)])

    def control_bounds(self, params):
        high = jnp.reshape(params["u_max"], (1,))
        return -high, high

    def observation(self, x, params):
        return jnp.stack([x[0], x[1], x[0] ** 2, x[2]])


TASK = Cart1D()
PARAMS = TASK.default_params()
K_S = 7.0  # the Sobolev weight: neither 1 nor 1e3, so a weight on the wrong term shows

NORMALIZER = networks.InputNormalizer(
    center=jnp.asarray([0.1, -0.2, 0.5, 0.4]), half_range=jnp.asarray([1.5, 2.0, 0.8, 0.4])
)

BATCH = Batch(
    x=jnp.asarray([[0.5, -0.3, 0.2], [-1.2, 0.8, 0.6], [0.9, 0.4, 0.8]]),
    cost_to_go=jnp.asarray([1.5, 2.0, -0.5]),
    x_boot=jnp.asarray([[0.3, 0.1, 0.4], [-0.7, 0.2, 0.8], [0.6, -0.5, 0.8]]),
    done=jnp.asarray([False, True, False]),
    # large time components: including them (not dropping t) changes the gradient term a lot
    value_grad=jnp.asarray([[0.7, -3.0, 50.0], [-20.0, 0.1, -10.0], [2.0, 2.5, 100.0]]),
    terminal=jnp.asarray([False, False, True]),
)


def _net(activation="siren"):
    return NetworkConfig(critic_widths=(3,), actor_widths=(4,), critic_activation=activation, siren_omega0=1.3)


def _layers(net, seed=0):
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(seed), 3)
    critic = networks.critic_init(k1, net, 4)
    target = networks.critic_init(k2, net, 4)  # another critic: the TD target must use this one
    actor = networks.actor_init(k3, net, 4, 1)
    # bigger actor output weights, non-zero biases: an unsaturated but clearly non-linear tanh, no dropped bias
    actor = [{"w": actor[0]["w"], "b": actor[0]["b"] + 0.1}, {"w": actor[1]["w"] * 8, "b": actor[1]["b"] + 0.2}]
    critic = [{"w": la["w"], "b": la["b"] + 0.3} for la in critic]
    return critic, target, actor


# ---- numpy forward and backward passes ---------------------------------------------------------------------


def _np(a):
    return np.asarray(a, np.float64)


def _np_obs(x):
    return np.array([x[0], x[1], x[0] ** 2, x[2]])


def _np_obs_jacobian(x):
    return np.array([[1, 0, 0], [0, 1, 0], [2 * x[0], 0, 0], [0, 0, 1]], float)  # d obs / d x


def _np_activation(net):
    w = net.siren_omega0
    return {
        "siren": (lambda z: np.sin(w * z), lambda z: w * np.cos(w * z)),
        "relu": (lambda z: np.maximum(z, 0), lambda z: (z > 0).astype(float)),
        "elu": (lambda z: np.where(z > 0, z, np.expm1(np.minimum(z, 0))), lambda z: np.where(z > 0, 1.0, np.exp(z))),
    }[net.critic_activation]


def _np_value_and_grad(net, critic, x):
    """V(x) and dV/dx for the one-hidden-layer critic, by hand."""
    act, dact = _np_activation(net)
    (w1, b1), (w2, b2) = [(_np(la["w"]), _np(la["b"])) for la in critic]
    half = _np(NORMALIZER.half_range)
    n = (_np_obs(x) - _np(NORMALIZER.center)) / half
    z = n @ w1 + b1
    v = float(act(z) @ w2[:, 0] + b2[0])
    dv_dn = w1 @ (dact(z) * w2[:, 0])
    dv_dx = _np_obs_jacobian(x).T @ (dv_dn / half)
    return v, dv_dx


def _np_logsym(z):
    return np.sign(z) * np.log1p(np.abs(z))


def _np_critic_terms(net, critic, target):
    b = jax.tree_util.tree_map(_np, BATCH)
    value_err, grad_err = [], []
    for i in range(3):
        v, dv_dx = _np_value_and_grad(net, critic, b.x[i])
        v_boot, _ = _np_value_and_grad(net, target, b.x_boot[i])
        y = b.cost_to_go[i] + (0.0 if b.done[i] else v_boot)
        value_err.append((y - v) ** 2)
        grad_err.append(np.sum((_np_logsym(b.value_grad[i, :2]) - _np_logsym(dv_dx[:2])) ** 2))  # t dropped
    return float(np.mean(value_err)), float(np.mean(grad_err))


def _np_actor_loss(net, actor, critic):
    (w1, b1), (w2, b2) = [(_np(la["w"]), _np(la["b"])) for la in actor]
    b = jax.tree_util.tree_map(_np, BATCH)
    qs, actions = [], []
    for i in range(3):
        x = b.x[i]
        n = (_np_obs(x) - _np(NORMALIZER.center)) / _np(NORMALIZER.half_range)
        z = n @ w1 + b1
        h = np.where(z >= 0, z, net.actor_leaky_slope * z)
        a = np.tanh(h @ w2 + b2)[0]
        actions.append(a)
        u = U_MAX * a  # [-1, 1] -> [-u_max, u_max]
        x_next = np.array([x[0] + DT * x[1], x[1] + DT * u, x[2] + DT])
        v_next, _ = _np_value_and_grad(net, critic, x_next)
        qs.append(x[0] ** 2 + 0.1 * x[1] ** 2 + 0.5 * u**2 + v_next)
    return float(np.mean(qs[:2])), np.asarray(qs), np.asarray(actions)  # the terminal sample 2 is excluded


# ---- the loss values ---------------------------------------------------------------------------------------


def _critic_loss(net, sobolev, weight=K_S):
    return functools.partial(
        losses.critic_loss, net=net, task=TASK, params=PARAMS, sobolev=sobolev, gradient_weight=weight
    )


def _actor_loss(net):
    return functools.partial(losses.actor_loss, net=net, task=TASK, params=PARAMS)


def test_logsym():
    z = np.asarray([-1e6, -3.0, -1e-3, 0.0, 1e-3, 3.0, 1e6], np.float32)
    np.testing.assert_allclose(np.asarray(losses.logsym(jnp.asarray(z))), _np_logsym(z.astype(float)), rtol=1e-6)


@pytest.mark.parametrize("activation", ["siren", "relu", "elu"])
def test_critic_losses_match_numpy(activation):
    net = _net(activation)
    critic, target, _ = _layers(net)
    value_err, grad_err = _np_critic_terms(net, critic, target)
    assert grad_err > 1e-2 and value_err > 1e-2  # non-trivial terms

    loss, m = _critic_loss(net, sobolev=True)(critic, target, NORMALIZER, BATCH)
    np.testing.assert_allclose(float(m["value_error"]), value_err, rtol=1e-5)
    np.testing.assert_allclose(float(m["gradient_error"]), grad_err, rtol=1e-5)
    np.testing.assert_allclose(float(loss), value_err + K_S * grad_err, rtol=1e-5)  # k_s scales the gradient term
    np.testing.assert_allclose(float(m["critic_loss"]), float(loss))

    loss_v, m_v = _critic_loss(net, sobolev=False)(critic, target, NORMALIZER, BATCH)
    np.testing.assert_allclose(float(loss_v), value_err, rtol=1e-5)
    np.testing.assert_allclose(float(m_v["gradient_error"]), grad_err, rtol=1e-5)  # logged for both losses


def test_td_target_uses_target_critic_and_done_mask():
    net = _net()
    critic, target, _ = _layers(net)
    y = losses.td_target(net, target, NORMALIZER, TASK, PARAMS, BATCH)
    b = jax.tree_util.tree_map(_np, BATCH)
    expected = [
        b.cost_to_go[i] + (0 if b.done[i] else _np_value_and_grad(net, target, b.x_boot[i])[0]) for i in (0, 1, 2)
    ]
    np.testing.assert_allclose(np.asarray(y), expected, rtol=1e-5)
    with_critic = [
        b.cost_to_go[i] + _np_value_and_grad(net, critic, b.x_boot[i])[0] * (1 - b.done[i]) for i in (0, 1, 2)
    ]
    assert not np.allclose(
        np.asarray(y), with_critic, rtol=1e-3
    )  # the two critics differ: the test can tell them apart


def test_td_target_skips_the_target_critic_only_when_every_sample_is_done(monkeypatch):
    """The run-time branch of td_target against the straightforward formulation (the target critic on every batch,
    SKIP_UNUSED_BOOTSTRAP = False): equal y, and equal Sobolev and std-critic losses and gradients, for a batch
    where some samples bootstrap and for one where all are done (Monte-Carlo targets)."""
    net = _net()
    critic, target, _ = _layers(net)
    all_done = dataclasses.replace(BATCH, done=jnp.ones(3, bool))
    critic_loss = _critic_loss(net, sobolev=True)
    std_loss = functools.partial(losses.std_critic_loss, net=net, task=TASK, params=PARAMS)

    def evaluate(batch):  # new functions each time: the flag is read when they are traced
        y = jax.jit(lambda t: losses.td_target(net, t, NORMALIZER, TASK, PARAMS, batch))(target)
        c = jax.jit(jax.value_and_grad(lambda c: critic_loss(c, target, NORMALIZER, batch), has_aux=True))(critic)
        s = jax.jit(jax.value_and_grad(lambda s: std_loss(s, critic, target, NORMALIZER, batch), has_aux=True))(critic)
        return y, c, s

    def jaxpr(batch):
        return str(jax.make_jaxpr(lambda t: losses.td_target(net, t, NORMALIZER, TASK, PARAMS, batch))(target))

    got = {"some": evaluate(BATCH), "all": evaluate(all_done)}
    assert "cond" in jaxpr(BATCH)
    monkeypatch.setattr(losses, "SKIP_UNUSED_BOOTSTRAP", False)
    want = {"some": evaluate(BATCH), "all": evaluate(all_done)}
    assert "cond" not in jaxpr(BATCH)
    for case in got:
        for a, b in zip(jax.tree_util.tree_leaves(got[case]), jax.tree_util.tree_leaves(want[case])):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(np.asarray(got["all"][0]), np.asarray(BATCH.cost_to_go))  # y = Vbar exactly
    assert not np.allclose(np.asarray(got["some"][0]), np.asarray(BATCH.cost_to_go))  # a bootstrap was added


def test_actor_loss_matches_numpy_and_skips_terminal_samples():
    net = _net()
    critic, _, actor = _layers(net)
    expected, qs, actions = _np_actor_loss(net, actor, critic)
    assert np.all(np.abs(actions) < 0.98) and np.abs(actions).max() > 0.2  # tanh neither saturated nor linear
    assert abs(qs[2] - qs[:2].mean()) > 1e-2  # including the terminal sample would change the mean
    loss, m = _actor_loss(net)(actor, critic, NORMALIZER, BATCH)
    np.testing.assert_allclose(float(loss), expected, rtol=1e-5)
    np.testing.assert_allclose(float(m["actor_loss"]), expected, rtol=1e-5)
    q = jax.vmap(lambda x: losses.q_value(actor, critic, NORMALIZER, x, net=net, task=TASK, params=PARAMS))(BATCH.x)
    np.testing.assert_allclose(np.asarray(q), qs, rtol=1e-5)


def test_the_saturation_penalty_moves_a_saturated_actor_that_q_cannot():
    """|z| > 2: the plain loss's gradient through tanh' ~ 0 vanishes, the penalty's does not and points to |z|
    smaller; |z| <= 2 everywhere: the penalty is zero and the loss is the plain one."""
    net = _net()
    critic, _, actor = _layers(net)
    plain, m = _actor_loss(net)(actor, critic, NORMALIZER, BATCH)
    with_penalty, _ = losses.actor_loss(
        actor, critic, NORMALIZER, BATCH, net=net, task=TASK, params=PARAMS, saturation_weight=1.0
    )
    assert float(m["actor_saturated"]) == 0.0 and float(with_penalty) == float(plain)
    big = [*actor[:-1], dict(actor[-1], b=actor[-1]["b"] + 30.0)]  # z ~ 30: tanh'(30) = 0 in float32
    g_plain = jax.grad(lambda a: _actor_loss(net)(a, critic, NORMALIZER, BATCH)[0])(big)
    g_pen = jax.grad(
        lambda a: losses.actor_loss(
            a, critic, NORMALIZER, BATCH, net=net, task=TASK, params=PARAMS, saturation_weight=1.0
        )[0]
    )(big)
    assert float(jnp.max(jnp.abs(g_plain[-1]["b"]))) < 1e-6
    assert float(jnp.min(g_pen[-1]["b"])) > 1.0, "descent lowers z"
    _, m_big = _actor_loss(net)(big, critic, NORMALIZER, BATCH)
    assert float(m_big["actor_saturated"]) == 1.0
    np.testing.assert_allclose(float(losses.saturation_penalty(jnp.asarray([3.0, -1.0, -4.5]))), 1.0 + 2.5**2)


def test_the_inward_tanh_passes_the_gradient_only_toward_zero():
    """tanh_inward is tanh forward; backward, dL/dz = g where descent shrinks |z| (g z > 0), g tanh'(z) elsewhere."""
    z = jnp.asarray([-24.0, -24.0, 5.0, 0.3, -0.7])
    c = jnp.asarray([-1.0, 1.0, -1.0, 1.0, -2.0])  # L = sum c tanh(z): g = c
    np.testing.assert_array_equal(np.asarray(losses.tanh_inward(z)), np.asarray(jnp.tanh(z)))
    grad = jax.grad(lambda z: jnp.sum(c * losses.tanh_inward(z)))(z)
    exact = np.asarray(c * (1.0 - jnp.tanh(z) ** 2))
    #   z=-24, g=-1: descent raises z toward 0 -> g;  z=-24, g=+1: descent pushes out -> exact (0)
    #   z=5, g=-1: out -> exact;  z=0.3, g=1: in -> g;  z=-0.7, g=-2: in -> g
    np.testing.assert_allclose(np.asarray(grad), [-1.0, exact[1], exact[2], 1.0, -2.0], rtol=1e-6)
    assert float(exact[0]) == 0.0, "float32 tanh'(24) is 0: the exact gradient cannot move this component"


def test_the_inward_tanh_gradient_moves_a_saturated_actor_by_dq_da():
    """A saturated actor (z ~ 30, u = +u_max) on the cart, whose Q wants a smaller u: the exact loss's gradient
    vanishes; the inward one's output-bias gradient is the mean dQ/da over the non-terminal samples (tanh' read
    as 1), and the loss's value is the same."""
    net = _net()
    critic, _, actor = _layers(net)
    big = [*actor[:-1], dict(actor[-1], b=actor[-1]["b"] + 30.0)]
    exact = _actor_loss(net)
    inward = functools.partial(exact, tanh_gradient="inward")
    assert float(inward(big, critic, NORMALIZER, BATCH)[0]) == float(exact(big, critic, NORMALIZER, BATCH)[0])
    g_exact = jax.grad(lambda a: exact(a, critic, NORMALIZER, BATCH)[0])(big)
    g_inward = jax.grad(lambda a: inward(a, critic, NORMALIZER, BATCH)[0])(big)
    assert float(jnp.max(jnp.abs(g_exact[-1]["b"]))) < 1e-6
    dq_da = jax.vmap(
        jax.grad(lambda x, a: losses._q_of_action(critic, NORMALIZER, x, a, net=net, task=TASK, params=PARAMS), 1)
    )(BATCH.x, jnp.ones((3, 1)))
    keep = ~np.asarray(BATCH.terminal)
    assert np.all(np.asarray(dq_da)[keep] > 0), "the case: Q wants the action down from +1 at every sample"
    np.testing.assert_allclose(np.asarray(g_inward[-1]["b"]), np.asarray(dq_da)[keep].mean(0), rtol=1e-5)
    with pytest.raises(ValueError, match="actor_tanh_gradient"):
        CactoConfig().replace(actor_tanh_gradient="linear")
    assert tuple(losses._TANHS) == ACTOR_TANH_GRADIENTS, "one tanh per config value"


def test_actor_loss_all_terminal_is_zero():
    net = _net()
    critic, _, actor = _layers(net)
    batch = dataclasses.replace(BATCH, terminal=jnp.ones(3, bool))
    loss, _ = _actor_loss(net)(actor, critic, NORMALIZER, batch)
    assert float(loss) == 0.0


# ---- gradients against central finite differences (float64) ------------------------------------------------


def _f64(tree):
    return jax.tree_util.tree_map(
        lambda a: jnp.asarray(a, jnp.float64) if jnp.issubdtype(a.dtype, jnp.floating) else a, tree
    )


def _check_fd(fn, params, n_dirs=3, eps=1e-6, seed=0, rtol=1e-6):
    """<grad fn(params), d> against (fn(params + eps d) - fn(params - eps d)) / (2 eps) for random unit d."""
    flat, unravel = ravel_pytree(params)
    scalar = jax.jit(lambda f: fn(unravel(f)))
    grad = jax.jit(jax.grad(lambda f: fn(unravel(f))))(flat)
    assert float(jnp.linalg.norm(grad)) > 1e-3  # a gradient that is not trivially zero
    rng = np.random.default_rng(seed)
    for _ in range(n_dirs):
        d = jnp.asarray(rng.normal(size=flat.shape))
        d = d / jnp.linalg.norm(d)
        fd = (float(scalar(flat + eps * d)) - float(scalar(flat - eps * d))) / (2 * eps)
        np.testing.assert_allclose(float(grad @ d), fd, rtol=rtol, atol=1e-8)


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield


def test_actor_gradient_matches_finite_differences(x64):
    net = _net()
    critic, _, actor = _f64(_layers(net))
    norm, batch = _f64(NORMALIZER), _f64(BATCH)
    _check_fd(lambda a: _actor_loss(net)(a, critic, norm, batch)[0], actor)


@pytest.mark.parametrize("activation", ["siren", "elu"])
def test_sobolev_gradient_matches_finite_differences(x64, activation):
    net = _net(activation)
    critic, target, _ = _f64(_layers(net))
    norm, batch = _f64(NORMALIZER), _f64(BATCH)
    loss = _critic_loss(net, sobolev=True)
    _check_fd(lambda c: loss(c, target, norm, batch)[0], critic)  # the whole Sobolev loss
    _check_fd(lambda c: loss(c, target, norm, batch)[1]["gradient_error"], critic, seed=1)  # its gradient term


def test_value_loss_gradient_has_no_gradient_term(x64):
    net = _net()
    critic, target, _ = _f64(_layers(net))
    norm, batch = _f64(NORMALIZER), _f64(BATCH)
    value_only = _critic_loss(net, sobolev=False)
    g_value = jax.grad(lambda c: value_only(c, target, norm, batch)[0])(critic)
    g_err = jax.grad(lambda c: _critic_loss(net, sobolev=True)(c, target, norm, batch)[1]["value_error"])(critic)
    for a, b in zip(jax.tree_util.tree_leaves(g_value), jax.tree_util.tree_leaves(g_err)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-14)
    _check_fd(lambda c: value_only(c, target, norm, batch)[0], critic)


def test_no_gradient_through_the_target(x64):
    net = _net()
    critic, target, _ = _f64(_layers(net))
    norm, batch = _f64(NORMALIZER), _f64(BATCH)
    g = jax.grad(lambda t: _critic_loss(net, sobolev=True)(critic, t, norm, batch)[0])(target)
    assert all(float(jnp.max(jnp.abs(leaf))) == 0.0 for leaf in jax.tree_util.tree_leaves(g))


def test_critic_input_gradient_matches_finite_differences(x64):
    net = _net()
    critic, target, _ = _f64(_layers(net))
    norm, batch = _f64(NORMALIZER), _f64(BATCH)
    value = jax.jit(lambda x: networks.state_value(net, critic, norm, TASK, PARAMS, x))
    eps = 1e-6
    fd_grads = []
    for x in np.asarray(batch.x):
        g = np.asarray(jax.grad(value)(jnp.asarray(x)))
        fd = [
            (float(value(jnp.asarray(x + eps * e))) - float(value(jnp.asarray(x - eps * e)))) / (2 * eps)
            for e in np.eye(3)
        ]
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(g, _np_value_and_grad(net, critic, x)[1], rtol=1e-9)  # and the hand backprop
        fd_grads.append(fd)
    # the Sobolev term is built from exactly this dV/dx (its time component dropped)
    diff = _np_logsym(np.asarray(batch.value_grad)[:, :2]) - _np_logsym(np.asarray(fd_grads)[:, :2])
    _, m = _critic_loss(net, sobolev=True)(critic, target, norm, batch)
    np.testing.assert_allclose(float(m["gradient_error"]), np.mean(np.sum(diff**2, axis=1)), rtol=1e-7)


# ---- one gradient step: critic, then actor with the updated critic, then the target --------------------------


def test_gradient_step_order():
    net = _net()
    critic, target, actor = _layers(net)
    config = CactoConfig().replace(network=net, gradient_weight=K_S, target_rate=0.25, batch_size=3)
    tx_c = optax.adamw(config.critic_lr, weight_decay=config.critic_weight_decay)
    tx_a = optax.adamw(config.actor_lr, weight_decay=config.actor_weight_decay)
    nets = update.Networks(critic, target, actor, tx_c.init(critic), tx_a.init(actor), NORMALIZER)
    new, metrics = update.gradient_step(nets, BATCH, config=config, task=TASK, params=PARAMS)

    g_c = jax.grad(lambda c: _critic_loss(net, True)(c, target, NORMALIZER, BATCH)[0])(critic)
    upd, _ = tx_c.update(g_c, tx_c.init(critic), critic)
    critic1 = optax.apply_updates(critic, upd)
    actor_loss = functools.partial(_actor_loss(net), tanh_gradient=config.actor_tanh_gradient)  # the default
    g_a = jax.grad(lambda a: actor_loss(a, critic1, NORMALIZER, BATCH)[0])(actor)
    upd, _ = tx_a.update(g_a, tx_a.init(actor), actor)
    actor1 = optax.apply_updates(actor, upd)
    target1 = jax.tree_util.tree_map(lambda t, c: t + 0.25 * (c - t), target, critic1)
    for got, want in [(new.critic, critic1), (new.actor, actor1), (new.target_critic, target1)]:
        for a, b in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-7)
    # the actor step with the OLD critic would be another step (so the check above can tell)
    g_old = jax.grad(lambda a: actor_loss(a, critic, NORMALIZER, BATCH)[0])(actor)
    assert not np.allclose(ravel_pytree(g_old)[0], ravel_pytree(g_a)[0], rtol=1e-3)
    np.testing.assert_allclose(
        float(metrics["actor_loss"]), float(_actor_loss(net)(actor, critic1, NORMALIZER, BATCH)[0]), rtol=1e-5
    )
    assert set(metrics) == {"critic_loss", "value_error", "gradient_error", "actor_loss", "actor_saturated"}
