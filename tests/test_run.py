"""The run shell (cacto_algo/run.py): plain JSON, atomic writes, the seed rule, the run directory, the resume rule,
the schedule helpers; and the metrics fields of a TO phase (cacto_algo/phase.py). No training here."""

import json
import math
import types

import numpy as np
import pytest

from cacto_algo import checkpoint, run
from cacto_algo.config import CactoConfig
from cacto_algo.phase import Phase

TASK_ID = "CactoPointMass-v0"
CONFIG = CactoConfig.for_task(TASK_ID, to_problems=16, batch_size=64)


def test_json_safe():
    doc = {"a": (np.float32(1.5), np.int64(3), np.bool_(True)), "b": [float("nan"), float("inf"), -float("inf")]}
    out = run.json_safe(doc)
    assert out == {"a": [1.5, 3, True], "b": [None, None, None]}
    assert type(out["a"][0]) is float and type(out["a"][1]) is int and type(out["a"][2]) is bool
    json.dumps(out, allow_nan=False)


def test_write_json_is_atomic_and_plain(tmp_path):
    path = run.write_json(tmp_path / "x.json", {"v": math.nan, "t": (1, 2)})
    assert json.loads(path.read_text()) == {"v": None, "t": [1, 2]}
    run.write_json(path, {"v": 2})
    assert json.loads(path.read_text()) == {"v": 2}
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]  # no temporary file left behind
    with pytest.raises(TypeError):  # a value JSON cannot hold: the old file stays whole
        run.write_json(path, {"v": object()})
    assert json.loads(path.read_text()) == {"v": 2} and [p.name for p in tmp_path.iterdir()] == ["x.json"]


@pytest.mark.parametrize("seed", [0, 7, np.int64(3), 2**32 - 1])
def test_check_seed_accepts(seed):
    assert run.check_seed(seed) == int(seed) and type(run.check_seed(seed)) is int


@pytest.mark.parametrize("seed", [True, False, np.bool_(True), -1, 2**32, 1.0, "1", None])
def test_check_seed_rejects(seed):
    with pytest.raises(ValueError, match=f"seed must be.*got {seed!r}"):
        run.check_seed(seed)


def test_every_entry_point_applies_the_seed_rule():
    from cacto_algo import training
    from cacto_algo.facade import Cacto

    with pytest.raises(ValueError, match="seed"):
        training.train(TASK_ID, CONFIG, seed=True, progress=False)
    with pytest.raises(ValueError, match="seed"):
        Cacto(TASK_ID, seed=True)


def _header(config=CONFIG, seed=0):
    return {"task": TASK_ID, "seed": seed, "config": config.to_dict()}


def test_run_dir_writes_and_reads(tmp_path):
    rd = run.RunDir(tmp_path / "r")
    assert not rd.holds_run() and rd.read_metrics() == []
    rd.start(_header(), [{"iteration": 0, "x": 1.0}])
    rd.append_metrics({"iteration": 1, "x": float("nan")})
    assert rd.read_header() == json.loads(json.dumps(_header()))
    assert json.loads((rd.path / run.PROVENANCE_FILE).read_text())
    assert rd.read_metrics() == [{"iteration": 0, "x": 1.0}, {"iteration": 1, "x": None}]
    assert rd.read_metrics(1) == [{"iteration": 0, "x": 1.0}]


def test_open_run(tmp_path):
    assert run.open_run(None, TASK_ID, 0, CONFIG, resume=False) is None
    with pytest.raises(ValueError, match="run_dir"):
        run.open_run(None, TASK_ID, 0, CONFIG, resume=True)
    rd = run.open_run(tmp_path / "r", TASK_ID, 0, CONFIG, resume=True)  # nothing there yet: a new run
    assert not rd.holds_run() and not rd.path.exists()
    rd.start(_header(), [])
    checkpoint.save(rd.checkpoints, {"w": np.zeros(2)}, checkpoint.Progress(iteration=1))
    with pytest.raises(FileExistsError, match="already holds a run"):
        run.open_run(rd.path, TASK_ID, 0, CONFIG, resume=False)
    assert run.open_run(rd.path, TASK_ID, 0, CONFIG.replace(total_updates=5), resume=True).holds_run()
    with pytest.raises(ValueError, match="batch_size"):
        run.open_run(rd.path, TASK_ID, 0, CONFIG.replace(batch_size=32), resume=True)


def test_the_resume_rule_lets_the_run_section_change_and_nothing_else():
    saved = json.loads(json.dumps(_header()))
    assert set(run.RESUMABLE_FIELDS) == {"total_updates", "max_minutes", "eval_every", "keep_checkpoints", "keep_best"}
    run.check_resume(saved, TASK_ID, 0, CONFIG.replace(total_updates=1, max_minutes=2.0, eval_every=3))
    run.check_resume(saved, TASK_ID, 0, CONFIG.replace(keep_checkpoints=5, keep_best=not CONFIG.keep_best))
    with pytest.raises(ValueError, match=r"differs in td_n, batch_size"):
        run.check_resume(saved, TASK_ID, 0, CONFIG.replace(batch_size=32, td_n=3))
    with pytest.raises(ValueError, match="network"):
        run.check_resume(saved, TASK_ID, 0, CONFIG.replace(network={"critic_widths": (8,)}))
    with pytest.raises(ValueError, match="seed 1"):
        run.check_resume(saved, TASK_ID, 1, CONFIG)
    with pytest.raises(ValueError, match="CactoToy1D-v0"):
        run.check_resume(saved, "CactoToy1D-v0", 0, CONFIG)
    # a run written in the flat form of earlier versions resumes the same way
    flat = {k: (v.__dict__ if k == "network" else v) for k, v in CONFIG.flat_dict().items()}
    run.check_resume({**saved, "config": json.loads(json.dumps(flat))}, TASK_ID, 0, CONFIG.replace(total_updates=9))


