"""The iteration-budget calibration: percentiles of the iterations to converge, and the generated table."""

import importlib.util
import sys

import numpy as np

import cacto_envs
from cacto_algo import trajopt_defaults
from cacto_algo.config import ILQRConfig
from cacto_algo.trajopt.calibration import _render_table, calibrate
from cacto_algo.trajopt_defaults import IterationBudget


def test_calibration_percentiles_are_those_of_the_solves():
    task = cacto_envs.make_task("CactoToy1D-v0")
    result = calibrate(task, n_starts=24, cap=60, seed=1)
    assert result.iterations.shape == (24,) and result.converged.all()
    assert result.budget.naive == int(np.ceil(np.percentile(result.iterations, 99)))
    assert result.budget.actor == int(np.ceil(np.percentile(result.iterations, 50)))
    assert 1 <= result.budget.actor <= result.budget.naive <= 60
    assert result.budget.converged_fraction == 1.0 and result.budget.n_starts == 24


def test_unconverged_problems_count_as_the_cap():
    # the problems of the test above (Toy1D needs up to ~14 iterations) under a cap of 2: its compiled solver
    task = cacto_envs.make_task("CactoToy1D-v0")
    result = calibrate(task, n_starts=24, cap=2, seed=1)
    assert not result.converged.all()
    assert np.all(result.iterations[~result.converged] == 2)
    assert result.budget.naive == 2


def test_generated_table_round_trips(tmp_path, monkeypatch):
    table = {"CactoX-v0": IterationBudget(naive=17, actor=5, n_starts=3, dtype="float32", converged_fraction=1.0)}
    path = tmp_path / "defaults.py"
    path.write_text(_render_table(table))
    spec = importlib.util.spec_from_file_location("generated_defaults", path)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, module)  # dataclasses look their module up there
    spec.loader.exec_module(module)
    assert module.ILQR_ITERATION_BUDGETS["CactoX-v0"].naive == 17


def test_built_in_tasks_have_calibrated_budgets():
    for task_id in [t for t in cacto_envs.list_tasks() if t.startswith("Cacto")]:
        budget = trajopt_defaults.ILQR_ITERATION_BUDGETS.get(task_id)
        assert budget is not None, (
            f"{task_id} has no calibrated budget: run python -m cacto_algo.trajopt.calibration --all --write"
        )
        assert ILQRConfig.for_task(task_id).max_iter == budget.naive
        assert ILQRConfig.for_task(task_id, warm_start="actor").max_iter == budget.actor
