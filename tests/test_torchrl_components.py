"""CACTO-BIC as TorchRL components: the torch networks, the LossModules and their gradients against the JAX path on
the same weights and batch, the TO collector's TensorDicts, and a tiny end-to-end TorchRL run acting in the env."""

from __future__ import annotations

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import torch
from tensordict import TensorDict

from cacto_algo import losses as jax_losses
from cacto_algo import networks, update
from cacto_algo.buffer import Batch
from cacto_algo.config import CactoConfig, NetworkConfig
from cacto_algo.torchrl import (
    CactoActor,
    CactoCritic,
    CactoLoss,
    StdCriticLoss,
    TrajOptCollector,
    actor_module,
    critic_module,
    trainer,
)
from cacto_envs.adapters.torch import TorchTask
from tests import test_train

#: the losses are used here without a target updater on purpose (the tests set the target weights by hand)
pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

TASK_ID = "CactoPointMass-v0"
NET = NetworkConfig(critic_widths=(16, 32), actor_widths=(16, 16))
S = 64


def _jax_nets(config: CactoConfig, seed: int = 0) -> update.Networks:
    tt = TorchTask(TASK_ID)
    return update.init_networks(jax.random.PRNGKey(seed), config, tt.task, tt.params)


def _torch_nets(config: CactoConfig, nets: update.Networks):
    tt = TorchTask(TASK_ID)
    obs_dim, m = tt.task.observation_dim, tt.task.control_dim
    actor = CactoActor(config.network, obs_dim, m).load_jax(nets.actor, nets.normalizer)
    critic = CactoCritic(config.network, obs_dim).load_jax(nets.critic, nets.normalizer)
    std = CactoCritic(config.network, obs_dim).load_jax(nets.std_critic, nets.normalizer)
    return tt, actor, critic, std


def _batch(tt: TorchTask, seed: int = 0) -> tuple[Batch, TensorDict]:
    """The same random batch for both paths: states at random times, random targets, some done / terminal rows."""
    task, params = tt.task, tt.params
    keys = jax.random.split(jax.random.PRNGKey(seed), 2 * S)
    xs = jax.vmap(lambda k: task.sample_initial_state(k, params))(keys)
    rng = np.random.default_rng(seed)
    x = np.asarray(xs[:S]).copy()
    x[:, -1] = rng.uniform(0, task.horizon * task.dt, S)
    x_boot = np.asarray(xs[S:]).copy()
    x_boot[:, -1] = rng.uniform(0, task.horizon * task.dt, S)
    batch = Batch(
        x=jnp.asarray(x, jnp.float32),
        cost_to_go=jnp.asarray(rng.normal(5.0, 3.0, S), jnp.float32),
        x_boot=jnp.asarray(x_boot, jnp.float32),
        done=jnp.asarray(rng.uniform(size=S) < 0.3),
        value_grad=jnp.asarray(rng.normal(0.0, 20.0, (S, task.state_dim)), jnp.float32),
        terminal=jnp.asarray(rng.uniform(size=S) < 0.2),
    )
    xt, xb = torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(x_boot, dtype=torch.float32)
    td = TensorDict(
        {
            "state": xt,
            "observation": tt.observation(xt),
            "observation_jacobian": tt.observation_jacobian(xt),
            "cost_to_go": torch.as_tensor(np.asarray(batch.cost_to_go))[:, None],
            "bootstrap_observation": tt.observation(xb),
            "done": torch.as_tensor(np.asarray(batch.done))[:, None],
            "value_gradient": torch.as_tensor(np.asarray(batch.value_grad)),
            "terminal": torch.as_tensor(np.asarray(batch.terminal))[:, None],
        },
        batch_size=[S],
    )
    return batch, td


