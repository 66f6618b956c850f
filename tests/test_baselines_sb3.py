"""The Stable-Baselines3 baselines (baselines/sb3_agents.py): budgets, checkpoints, callbacks, policies, save/load.

Runs are tiny (a few hundred env steps on CactoToy1D-v0): these test the plumbing, not learning quality, except the
``slow`` test. To see gradient updates within such budgets, the tests patch the module's data table with a small
row for the task (fewer envs, short rollouts, small nets, an early learning start); the interface is unchanged.
"""

import contextlib
import json
import time

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO, SAC

from baselines import registry
from baselines.api import Budget, Checkpoint, Policy, saved_progress
from baselines.sb3_agents import HYPERPARAMS, SB3PPO, SB3SAC, SB3Policy, resolve_hyperparameters

TASK = "CactoToy1D-v0"  # obs_dim 2, m = 1, horizon 100
OBS_DIM, ACT_DIM = 2, 1

#: small rows for the tests: an update within ~100 steps, small nets
TINY = {
    "ppo": {"n_envs": 4, "n_steps": 32, "batch_size": 64, "n_epochs": 2, "policy_kwargs": {"net_arch": [16, 16]}},
    "sac": {"learning_starts": 50, "batch_size": 32, "buffer_size": 5000, "policy_kwargs": {"net_arch": [16, 16]}},
}
SLEEP = 0.2


def tiny_rows(mp: pytest.MonkeyPatch) -> None:
    for algo, row in TINY.items():
        mp.setitem(HYPERPARAMS[algo]["tasks"], TASK, {**HYPERPARAMS[algo]["tasks"][TASK], **row})


def observations(n: int = 7) -> np.ndarray:
    rng = np.random.default_rng(0)
    obs = np.stack([rng.uniform(-2.5, 2.5, n), rng.uniform(0.0, 5.0, n)], axis=1).astype(np.float32)
    obs[0] = [1e3, -1e3]  # far outside the training data: still an action in [-1, 1]
    return obs


