"""The AlienGO planner's high-level controllers, their LIPM walks and the hierarchy's summaries (cacto_algo.aliengo):
each controller is the map it claims to be, on a couple of rooms with a tiny iLQR budget."""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_algo import evaluate
from cacto_algo.aliengo import controllers, episodes, planner_eval, walks
from cacto_algo.config import ILQRConfig
from cacto_algo.trajopt import solve_batch
from cacto_envs import functional
from cacto_envs.tasks.aliengo import outcomes

TASK = "CactoAlienGoPlanner-v1"


def _policy(obs):
    """A fixed smooth policy: actions in (-1, 1) from the first six observation values."""
    return jnp.tanh(0.3 * obs[:, :6] - 0.1)


@pytest.fixture(scope="module")
def setup():
    task = cacto_envs.make_task(TASK)
    params = task.default_params()
    x0s = jnp.asarray(outcomes.evaluation_rooms(task, params, 2))
    tiny = ILQRConfig.for_task(TASK, warm_start="naive", max_iter=2)
    return task, params, x0s, tiny


def test_policy_alone_is_the_first_control_of_the_policy_rollout(setup):
    task, params, x0s, _ = setup
    us = controllers.policy_alone(task, params, _policy)(x0s)
    rollout = evaluate.policy_rollout(task, _policy, x0s, params)
    np.testing.assert_allclose(np.asarray(us), np.asarray(rollout[:, 0]), rtol=1e-6, atol=1e-6)
    low, high = task.control_bounds(params)
    assert bool(jnp.all((us >= low - 1e-6) & (us <= high + 1e-6)))


@pytest.mark.slow  # the planner's iLQR compiles (~2-5 min on one shared core)
def test_the_mpc_controllers_apply_the_first_control_of_their_plans(setup):
    task, params, x0s, tiny = setup
    named = controllers.high_level_controllers(task, params, _policy, config=tiny)
    assert tuple(named) == controllers.CONTROLLERS
    warm, naive = named[controllers.POLICY_WARM_TO], named[controllers.NAIVE_TO]
    expected_warm = solve_batch(
        task, x0s, evaluate.policy_rollout(task, _policy, x0s, params), params=params, config=tiny
    )
    expected_naive = solve_batch(task, x0s, None, params=params, config=tiny)
    np.testing.assert_array_equal(np.asarray(warm(x0s)), np.asarray(expected_warm.us[:, 0]))
    np.testing.assert_array_equal(np.asarray(naive(x0s)), np.asarray(expected_naive.us[:, 0]))
    assert len(warm.success_rates) == 1 and 0.0 <= warm.success_rates[0] <= 1.0
    # a longer planning window: the same task with a 12-phase horizon
    longer = controllers.MPCController(task, params, None, horizon=12, config=tiny)
    assert longer.window_task.horizon == 12 and longer.window_task.id == task.id
    assert longer.params is params and longer.config == tiny
    assert controllers.MPCController(task, params, horizon=task.horizon).window_task is task
    with pytest.raises(ValueError, match="horizon"):
        controllers.MPCController(task, params, horizon=0)


def test_env_controller_maps_the_observation_state_to_a_gymnasium_action(setup):
    task, params, x0s, _ = setup
    act = controllers.policy_alone(task, params, _policy)
    agent = controllers.env_controller(task, params, act)
    obs = np.asarray(task.observation(x0s[0], params), np.float32)
    action = agent(obs)
    expected = functional.control_to_action(task, params, act(jnp.asarray(obs[None, :-1]))[0])
    assert action.shape == (task.control_dim,)
    np.testing.assert_allclose(action, np.asarray(expected), rtol=1e-6)


