"""The notebook facade ``cacto_algo.Cacto``: learn (and learn again), policy, save / load, evaluate."""

import gymnasium as gym
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_algo
from cacto_algo import Cacto

#: 16 sampled evaluation states (tests/conftest.py): the evaluations reuse the TO phases' compiled batch
pytestmark = pytest.mark.usefixtures("small_generic_eval_set")

TASK = "CactoToy1D-v0"
#: The tiny run of tests/test_cli.py (the same config: its compiled programs are reused in one pytest process).
TINY = dict(to_problems=16, batch_size=64, buffer_size=4096, updates_schedule=(10,), chunk=10)


@pytest.fixture(scope="module")
def model():
    return Cacto(TASK, algo="cacto-bic", seed=0, **TINY).learn(total_updates=20, progress=False)


def test_package_exports():
    assert cacto_algo.Cacto is Cacto
    from cacto_algo import training

    assert cacto_algo.train is training.train and cacto_algo.load_run is training.load_run


def test_bad_arguments():
    with pytest.raises(gym.error.NameNotFound, match="CactoToy1D-v0"):
        Cacto("CactoToy1d-v0")
    with pytest.raises(ValueError, match="algo"):
        Cacto(TASK, algo="ppo")
    with pytest.raises(ValueError, match="batch_size"):
        Cacto(TASK, batch_size=0)
    with pytest.raises(ValueError, match="total_updates"):
        Cacto(TASK).learn(total_updates=0)
    with pytest.raises(RuntimeError, match="learn"):
        Cacto(TASK).save("unused")


def test_policy_shapes_range_and_errors(model):
    env = gym.make(TASK)
    obs, _ = env.reset(seed=0)
    a = model.policy(obs)
    assert a.shape == env.action_space.shape and a.dtype == np.float32
    batch = np.stack([obs, obs + 0.1, obs - 0.1])
    b = model.policy(jnp.asarray(batch))
    assert b.shape == (3, *env.action_space.shape) and b.dtype == np.float32
    assert np.all(np.abs(b) <= 1.0)
    np.testing.assert_allclose(b[0], a, rtol=1e-6)
    with pytest.raises(ValueError, match="shape"):
        model.policy(np.zeros(obs.shape[0] + 1))
    with pytest.raises(ValueError, match="shape"):
        model.policy(np.zeros((2, 2, obs.shape[0])))
    with pytest.raises(ValueError, match="NaN"):
        model.policy(np.full(obs.shape, np.nan))


def test_policy_drives_a_gymnasium_episode(model):
    env = gym.make(TASK)
    obs, _ = env.reset(seed=1)
    total, steps, done = 0.0, 0, False
    while not done:
        action = model.policy(obs)
        assert env.action_space.contains(action)
        obs, reward, terminated, truncated, _ = env.step(action)
        total, steps, done = total + reward, steps + 1, terminated or truncated
    assert steps == env.unwrapped.task.horizon and np.isfinite(total)


def test_untrained_policy_acts(model):
    fresh = Cacto(TASK, **TINY)
    obs = np.zeros(fresh.task.observation_dim, np.float32)
    assert fresh.policy(obs).shape == (fresh.task.control_dim,)


def test_learn_again_continues_the_run(tmp_path, model):
    m = Cacto(TASK, seed=0, run_dir=tmp_path / "run", **TINY).learn(total_updates=10, progress=False)
    assert m.result.progress.updates == 10
    m.learn(total_updates=10, progress=False)
    assert m.result.progress.updates == 20 and m.result.progress.iteration == 2
    # a run learned in two calls is the run learned in one (resume is bit-for-bit)
    obs = np.linspace(-1.0, 1.0, 3 * m.task.observation_dim).reshape(3, -1).astype(np.float32)
    np.testing.assert_array_equal(m.policy(obs), model.policy(obs))


def test_save_load_round_trip(tmp_path, model):
    saved = model.save(tmp_path / "saved")
    assert (saved / "config.json").is_file() and (saved / "metrics.jsonl").is_file()
    assert len(list((saved / "checkpoints").iterdir())) == 1
    loaded = Cacto.load(saved)
    assert loaded.task_id == TASK and loaded.seed == 0 and loaded.config == model.config
    assert loaded.result.progress == model.result.progress
    obs = np.linspace(-2.0, 2.0, 5 * model.task.observation_dim).reshape(5, -1)
    np.testing.assert_array_equal(loaded.policy(obs), model.policy(obs))
    with pytest.raises(FileExistsError):
        model.save(saved)
    with pytest.raises(FileNotFoundError):
        Cacto.load(tmp_path / "nothing")


def test_evaluate_gives_the_eval_rows(model):
    rows = model.evaluate()
    assert set(rows) == {"policy", "naive"}
    assert rows["policy"]["mean_cost"] == pytest.approx(model.result.final_eval["policy"]["mean_cost"], rel=1e-6)
