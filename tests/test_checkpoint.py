"""Atomic, verified checkpoints (cacto_algo/checkpoint.py): bit-exact round trips, rotation, corruption detection
and the fall-back to the previous good checkpoint."""

import json
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_algo import checkpoint, training
from cacto_algo.checkpoint import CheckpointError, Progress
from cacto_algo.config import CactoConfig, NetworkConfig

TASK_ID = "CactoPointMass-v0"
CONFIG = CactoConfig.for_task(TASK_ID, buffer_size=256, network=NetworkConfig(critic_widths=(8, 8), actor_widths=(8,)))


@pytest.fixture(scope="module")
def task_and_params():
    task = cacto_envs.make_task(TASK_ID)
    return task, task.default_params()


def _randomized(state, seed):
    """The same pytree with every leaf redrawn (floats, ints, bools, the RNG key), so a round trip is non-trivial."""
    rng = np.random.default_rng(seed)

    def redraw(leaf):
        a = np.asarray(leaf)
        if a.dtype == np.bool_:
            return jnp.asarray(rng.random(a.shape) < 0.5)
        if np.issubdtype(a.dtype, np.integer):
            info = np.iinfo(a.dtype)
            return jnp.asarray(rng.integers(0, min(info.max, 2**31 - 1), a.shape, dtype=a.dtype))
        return jnp.asarray(rng.normal(size=a.shape).astype(a.dtype))

    return jax.tree_util.tree_map(redraw, state)


@pytest.fixture(scope="module")
def template(task_and_params):
    task, params = task_and_params
    return training.init_state(task, params, CONFIG, seed=0)


def _assert_same(a, b):
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    assert ta == tb and len(la) == len(lb)
    for x, y in zip(la, lb):
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(x, y)


def test_round_trip_is_bit_exact(tmp_path, template):
    state = _randomized(template, 1)
    dtypes = {np.asarray(leaf).dtype for leaf in jax.tree_util.tree_leaves(state)}
    assert {np.dtype(np.float32), np.dtype(np.bool_), np.dtype(np.int32), np.dtype(np.uint32)} <= dtypes
    prog = Progress(iteration=3, updates=1234, to_problems=48, to_failed=5, wall_seconds=12.345678901234567)
    path = checkpoint.save(tmp_path, state, prog, extra={"task": TASK_ID, "seed": 7})
    assert path.name == "ckpt_000003" and (path / "state.npz").is_file() and (path / "manifest.json").is_file()
    loaded, prog2, extra = checkpoint.load(path, template)
    _assert_same(loaded, state)
    assert prog2 == prog and isinstance(prog2.wall_seconds, float)
    assert extra == {"task": TASK_ID, "seed": 7}
    assert type(loaded) is type(state) and type(loaded.nets) is type(state.nets)
    latest, prog3, _, latest_path = checkpoint.load_latest(tmp_path, template)
    _assert_same(latest, state)
    assert prog3 == prog and latest_path == path


