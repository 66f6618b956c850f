"""The critic and actor networks (cacto_algo/networks.py): initializations, forward passes written out in numpy,
the per-task input scale, and the policy pytree that does not recompile for new weights."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_algo import networks
from cacto_algo.config import NetworkConfig

OBS_DIM, CONTROL_DIM = 5, 2


def _normalizer(dim=OBS_DIM, seed=3):
    rng = np.random.default_rng(seed)
    return networks.InputNormalizer(
        center=jnp.asarray(rng.normal(size=dim), jnp.float32),
        half_range=jnp.asarray(rng.uniform(0.5, 3.0, size=dim), jnp.float32),
    )


# ---- initializations ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("omega0, c", [(1.0, 6.0), (2.5, 3.0)])
def test_siren_init_bounds_and_spread(omega0, c):
    net = NetworkConfig(critic_widths=(256, 256, 128), critic_activation="siren", siren_omega0=omega0, siren_c=c)
    layers = networks.critic_init(jax.random.PRNGKey(1), net, OBS_DIM)
    sizes = [OBS_DIM, 256, 256, 128, 1]
    assert [layer["w"].shape for layer in layers] == list(zip(sizes[:-1], sizes[1:]))
    assert [layer["b"].shape for layer in layers] == [(s,) for s in sizes[1:]]
    for i, layer in enumerate(layers[:-1]):
        w, b = np.asarray(layer["w"], float), np.asarray(layer["b"], float)
        fan_in = sizes[i]
        bound = math.sqrt(c / fan_in) / omega0
        assert np.all(np.abs(w) <= bound * (1 + 1e-6)), f"layer {i}: a kernel entry beyond sqrt(c/fan_in)/omega0"
        # U(-a, a) has std a / sqrt(3); a tighter or wider distribution (e.g. no 1/omega0) fails this
        np.testing.assert_allclose(w.std(), bound / math.sqrt(3.0), rtol=0.06, err_msg=f"layer {i} kernel std")
        assert np.abs(w).max() > 0.95 * bound  # the bound is reached (not some smaller spread)
        b_bound = 1.0 / math.sqrt(fan_in)
        assert np.all(np.abs(b) <= b_bound * (1 + 1e-6)) and np.abs(b).max() > 0.5 * b_bound
    w_out = np.asarray(layers[-1]["w"], float)
    assert np.all(np.abs(w_out) <= math.sqrt(1.0 / 128) * (1 + 1e-6))
    np.testing.assert_array_equal(np.asarray(layers[-1]["b"]), 0.0)


@pytest.mark.parametrize("activation", ["relu", "elu"])
def test_relu_elu_init_is_he_uniform(activation):
    net = NetworkConfig(critic_widths=(256, 256), critic_activation=activation)
    layers = networks.critic_init(jax.random.PRNGKey(2), net, OBS_DIM)
    for fan_in, layer in zip([OBS_DIM, 256], layers[:-1]):
        w = np.asarray(layer["w"], float)
        bound = math.sqrt(6.0 / fan_in)
        assert np.all(np.abs(w) <= bound * (1 + 1e-6))
        np.testing.assert_allclose(w.std(), bound / math.sqrt(3.0), rtol=0.06)
        np.testing.assert_array_equal(np.asarray(layer["b"]), 0.0)


def test_init_is_deterministic_and_key_dependent():
    net = NetworkConfig(critic_widths=(8, 8), actor_widths=(8,))
    a = networks.critic_init(jax.random.PRNGKey(0), net, OBS_DIM)
    b = networks.critic_init(jax.random.PRNGKey(0), net, OBS_DIM)
    c = networks.critic_init(jax.random.PRNGKey(1), net, OBS_DIM)
    for la, lb, lc in zip(a, b, c):
        np.testing.assert_array_equal(la["w"], lb["w"])
        assert not np.array_equal(np.asarray(la["w"]), np.asarray(lc["w"]))


# ---- forward passes, written out in numpy ------------------------------------------------------------------


def _np_critic(net, layers, normalizer, obs):
    h = (np.asarray(obs, float) - np.asarray(normalizer.center, float)) / np.asarray(normalizer.half_range, float)
    act = {
        "siren": lambda z: np.sin(net.siren_omega0 * z),
        "relu": lambda z: np.maximum(z, 0.0),
        "elu": lambda z: np.where(z > 0, z, np.expm1(np.minimum(z, 0.0))),
    }[net.critic_activation]
    for layer in layers[:-1]:
        h = act(h @ np.asarray(layer["w"], float) + np.asarray(layer["b"], float))
    return (h @ np.asarray(layers[-1]["w"], float) + np.asarray(layers[-1]["b"], float))[..., 0]


def _np_actor_preactivation(net, layers, normalizer, obs):
    h = (np.asarray(obs, float) - np.asarray(normalizer.center, float)) / np.asarray(normalizer.half_range, float)
    for layer in layers[:-1]:
        z = h @ np.asarray(layer["w"], float) + np.asarray(layer["b"], float)
        h = np.where(z >= 0, z, net.actor_leaky_slope * z)
    return h @ np.asarray(layers[-1]["w"], float) + np.asarray(layers[-1]["b"], float)


@pytest.mark.parametrize("activation", ["siren", "relu", "elu"])
def test_critic_forward_matches_numpy_and_shapes(activation):
    net = NetworkConfig(critic_widths=(7, 6), critic_activation=activation, siren_omega0=1.7)
    layers = networks.critic_init(jax.random.PRNGKey(4), net, OBS_DIM)
    # non-zero biases everywhere, so a dropped bias would show
    layers = [{"w": la["w"], "b": la["b"] + 0.1 * (i + 1)} for i, la in enumerate(layers)]
    norm = _normalizer()
    obs = np.random.default_rng(0).normal(size=(9, OBS_DIM)).astype(np.float32)
    v_one = networks.critic_apply(net, layers, norm, jnp.asarray(obs[0]))
    assert v_one.shape == ()
    v = jax.vmap(lambda o: networks.critic_apply(net, layers, norm, o))(jnp.asarray(obs))
    assert v.shape == (9,)
    np.testing.assert_allclose(np.asarray(v), _np_critic(net, layers, norm, obs), rtol=2e-5, atol=2e-5)


def test_state_value_reads_the_observation():
    task = cacto_envs.make_task("CactoPointMass-v0")
    params = task.default_params()
    net = NetworkConfig(critic_widths=(8,))
    layers = networks.critic_init(jax.random.PRNGKey(0), net, task.observation_dim)
    norm = _normalizer(task.observation_dim)
    x = jnp.asarray([3.0, -2.0, 1.0, 0.5, 2.0])
    np.testing.assert_allclose(
        networks.state_value(net, layers, norm, task, params, x),
        networks.critic_apply(net, layers, norm, task.observation(x, params)),
    )


def test_actor_is_tanh_of_its_preactivation_and_bounded():
    net = NetworkConfig(actor_widths=(11, 5), actor_leaky_slope=0.3)
    layers = networks.actor_init(jax.random.PRNGKey(5), net, OBS_DIM, CONTROL_DIM)
    layers = [{"w": la["w"], "b": la["b"] - 0.05 * (i + 1)} for i, la in enumerate(layers)]
    norm = _normalizer()
    obs = np.random.default_rng(1).normal(size=(16, OBS_DIM)).astype(np.float32) * 3
    a_one = networks.actor_apply(net, layers, norm, jnp.asarray(obs[0]))
    assert a_one.shape == (CONTROL_DIM,)
    actions = networks.actor_policy(net, layers, norm, jnp.asarray(obs))
    assert actions.shape == (16, CONTROL_DIM)
    pre = _np_actor_preactivation(net, layers, norm, obs)
    assert np.any(pre < 0) and np.any(pre > 0)
    np.testing.assert_allclose(np.asarray(actions), np.tanh(pre), rtol=1e-5, atol=1e-6)
    # scaled-up output weights saturate the tanh: still inside [-1, 1], and at the rails
    big = [*layers[:-1], {"w": layers[-1]["w"] * 1e4, "b": layers[-1]["b"]}]
    saturated = np.asarray(networks.actor_policy(net, big, norm, jnp.asarray(obs)))
    assert np.all(np.abs(saturated) <= 1.0) and np.abs(saturated).max() > 0.999
    np.testing.assert_allclose(saturated, np.tanh(_np_actor_preactivation(net, big, norm, obs)), atol=1e-5)


def test_actor_output_layer_starts_small():
    net = NetworkConfig(actor_widths=(64, 64))
    layers = networks.actor_init(jax.random.PRNGKey(6), net, OBS_DIM, CONTROL_DIM)
    assert np.all(np.abs(np.asarray(layers[-1]["w"])) <= 0.1 / math.sqrt(64) * (1 + 1e-6))
    for fan_in, layer in zip([OBS_DIM, 64], layers[:-1]):
        assert np.all(np.abs(np.asarray(layer["w"])) <= math.sqrt(6.0 / fan_in) * (1 + 1e-6))


# ---- the narrow output layer (networks.linear) against the plain matmul ------------------------------------


def _max_rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-30))


@pytest.mark.parametrize("fan_out", [1, 2, 3, 4, 5])
def test_linear_is_the_matmul_in_value_and_gradients(fan_out):
    rng = np.random.default_rng(fan_out)
    layer = {"w": jnp.asarray(rng.normal(size=(6, fan_out)), jnp.float32), "b": jnp.asarray(rng.normal(size=fan_out))}
    for h in (jnp.asarray(rng.normal(size=6), jnp.float32), jnp.asarray(rng.normal(size=(9, 6)), jnp.float32)):
        out, vjp = jax.vjp(networks.linear, h, layer)
        out_ref, vjp_ref = jax.vjp(lambda h, la: h @ la["w"] + la["b"], h, layer)
        assert out.shape == out_ref.shape == (*h.shape[:-1], fan_out)
        np.testing.assert_allclose(np.asarray(out), np.asarray(out_ref), rtol=1e-6, atol=1e-6)
        g = jnp.asarray(rng.normal(size=out.shape), jnp.float32)
        for got, want in zip(jax.tree_util.tree_leaves(vjp(g)), jax.tree_util.tree_leaves(vjp_ref(g))):
            np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-6, atol=1e-6)


@pytest.mark.slow
def test_the_losses_with_the_column_output_layer_match_the_plain_matmul(monkeypatch):
    """The Sobolev critic loss and the actor loss (the std-critic's is the critic's forward pass) and their weight
    gradients on a Dubins-car batch: the default (narrow output layers by columns, the critic's 1 and the
    actor's 2) against NARROW_OUTPUT = 0 (every layer one matmul)."""
    from cacto_algo import losses
    from cacto_algo.buffer import Batch

    task = cacto_envs.make_task("CactoDubinsCar-v0")
    params = task.default_params()
    net = NetworkConfig(critic_widths=(16, 32), actor_widths=(32,))
    rng = np.random.default_rng(7)

    def layers(sizes, scale):  # random weights of the networks' shapes (numpy: no op-by-op compiles)
        return [
            {"w": jnp.asarray(rng.uniform(-1, 1, (i, o)) * scale / np.sqrt(i), jnp.float32), "b": jnp.zeros(o) + 0.1}
            for i, o in zip(sizes[:-1], sizes[1:])
        ]

    obs_dim, m = task.observation_dim, task.control_dim
    critic, target = (layers([obs_dim, *net.critic_widths, 1], 2.0) for _ in range(2))
    actor = layers([obs_dim, *net.actor_widths, m], 1.5)
    normalizer = _normalizer(obs_dim)
    x = rng.uniform(-1.0, 1.0, size=(64, task.state_dim)) * [1.5, 1.5, 3.0, 1.0, 1.0, 5.0] + [0, 0, 0, 0, 0, 5]
    batch = Batch(
        x=jnp.asarray(x, jnp.float32),
        cost_to_go=jnp.asarray(rng.normal(size=64) * 10.0, jnp.float32),
        x_boot=jnp.asarray(np.roll(x, 1, axis=0), jnp.float32),
        done=jnp.asarray(rng.uniform(size=64) < 0.3),
        value_grad=jnp.asarray(rng.normal(size=x.shape), jnp.float32),
        terminal=jnp.asarray(np.arange(64) % 9 == 0),
    )
    kw = dict(net=net, task=task, params=params)
    pieces = {
        "critic": (
            lambda c: losses.critic_loss(c, target, normalizer, batch, sobolev=True, gradient_weight=7.0, **kw),
            critic,
        ),
        "actor": (lambda a: losses.actor_loss(a, critic, normalizer, batch, tanh_gradient="inward", **kw), actor),
    }

    # NARROW_OUTPUT is read when a function is traced, and JAX caches traces by function: a new one each time
    def evaluate():
        return {k: jax.jit(jax.value_and_grad(lambda p, f=f: f(p), has_aux=True))(p) for k, (f, p) in pieces.items()}

    def matmuls():  # in the actor loss: the actor's output layer is one matmul, or two matrix-vector products
        return str(jax.make_jaxpr(lambda a: pieces["actor"][0](a))(actor)).count("dot_general")

    columns, matmuls_columns = evaluate(), matmuls()
    monkeypatch.setattr(networks, "NARROW_OUTPUT", 0)
    plain, matmuls_plain = evaluate(), matmuls()
    assert matmuls_columns == matmuls_plain + 1  # the two formulations really were traced
    for name in pieces:
        (loss, metrics), grads = columns[name]
        (loss_ref, metrics_ref), grads_ref = plain[name]
        assert _max_rel(loss, loss_ref) < 1e-6, name
        for m in metrics_ref:
            assert _max_rel(metrics[m], metrics_ref[m]) < 1e-5, (name, m)
        for got, want in zip(jax.tree_util.tree_leaves(grads), jax.tree_util.tree_leaves(grads_ref)):
            assert _max_rel(got, want) < 1e-5, name
        assert max(float(jnp.max(jnp.abs(g))) for g in jax.tree_util.tree_leaves(grads)) > 1e-6  # not trivially 0


# ---- the input scale ---------------------------------------------------------------------------------------


def test_input_normalizer_point_mass():
    task = cacto_envs.make_task("CactoPointMass-v0")
    params = task.default_params()
    norm = networks.input_normalizer(task, params)
    # the start distribution: p ~ U[-15, 15]^2 (feasible), v ~ U[-6, 6]^2; t in [0, T dt] = [0, 10]
    np.testing.assert_allclose(np.asarray(norm.half_range), [15, 15, 6, 6, 5], rtol=0.01)
    np.testing.assert_allclose(np.asarray(norm.center), [0, 0, 0, 0, 5], atol=0.15)
    np.testing.assert_allclose(float(norm.center[4]), 5.0, rtol=1e-6)  # the time range is exact
    np.testing.assert_allclose(float(norm.half_range[4]), 5.0, rtol=1e-6)
    rng = np.random.default_rng(0)
    xs = np.concatenate(
        [rng.uniform(-15, 15, (50, 2)), rng.uniform(-6, 6, (50, 2)), rng.uniform(0, 10, (50, 1))], axis=1
    ).astype(np.float32)
    expected = np.concatenate([xs[:, :2] / 15, xs[:, 2:4] / 6, xs[:, 4:] / 5 - 1], axis=1)
    got = jax.vmap(lambda x: norm(task.observation(x, params)))(jnp.asarray(xs))
    np.testing.assert_allclose(np.asarray(got), expected, atol=0.02)
    corners = jnp.asarray([[15, 15, 6, 6, 10], [-15, -15, -6, -6, 0]], jnp.float32)
    np.testing.assert_allclose(np.asarray(jax.vmap(norm)(corners)), [[1] * 5, [-1] * 5], atol=0.02)
    np.testing.assert_allclose(np.asarray(norm(corners[1]))[4], -1.0, atol=1e-6)  # t = 0 -> -1 exactly
    np.testing.assert_allclose(np.asarray(norm(corners[0]))[4], 1.0, atol=1e-6)  # t = T dt -> 1 exactly


def test_input_normalizer_constant_component_is_only_centred():
    class AtRest(cacto_envs.make_task("CactoPointMass-v0").__class__):
        def sample_initial_state(self, key, params):
            x = super().sample_initial_state(key, params)
            return x.at[2:4].set(jnp.asarray([0.7, 0.0]))  # velocities always the same

    task = AtRest()
    params = task.default_params()
    norm = networks.input_normalizer(task, params)
    np.testing.assert_allclose(np.asarray(norm.half_range)[2:4], 1.0)
    np.testing.assert_allclose(np.asarray(norm.center)[2:4], [0.7, 0.0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(norm.half_range)[:2], 15.0, rtol=0.01)


# ---- the policy pytree -------------------------------------------------------------------------------------


def test_make_policy_does_not_recompile_for_new_weights():
    net = NetworkConfig(actor_widths=(8, 8))
    traces = []

    @jax.jit
    def act(policy, obs):
        traces.append(1)  # a Python side effect: runs once per trace
        return policy(obs)

    obs = jnp.asarray(np.random.default_rng(2).normal(size=(4, OBS_DIM)), jnp.float32)
    norm = _normalizer()
    outs = []
    for seed in range(3):
        layers = networks.actor_init(jax.random.PRNGKey(seed), net, OBS_DIM, CONTROL_DIM)
        layers = [{"w": la["w"], "b": la["b"]} for la in layers]
        # a config equal to (not the same object as) the first one: the cached function part is the same
        policy = networks.make_policy(NetworkConfig(actor_widths=(8, 8)), layers, norm)
        outs.append(np.asarray(act(policy, obs)))
        np.testing.assert_allclose(outs[-1], networks.actor_policy(net, layers, norm, obs), rtol=1e-6)
    assert len(traces) == 1, f"traced {len(traces)} times for 3 weight sets"
    assert not np.allclose(outs[0], outs[1])  # the new weights were really used
    # another architecture is another program
    other = networks.actor_init(jax.random.PRNGKey(0), NetworkConfig(actor_widths=(4,)), OBS_DIM, CONTROL_DIM)
    act(networks.make_policy(NetworkConfig(actor_widths=(4,)), other, norm), obs)
    assert len(traces) == 2