def test_schedule_helpers():
    config = CONFIG.replace(updates_schedule=(10, 30), total_updates=50, eval_every=2)
    assert [run.iteration_updates(config, i, done) for i, done in ((0, 0), (1, 10), (2, 40))] == [10, 30, 10]
    assert [run.evaluates(i, 2, last=False) for i in range(4)] == [False, True, False, True]
    assert run.evaluates(2, 2, last=True)
    clock = run.Clock(before=120.0)
    assert clock.seconds() >= 120.0 and clock.out_of_time(2.0) and not clock.out_of_time(None)
    assert not run.Clock().out_of_time(1.0)
    bar = run.progress_bar(10, 3, enabled=False)
    bar.update(2)
    bar.close()


def test_phase_metrics_and_counts():
    solution = types.SimpleNamespace(
        converged=np.array([True, False, True, True]),
        iterations=np.array([3, 10, 4, 5]),
        cost=np.array([1.0, 50.0, 3.0, np.nan]),
    )
    keep = np.array([True, False, True, False])
    pick = types.SimpleNamespace(
        selected_log_variance=np.array([2.0, 4.0]),
        log_variance=np.array([1.0, 2.0, 4.0, 9.0]),
        feasible=np.array([True, True, True, False]),
    )
    ilqr = types.SimpleNamespace(max_iter=10)
    phase = Phase(1, solution, keep, None, "actor", ilqr, pick, 0.5, {"to_explored": 8}, "distribution")
    assert (phase.solved, phase.failed) == (12, 2)
    assert phase.metrics() == {
        "to_batch": 4,
        "to_success_rate": 0.5,
        "to_warm_start": "actor",
        "to_start_sampling": "biased",
        "to_start_source": "distribution",
        "to_max_iter": 10,
        "to_capped_rate": 0.25,
        "to_mean_iterations": 5.5,
        "to_mean_cost": 2.0,
        "to_explored": 8,
        "bic_selected_log_variance": 3.0,
        "bic_candidates_log_variance": 7.0 / 3.0,
    }
    none_kept = Phase(0, solution, np.zeros(4, bool), None, "naive", ilqr, None, None, {}, "distribution")
    row = none_kept.metrics()
    assert (
        row["to_mean_cost"] is None and row["to_start_sampling"] == "uniform" and "bic_selected_log_variance" not in row
    )


def test_the_end_of_an_iteration(tmp_path):
    solution = types.SimpleNamespace(
        converged=np.array([True, True]), iterations=np.array([2, 4]), cost=np.array([1.0, 3.0])
    )
    ilqr = types.SimpleNamespace(max_iter=10)
    phase = Phase(2, solution, np.array([True, False]), None, "actor", ilqr, None, 1.0, {}, "distribution")
    before = checkpoint.Progress(iteration=2, updates=30, to_problems=40, to_failed=3, wall_seconds=5.0)
    clock = run.Clock(before=5.0)
    prog, last = run.iteration_end(before, 2, phase, 20, clock, total_updates=60, stopped=False)
    assert (prog.iteration, prog.updates, prog.to_problems, prog.to_failed) == (3, 50, 42, 4)
    assert prog.wall_seconds >= 5.0 and not last
    assert run.iteration_end(before, 2, phase, 30, clock, total_updates=60, stopped=False)[1]  # the budget is spent
    assert run.iteration_end(before, 2, phase, 1, clock, total_updates=60, stopped=True)[1]  # out of time
    row = run.iteration_row(
        2,
        prog,
        phase,
        extra={"to_actor_warm_start_share": 1.0},
        seconds={"to_seconds": 1.5, "update_seconds": 2.5, "std_seconds": 0.5},
        buffer_size=99,
        means={"critic_loss": 0.25},
    )
    assert list(row)[:4] == ["iteration", "updates", "to_problems", "to_failed"]
    assert row["iteration"] == 2 and row["updates"] == 50 and row["to_batch"] == 2 and row["to_mean_cost"] == 1.0
    assert list(row)[-6:] == [
        "to_actor_warm_start_share",
        "to_seconds",
        "update_seconds",
        "std_seconds",
        "buffer_size",
        "critic_loss",
    ]
    # recorded: the wall time stamped on both, the row kept, appended to metrics.jsonl, one checkpoint saved
    rd, metrics, saved = run.RunDir(tmp_path / "r"), [], []
    rd.start({"task": TASK_ID, "seed": 0, "config": CONFIG.to_dict()}, [])
    stamped = run.record_iteration(row, prog, clock, metrics, rd, saved.append)
    assert stamped.wall_seconds >= prog.wall_seconds and row["wall_seconds"] == stamped.wall_seconds
    assert metrics == [row] and saved == [stamped]
    assert rd.read_metrics() == [json.loads(json.dumps(row))]
    # no run directory: the row is kept, nothing is written
    assert run.record_iteration(dict(row), prog, clock, metrics, None, saved.append).iteration == 3
    assert len(metrics) == 2 and len(saved) == 1
