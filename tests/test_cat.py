"""CaT, Constraints as Terminations (cacto_algo/cat): the running maxima, delta, the shaped reward, the CaT-GAE in JAX
and torch (against Brax's compute_gae, TorchRL's GAE and hand-computed values), the TorchRL Transform on a real
cacto env (check_env_specs, a collector, ClipPPOLoss), the Brax wrapper and loss, and (slow) Brax CaT-PPO training.

The synthetic constraints come from test-only wrappers around CactoToy1D-v0 (the cheapest env to compile): a soft
one |a| - 0.5 and a hard one |a| - 0.95 on the single action, and a survival bonus of 1 on the reward (CaT assumes a
non-negative task reward; cacto rewards are negative costs, which the shaping would clip to 0)."""

from __future__ import annotations

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import torch
from brax import envs as brax_envs
from brax.training import types as brax_types
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks
from tensordict import TensorDict
from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule
from torchrl.collectors import Collector
from torchrl.data import Unbounded
from torchrl.envs import Compose, GymWrapper, Transform, TransformedEnv
from torchrl.envs.utils import check_env_specs
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from cacto_algo.cat import core
from cacto_algo.cat.brax_ppo import CaTBraxWrapper, CaTPPOConfig, cat_ppo_loss, train
from cacto_algo.cat.core import CaTSpec
from cacto_algo.cat.torchrl import CaTGAE, CaTTransform, update_maxima, use_cat_gae
from cacto_envs.adapters.brax import CactoBraxEnv

TOY = "CactoToy1D-v0"
THRESHOLDS = (0.5, 0.95)  # soft |a| - 0.5, hard |a| - 0.95
SPEC = CaTSpec.create({"action_soft": "soft", "action_hard": "hard"})
BONUS = 1.0


# ---- the spec --------------------------------------------------------------------------------------------------


def test_spec_defaults_and_validation():
    spec = CaTSpec.create({"torque": "soft", "trunk_contact": "hard"}, max_p={"torque": 0.1})
    assert spec.names == ("torque", "trunk_contact") and spec.kinds == ("soft", "hard")
    assert spec.max_p == (0.1, 1.0) and spec.decay == 0.95 and spec.size == 2
    assert CaTSpec.create({"a": "soft"}).max_p == (0.25,)
    with pytest.raises(ValueError, match="unknown constraint kinds"):
        CaTSpec.create({"a": "medium"})
    with pytest.raises(ValueError, match="max_p must be in"):
        CaTSpec.create({"a": "soft"}, max_p={"a": 1.5})
    with pytest.raises(ValueError, match="max_p given for unknown"):
        CaTSpec.create({"a": "soft"}, max_p={"b": 0.5})
    with pytest.raises(ValueError, match="decay"):
        CaTSpec.create({"a": "soft"}, decay=1.0)
    with pytest.raises(ValueError, match="floor"):
        CaTSpec.create({"a": "soft"}, floor=0.0)
    with pytest.raises(ValueError, match="duplicate"):
        CaTSpec(("a", "a"), ("soft", "soft"), (0.25, 0.25))
    with pytest.raises(ValueError, match="at least one"):
        CaTSpec.create({})
    with pytest.raises(ValueError, match=r"missing constraints \['trunk_contact'\], unknown constraints \['x'\]"):
        spec.stack({"torque": jnp.zeros(3), "x": jnp.zeros(3)})
    stacked = spec.stack({"trunk_contact": jnp.ones(3), "torque": jnp.zeros(3)})
    np.testing.assert_array_equal(stacked, np.tile([0.0, 1.0], (3, 1)))


# ---- running maxima, probabilities, delta ----------------------------------------------------------------------


