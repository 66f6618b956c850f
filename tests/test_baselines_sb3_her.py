"""SB3 SAC + HER on the goal view (baselines/sb3_her.py): the row, a tiny run that acts in the env, save/load.

The run is tiny (250 env steps, 50 gradient steps of small nets on CactoPointMassGoal-v0): it tests the plumbing
(HER relabels through the env's ``compute_reward``, the checkpoints, the fixed-goal policy), not learning quality.
"""

import gymnasium as gym
import numpy as np
import pytest

from baselines import registry
from baselines.api import Budget, saved_progress
from baselines.sb3_agents import HYPERPARAMS, resolve_hyperparameters
from baselines.sb3_her import HER_ROW, SB3HERPolicy

TASK = "CactoPointMass-v0"
#: a small row: one episode (200 steps) before the first update, small nets and batches
TINY = {"learning_starts": 200, "batch_size": 32, "buffer_size": 2000, "policy_kwargs": {"net_arch": [16, 16]}}


def test_the_row_is_sb3_sacs_with_her():
    hp = registry.get("sb3-sac-her").hyperparameters(TASK)
    sac = resolve_hyperparameters("sac", TASK)
    assert {k: v for k, v in hp.items() if k not in (*HER_ROW, "goal_env")} == {
        k: v for k, v in sac.items() if k != "policy"
    }
    assert hp["policy"] == "MultiInputPolicy" and hp["goal_env"] == "CactoPointMassGoal-v0"
    assert hp["replay_buffer_kwargs"] == {
        "n_sampled_goal": 4,
        "goal_selection_strategy": "future",
        "copy_info_dict": True,
    }
    with pytest.raises(ValueError, match="no goal-conditioned view"):
        registry.get("sb3-sac-her").hyperparameters("CactoToy1D-v0")


def test_a_tiny_her_run_acts_in_the_env(monkeypatch, tmp_path):
    monkeypatch.setitem(HYPERPARAMS["sac"]["tasks"], TASK, {**HYPERPARAMS["sac"]["tasks"][TASK], **TINY})
    seen = []
    policy = registry.get("sb3-sac-her").train(
        TASK,
        seed=0,
        budget=Budget(env_steps=250, checkpoints=2),
        callback=lambda c, p: seen.append(c),
        run_dir=tmp_path,
    )
    assert [c.env_steps for c in seen] == [125, 250] and seen[-1].final
    assert seen[0].updates == 0 and seen[-1].updates > 0  # gradient steps once the first episode is in
    assert isinstance(policy, SB3HERPolicy)
    np.testing.assert_array_equal(policy.desired_goal, [-7.0, 0.0])  # evaluated at the fixed-goal task's goal
    # the fixed-goal task's observations in, actions in [-1, 1] out: it drives the fixed-goal env ...
    env = gym.make(TASK)
    obs, _ = env.reset(seed=0)
    d = policy.goal_observations(obs[None])
    np.testing.assert_array_equal(d["achieved_goal"], obs[None, :2])
    for _ in range(5):
        a = policy(obs)
        assert a.shape == (2,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1.0)
        obs, *_ = env.step(a)
    # ... and the goal view, where its Dict observation is what the model takes
    goal_env = gym.make("CactoPointMassGoal-v0")
    gobs, _ = goal_env.reset(seed=1)
    action, _ = policy.model.predict(gobs, deterministic=True)
    assert goal_env.step(action)[0]["desired_goal"].shape == (2,)
    # the checkpoints are saved, and load back to the same actions
    batch = np.stack([obs, obs * 0.5]).astype(np.float32)
    loaded = registry.get("sb3-sac-her").load_policy(tmp_path / "policy_250", TASK)
    np.testing.assert_array_equal(loaded.act(batch), policy.act(batch))
    # compact (the actor alone, a benchmark cell's kept policy): the same actions, and stays compact when saved again
    compact = SB3HERPolicy.load(policy.save_compact(tmp_path / "compact"), TASK)
    assert sorted(p.name for p in (tmp_path / "compact").iterdir()) == ["actor.pth", "policy.json"]
    np.testing.assert_array_equal(compact.act(batch), policy.act(batch))
    assert (compact.save(tmp_path / "again") / "actor.pth").is_file()
    with pytest.raises(ValueError, match="shape"):
        policy.act(np.zeros((2, 3), np.float32))
    with pytest.raises(ValueError, match="trained for"):
        SB3HERPolicy.load(tmp_path / "policy_250", "CactoSingleIntegrator-v0")


def test_a_killed_her_run_resumes_with_its_replay_buffer(monkeypatch, tmp_path):
    """Killed during the 2nd checkpoint's callback, resumed: the uninterrupted run's checkpoints and update counts
    (HerReplayBuffer saved and loaded with the new env; the episode under way at the save is truncated)."""
    monkeypatch.setitem(HYPERPARAMS["sac"]["tasks"], TASK, {**HYPERPARAMS["sac"]["tasks"][TASK], **TINY})
    budget = Budget(env_steps=300, checkpoints=2)
    full, seen = [], []
    registry.get("sb3-sac-her").train(TASK, 0, budget, callback=lambda c, p: full.append(c), run_dir=tmp_path / "a")

    def killed(ckpt, policy):
        if seen:
            raise KeyboardInterrupt
        seen.append(ckpt)

    with pytest.raises(KeyboardInterrupt):
        registry.get("sb3-sac-her").train(TASK, 0, budget, callback=killed, run_dir=tmp_path / "b")
    saved = saved_progress(tmp_path / "b")
    assert saved.checkpoints_passed == 1 and (tmp_path / "b" / saved.state / "replay_buffer.pkl").is_file()
    registry.get("sb3-sac-her").train(
        TASK, 0, budget, callback=lambda c, p: seen.append(c), run_dir=tmp_path / "b", resume=True
    )
    assert [(c.env_steps, c.updates, c.final) for c in seen] == [(c.env_steps, c.updates, c.final) for c in full]