def test_keep_removes_older(tmp_path, template):
    states = {}
    for it in (1, 2, 3, 4):
        states[it] = _randomized(template, it)
        checkpoint.save(tmp_path, states[it], Progress(iteration=it), keep=2)
    assert [p.name for p in checkpoint.list_checkpoints(tmp_path)] == ["ckpt_000003", "ckpt_000004"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt_000003", "ckpt_000004"]  # no temporary left
    state, prog, _, _ = checkpoint.load_latest(tmp_path, template)
    _assert_same(state, states[4])
    assert prog.iteration == 4
    # the same iteration saved again (a re-run after a resume) replaces it
    checkpoint.save(tmp_path, states[1], Progress(iteration=4), keep=2)
    _assert_same(checkpoint.load(tmp_path / "ckpt_000004", template)[0], states[1])


def _two_checkpoints(tmp_path, template):
    good, bad = _randomized(template, 10), _randomized(template, 11)
    checkpoint.save(tmp_path, good, Progress(iteration=1, updates=10), keep=5)
    newest = checkpoint.save(tmp_path, bad, Progress(iteration=2, updates=20), keep=5)
    return good, newest


def _truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _flip_byte(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("damage", [_truncate, _flip_byte], ids=["truncated", "flipped-byte"])
def test_corrupt_state_is_detected_and_skipped(tmp_path, template, damage):
    good, newest = _two_checkpoints(tmp_path, template)
    damage(newest / "state.npz")
    with pytest.raises(CheckpointError, match=r"ckpt_000002.*state\.npz.*SHA-256"):
        checkpoint.load(newest, template)
    with pytest.warns(RuntimeWarning, match="ckpt_000002.*trying the previous checkpoint"):
        state, prog, _, path = checkpoint.load_latest(tmp_path, template)
    assert path.name == "ckpt_000001" and prog == Progress(iteration=1, updates=10)
    _assert_same(state, good)


def test_all_corrupt_raises(tmp_path, template):
    _, newest = _two_checkpoints(tmp_path, template)
    _truncate(newest / "state.npz")
    (tmp_path / "ckpt_000001" / "manifest.json").unlink()
    with pytest.warns(RuntimeWarning), pytest.raises(CheckpointError, match="no usable checkpoint"):
        checkpoint.load_latest(tmp_path, template)
    with pytest.raises(CheckpointError, match="manifest.json"):
        checkpoint.load(tmp_path / "ckpt_000001", template)
    with pytest.raises(CheckpointError, match="no checkpoint"):
        checkpoint.load_latest(tmp_path / "empty", template)


def test_missing_state_file(tmp_path, template):
    _, newest = _two_checkpoints(tmp_path, template)
    (newest / "state.npz").unlink()
    with pytest.raises(CheckpointError, match="state.npz is missing"):
        checkpoint.load(newest, template)


def test_unreadable_npz_with_a_matching_hash(tmp_path, template):
    """Corruption that the hash cannot see (a manifest rewritten to match a truncated file) is still a
    CheckpointError, not a zipfile error from deep inside numpy."""
    _, newest = _two_checkpoints(tmp_path, template)
    _truncate(newest / "state.npz")
    manifest = json.loads((newest / "manifest.json").read_text())
    manifest["sha256"] = checkpoint._sha256(newest / "state.npz")
    (newest / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match="unreadable state.npz"):
        checkpoint.load(newest, template)


def test_template_of_another_configuration(tmp_path, task_and_params, template):
    task, params = task_and_params
    path = checkpoint.save(tmp_path, template, Progress(iteration=1))
    deeper = CactoConfig.for_task(
        TASK_ID, buffer_size=256, network=NetworkConfig(critic_widths=(8, 8, 8), actor_widths=(8,))
    )
    with pytest.raises(CheckpointError, match="another structure"):
        checkpoint.load(path, training.init_state(task, params, deeper, seed=0))
    wider = CactoConfig.for_task(
        TASK_ID, buffer_size=256, network=NetworkConfig(critic_widths=(8, 16), actor_widths=(8,))
    )
    with pytest.raises(CheckpointError, match=r"leaf \d+ is float32\[8\], this configuration needs float32\[16\]"):
        checkpoint.load(path, training.init_state(task, params, wider, seed=0))
    bigger_buffer = CactoConfig.for_task(TASK_ID, buffer_size=512, network=CONFIG.network)
    with pytest.raises(CheckpointError, match="leaf"):
        checkpoint.load(path, training.init_state(task, params, bigger_buffer, seed=0))


def test_leftover_temporary_directory_is_ignored(tmp_path, template):
    state = _randomized(template, 3)
    checkpoint.save(tmp_path, state, Progress(iteration=5))
    leftover = tmp_path / ".ckpt_000006.tmp-12345"  # a save killed before its rename
    leftover.mkdir()
    (leftover / "state.npz").write_bytes(b"partial")
    (tmp_path / "ckpt_notanumber").mkdir()
    (tmp_path / "ckpt_000009.txt").write_text("a file, not a checkpoint")
    assert [p.name for p in checkpoint.list_checkpoints(tmp_path)] == ["ckpt_000005"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no fall-back warning: the leftover is not even tried
        loaded, prog, _, path = checkpoint.load_latest(tmp_path, template)
    assert path.name == "ckpt_000005" and prog.iteration == 5
    _assert_same(loaded, state)
    # the next save of that iteration is not disturbed by the leftover
    checkpoint.save(tmp_path, state, Progress(iteration=6))
    assert [p.name for p in checkpoint.list_checkpoints(tmp_path)] == ["ckpt_000005", "ckpt_000006"]


def test_list_checkpoints_sorts_numerically(tmp_path, template):
    for it in (10, 9, 100):
        checkpoint.save(tmp_path, template, Progress(iteration=it), keep=10)
    assert [p.name for p in checkpoint.list_checkpoints(tmp_path)] == ["ckpt_000009", "ckpt_000010", "ckpt_000100"]
    assert checkpoint.list_checkpoints(tmp_path / "missing") == []


# ---- host states (the TorchRL loop's state_dicts) ---------------------------------------------------------------


def _host_tree(seed):
    rng = np.random.default_rng(seed)
    return {
        "weights": {"layers.0.weight": rng.normal(size=(3, 2)).astype(np.float32), "flag": rng.random(4) < 0.5},
        "optimizer": {
            "state": {0: {"step": np.asarray(7.0, np.float32), "exp_avg": rng.normal(size=3)}},
            "param_groups": [{"lr": 1e-3, "betas": (0.9, 0.999), "foreach": None, "fused": True, "params": [0]}],
        },
        "rng": (rng.integers(0, 255, 16, dtype=np.uint8), "cpu"),
        "counts": [np.arange(3, dtype=np.int64), 2, "name", -0.5],
    }


def _assert_same_host(a, b):
    assert type(a) is type(b)
    if isinstance(a, dict):
        assert list(a) == list(b)
        for k in a:
            _assert_same_host(a[k], b[k])
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _assert_same_host(x, y)
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b


def test_host_state_round_trip_is_exact(tmp_path):
    tree = _host_tree(0)
    prog = Progress(iteration=2, updates=40)
    path = checkpoint.save(tmp_path, checkpoint.HostState(tree), prog, extra={"task": TASK_ID})
    loaded, prog2, extra = checkpoint.load(path)
    assert isinstance(loaded, checkpoint.HostState) and prog2 == prog and extra == {"task": TASK_ID}
    _assert_same_host(loaded.tree, tree)  # int keys, tuples, lists, scalars and every dtype come back as they were
    # the same keep-N rule and fall-back as pytree checkpoints
    for it in (3, 4):
        checkpoint.save(tmp_path, checkpoint.HostState(_host_tree(it)), Progress(iteration=it), keep=2)
    assert [p.name for p in checkpoint.list_checkpoints(tmp_path)] == ["ckpt_000003", "ckpt_000004"]
    _flip_byte(tmp_path / "ckpt_000004" / "state.npz")
    with pytest.warns(RuntimeWarning, match="ckpt_000004"):
        latest, prog3, _, _ = checkpoint.load_latest(tmp_path)
    assert prog3.iteration == 3
    _assert_same_host(latest.tree, _host_tree(3))


def test_host_and_pytree_checkpoints_are_not_mixed_up(tmp_path, template):
    host = checkpoint.save(tmp_path / "host", checkpoint.HostState(_host_tree(0)), Progress(iteration=1))
    tree = checkpoint.save(tmp_path / "tree", template, Progress(iteration=1))
    with pytest.raises(CheckpointError, match="host state"):
        checkpoint.load(host, template)
    with pytest.raises(CheckpointError, match="needs a template"):
        checkpoint.load(tree)
    with pytest.raises(TypeError, match="HostState"):
        checkpoint.save(tmp_path / "bad", checkpoint.HostState({"x": object()}), Progress(iteration=1))