def test_lipm_walks_score_every_controller_from_the_same_rooms(setup):
    task, params, x0s, _ = setup
    alone = controllers.policy_alone(task, params, _policy)
    still = task.naive_controls(x0s[0], params)[0]  # the naive warm start's control: a phase of zero duration
    named = {"policy alone": alone, "standing still": lambda xs: jnp.broadcast_to(still, (xs.shape[0], still.size))}
    rows = walks.lipm_walks(task, params, x0s, named, phases=2)
    assert list(rows) == list(named)
    for row in rows.values():
        xs, us = row["_trajectories"]
        assert xs.shape == (2, 3, task.state_dim) and us.shape == (2, 2, task.control_dim)
        np.testing.assert_array_equal(xs[:, 0], np.asarray(x0s))
        assert row["n"] == 2 and row["_success"].shape == (2,) and row["seconds"] >= 0.0
    # the policy alone's first phase: its control from the window state of phase 0
    first = alone(outcomes.window_state(task, x0s, 0))
    np.testing.assert_allclose(rows["policy alone"]["_trajectories"][1][:, 0], np.asarray(first), rtol=1e-6)
    # the hierarchy's perfect-tracking row is the same walk's outcome
    model = episodes.perfect_tracking(task, params, alone, x0s, 2)
    assert model == {k: v for k, v in rows["policy alone"].items() if k in model}
    assert walks.WALKERS == ("policy alone", "naive TO (MPC)", "policy-warm-started TO (MPC)")


def test_the_episode_summary_counts_rates_and_touchdowns():
    def episode(success, collided, fell, phases, errors):
        return {
            "success": success,
            "collided": collided,
            "fell": fell,
            "phases": phases,
            "final_distance": 0.1 * phases,
            "seconds": 1.0,
            "mean_tracking_reward": 0.5,
            "_touchdown_errors": errors,
        }

    summary = episodes.summary([episode(True, False, False, 4, [0.01, 0.08]), episode(False, True, False, 2, [0.03])])
    assert summary["success_rate"] == 0.5 and summary["collision_rate"] == 0.5 and summary["fall_rate"] == 0.0
    assert summary["mean_phases"] == 3.0 and summary["touchdowns"] == 3 and summary["n"] == 2
    assert summary["touchdown_fraction_under_5cm"] == pytest.approx(2 / 3)
    assert summary["touchdown_error_quantiles"]["0.5"] == pytest.approx(0.03)
    empty = episodes.summary([episode(False, False, True, 1, [])])
    assert empty["touchdowns"] == 0 and empty["touchdown_error_quantiles"] == {} and empty["fall_rate"] == 1.0


def test_training_curve_finds_the_first_evaluation_near_the_best(tmp_path):
    def row(t, updates, alone, to=10.0, naive=100.0):
        return {
            "wall_seconds": t,
            "updates": updates,
            "eval": {"policy": {"policy_alone_cost": alone, "mean_cost": to}, "naive": {"mean_cost": naive}},
        }

    rows = [row(1.0, 10, None), row(2.0, 20, 50.0), {"wall_seconds": 2.5, "updates": 25}, row(3.0, 30, 13.0)]
    rows.append(row(4.0, 40, 10.0))
    (tmp_path / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    curve = planner_eval.training_curve(tmp_path)
    assert curve["wall_seconds"] == [1.0, 2.0, 3.0, 4.0] and curve["policy_alone_cost"] == [None, 50.0, 13.0, 10.0]
    # best 10, naive 100: the threshold is 10 + 0.05 * 90 = 14.5, first met at t = 3
    assert curve["seconds_to_converged_policy"] == 3.0 and curve["naive_to_cost"] == 100.0
    assert curve["total_seconds"] == 4.0 and curve["total_updates"] == 40


@pytest.mark.slow  # the planner's naive-budget iLQR compiles (~30 s)
def test_plans_compare_naive_and_policy_warm_to_under_one_budget(setup):
    task, params, x0s, _ = setup
    rows = planner_eval.plans(task, params, _policy, x0s)
    assert set(rows) == {"naive TO", "policy-warm-started TO", "policy alone"}
    rollout = evaluate.policy_rollout(task, _policy, x0s, params)
    np.testing.assert_array_equal(rows["policy alone"]["_trajectories"][1], np.asarray(rollout))
    for name in ("naive TO", "policy-warm-started TO"):
        assert 0.0 <= rows[name]["to_success_rate"] <= 1.0
        assert rows[name]["mean_cost"] == pytest.approx(float(np.mean(rows[name]["_costs"])))
    assert 0.0 <= rows["policy-warm-started TO"]["better_than_naive_share"] <= 1.0