def test_running_max_on_a_hand_made_sequence():
    """Two envs, a soft constraint s (max_p 0.25) and a hard one h (max_p 1), decay 0.95, floor 1e-6.

    step  s          batch max m   c_max[s]                                p_s                  h          delta
    1     [0, 2]     2             2 (first update: = m)                   [0, .25]             [0, 0]     [0, .25]
    2     [1, -1]    1             .95*2 + .05*1 = 1.95                    [.25/1.95, 0]        [0, 0]     = p_s
    3     [0, 0]     1e-6 (floor)  .95*1.95 + .05*1e-6 = 1.85250005        [0, 0]               [0, 0]     [0, 0]
    4     [4, 1]     4             .95*1.85250005 + .05*4 = 1.9598750475   [.25, .25/1.9599]    [.001, 0]  [1, .1276]
    """
    spec = CaTSpec.create({"s": "soft", "h": "hard"})
    state = core.init(spec)
    np.testing.assert_allclose(state.c_max, [1e-6, 1e-6])  # c_max is never 0: the floor before any violation
    s_seq = [[0.0, 2.0], [1.0, -1.0], [0.0, 0.0], [4.0, 1.0]]
    h_seq = [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.001, 0.0]]
    c_max_s = [2.0, 0.95 * 2 + 0.05 * 1, 0.95 * 1.95 + 0.05 * 1e-6, 0.95 * (0.95 * 1.95 + 0.05 * 1e-6) + 0.05 * 4]
    deltas = [[0.0, 0.25], [0.25 / 1.95, 0.0], [0.0, 0.0], [1.0, 0.25 / c_max_s[3]]]
    for s, h, c, d in zip(s_seq, h_seq, c_max_s, deltas, strict=True):
        state, delta = core.update(state, jnp.stack([jnp.array(s), jnp.array(h)], axis=-1))
        np.testing.assert_allclose(state.c_max[0], c, rtol=1e-6)
        np.testing.assert_allclose(delta, d, rtol=1e-6, atol=1e-7)
    assert int(state.count) == 4
    # the hard constraint's maximum is tracked too (the floor until step 4: .95*1e-6 + .05*1e-6 = 1e-6), not used for p
    np.testing.assert_allclose(state.c_max[1], 0.95 * 1e-6 + 0.05 * 0.001, rtol=1e-5)


def test_quiet_constraint_then_a_tiny_violation_saturates():
    spec = CaTSpec.create({"s": "soft"})
    state = core.init(spec)
    for _ in range(10):  # never violated: c_max stays at the floor, p = 0
        state, delta = core.update(state, jnp.array([[-1.0], [0.0]]))
        np.testing.assert_array_equal(delta, [0.0, 0.0])
    np.testing.assert_allclose(state.c_max, [1e-6])
    state, delta = core.update(state, jnp.array([[1e-3], [0.0]]))
    np.testing.assert_allclose(delta, [0.25, 0.0])  # 1e-3 / (0.95e-6 + 0.05e-3) > 1: clipped


def test_hard_constraint_gives_delta_one_and_zero_reward():
    state = core.init(SPEC)
    violations = jnp.array([[-0.2, -0.1], [0.3, 1e-4], [0.1, -1.0]])  # env 1 breaks the hard constraint a little
    state, delta = core.update(state, violations)
    np.testing.assert_allclose(delta, [0.0, 1.0, 0.25 * 0.1 / 0.3], rtol=1e-6)
    np.testing.assert_allclose(core.shaped_reward(jnp.array([2.0, 2.0, 2.0]), delta), [2.0, 0.0, 2.0 * (1 - 0.25 / 3)])
    np.testing.assert_array_equal(core.shaped_reward(jnp.array([-1.0]), jnp.array([0.0])), [0.0])  # max(r, 0)


def test_bad_violations_are_refused_and_nan_under_jit_is_a_full_violation():
    state = core.init(SPEC)
    with pytest.raises(ValueError, match=r"shape \[\.\.\., 2\]"):
        core.update(state, jnp.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"NaN constraint violations for \['action_hard'\]"):
        core.update(state, jnp.array([[0.0, jnp.nan]]))
    with pytest.raises(ValueError, match="NaN constraint violations"):
        update_maxima(SPEC, torch.zeros(2), 0, torch.tensor([[jnp.nan, 0.0]]))
    with pytest.raises(ValueError, match=r"shape \[\.\.\., 2\]"):
        update_maxima(SPEC, torch.zeros(2), 0, torch.zeros(4, 1))
    new, delta = jax.jit(core.update)(state, jnp.array([[jnp.nan, -1.0], [0.5, -1.0], [jnp.inf, -jnp.inf]]))
    np.testing.assert_allclose(new.c_max, [0.5, 1e-6])  # non-finite values stay out of the running maximum
    np.testing.assert_allclose(delta, [0.25, 0.25, 0.25])


