"""AlienGoTrackingVectorEnv (N MuJoCo simulations, one batched evaluation) and host-side CaT-PPO on it."""

from __future__ import annotations

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from cacto_algo.cat import host_ppo
from cacto_algo.cat.brax_ppo import CaTPPOConfig, Learner
from cacto_algo.cat.core import CaTSpec
from cacto_envs.tasks.aliengo import tracking, tracking_env
from cacto_envs.tasks.aliengo.tracking_vector import AlienGoTrackingVectorEnv


def _row(batch, i):
    return jax.tree.map(lambda x: np.asarray(x[i]), batch)


@pytest.mark.slow  # ~3 s of MuJoCo stepping and two evaluate compiles; the default run is near its 10-minute budget
def test_each_env_is_the_gymnasium_env_on_its_plan():
    vec = AlienGoTrackingVectorEnv(3)
    obs, info = vec.reset(seed=0)
    assert obs.shape == (3, tracking.OBSERVATION_DIM) and obs.dtype == np.float32
    assert info["constraint_violations"].shape == (3, len(tracking.CONSTRAINTS))
    single = tracking_env.AlienGoTrackingEnv()
    first, _ = single.reset(seed=0, options={"plan": _row(vec.plans, 1)})
    np.testing.assert_allclose(obs[1], first, atol=1e-6)
    rng = np.random.default_rng(0)
    for _ in range(15):
        actions = rng.uniform(-0.5, 0.5, (3, tracking.ACTION_DIM)).astype(np.float32)
        obs, reward, terminated, truncated, info = vec.step(actions)
        o, r, term, _, i = single.step(actions[1])
        np.testing.assert_allclose(obs[1], o, atol=2e-5)
        assert reward[1] == pytest.approx(r, abs=1e-5)
        assert terminated[1] == term and not truncated[1]
        np.testing.assert_allclose(info["constraint_violations"][1], i["constraint_violations"], atol=1e-4)
    assert len({tuple(np.asarray(vec.plans.durations)[i]) for i in range(3)}) == 3  # a plan each


def test_same_step_autoreset_on_truncation_and_termination():
    vec = AlienGoTrackingVectorEnv(2, max_episode_steps=3)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    vec.reset(seed=1)
    zero = np.zeros((2, tracking.ACTION_DIM), np.float32)
    for _ in range(2):
        _, _, terminated, truncated, info = vec.step(zero)
        assert not (terminated.any() or truncated.any() or info["_final_obs"].any())
    # env 1 jumps past its plan's end: a termination (the plan is over) at the same step as env 0's truncation
    vec.t[1] = float(np.sum(vec.plans.durations[1])) + 0.1
    before = np.asarray(vec.plans.durations).copy()
    obs, _, terminated, truncated, info = vec.step(zero)
    np.testing.assert_array_equal(terminated, [False, True])
    np.testing.assert_array_equal(truncated, [True, False])
    np.testing.assert_array_equal(info["_final_obs"], [True, True])
    assert np.all(vec.t == 0.0) and np.all(vec.steps == 0)  # both restarted
    assert not np.array_equal(before, np.asarray(vec.plans.durations))  # on fresh plans
    assert np.any(info["final_obs"] != obs)  # the returned observations are the new episodes' first ones
    first = tracking.OBSERVATION_FIELDS
    time_left = sum(size for name, size in first[: [n for n, _ in first].index("time_left")])
    np.testing.assert_allclose(obs[:, time_left], np.asarray(vec.plans.durations)[:, 0], atol=1e-6)


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="num_envs"):
        AlienGoTrackingVectorEnv(0)
    vec = AlienGoTrackingVectorEnv(2)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((2, 12)))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((3, 12)))
    with pytest.raises(ValueError, match="finite"):
        vec.step(np.full((2, 12), np.nan))


