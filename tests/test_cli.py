"""The ``cacto`` command line: argument errors (one line, exit 2), a tiny ``cacto train`` + ``cacto eval``, the
run plots. ``main(argv)`` runs in-process (the compiled programs are shared between the tests)."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_algo import checkpoint, cli, evaluate, plots, training
from cacto_algo.config import CactoConfig
from cacto_envs import functional

#: 16 sampled evaluation states (tests/conftest.py): the evaluations reuse the TO phases' compiled batch
pytestmark = pytest.mark.usefixtures("small_generic_eval_set")

#: A run small enough for this CPU: 2 iterations of 10 updates (the second warm-started by the actor).
TINY = [
    "--updates",
    "20",
    "--to-problems",
    "16",
    "--batch-size",
    "64",
    "--buffer-size",
    "4096",
    "--updates-schedule",
    "10",
    "--chunk",
    "10",
    "--no-progress",
]
FAST_TASK = "CactoToy1D-v0"  # evaluated on 64 sampled start states: no Hard Region reference rows to solve


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    return lines[0]


# ---- bad arguments ----------------------------------------------------------------------------------------------


def test_unknown_task_is_one_line_with_close_ids(tmp_path, capsys):
    assert cli.main(["train", "CactoPointMas-v0", "--out", str(tmp_path / "r")]) == 2
    line = _error_line(capsys)
    assert line.startswith("cacto: error:") and "CactoPointMass-v0" in line
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("flag,value", [("--updates", "0"), ("--updates", "-5"), ("--minutes", "0"), ("--seed", "-1")])
def test_non_positive_budget(tmp_path, capsys, flag, value):
    assert cli.main(["train", FAST_TASK, flag, value, "--out", str(tmp_path / "r")]) == 2
    assert flag in _error_line(capsys)


def test_unknown_algo_and_bad_values_exit_2(capsys):
    assert cli.main(["train", FAST_TASK, "--algo", "ppo"]) == 2
    assert "invalid choice" in _error_line(capsys)
    assert cli.main(["train", FAST_TASK, "--updates-schedule", "10,x"]) == 2
    assert "comma-separated" in _error_line(capsys)


def test_eval_of_a_directory_that_is_not_a_run(tmp_path, capsys):
    assert cli.main(["eval", str(tmp_path)]) == 2
    assert "not a cacto run directory" in _error_line(capsys)
    assert cli.main(["eval", str(tmp_path / "missing")]) == 2
    _error_line(capsys)


def test_help_exits_0(capsys):
    assert cli.main(["train", "--help"]) == 0
    assert "--minutes" in capsys.readouterr().out


# ---- a tiny run: cacto train, then cacto eval on its directory ---------------------------------------------------


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """One tiny `cacto train --resume` into a fresh directory (--resume without a run starts one)."""
    out = tmp_path_factory.mktemp("cli") / "run"
    import io
    from contextlib import redirect_stdout

    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = cli.main(["train", FAST_TASK, "--resume", "--out", str(out), *TINY])
    return out, rc, buf.getvalue()


def test_train_writes_the_run_and_prints_the_table(tiny_run):
    out, rc, stdout = tiny_run
    assert rc == 0
    for name in ("config.json", "provenance.json", "metrics.jsonl", "eval.json", "plots/curves.png"):
        assert (out / name).is_file(), name
    assert checkpoint.list_checkpoints(out / "checkpoints")
    assert "policy (cacto-bic)" in stdout and "naive" in stdout and "mean cost" in stdout
    assert "(policy: the " in stdout  # which actor the table scores (the best on the validation set, or the newest)
    assert str(out / "plots") in stdout and str(out / "metrics.jsonl") in stdout
    doc = json.loads((out / "eval.json").read_text())
    assert doc["task"] == FAST_TASK and doc["progress"]["updates"] == 20
    # the best actor's row, and the newest one's when it is another
    assert set(doc["rows"]) - {"newest policy"} == {"policy", "naive"}
    assert doc["rows"]["policy"]["n"] == training.GENERIC_EVAL_STATES and "which" in doc["rows"]["policy"]
    saved = json.loads((out / "config.json").read_text())["config"]
    phase, budgets = saved["phase"], saved["run"]
    assert phase["to_problems"] == 16 and phase["updates_schedule"] == [10] and budgets["total_updates"] == 20


def test_train_into_an_existing_run_needs_resume(tiny_run, capsys):
    out, _, _ = tiny_run
    capsys.readouterr()
    assert cli.main(["train", FAST_TASK, "--out", str(out), *TINY]) == 2
    assert "--resume" in _error_line(capsys)
    # resuming may change the budget only
    assert cli.main(["train", FAST_TASK, "--resume", "--out", str(out), "--to-problems", "32"]) == 2
    assert "--to-problems" in _error_line(capsys)
    assert cli.main(["train", "CactoPointMass-v0", "--resume", "--out", str(out)]) == 2
    assert FAST_TASK in _error_line(capsys)
    assert cli.main(["train", FAST_TASK, "--resume", "--out", str(out), "--seed", "3"]) == 2
    assert "seed" in _error_line(capsys)


def test_eval_reevaluates_the_run(tiny_run, capsys):
    out, _, _ = tiny_run
    before = json.loads((out / "eval.json").read_text())
    (out / "eval.json").unlink()
    capsys.readouterr()
    assert cli.main(["eval", str(out), "--plots"]) == 0
    stdout = capsys.readouterr().out
    assert "policy (cacto-bic)" in stdout and "naive" in stdout and "(policy: the " in stdout
    after = json.loads((out / "eval.json").read_text())
    # the same (best) policy on the same start states: the same TO costs as the train command's table
    assert after["rows"]["policy"]["mean_cost"] == pytest.approx(before["rows"]["policy"]["mean_cost"], rel=1e-6)
    assert after["rows"]["naive"] == before["rows"]["naive"]
    assert cli.main(["eval", str(out), "--policy", "last"]) == 0
    last = json.loads((out / "eval.json").read_text())["rows"]["policy"]
    newest = before["rows"].get("newest policy", before["rows"]["policy"])
    assert last["mean_cost"] == pytest.approx(newest["mean_cost"], rel=1e-6) and "newest" in last["which"]


def test_resume_extends_the_budget(tiny_run, capsys):
    out, _, _ = tiny_run
    capsys.readouterr()
    assert cli.main(["train", FAST_TASK, "--resume", "--out", str(out), "--updates", "30", "--no-progress"]) == 0
    assert "resuming" in capsys.readouterr().out
    result = training.load_run(out)
    assert result.progress.updates == 30 and result.progress.iteration == 3
    assert [r["iteration"] for r in result.metrics] == [0, 1, 2]


def _files(directory) -> dict:
    return {str(p.relative_to(directory)): p.read_bytes() for p in sorted(directory.rglob("*")) if p.is_file()}


def test_snapshot_keeps_the_learned_state_without_the_buffer_and_continues(tiny_run, tmp_path, capsys):
    out, _, _ = tiny_run
    run = training.load_run(out)
    assert int(run.state.buffer.size) > 0
    snap = tmp_path / "snap"
    capsys.readouterr()
    assert cli.main(["snapshot", str(out), str(snap)]) == 0
    assert "MB" in capsys.readouterr().out
    kept = training.load_run(snap)
    # the networks, optimizer states, key and counters bit for bit; the buffer's shapes with no sample in it
    same = jax.tree_util.tree_map(lambda a, b: bool(np.array_equal(a, b)), run.state.nets, kept.state.nets)
    assert all(jax.tree_util.tree_leaves(same))
    assert np.array_equal(jax.random.key_data(run.state.key), jax.random.key_data(kept.state.key))
    assert kept.progress == run.progress and kept.metrics == run.metrics
    assert int(kept.state.buffer.size) == 0 and kept.state.buffer.capacity == run.state.buffer.capacity
    assert not np.any(np.asarray(kept.state.buffer.data.x))
    (ckpt,) = checkpoint.list_checkpoints(snap / "checkpoints")
    (full,) = checkpoint.list_checkpoints(out / "checkpoints")[-1:]
    buffer_bytes = sum(np.asarray(a).nbytes for a in jax.tree_util.tree_leaves(run.state.buffer))
    saved = (full / "state.npz").stat().st_size - (ckpt / "state.npz").stat().st_size
    assert saved > 0.9 * buffer_bytes
    # a snapshot goes to an empty directory only, and --init-from needs a snapshot and a fresh --out
    assert cli.main(["snapshot", str(out), str(snap)]) == 2
    assert "not an empty directory" in _error_line(capsys)
    assert cli.main(["train", FAST_TASK, "--init-from", str(out), "--out", str(tmp_path / "x")]) == 2
    assert "not a snapshot" in _error_line(capsys)
    assert cli.main(["train", FAST_TASK, "--init-from", str(snap), "--out", str(out)]) == 2
    assert "--init-from" in _error_line(capsys)
    # continuing: a new run dir that goes on from the snapshot's counters; the snapshot is not written to
    before = _files(snap)
    more = tmp_path / "more"
    budget = ["--updates", str(run.progress.updates + 10), "--no-progress", "--no-plots"]
    assert cli.main(["train", FAST_TASK, "--init-from", str(snap), "--out", str(more), *budget]) == 0
    assert "continuing" in capsys.readouterr().out
    cont = training.load_run(more)
    assert cont.progress.updates == run.progress.updates + 10
    assert cont.progress.iteration == run.progress.iteration + 1
    assert [r["iteration"] for r in cont.metrics] == list(range(run.progress.iteration + 1))
    assert int(cont.state.buffer.size) > 0  # refilled by the continuation's TO phase
    assert _files(snap) == before


# ---- the plots (on a synthetic run of a navigation task: no training needed) -------------------------------------


def _synthetic_run(task_id, tmp_path):
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    config = CactoConfig.for_task(task_id, buffer_size=1024)
    state = training.init_state(task, params, config, seed=0)
    nan = float("nan")
    rows = {
        "policy": {"mean_cost": -50.0, "best_basin_rate": 0.4, "gap_closed": 0.7},
        "naive": {"mean_cost": 14.0, "best_basin_rate": 0.1, "gap_closed": 0.0},
        "constant push": {"mean_cost": -64.0, "best_basin_rate": nan, "gap_closed": None},
    }
    metrics = [
        {"iteration": 0, "to_problems": 16, "wall_seconds": 10.0, "eval": rows},
        {"iteration": 1, "to_problems": 32, "wall_seconds": 20.0},  # not evaluated
        {"iteration": 2, "to_problems": 48, "wall_seconds": 30.0, "eval": {**rows, "policy": dict(rows["policy"])}},
    ]
    return training.TrainResult(
        task_id=task_id,
        seed=0,
        config=config,
        state=state,
        progress=checkpoint.Progress(iteration=3, updates=30, to_problems=48, wall_seconds=30.0),
        metrics=metrics,
        final_eval=rows,
        run_dir=tmp_path,
    )


@pytest.mark.slow  # 10-25 s, mostly compiling: in the slow run so that the default run fits 10 minutes
def test_value_map_and_run_plots_of_a_navigation_task(tmp_path):
    result = _synthetic_run("CactoPointMass-v0", tmp_path)
    task = cacto_envs.make_task("CactoPointMass-v0")
    params = task.default_params()
    xs, ys, v = plots.value_map(result, task, params, points=31)
    assert xs.shape == ys.shape == (31,) and v.shape == (31, 31)
    assert np.isfinite(v).all()  # the point mass can be placed anywhere
    # the critic at one grid point, by hand
    nets = result.state.nets
    x = task.rest_state_at(jnp.asarray([xs[3], ys[5]]), jax.random.PRNGKey(0), params)
    from cacto_algo import networks

    expected = networks.state_value(result.config.network, nets.critic, nets.normalizer, task, params, x)
    assert v[5, 3] == pytest.approx(float(expected), rel=1e-5, abs=1e-6)
    # the trajectory panels from given solutions (zero-control rollouts stand in for TO solutions)
    grid = evaluate.hard_region_grid(task, params)
    x0s = jnp.asarray(grid.x0s[:8])
    zero = jnp.zeros((8, task.horizon, task.control_dim))
    states = np.asarray(jax.vmap(lambda x0, us: functional.rollout(task, params, x0, us))(x0s, zero))
    fake = evaluate.WarmStartResult(
        cost=np.zeros(8), success=np.ones(8, bool), warm_start_cost=np.zeros(8), xs=states,
        us=np.asarray(zero), iterations=np.zeros(8, int), seconds=0.0,
    )  # fmt: skip
    paths = plots.write_run_plots(result, policy_solution=fake, naive_solution=fake)
    assert [p.name for p in paths] == ["value_map.png", "trajectories.png", "curves.png"]
    assert all(p.is_file() and p.stat().st_size > 10_000 for p in paths)


def test_curves_skip_unknown_scores_and_non_navigation_tasks(tmp_path):
    result = _synthetic_run("CactoToy1D-v0", tmp_path)
    curves = plots.eval_curves(result.metrics)
    np.testing.assert_array_equal(curves["to_problems"], [16, 48])
    assert np.isnan(curves["rows"]["constant push"]["gap_closed"])
    paths = plots.write_run_plots(result, out_dir=tmp_path / "p")
    assert [p.name for p in paths] == ["curves.png"]
    no_eval = dataclasses.replace(result, metrics=[{"iteration": 0, "to_problems": 16, "wall_seconds": 1.0}])
    assert plots.write_run_plots(no_eval, out_dir=tmp_path / "q") == []


# ---- the README's main command, shortened: a navigation task, its reference rows and every plot ------------------


@pytest.mark.slow
def test_train_point_mass_prints_the_reference_rows(tmp_path, capsys):
    out = tmp_path / "pm"
    assert cli.main(["train", "CactoPointMass-v0", "--out", str(out), *TINY]) == 0
    stdout = capsys.readouterr().out
    assert "Hard Region grid" in stdout
    for row in ("policy (cacto-bic)", "naive", "constant push", "side push", "best-basin R", "gap closed G"):
        assert row in stdout, row
    assert "best constant " in stdout and "best constant per point (oracle)" in stdout
    for name in ("value_map.png", "trajectories.png", "curves.png"):
        assert (out / "plots" / name).is_file()
    assert sorted((out / "plots" / "bic").glob("iteration_*.png")) and "variance maps" in stdout  # CACTO-BIC
    rows = json.loads((out / "eval.json").read_text())["rows"]
    assert set(rows) == {"policy", *evaluate.REFERENCE_ROWS}


def test_the_table_prints_the_reference_rows_and_marks_the_oracle(tmp_path, capsys):
    """print_table and eval.json on hand-made rows: every reference row present, in order; the oracle says so."""
    assert cli.TABLE_ROWS == evaluate.REFERENCE_ROWS and cli.ORACLE_ROWS == evaluate.ORACLE_ROWS
    config = CactoConfig.for_task("CactoPointMass-v0")
    result = training.TrainResult(
        task_id="CactoPointMass-v0", seed=0, config=config, state=None,
        progress=checkpoint.Progress(iteration=1, updates=10, to_problems=16, wall_seconds=3.0),
        metrics=[], final_eval={}, run_dir=tmp_path,
    )  # fmt: skip
    score = lambda c, r, g: {"mean_cost": c, "best_basin_rate": r, "gap_closed": g, "success_rate": 1.0, "n": 112}  # noqa: E731
    rows = {
        "policy": score(-70.0, 0.8, 0.95),
        "naive": score(14.07, 0.07, 0.0),
        "side push": score(-76.7, 0.88, 0.98),
        "best constant": score(-64.8, 0.5, 0.85),
        "best constant per point": score(-78.0, 0.96, 0.999),
    }
    cli.print_table(result, rows, "Hard Region grid")
    out = capsys.readouterr().out
    lines = [line.strip() for line in out.splitlines()]
    labels = ["policy (cacto-bic)", "naive", "side push", "best constant", "best constant per point (oracle)"]
    found = [next(i for i, line in enumerate(lines) if line.startswith(label + " ")) for label in labels]
    assert found == sorted(found)  # in TABLE_ROWS order, the absent constant push skipped
    assert "constant push" not in out
    assert lines[found[3]].split()[2:5] == ["-64.800", "0.500", "0.850"]
    assert lines[found[4]].split()[5:8] == ["-78.000", "0.960", "0.999"]
    assert "oracle: per point the best of the 32 held constant actions" in out
    cli._write_eval_json(result, rows, "Hard Region grid", tmp_path / "eval.json")
    doc = json.loads((tmp_path / "eval.json").read_text())
    assert set(doc["rows"]) == set(rows) and doc["oracle_rows"] == ["best constant per point"]
    # without the constant rows (an older reference): neither they nor the note
    cli.print_table(result, {k: rows[k] for k in ("policy", "naive", "side push")}, "Hard Region grid")
    assert "best constant" not in capsys.readouterr().out