def test_jax_and_torch_running_maxima_agree():
    rng = np.random.default_rng(0)
    state, c_max = core.init(SPEC), torch.full((2,), SPEC.floor)
    for step in range(25):
        v = rng.normal(0.0, 1.0, (5, 2)).astype(np.float32)
        if step == 7:
            v[2, 0] = np.inf
        if step in (3, 4):
            v[:] = -1.0  # a quiet step
        state, delta_jax = core.update(state, jnp.asarray(v))
        c_max, delta_torch = update_maxima(SPEC, c_max, step, torch.from_numpy(v))
        np.testing.assert_allclose(c_max.numpy(), np.asarray(state.c_max), rtol=1e-6)
        np.testing.assert_allclose(delta_torch.numpy(), np.asarray(delta_jax), rtol=1e-6, atol=1e-7)


# ---- CaT-GAE -----------------------------------------------------------------------------------------------------

# The 3-step example (one env, gamma 0.9, lambda 0.5, no termination or truncation), by hand:
#   r = [1, 2, 3], V = [0.5, 1.0, 1.5], bootstrap V_3 = 2.0, delta = [0, 0.5, 1]
#   gamma_t = 0.9 (1 - delta_t) = [0.9, 0.45, 0]
#   d_t = r_t + gamma_t V_{t+1} - V_t:
#     d0 = 1 + 0.9*1.0 - 0.5 = 1.4,  d1 = 2 + 0.45*1.5 - 1 = 1.675,  d2 = 3 + 0 - 1.5 = 1.5
#   A_t = d_t + gamma_t lambda A_{t+1}:
#     A2 = 1.5,  A1 = 1.675 + 0.45*0.5*1.5 = 2.0125,  A0 = 1.4 + 0.9*0.5*2.0125 = 2.305625
#   value targets vs = A + V = [2.805625, 3.0125, 3.0]   (TorchRL's advantage: A)
#   Brax's advantage r_t + gamma_t vs_{t+1} - V_t:
#     1 + 0.9*3.0125 - 0.5 = 3.21125,  2 + 0.45*3 - 1 = 2.35,  3 - 1.5 = 1.5
HAND = {
    "rewards": [1.0, 2.0, 3.0],
    "values": [0.5, 1.0, 1.5],
    "bootstrap": 2.0,
    "delta": [0.0, 0.5, 1.0],
    "gae": [2.305625, 2.0125, 1.5],
    "value_targets": [2.805625, 3.0125, 3.0],
    "brax_advantages": [3.21125, 2.35, 1.5],
}


def test_cat_gae_jax_hand_computed():
    zeros = jnp.zeros((3, 1))
    col = lambda key: jnp.array(HAND[key])[:, None]  # noqa: E731  [T, B=1]
    vs, adv = core.cat_gae(
        col("rewards"), col("values"), jnp.array([HAND["bootstrap"]]), col("delta"), zeros, zeros, 0.9, 0.5
    )
    np.testing.assert_allclose(vs[:, 0], HAND["value_targets"], rtol=1e-6)
    np.testing.assert_allclose(adv[:, 0], HAND["brax_advantages"], rtol=1e-6)


def _gae_td(reward, value, next_value, done, terminated, delta) -> TensorDict:
    """A [B, T] tensordict (time last) of TorchRL's GAE inputs from [B, T] arrays."""
    t = lambda x, dtype=torch.float32: torch.as_tensor(np.asarray(x)).to(dtype)[..., None]  # noqa: E731
    return TensorDict(
        {
            "state_value": t(value),
            "next": {
                "reward": t(reward),
                "state_value": t(next_value),
                "done": t(done, torch.bool),
                "terminated": t(terminated, torch.bool),
                "cat_delta": t(delta),
            },
        },
        batch_size=np.asarray(reward).shape,
    )