class _CountingVectorEnv(gymnasium.vector.VectorEnv):
    """Two envs whose observation is (episode step, episode index); env 0 terminates after 3 steps, env 1 is
    truncated after 2; one constraint, violated by 1 at every second step."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self):
        self.num_envs = 2
        self.single_observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.single_action_space = gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.steps, self.episodes, self.t = np.zeros(2), np.zeros(2), 0

    def _obs(self):
        return np.stack([self.steps, self.episodes], axis=1).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        self.steps[:], self.episodes[:] = 0, 0
        return self._obs(), {}

    def step(self, actions):
        self.steps += 1
        self.t += 1
        terminated = np.array([self.steps[0] >= 3, False])
        truncated = np.array([False, self.steps[1] >= 2])
        done = terminated | truncated
        final = self._obs()
        self.steps[done] = 0
        self.episodes[done] += 1
        violations = np.full((2, 1), 1.0 if self.t % 2 == 0 else -1.0, np.float32)
        info = {"constraint_violations": violations, "final_obs": final, "_final_obs": done}
        return self._obs(), np.ones(2, np.float32), terminated, truncated, info


def _tiny_config(num_envs, **kw):
    return CaTPPOConfig(
        num_timesteps=kw.pop("num_timesteps", 1),
        episode_length=10,
        num_envs=num_envs,
        batch_size=2,
        num_minibatches=1,
        unroll_length=3,
        num_updates_per_batch=1,
        policy_hidden_layer_sizes=(8,),
        value_hidden_layer_sizes=(8,),
        **kw,
    )


@pytest.mark.slow  # ~2.5 s: the learner's compile; the default run is near its 10-minute budget
def test_host_transitions_follow_brax_auto_reset_semantics(monkeypatch):
    seen = []

    def learn(self, training_state, data, key):  # (traced under host_ppo's jit: the data comes out by callback)
        jax.debug.callback(lambda d: seen.append(jax.device_get(d)), data)
        return training_state, {"policy_loss": jnp.zeros(())}

    monkeypatch.setattr(Learner, "learn", learn)
    spec = CaTSpec.create({"c": "hard"})
    host_ppo.train(_CountingVectorEnv(), spec, _tiny_config(2), seed=0)
    (data,) = seen
    # one training step: batch_size * num_minibatches / num_envs = 1 unroll of 3 steps per env: rows [env, T]
    assert data.observation.shape == (2, 3, 2)
    np.testing.assert_array_equal(data.observation[0, :, 0], [0, 1, 2])
    np.testing.assert_array_equal(data.next_observation[0, :, 0], [1, 2, 0])  # after the end: the next episode
    np.testing.assert_array_equal(data.discount[0], [1, 1, 0])  # env 0 terminates at its 3rd step
    np.testing.assert_array_equal(data.extras["state_extras"]["truncation"][0], [0, 0, 0])
    np.testing.assert_array_equal(data.discount[1], [1, 0, 1])  # env 1 is cut at its 2nd step ...
    np.testing.assert_array_equal(data.extras["state_extras"]["truncation"][1], [0, 1, 0])  # ... a truncation
    # CaT: the hard constraint is violated at every second env step: delta 1 there, and the reward zeroed
    np.testing.assert_array_equal(data.extras["state_extras"]["cat_delta"][:, 1], [1.0, 1.0])
    np.testing.assert_array_equal(data.extras["state_extras"]["cat_delta"][:, 0], [0.0, 0.0])
    np.testing.assert_array_equal(data.reward[:, 1], [0.0, 0.0])
    np.testing.assert_array_equal(data.reward[:, 0], [1.0, 1.0])
    assert set(data.extras["policy_extras"]) >= {"log_prob", "raw_action"}


@pytest.mark.slow  # ~8 s: two tiny CaT-PPO trainings (their compiles); the default run is near its 10-minute budget
def test_host_ppo_trains_and_resumes_on_the_vector_env():
    from cacto_algo.aliengo.tracker import cat_spec

    env = AlienGoTrackingVectorEnv(2)
    cfg = _tiny_config(2, num_timesteps=12)  # two training steps of 6 env steps
    snapshots = []

    def keep(snapshot, metrics):
        snapshots.append((snapshot, metrics))

    result = host_ppo.train(env, cat_spec(), cfg, seed=0, snapshot_fn=keep)
    assert result.env_steps == 12 and [s.env_steps for s, _ in snapshots] == [6, 12]
    assert all(np.isfinite(v) for v in snapshots[-1][1].values())
    changed = jax.tree.map(
        lambda a, b: bool(np.any(np.asarray(a) != np.asarray(b))), result.params[1], result.initial_params[1]
    )
    assert any(jax.tree.leaves(changed))  # the policy learned something
    assert int(result.env_state.count) == 12 // 2  # the running maxima saw every env step
    more = host_ppo.train(env, cat_spec(), _tiny_config(2, num_timesteps=18), seed=0, resume=snapshots[-1][0])
    assert more.env_steps == 18 and int(more.env_state.count) == 9
    with pytest.raises(ValueError, match="num_envs"):
        host_ppo.train(AlienGoTrackingVectorEnv(3), cat_spec(), cfg)
    with pytest.raises(ValueError, match="SAME_STEP"):
        host_ppo.train(gymnasium.vector.SyncVectorEnv([lambda: tracking_env.AlienGoTrackingEnv()] * 2), cat_spec(), cfg)