def _assert_grads_equal(torch_module, jax_grads, rtol=2e-3, what=""):
    for k, (lin, g) in enumerate(zip(torch_module.layers, jax_grads)):
        for got, want, name in ((lin.weight.grad.T, g["w"], "w"), (lin.bias.grad, g["b"], "b")):
            want = np.asarray(want)
            scale = float(np.max(np.abs(want))) + 1e-12
            np.testing.assert_allclose(
                got.numpy(), want, rtol=rtol, atol=rtol * scale, err_msg=f"{what} layer {k} {name}"
            )


# ---- the networks ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("activation", ["siren", "relu", "elu"])
def test_networks_equal_the_jax_networks_on_the_same_weights(activation):
    config = CactoConfig.for_task(TASK_ID, network=dataclasses.replace(NET, critic_activation=activation))
    nets = _jax_nets(config)
    tt, actor, critic, _ = _torch_nets(config, nets)
    _, td = _batch(tt)
    obs = td["observation"]
    v_jax = jax.vmap(lambda o: networks.critic_apply(config.network, nets.critic, nets.normalizer, o))(
        jnp.asarray(obs.numpy())
    )
    a_jax = networks.actor_policy(config.network, nets.actor, nets.normalizer, jnp.asarray(obs.numpy()))
    np.testing.assert_allclose(critic(obs).squeeze(-1).detach().numpy(), v_jax, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(actor(obs).detach().numpy(), a_jax, rtol=1e-5, atol=1e-6)
    # and back: the exported layers are the JAX ones
    for mine, theirs in zip(critic.jax_layers(), nets.critic):
        np.testing.assert_array_equal(np.asarray(mine["w"]), np.asarray(theirs["w"]))
    np.testing.assert_array_equal(np.asarray(actor.jax_normalizer().half_range), np.asarray(nets.normalizer.half_range))


@pytest.mark.parametrize("activation", ["siren", "relu"])
def test_the_critics_value_and_gradient_equal_autograds_to_second_order(activation):
    """CactoCritic.value_and_gradient (closed form for the SIREN) gives V and dV/dobs, and the gradients of a loss
    of both with respect to the weights, as torch.autograd.grad(create_graph=True) does."""
    config = CactoConfig.for_task(TASK_ID, network=dataclasses.replace(NET, critic_activation=activation))
    nets = _jax_nets(config)
    tt, _, critic, _ = _torch_nets(config, nets)
    _, td = _batch(tt)
    obs = td["observation"]
    v, g = critic.value_and_gradient(obs)
    o = obs.detach().requires_grad_(True)
    v_ref = critic(o)
    (g_ref,) = torch.autograd.grad(v_ref.sum(), o, create_graph=True)
    torch.testing.assert_close(v, v_ref, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(g, g_ref, rtol=1e-4, atol=1e-4)
    weights = list(critic.parameters())
    mix = torch.linspace(-1.0, 1.0, obs.shape[-1])
    mine = torch.autograd.grad((v.square() + (g * mix).sum(-1, keepdim=True).square()).mean(), weights)
    ref = torch.autograd.grad((v_ref.square() + (g_ref * mix).sum(-1, keepdim=True).square()).mean(), weights)
    for a, b in zip(mine, ref):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5 * float(b.abs().max()))
    with pytest.raises(ValueError, match="value_and_gradient"):
        critic.value_and_gradient(obs[None])


def test_initializations_follow_the_reference_bounds():
    config = CactoConfig.for_task(TASK_ID)  # the reference widths: critic 64, 64, 128, 128; actor 256, 256
    g = torch.Generator().manual_seed(0)
    critic = CactoCritic(config.network, 5, generator=g)
    actor = CactoActor(config.network, 5, 2, generator=g)
    assert [lin.out_features for lin in critic.layers] == [*config.network.critic_widths, 1]
    assert [lin.out_features for lin in actor.layers] == [*config.network.actor_widths, 2]
    c, w0 = config.network.siren_c, config.network.siren_omega0
    for k, lin in enumerate(critic.layers):
        fan_in = lin.in_features
        bound = math.sqrt(1.0 / fan_in) if k == len(critic.layers) - 1 else math.sqrt(c / fan_in) / w0
        w = lin.weight.detach().abs().max().item()
        assert 0.9 * bound < w <= bound, (k, w, bound)
    for k, lin in enumerate(actor.layers):
        fan_in = lin.in_features
        bound = 0.1 / math.sqrt(fan_in) if k == len(actor.layers) - 1 else math.sqrt(6.0 / fan_in)
        assert 0.9 * bound < lin.weight.detach().abs().max().item() <= bound
        assert lin.bias.detach().abs().max().item() == 0.0
    with pytest.raises(ValueError, match=r"\[\.\.\., 5\]"):
        critic(torch.zeros(3, 4))


# ---- the losses against the JAX losses ------------------------------------------------------------------------


@pytest.mark.parametrize("critic_loss", ["sobolev", "value"])
def test_cacto_loss_and_gradients_equal_the_jax_losses(critic_loss):
    config = CactoConfig.for_task(TASK_ID, network=NET, critic_loss=critic_loss)
    nets = _jax_nets(config)
    # a target critic that differs from the critic, so that the target path is exercised
    target = jax.tree_util.tree_map(lambda w: 0.9 * w, nets.critic)
    tt, actor, critic, _ = _torch_nets(config, nets)
    batch, td = _batch(tt)
    loss = CactoLoss(actor_module(actor), critic_module(critic), tt, critic_loss=critic_loss, gradient_weight=1000.0)
    target_critic = CactoCritic(config.network, tt.task.observation_dim).load_jax(target, nets.normalizer)
    with torch.no_grad():  # the loss's target params are a copy of the critic's: give them other weights
        loss.target_value_network_params.update_(TensorDict.from_module(critic_module(target_critic)))
    kw = dict(net=config.network, task=tt.task, params=tt.params)
    (c_jax, c_metrics), c_grads = jax.value_and_grad(jax_losses.critic_loss, has_aux=True)(
        nets.critic, target, nets.normalizer, batch, sobolev=critic_loss == "sobolev", gradient_weight=1000.0, **kw
    )
    (a_jax, _), a_grads = jax.value_and_grad(jax_losses.actor_loss, has_aux=True)(
        nets.actor, nets.critic, nets.normalizer, batch, **kw
    )
    c_torch, metrics = loss.loss_critic(td)
    np.testing.assert_allclose(float(c_torch.detach()), float(c_jax), rtol=1e-4)
    np.testing.assert_allclose(float(metrics["value_error"]), float(c_metrics["value_error"]), rtol=1e-4)
    if critic_loss == "sobolev":
        np.testing.assert_allclose(float(metrics["gradient_error"]), float(c_metrics["gradient_error"]), rtol=1e-4)
    c_torch.backward()
    _assert_grads_equal(critic, c_grads, what="critic")
    critic_weights = list(loss.value_network_params.values(True, True))  # the loss's own (functional) copies
    assert any(w.grad is not None for w in critic_weights)
    for w in critic_weights:
        w.grad = None
    a_torch, _ = loss.loss_actor(td)
    np.testing.assert_allclose(float(a_torch.detach()), float(a_jax), rtol=1e-4)
    a_torch.backward()
    _assert_grads_equal(actor, a_grads, what="actor")
    assert all(w.grad is None for w in critic_weights)  # the critic is a constant of the actor loss
    out = loss(td)
    assert set(out.keys()) == {"loss_critic", "loss_actor", "value_error", "gradient_error"}


def test_std_critic_loss_equals_the_jax_loss_and_leaves_the_critic_alone():
    config = CactoConfig.for_task(TASK_ID, network=NET)
    nets = _jax_nets(config)
    tt, actor, critic, std = _torch_nets(config, nets)
    batch, td = _batch(tt, seed=1)
    loss = CactoLoss(actor_module(actor), critic_module(critic), tt)
    std_loss = StdCriticLoss(critic_module(std, out_key="log_variance"), loss)
    (s_jax, m_jax), s_grads = jax.value_and_grad(jax_losses.std_critic_loss, has_aux=True)(
        nets.std_critic, nets.critic, nets.critic, nets.normalizer, batch, net=config.network, task=tt.task,
        params=tt.params,
    )  # fmt: skip
    out = std_loss(td)
    np.testing.assert_allclose(float(out["loss_std"].detach()), float(s_jax), rtol=1e-4)
    np.testing.assert_allclose(float(out["td_error_sq"]), float(m_jax["td_error_sq"]), rtol=1e-4)
    out["loss_std"].backward()
    _assert_grads_equal(std, s_grads, what="std-critic")
    assert all(p.grad is None for p in critic.parameters())
    # the TD errors computed once (in chunks, as the std phase does) give the same loss on their rows
    errors = std_loss.td_errors(td, chunk=7)
    assert errors.shape == (td.batch_size[0],) and not errors.requires_grad
    rows = TensorDict({"observation": td["observation"], "td_error": errors[:, None]}, batch_size=td.batch_size)
    pre = std_loss(rows)
    np.testing.assert_allclose(float(pre["loss_std"].detach()), float(s_jax), rtol=1e-4)
    np.testing.assert_allclose(float(pre["td_error_sq"]), float(m_jax["td_error_sq"]), rtol=1e-4)
    with pytest.raises(KeyError, match="bootstrap_observation"):
        std_loss.td_errors(TensorDict({"observation": td["observation"]}, batch_size=td.batch_size))


def test_set_keys_and_soft_update():
    from torchrl.objectives import SoftUpdate

    config = CactoConfig.for_task(TASK_ID, network=NET)
    nets = _jax_nets(config)
    tt, actor, critic, _ = _torch_nets(config, nets)
    _, td = _batch(tt)
    loss = CactoLoss(actor_module(actor), critic_module(critic), tt)
    before = float(loss.loss_critic(td)[0])
    td_renamed = td.rename_key_("cost_to_go", "vbar")
    loss.set_keys(cost_to_go="vbar")
    assert float(loss.loss_critic(td_renamed)[0]) == pytest.approx(before)
    with pytest.raises(KeyError, match="cost_to_go|vbar"):
        loss.loss_critic(td_renamed.exclude("vbar"))
    # SoftUpdate moves the target's weights by tau towards the critic's (the input-scale buffers are constants)
    updater = SoftUpdate(loss, tau=0.25)
    weights = [k for k, v in loss.value_network_params.items(True, True) if isinstance(v, torch.nn.Parameter)]
    assert len(weights) == 2 * len(critic.layers)
    with torch.no_grad():
        for k in weights:
            loss.value_network_params[k].add_(1.0)
    old = {k: loss.target_value_network_params[k].clone() for k in weights}
    updater.step()
    for k in weights:
        want = 0.75 * old[k] + 0.25 * loss.value_network_params[k]
        torch.testing.assert_close(loss.target_value_network_params[k], want)
    with pytest.raises(ValueError, match="critic_loss"):
        CactoLoss(actor_module(actor), critic_module(critic), tt, critic_loss="huber")


# ---- the collector and the training loop ----------------------------------------------------------------------

#: the JAX path's tiny CACTO-BIC run (N = 16 then N' = 4 biased, 2 x 20 updates, 16-wide networks)
TINY = test_train.CONFIG


@pytest.mark.slow
def test_collector_yields_the_targets_with_keys_shapes_and_dtypes():
    tt = TorchTask(TASK_ID)
    task = tt.task
    generator = torch.Generator().manual_seed(0)  # not the global RNG: the test's outcome must not hang on test order
    actor = CactoActor(NET, task.observation_dim, task.control_dim, generator=generator)
    std = CactoCritic(NET, task.observation_dim, generator=generator)
    collector = TrajOptCollector(
        tt, actor_module(actor), TINY, std_critic=critic_module(std, out_key="log_variance"), total_phases=2
    )
    items = list(collector)
    assert len(items) == 2 and len(collector) == 2
    n, obs, rows = task.state_dim, task.observation_dim, task.horizon + 1
    for data, batch in zip(items, (16, 4)):
        kept = data.batch_size[0] // rows
        assert data.batch_size[0] == kept * rows and 1 <= kept <= batch
        want = {
            "state": ((n,), torch.float32),
            "observation": ((obs,), torch.float32),
            "observation_jacobian": ((obs, n), torch.float32),
            "cost_to_go": ((1,), torch.float32),
            "bootstrap_state": ((n,), torch.float32),
            "bootstrap_observation": ((obs,), torch.float32),
            "done": ((1,), torch.bool),
            "value_gradient": ((n,), torch.float32),
            "terminal": ((1,), torch.bool),
        }
        assert set(data.keys()) == set(want)
        for k, (shape, dtype) in want.items():
            assert tuple(data[k].shape[1:]) == shape and data[k].dtype == dtype, k
        assert int(data["terminal"].sum()) == kept  # one horizon-end row per kept solution
        assert bool(torch.isfinite(data["value_gradient"]).all())
        torch.testing.assert_close(data["observation"], tt.observation(data["state"]))
    assert collector.last_phase["to_batch"] == 4 and collector.last_phase["to_start_sampling"] == "biased"
    assert collector.last_phase["to_warm_start"] == "actor"
    # the same key state draws the same start states
    again = TrajOptCollector(tt, actor_module(actor), TINY, std_critic=critic_module(std, out_key="log_variance"))
    torch.testing.assert_close(again.next()["state"], items[0]["state"])
    with pytest.raises(ValueError, match="std_critic"):
        TrajOptCollector(tt, actor_module(actor), TINY)


@pytest.mark.slow
def test_a_tiny_torchrl_run_trains_resumes_and_acts_in_the_env(tmp_path):
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    run_dir = tmp_path / "run"
    first = trainer.train(TASK_ID, TINY.replace(total_updates=20), seed=0, run_dir=run_dir, progress=False)
    assert [m["iteration"] for m in first.metrics] == [0]
    resumed = trainer.train(TASK_ID, TINY, seed=0, run_dir=run_dir, resume=True, progress=False)
    rows = resumed.metrics
    assert [m["updates"] for m in rows] == [20, 40] and [m["to_batch"] for m in rows] == [16, 4]
    assert rows[1]["to_start_sampling"] == "biased" and rows[1]["to_max_iter"] < rows[0]["to_max_iter"]
    for m in rows:
        assert np.isfinite(m["critic_loss"]) and np.isfinite(m["actor_loss"]) and np.isfinite(m["std_loss"])
        assert 0.0 <= m["eval"]["policy"]["best_basin_rate"] <= 1.0
    lines = [json.loads(s) for s in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [m["iteration"] for m in lines] == [0, 1]
    with pytest.raises(FileExistsError):
        trainer.train(TASK_ID, TINY, seed=0, run_dir=run_dir, progress=False)
    # the resumed run is the uninterrupted one (its checkpoint restores every state_dict bit for bit)
    straight = trainer.train(TASK_ID, TINY, seed=0, run_dir=tmp_path / "straight", progress=False)
    assert test_train._drop_wall_clock(test_train._json_rows(straight.metrics)) == test_train._drop_wall_clock(
        test_train._json_rows(rows)
    )
    # the trained actor is a TorchRL policy acting in the env (TorchRL's Gym wrapper, its specs checked)
    env = GymEnv(TASK_ID)
    check_env_specs(env, seed=0)
    with torch.no_grad():
        rollout = env.rollout(10, policy=actor_module(resumed.components.actor))
    assert rollout["action"].shape == (10, env.action_spec.shape[-1])
    assert bool((rollout["action"].abs() <= 1.0).all())
    # and its JAX export is the policy the evaluation scored
    obs = jnp.asarray(rollout["observation"].numpy())
    np.testing.assert_allclose(np.asarray(resumed.policy()(obs)), rollout["action"].numpy(), rtol=1e-5, atol=1e-6)


def _saturated(seed):
    """Both paths' networks with a saturated actor (output kernel x300: most |z| > 2), a batch, the loss kwargs."""
    config = CactoConfig.for_task(TASK_ID, network=NET)
    nets = _jax_nets(config)
    last = dict(nets.actor[-1], w=nets.actor[-1]["w"] * 300.0)
    nets = dataclasses.replace(nets, actor=[*nets.actor[:-1], last])
    tt, actor, critic, _ = _torch_nets(config, nets)
    batch, td = _batch(tt, seed=seed)
    return config, nets, tt, actor, critic, batch, td, dict(net=config.network, task=tt.task, params=tt.params)


def test_the_inward_tanh_gradient_equals_the_jax_one():
    """A saturated actor: the torch actor loss with tanh_gradient="inward" has the JAX path's value and gradients,
    and they are not the exact loss's (which vanish where the actor is saturated)."""
    config, nets, tt, actor, critic, batch, td, kw = _saturated(seed=3)
    (a_jax, _), a_grads = jax.value_and_grad(jax_losses.actor_loss, has_aux=True)(
        nets.actor, nets.critic, nets.normalizer, batch, tanh_gradient="inward", **kw
    )
    exact_grads = jax.grad(lambda a: jax_losses.actor_loss(a, nets.critic, nets.normalizer, batch, **kw)[0])(nets.actor)
    assert float(jnp.max(jnp.abs(a_grads[-1]["b"] - exact_grads[-1]["b"]))) > 1e-3, "inward differs from exact"
    loss = CactoLoss(actor_module(actor), critic_module(critic), tt, tanh_gradient="inward")
    a_torch, _ = loss.loss_actor(td)
    np.testing.assert_allclose(float(a_torch.detach()), float(a_jax), rtol=1e-4)
    a_torch.backward()
    _assert_grads_equal(actor, a_grads, what="actor")
    with pytest.raises(ValueError, match="tanh_gradient"):
        CactoLoss(actor_module(actor), critic_module(critic), tt, tanh_gradient="linear")
    with pytest.raises(ValueError, match="preactivation"):
        CactoLoss(actor_module(torch.nn.Tanh()), critic_module(critic), tt, tanh_gradient="inward")


def test_the_actor_saturation_penalty_equals_the_jax_one():
    """A saturated actor (output kernel scaled up: most |z| > 2): the torch loss with the saturation penalty and its
    gradients equal the JAX path's, and the penalty is there (the loss differs from the plain mean Q)."""
    config, nets, tt, actor, critic, batch, td, kw = _saturated(seed=2)
    (a_jax, m_jax), a_grads = jax.value_and_grad(jax_losses.actor_loss, has_aux=True)(
        nets.actor, nets.critic, nets.normalizer, batch, saturation_weight=0.5, **kw
    )
    assert float(m_jax["actor_saturated"]) > 0.5
    assert float(a_jax) > float(m_jax["actor_loss"]) + 1.0, "the penalty is part of the loss"
    loss = CactoLoss(actor_module(actor), critic_module(critic), tt, saturation_weight=0.5)
    a_torch, _ = loss.loss_actor(td)
    np.testing.assert_allclose(float(a_torch.detach()), float(a_jax), rtol=1e-4)
    a_torch.backward()
    _assert_grads_equal(actor, a_grads, what="actor")
    with pytest.raises(ValueError, match="saturation_weight"):
        CactoLoss(actor_module(actor), critic_module(critic), tt, saturation_weight=-1.0)
    with pytest.raises(ValueError, match="preactivation"):
        CactoLoss(actor_module(torch.nn.Tanh()), critic_module(critic), tt, saturation_weight=1.0)