@pytest.mark.parametrize("vectorized", [True, False])
def test_cat_gae_torch_hand_computed(vectorized):
    v = HAND["values"]
    td = _gae_td([HAND["rewards"]], [v], [[*v[1:], HAND["bootstrap"]]], [[0, 0, 0]], [[0, 0, 0]], [HAND["delta"]])
    out = CaTGAE(gamma=0.9, lmbda=0.5, value_network=None, vectorized=vectorized)(td)
    np.testing.assert_allclose(out["advantage"][0, :, 0], HAND["gae"], rtol=1e-6)
    np.testing.assert_allclose(out["value_target"][0, :, 0], HAND["value_targets"], rtol=1e-6)
    assert float(CaTGAE(gamma=0.9, lmbda=0.5, value_network=None).gamma) == pytest.approx(0.9)


def _episodes(rng, shape, p_end=0.2):
    """(terminated, truncated) float arrays of ``shape``, never both at one step."""
    ends = rng.random(shape) < p_end
    truncated = ends & (rng.random(shape) < 0.5)
    return (ends & ~truncated).astype(np.float32), truncated.astype(np.float32)


def test_cat_gae_with_zero_delta_is_brax_compute_gae():
    rng = np.random.default_rng(1)
    T, B = 7, 5
    terminated, truncated = _episodes(rng, (T, B))
    rewards, values = rng.normal(size=(T, B)).astype(np.float32), rng.normal(size=(T, B)).astype(np.float32)
    bootstrap = rng.normal(size=B).astype(np.float32)
    ours = core.cat_gae(rewards, values, bootstrap, np.zeros((T, B)), terminated, truncated, 0.97, 0.9)
    brax = ppo_losses.compute_gae(truncated, terminated, rewards, values, bootstrap, lambda_=0.9, discount=0.97)
    np.testing.assert_allclose(ours.value_targets, brax[0], atol=1e-6)
    np.testing.assert_allclose(ours.advantages, brax[1], atol=1e-6)
    delta = rng.random((T, B)).astype(np.float32)
    assert not np.allclose(
        core.cat_gae(rewards, values, bootstrap, delta, terminated, truncated, 0.97, 0.9)[0], brax[0]
    )
    with pytest.raises(ValueError, match=r"delta must lie in \[0, 1\]"):
        core.cat_gae(rewards, values, bootstrap, delta + 1.0, terminated, truncated, 0.97, 0.9)
    with pytest.raises(ValueError, match="one shape"):
        core.cat_gae(rewards, values, bootstrap[:2], delta, terminated, truncated, 0.97, 0.9)


@pytest.mark.parametrize("vectorized", [True, False])
def test_cat_gae_torch_with_zero_delta_is_torchrl_gae(vectorized):
    rng = np.random.default_rng(2)
    B, T = 4, 9
    terminated, truncated = _episodes(rng, (B, T))
    r, v, nv = (rng.normal(size=(B, T)).astype(np.float32) for _ in range(3))
    td = _gae_td(r, v, nv, terminated + truncated, terminated, np.zeros((B, T)))
    ours = CaTGAE(gamma=0.95, lmbda=0.8, value_network=None, vectorized=vectorized)(td.clone())
    stock = GAE(gamma=0.95, lmbda=0.8, value_network=None, vectorized=vectorized)(td.clone())
    torch.testing.assert_close(ours["advantage"], stock["advantage"], atol=1e-6, rtol=0)
    torch.testing.assert_close(ours["value_target"], stock["value_target"], atol=1e-6, rtol=0)
    with pytest.raises(KeyError, match="cat_delta"):
        CaTGAE(gamma=0.95, lmbda=0.8, value_network=None)(td.exclude(("next", "cat_delta")))