class Recorder:
    """A callback that sleeps, checks the wall time it is given, and keeps what it saw."""

    def __init__(self, stop_after: int | None = None):
        self.stop_after = stop_after
        self.calls: list[tuple[Checkpoint, Policy, np.ndarray]] = []
        self.slept = 0.0
        self.start = time.perf_counter()  # set just before train(): the baseline's clock starts later

    def __call__(self, ckpt: Checkpoint, policy: Policy):
        real = time.perf_counter() - self.start
        # training time excludes every earlier callback's sleep (and the checkpoint overhead)
        assert ckpt.wall_seconds <= real - self.slept + 1e-3, (ckpt, real, self.slept)
        self.calls.append((ckpt, policy, policy.act(observations())))
        time.sleep(SLEEP)
        self.slept += SLEEP
        return self.stop_after is not None and len(self.calls) >= self.stop_after


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One tiny training run per algorithm: (baseline, final policy, recorder, run_dir, budget)."""
    out = {}
    with pytest.MonkeyPatch.context() as mp:
        tiny_rows(mp)
        for baseline, budget in ((SB3PPO(), Budget(env_steps=512, checkpoints=4)), (SB3SAC(), Budget(300, None, 3))):
            run_dir = tmp_path_factory.mktemp(baseline.name)
            rec = Recorder()
            policy = baseline.train(TASK, seed=0, budget=budget, callback=rec, run_dir=run_dir)
            out[baseline.algorithm] = (baseline, policy, rec, run_dir, budget)
    return out


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_checkpoints_at_the_budget_steps(runs, algo):
    _, _, rec, _, budget = runs[algo]
    ckpts = [c for c, _, _ in rec.calls]
    assert [c.env_steps for c in ckpts] == budget.checkpoint_steps()  # 128, 256, ... (multiples of n_envs here)
    assert [c.final for c in ckpts] == [False] * (len(ckpts) - 1) + [True]
    walls = [c.wall_seconds for c in ckpts]
    assert all(b > a for a, b in zip(walls, walls[1:])), walls
    # Recorder asserted at each call that wall_seconds <= real time - the earlier callbacks' sleeps
    assert rec.slept == pytest.approx(SLEEP * len(ckpts))
    updates = [c.updates for c in ckpts]
    assert updates == sorted(updates) and updates[-1] > 0, updates


def test_update_counts_are_gradient_steps(runs):
    ppo = [c.updates for c, _, _ in runs["ppo"][2].calls]
    # a rollout of 4 x 32 = 128 transitions, 2 minibatches of 64, 2 epochs: 4 gradient steps per rollout; the last
    # rollout (ending at the budget) is not trained on
    assert ppo == [0, 4, 8, 12]
    sac = [c.updates for c, _, _ in runs["sac"][2].calls]
    assert sac[0] == 100 - 50 - 1 and sac[-1] == 300 - 50 - 1  # one per step after learning_starts


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_policy_actions(runs, algo):
    _, policy, rec, _, _ = runs[algo]
    assert isinstance(policy, SB3Policy) and policy.framework == "sb3"
    obs = observations()
    a = policy.act(obs)
    assert a.shape == (len(obs), ACT_DIM) and a.dtype == np.float32
    assert np.all(np.abs(a) <= 1.0) and np.all(np.isfinite(a))
    np.testing.assert_array_equal(policy.act(obs), a)  # deterministic
    single = policy(obs[1])
    assert single.shape == (ACT_DIM,)
    np.testing.assert_allclose(single, a[1], atol=1e-6)
    np.testing.assert_array_equal(rec.calls[-1][2], a)  # the final checkpoint's policy is the returned one
    with pytest.raises(ValueError, match="shape"):
        policy.act(np.zeros((3, OBS_DIM + 1), np.float32))


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_checkpoint_policies_are_snapshots(runs, algo):
    _, _, rec, _, _ = runs[algo]
    first_ckpt, first_policy, first_actions = rec.calls[0]
    # acting on the first checkpoint's policy after training gives what it gave during its callback
    np.testing.assert_array_equal(first_policy.act(observations()), first_actions)
    if first_ckpt.updates == 0 and rec.calls[-1][0].updates > 0:
        assert not np.array_equal(first_actions, rec.calls[-1][2])


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_save_load_and_run_dir(runs, algo, tmp_path):
    _, policy, rec, run_dir, budget = runs[algo]
    obs = observations()
    saved = policy.save(tmp_path / "p")
    loaded = SB3Policy.load(saved, TASK)
    np.testing.assert_array_equal(loaded.act(obs), policy.act(obs))
    assert json.loads((saved / "policy.json").read_text())["algorithm"] == algo

    # run_dir: one directory per checkpoint, each loadable with the actions its callback saw, and the training state
    names = sorted(p.name for p in run_dir.iterdir() if p.name.startswith("policy_"))
    assert names == sorted(f"policy_{s}" for s in budget.checkpoint_steps())
    assert saved_progress(run_dir).final and len(list(run_dir.glob("state_*"))) == 1
    for ckpt, _, actions in rec.calls:
        again = SB3Policy.load(run_dir / f"policy_{ckpt.env_steps}", TASK)
        np.testing.assert_array_equal(again.act(obs), actions)

    # model.zip is a normal SB3 zip: the algorithm's own load and predict give the same actions
    model = {"ppo": PPO, "sac": SAC}[algo].load(saved / "model.zip", device="cpu")
    norm = policy.obs_normalizer
    x = obs if norm is None else norm.normalize_obs(obs)
    np.testing.assert_allclose(np.clip(model.predict(x, deterministic=True)[0], -1, 1), policy.act(obs), atol=1e-6)
    assert (norm is not None) == (algo == "ppo")  # PPO runs with VecNormalize, SAC without

    with pytest.raises(ValueError, match="trained on"):
        SB3Policy.load(saved, "CactoPointMass-v0")
    with pytest.raises(FileNotFoundError):
        SB3Policy.load(tmp_path / "missing", TASK)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_save_compact(runs, algo, tmp_path):
    """SAC's compact policy is its actor alone (SB3's Actor.save); PPO's is its save (already small)."""
    _, policy, _, _, _ = runs[algo]
    out = policy.save_compact(tmp_path / "compact")
    files = ["actor.pth", "policy.json"] if algo == "sac" else ["model.zip", "policy.json", "vecnormalize.pkl"]
    assert sorted(p.name for p in out.iterdir()) == files
    loaded = SB3Policy.load(out, TASK)
    np.testing.assert_array_equal(loaded.act(observations()), policy.act(observations()))
    again = SB3Policy.load(loaded.save(tmp_path / "again"), TASK)  # a compact policy saves compact
    assert sorted(p.name for p in (tmp_path / "again").iterdir()) == files
    np.testing.assert_array_equal(again.act(observations()), policy.act(observations()))