def test_cat_gae_jax_and_torch_agree():
    """Same trajectories (terminations, no truncation), random delta with exact 0s and 1s: the lambda-returns agree,
    and TorchRL's advantage is vs - V of the JAX estimate (Brax's advantage is defined otherwise, see core)."""
    rng = np.random.default_rng(3)
    T, B = 8, 6
    terminated, _ = _episodes(rng, (T, B), p_end=0.25)
    delta = rng.random((T, B)).astype(np.float32)
    delta[rng.random((T, B)) < 0.2], delta[rng.random((T, B)) < 0.1] = 0.0, 1.0
    rewards, v_all = rng.normal(size=(T, B)).astype(np.float32), rng.normal(size=(T + 1, B)).astype(np.float32)
    vs, _ = core.cat_gae(rewards, v_all[:-1], v_all[-1], delta, terminated, np.zeros((T, B)), 0.99, 0.95)
    td = _gae_td(rewards.T, v_all[:-1].T, v_all[1:].T, terminated.T, terminated.T, delta.T)
    out = CaTGAE(gamma=0.99, lmbda=0.95, value_network=None)(td)
    np.testing.assert_allclose(out["value_target"][..., 0].numpy().T, vs, atol=1e-5)
    np.testing.assert_allclose(out["advantage"][..., 0].numpy().T, vs - v_all[:-1], atol=1e-5)


# ---- the TorchRL transform on a real env ------------------------------------------------------------------------


class _ActionViolations(Transform):
    """Test-only: emits [|a| - 0.5, |a| - 0.95] as "constraint_violations", adds BONUS to the reward and records that
    reward (before CaT) as "raw_reward"."""

    def __init__(self):
        super().__init__(in_keys=[], out_keys=["constraint_violations", "raw_reward"])

    def _step(self, tensordict, next_tensordict):
        action = tensordict.get("action")
        next_tensordict.set(
            "constraint_violations", action.abs().expand(*action.shape[:-1], 2) - torch.tensor(THRESHOLDS)
        )
        reward = next_tensordict.get("reward") + BONUS
        next_tensordict.set("reward", reward)
        next_tensordict.set("raw_reward", reward.clone())
        return next_tensordict

    def _reset(self, tensordict, tensordict_reset):
        batch = tensordict_reset.batch_size
        tensordict_reset.set("constraint_violations", torch.zeros(*batch, 2))
        tensordict_reset.set("raw_reward", torch.zeros(*batch, 1))
        return tensordict_reset

    def transform_observation_spec(self, observation_spec):
        batch = tuple(observation_spec.shape)
        observation_spec["constraint_violations"] = Unbounded(shape=(*batch, 2), dtype=torch.float32)
        observation_spec["raw_reward"] = Unbounded(shape=(*batch, 1), dtype=torch.float32)
        return observation_spec


@pytest.fixture(scope="module")
def toy_env():
    """CactoToy1D-v0 x 4 (cacto's JAX vector env in GymWrapper) -> _ActionViolations -> CaTTransform(SPEC)."""
    env = GymWrapper(gym.make_vec(TOY, num_envs=4, vectorization_mode="vector_entry_point"))
    env = env if isinstance(env, TransformedEnv) else TransformedEnv(env)
    env.append_transform(_ActionViolations())
    env.append_transform(CaTTransform(SPEC))
    env.set_seed(0)
    yield env
    env.close()


def _cat(env) -> CaTTransform:
    return next(t for t in env.transform if isinstance(t, CaTTransform))


def test_transform_passes_check_env_specs(toy_env):
    check_env_specs(toy_env)
    spec = toy_env.observation_spec["cat_delta"]
    assert spec.shape == (4, 1) and spec.dtype == torch.float32
    assert "cat_delta" not in toy_env.full_done_spec.keys(True, True)  # delta is never a done flag
    assert toy_env.full_done_spec == toy_env.base_env.full_done_spec and toy_env.reward_keys == ["reward"]


def test_transform_writes_the_cores_delta_and_the_shaped_reward(toy_env):
    cat = _cat(toy_env)
    before = core.CaTState(spec=SPEC, c_max=jnp.array(cat.c_max.numpy().copy()), count=jnp.asarray(int(cat.count)))
    with torch.random.fork_rng():  # the random actions come from torch's global RNG: make them this test's own
        torch.manual_seed(0)
        td = toy_env.rollout(12, break_when_any_done=False)  # random actions in [-1, 1]: both constraints fire
    violations, delta = td["next", "constraint_violations"], td["next", "cat_delta"][..., 0]
    assert torch.all(td["cat_delta"][:, 0] == 0)  # 0 at reset
    assert (delta == 1).any() and ((delta > 0) & (delta < 1)).any()
    state = before
    for t in range(12):  # one update per env step over the 4 envs, as the JAX core does it
        state, expected = core.update(state, jnp.asarray(violations[:, t].numpy()))
        np.testing.assert_allclose(delta[:, t].numpy(), np.asarray(expected), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(cat.c_max.numpy(), np.asarray(state.c_max), rtol=1e-5)
    raw = td["next", "raw_reward"]
    torch.testing.assert_close(td["next", "reward"], (raw * (1 - td["next", "cat_delta"])).clamp(min=0))
    assert not td["next", "terminated"].any()  # 12 < the 100-step horizon: delta did not terminate anything


def test_transform_refuses_wrong_inputs(toy_env):
    three = CaTSpec.create({"a": "soft", "b": "soft", "c": "hard"})
    with pytest.raises(ValueError, match=r"has shape \(4, 2\), expected \(4, 3\)"):
        _ = TransformedEnv(toy_env.base_env, Compose(_ActionViolations(), CaTTransform(three))).observation_spec
    with pytest.raises(KeyError, match=r"no \W+gap\W+ observation entry"):
        _ = TransformedEnv(toy_env.base_env, Compose(_ActionViolations(), CaTTransform(SPEC, "gap"))).observation_spec
    with pytest.raises(RuntimeError, match="stored data"):
        CaTTransform(SPEC)(TensorDict({}, []))
    with pytest.raises(TypeError, match="CaTSpec"):
        CaTTransform({"a": "soft"})
    # violations as a composite of named entries are stacked in spec order
    t = CaTTransform(SPEC)
    td = TensorDict({"constraint_violations": {"action_hard": torch.ones(3), "action_soft": torch.zeros(3, 1)}}, [3])
    torch.testing.assert_close(t._violations(td), torch.tensor([[0.0, 1.0]] * 3))


def test_torchrl_cat_ppo_end_to_end(toy_env):
    """Collector -> CaT-GAE (ClipPPOLoss's value estimator) -> ClipPPOLoss backward, 3 iterations: the loss is finite,
    the actor and critic move, and delta reaches the advantages (they differ from plain GAE's on the same batch)."""
    torch.manual_seed(0)
    obs_dim = toy_env.observation_spec["observation"].shape[-1]
    net = torch.nn.Sequential(
        MLP(in_features=obs_dim, out_features=1, num_cells=[16]), AddStateIndependentNormalScale(1)
    )
    actor = ProbabilisticActor(
        TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -torch.ones(1), "high": torch.ones(1)},
        spec=toy_env.full_action_spec_unbatched,
        return_log_prob=True,
    )
    critic = ValueOperator(MLP(in_features=obs_dim, out_features=1, num_cells=[16]), in_keys=["observation"])
    loss_module = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=0.01)
    assert isinstance(use_cat_gae(loss_module, gamma=0.99, lmbda=0.95), CaTGAE)
    assert isinstance(loss_module.value_estimator, CaTGAE)
    plain = GAE(gamma=0.99, lmbda=0.95, value_network=critic)
    optim = torch.optim.Adam(loss_module.parameters(), lr=1e-2)
    before = [p.detach().clone() for p in loss_module.parameters()]
    collector = Collector(
        toy_env, actor, frames_per_batch=64, total_frames=3 * 64, auto_register_policy_transforms=False
    )
    iterations = 0
    try:
        for data in collector:
            assert (data["next", "cat_delta"] > 0).any()
            loss = loss_module(data)  # no "advantage" in data: the loss runs its value estimator, CaTGAE
            total = loss["loss_objective"] + loss["loss_critic"] + loss["loss_entropy"]
            assert torch.isfinite(total)
            with torch.no_grad():  # the same loss from precomputed advantages: CaT-GAE's, then plain GAE's
                cat_adv = loss_module.value_estimator(data.clone())
                plain_adv = plain(data.clone())
                assert not torch.allclose(cat_adv["advantage"], plain_adv["advantage"])
                # the critic's target is the value estimator's: the loss's own is CaT-GAE's, not GAE's
                torch.testing.assert_close(loss_module(cat_adv)["loss_critic"], loss["loss_critic"])
                assert not torch.allclose(loss_module(plain_adv)["loss_critic"], loss["loss_critic"])
            total.backward()
            optim.step()
            optim.zero_grad()
            iterations += 1
    finally:
        collector.shutdown()
    assert iterations == 3
    assert all(not torch.equal(a, b) for a, b in zip(before, loss_module.parameters(), strict=True))