@pytest.mark.parametrize("cls", [SB3PPO, SB3SAC])
def test_callback_returning_true_stops_training(cls, monkeypatch, tmp_path):
    tiny_rows(monkeypatch)
    rec = Recorder(stop_after=1)
    policy = cls().train(TASK, seed=1, budget=Budget(env_steps=10_000, checkpoints=50), callback=rec, run_dir=tmp_path)
    assert len(rec.calls) == 1
    ckpt = rec.calls[0][0]
    assert ckpt.env_steps == 200 and not ckpt.final
    assert sorted(p.name for p in tmp_path.iterdir()) == ["policy_200", "resume.json", "state_1"]
    np.testing.assert_array_equal(policy.act(observations()), rec.calls[0][2])


class _Killed(Exception):
    """The process dying (simulated: raised from the callback, so nothing after it runs)."""


@pytest.mark.parametrize("algo", ["ppo", "sac"])
@pytest.mark.parametrize("how", ["killed", "stopped"])
def test_a_stopped_run_resumes_to_the_same_checkpoints(runs, algo, how, monkeypatch, tmp_path):
    """Killed during the 2nd checkpoint's callback (it comes again), or stopped by the 1st callback returning True;
    resumed with the same command it calls back at the uninterrupted run's remaining checkpoints, counting on from
    the saved env steps, updates and training seconds."""
    tiny_rows(monkeypatch)
    baseline, _, rec, _, budget = runs[algo]
    full = [c for c, _, _ in rec.calls]
    before = []

    def callback(ckpt, policy):
        if how == "killed" and before:
            raise _Killed
        before.append(ckpt)
        return how == "stopped"

    with pytest.raises(_Killed) if how == "killed" else contextlib.nullcontext():
        type(baseline)().train(TASK, seed=0, budget=budget, callback=callback, run_dir=tmp_path)
    saved = saved_progress(tmp_path)
    assert saved.checkpoints_passed == 1 and not saved.final and saved.env_steps >= before[0].env_steps
    after = []
    type(baseline)().train(TASK, 0, budget, callback=lambda c, p: after.append(c), run_dir=tmp_path, resume=True)
    steps = [c.env_steps for c in before + after]
    assert steps == [c.env_steps for c in full] and [c.final for c in before + after] == [c.final for c in full]
    assert after[0].wall_seconds >= saved.wall_seconds and after[0].updates >= saved.updates
    if how == "killed":  # saved at the next rollout start: nothing collected is lost, the counts are the full run's
        assert [c.updates for c in before + after] == [c.updates for c in full]
    assert saved_progress(tmp_path).final
    # a finished run resumed: its final policy, no training, no callback
    done = type(baseline)().train(
        TASK, 0, budget, callback=lambda c, p: pytest.fail("called"), run_dir=tmp_path, resume=True
    )
    np.testing.assert_array_equal(
        done.act(observations()), SB3Policy.load(tmp_path / f"policy_{steps[-1]}", TASK).act(observations())
    )


def test_resume_needs_its_own_run(runs, tmp_path):
    _, _, _, run_dir, budget = runs["ppo"]
    with pytest.raises(ValueError, match="needs the run_dir"):
        SB3PPO().train(TASK, 0, budget, resume=True)
    with pytest.raises(ValueError, match="seed 0, not of sb3-ppo on CactoToy1D-v0 seed 1"):
        SB3PPO().train(TASK, 1, budget, run_dir=run_dir, resume=True)
    assert SB3PPO.resumable and SB3SAC.resumable


def test_env_steps_round_up_to_whole_vector_steps(monkeypatch):
    tiny_rows(monkeypatch)  # PPO: 4 envs
    seen = []
    SB3PPO().train(TASK, seed=0, budget=Budget(env_steps=10, checkpoints=3), callback=lambda c, p: seen.append(c))
    # targets 3, 7, 10: the first vector step passes 3, the second 7, the third ends the run at 12
    assert [(c.env_steps, c.final) for c in seen] == [(4, False), (8, False), (12, True)]