# ---- Brax: the wrapper and the loss ------------------------------------------------------------------------------


class BraxActionViolations(brax_envs.Wrapper):
    """Test-only (unbatched; shared with test_cat_resume): info["constraint_violations"] = [|a| - 0.5, |a| - 0.95],
    reward + BONUS."""

    def reset(self, rng):
        state = self.env.reset(rng)
        state.info["constraint_violations"] = jnp.zeros(2)
        return state

    def step(self, state, action):
        state = self.env.step(state, action)
        state.info["constraint_violations"] = jnp.abs(action[0]) - jnp.array(THRESHOLDS)
        return state.replace(reward=state.reward + BONUS)


def test_brax_wrapper_matches_the_core():
    base = brax_envs.training.wrap(BraxActionViolations(CactoBraxEnv(TOY)), episode_length=100)
    env = CaTBraxWrapper(base, SPEC)
    actions = jnp.array([[0.2], [-0.7], [0.99], [0.6]])

    @jax.jit
    def run(keys):  # 3 steps with CaT and, from the same states, without: one compile
        state, out = env.reset(keys), []
        for t in range(3):
            plain = base.step(state, actions * (t + 1) / 3)
            state = env.step(state, actions * (t + 1) / 3)
            out.append((plain, state))
        return env.reset(keys).info["cat_delta"], out

    reset_delta, out = run(jax.random.split(jax.random.PRNGKey(0), 4))
    np.testing.assert_array_equal(reset_delta, np.zeros(4))
    cat = core.init(SPEC)
    for plain, state in out:
        cat, delta = core.update(cat, plain.info["constraint_violations"])
        np.testing.assert_allclose(state.info["cat_delta"], delta, rtol=1e-6)
        np.testing.assert_allclose(state.reward, np.maximum(plain.reward * (1 - delta), 0), rtol=1e-6)
        np.testing.assert_array_equal(state.done, plain.done)  # delta never reaches done
        np.testing.assert_allclose(state.info["cat_c_max"], np.tile(cat.c_max, (4, 1)), rtol=1e-6)
    assert float(out[-1][1].info["cat_delta"][2]) == 1.0  # |0.99| > 0.95 at the last step: the hard constraint
    # |0.6| - 0.5 = 0.1 is soft and above the running max (0.95 * 0.008 + 0.05 * 0.49 = 0.032): saturated at 0.25
    np.testing.assert_allclose(out[-1][1].info["cat_delta"][3], 0.25)
    with pytest.raises(KeyError, match="no 'constraint_violations'"):
        CaTBraxWrapper(brax_envs.training.wrap(CactoBraxEnv(TOY), episode_length=100), SPEC).reset(
            jax.random.split(jax.random.PRNGKey(0), 2)
        )


def _loss_data(rng, batch=4, T=5, obs=3, m=2):
    """A synthetic Transition [batch, T] with the extras generate_unroll collects (and CaT's delta, zero)."""
    f = lambda *shape: jnp.asarray(rng.normal(size=shape).astype(np.float32))  # noqa: E731
    done = jnp.asarray((rng.random((batch, T)) < 0.2).astype(np.float32))
    truncation = done * jnp.asarray((rng.random((batch, T)) < 0.5).astype(np.float32))
    return brax_types.Transition(
        observation=f(batch, T, obs),
        action=jnp.tanh(f(batch, T, m)),
        reward=f(batch, T),
        discount=1.0 - done,
        next_observation=f(batch, T, obs),
        extras={
            "policy_extras": {
                "raw_action": f(batch, T, m),
                "log_prob": f(batch, T),
                "distribution_params": f(batch, T, 2 * m),
            },
            "state_extras": {"truncation": truncation, "cat_delta": jnp.zeros((batch, T))},
        },
    )


def test_cat_ppo_loss_with_zero_delta_is_brax_ppo_loss():
    network = ppo_networks.make_ppo_networks(
        3,
        2,
        preprocess_observations_fn=running_statistics.normalize,
        policy_hidden_layer_sizes=(8,),
        value_hidden_layer_sizes=(8,),
    )
    hp = dict(entropy_cost=0.01, discounting=0.97, reward_scaling=1.0, gae_lambda=0.95, clipping_epsilon=0.3)
    data = _loss_data(np.random.default_rng(4))
    extras = {**data.extras, "state_extras": {**data.extras["state_extras"], "cat_delta": jnp.full((4, 5), 0.5)}}
    with_delta = data._replace(extras=extras)

    @jax.jit
    def losses(key):  # one compile: network init, ours with delta 0 and 0.5, Brax's
        key_p, key_v, key_loss = jax.random.split(key, 3)
        params = ppo_losses.PPONetworkParams(
            policy=network.policy_network.init(key_p), value=network.value_network.init(key_v)
        )
        normalizer = running_statistics.init_state(specs.Array((3,), jnp.dtype("float32")))
        ours = cat_ppo_loss(params, normalizer, data, key_loss, network, **hp)
        brax = ppo_losses.compute_ppo_loss(params, normalizer, data, key_loss, network, **hp)
        return ours, brax, cat_ppo_loss(params, normalizer, with_delta, key_loss, network, **hp)

    (ours, metrics), (brax, brax_metrics), (delta_loss, delta_metrics) = losses(jax.random.PRNGKey(0))
    np.testing.assert_allclose(ours, brax, rtol=1e-6, atol=1e-6)
    for name in ("policy_loss", "v_loss", "entropy_loss"):
        np.testing.assert_allclose(metrics[name], brax_metrics[name], rtol=1e-6, atol=1e-6)
    assert float(delta_metrics["mean_delta"]) == 0.5
    assert not np.isclose(float(delta_metrics["v_loss"]), float(brax_metrics["v_loss"]), rtol=1e-3)


def test_cat_ppo_config_validation():
    with pytest.raises(ValueError, match="divisible by num_envs"):
        CaTPPOConfig(num_envs=3, batch_size=4, num_minibatches=2)
    with pytest.raises(ValueError, match="num_evals"):
        CaTPPOConfig(num_evals=1)
    with pytest.raises(ValueError, match="unknown activation"):
        CaTPPOConfig(activation="sigmoidish")


@pytest.mark.slow  # ~10 s (two epoch compiles), which would double this file's share of the default run
def test_brax_cat_ppo_trains():
    """CaT-PPO on CactoToy1D with the synthetic constraints, 2 epochs x 2 training steps of 64 env steps."""
    config = CaTPPOConfig(
        num_timesteps=256,
        episode_length=100,
        num_envs=4,
        batch_size=4,
        num_minibatches=2,
        unroll_length=8,
        num_updates_per_batch=1,
        num_evals=3,
        discounting=0.99,
        policy_hidden_layer_sizes=(16, 16),
        value_hidden_layer_sizes=(16, 16),
    )
    log = []
    result = train(
        BraxActionViolations(CactoBraxEnv(TOY)), SPEC, config, seed=0, progress_fn=lambda s, m: log.append((s, m))
    )
    assert [s for s, _ in log] == [0, 128, 256] and result.env_steps == 256
    last = log[-1][1]
    assert all(np.isfinite(v) for v in last.values())
    assert last["training/mean_delta"] > 0.0  # delta reached the loss
    # the wrapper advanced the running maxima once per env step: 256 env steps / 4 envs
    np.testing.assert_array_equal(result.env_state.info["cat_count"], np.full(4, 64))
    moved = jax.tree_util.tree_map(lambda a, b: bool(jnp.any(a != b)), result.params[1:], result.initial_params[1:])
    assert all(jax.tree_util.tree_leaves(moved))  # every policy and value layer changed
    actions, _ = result.make_policy(result.params, deterministic=True)(jnp.zeros((2, 2)), jax.random.PRNGKey(1))
    assert actions.shape == (2, 1) and bool(jnp.all(jnp.abs(actions) <= 1))