def test_wall_time_budget_stops(monkeypatch):
    tiny_rows(monkeypatch)
    rec = Recorder()
    SB3SAC().train(TASK, seed=0, budget=Budget(wall_seconds=1.0, checkpoints=2), callback=rec)
    ckpts = [c for c, _, _ in rec.calls]
    assert [c.final for c in ckpts] == [False, True]  # one at half the time, then the end
    assert 0.5 <= ckpts[0].wall_seconds < 1.0 <= ckpts[1].wall_seconds < 1.5, ckpts
    assert ckpts[1].env_steps > ckpts[0].env_steps > 0


def test_same_seed_same_policy(monkeypatch):
    tiny_rows(monkeypatch)
    budget = Budget(env_steps=120, checkpoints=1)
    a = SB3SAC().train(TASK, seed=3, budget=budget).act(observations())
    b = SB3SAC().train(TASK, seed=3, budget=budget).act(observations())
    np.testing.assert_array_equal(a, b)


def test_hyperparameters_table():
    for cls in (SB3PPO, SB3SAC):
        b = cls()
        for task_id in ("CactoToy1D-v0", "CactoPointMass-v0", "CactoReacher-v0"):
            hp = b.hyperparameters(task_id)
            assert json.loads(json.dumps(hp)) == hp  # JSON-serializable as is
            assert hp["n_envs"] >= 1 and hp["policy_kwargs"]["net_arch"]
        assert b.hyperparameters("CactoPointMass-v0")["gamma"] == 0.995  # 1 - 1/horizon, horizon 200
        with pytest.raises(gym.error.NameNotFound):
            b.hyperparameters("CactoNope-v0")
    ppo = SB3PPO().hyperparameters("CactoPointMass-v0")
    assert ppo["n_envs"] == 8 and ppo["n_steps"] == 256 and ppo["normalize"]["norm_obs"]
    assert ppo["policy_kwargs"]["net_arch"] == {"pi": [64, 64], "vf": [64, 64]}
    sac = SB3SAC().hyperparameters("CactoPointMass-v0")
    assert sac["n_envs"] == 1 and sac["learning_starts"] == 10_000 and sac["policy_kwargs"]["net_arch"] == [256, 256]
    # a task without a row gets the algorithm's defaults; task overrides merge into policy_kwargs key by key
    assert resolve_hyperparameters("sac", "Pendulum-v1")["gamma"] == 0.99


def test_registry_names():
    ppo, sac = registry.get("sb3-ppo"), registry.get("sb3-sac")
    assert isinstance(ppo, SB3PPO) and isinstance(sac, SB3SAC)
    assert (ppo.name, ppo.library, ppo.algorithm) == ("sb3-ppo", "stable-baselines3", "ppo")
    assert (sac.name, sac.algorithm) == ("sb3-sac", "sac")


@pytest.mark.parametrize("seed", [-1, 1.5, "0", True, 2**32, None])
def test_bad_seed(seed):
    with pytest.raises(ValueError, match="seed"):
        SB3SAC().train(TASK, seed=seed, budget=Budget(env_steps=10))


def test_bad_arguments():
    with pytest.raises(gym.error.NameNotFound):
        SB3PPO().train("CactoNope-v0", seed=0, budget=Budget(env_steps=10))
    with pytest.raises(TypeError, match="Budget"):
        SB3PPO().train(TASK, seed=0, budget=10)
    with pytest.raises(TypeError, match="callable"):
        SB3PPO().train(TASK, seed=0, budget=Budget(env_steps=10), callback="no")


def mean_return(policy: Policy, episodes: int = 32) -> float:
    env = gym.make_vec(TASK, num_envs=episodes, vectorization_mode="vector_entry_point")
    obs, _ = env.reset(seed=123)
    total = np.zeros(episodes)
    for _ in range(100):  # the horizon: every sub-env ends at the last step
        obs, r, *_ = env.step(policy.act(obs))
        total += r
    env.close()
    return float(total.mean())


@pytest.mark.slow
def test_sac_learns_toy1d():
    """A modest budget (the table's own Toy1D row) improves the deterministic return over the untrained policy."""
    returns = {}

    def on_checkpoint(ckpt, policy):
        if ckpt.updates == 0 or ckpt.final:
            returns.setdefault("untrained" if ckpt.updates == 0 else "final", mean_return(policy))

    SB3SAC().train(TASK, seed=0, budget=Budget(env_steps=3000, checkpoints=30), callback=on_checkpoint)
    assert returns["final"] > returns["untrained"] + 1.0, returns  # seed 0: 3.6 after 200 updates, 21.5 at the end
