"""The goal-conditioned views (cacto_envs/goal.py, cacto_envs/adapters/goal_env.py): the reward is the task's own
cost with the episode's goal, ``compute_reward`` is vectorized and exact, the checkers pass, input is validated.

The point mass runs in the default run; the other navigation tasks' cases are slow (their compilation)."""

from __future__ import annotations

import functools
import pickle
import re
import warnings

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_envs import functional, goal

GOAL_IDS = {
    "CactoPointMass-v0": "CactoPointMassGoal-v0",
    "CactoSingleIntegrator-v0": "CactoSingleIntegratorGoal-v0",
    "CactoDubinsCar-v0": "CactoDubinsCarGoal-v0",
    "CactoManipulator-v0": "CactoManipulatorGoal-v0",
}
TASKS = [t if t == "CactoPointMass-v0" else pytest.param(t, marks=pytest.mark.slow) for t in GOAL_IDS]
ALLOWED = (r"A Box observation space m(in|ax)imum value is -?infinity", r"We detected your env to be a GoalEnv")


@functools.partial(jax.jit, static_argnames=("task",))
def _task_costs(task, params, x0, actions):
    """The task's own costs of each step (l(x_k, u_k), plus l_T(x_T) on the last) and the states, by its hooks."""
    us = jax.vmap(functional.action_to_control, in_axes=(None, None, 0))(task, params, actions)
    xs = functional.rollout(task, params, x0, us)
    running = jax.vmap(task.running_cost, in_axes=(0, 0, None))(xs[:-1], us, params)
    positions = jax.vmap(task.position, in_axes=(0, None))(xs, params)
    return running.at[-1].add(task.terminal_cost(xs[-1], params)), positions


#: s(p; g) jitted (eager, its many small ops would each compile once)
_state_cost = jax.jit(goal.state_cost)
_goal_is_feasible = jax.jit(goal.goal_is_feasible)


def _episode(env, actions, seed=0, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    steps = [(obs, None, None, None, None)]
    for a in actions:
        obs, r, terminated, truncated, info = env.step(a)
        steps.append((obs, r, terminated, truncated, info))
        if terminated:
            break
    return steps


def test_every_navigation_task_has_a_goal_view_and_no_other_task_does():
    # the built-in ids only: other test files may have registered third-party tasks in this process
    assert [g for g in cacto_envs.list_goal_views() if g.startswith("Cacto")] == sorted(GOAL_IDS.values())
    for task_id in (t for t in cacto_envs.list_tasks() if t.startswith("Cacto")):
        spec = cacto_envs.task_spec(task_id)
        assert spec.goal_id == GOAL_IDS.get(task_id), task_id
    assert cacto_envs.goal_view_id("CactoPointMass-v0") == "CactoPointMassGoal-v0"
    with pytest.raises(ValueError, match="Name-vN"):
        cacto_envs.goal_view_id("NoVersion")
    with pytest.raises(TypeError, match="not a navigation task"):
        from cacto_envs.adapters.goal_env import CactoGoalEnv

        CactoGoalEnv("CactoToy1D-v0")


@pytest.mark.parametrize("task_id", TASKS)
def test_reward_is_minus_the_tasks_running_cost_with_the_episodes_goal(task_id):
    """r_k = -l(x_k, u_k; g), the last step also -l_T(x_T; g), for a drawn goal (the task's hooks with the goal g)."""
    env = gym.make(GOAL_IDS[task_id]).unwrapped
    task, params = env.task, env.params
    actions = np.random.default_rng(1).uniform(-1.1, 1.1, (task.horizon, task.control_dim)).astype(np.float32)
    steps = _episode(env, actions, seed=3)
    g = steps[0][0]["desired_goal"]
    assert not np.allclose(g, params.cost.goal)
    pg = goal.with_goal(params, g)
    env.reset(seed=3)  # the same start state and goal again
    costs, positions = _task_costs(task, pg, jnp.asarray(env.state), jnp.asarray(actions))
    for k, (obs, r, terminated, _, info) in enumerate(steps[1:]):
        np.testing.assert_allclose(r, -float(costs[k]), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(obs["achieved_goal"], positions[k + 1], rtol=1e-4, atol=1e-4)
        assert terminated == (k == task.horizon - 1) and not info["diverged"]
        assert env.compute_terminated(obs["achieved_goal"], obs["desired_goal"], info) == terminated
    assert len(steps) == task.horizon + 1


@pytest.mark.slow
@pytest.mark.parametrize("task_id", list(GOAL_IDS))
def test_at_the_papers_goal_the_goal_view_is_the_fixed_goal_env(task_id):
    """Same seed, same actions, the goal given as the task's own: the fixed-goal env's observations, rewards and
    flags, step for step; the picture draws the episode's goal."""
    env = gym.make(GOAL_IDS[task_id], render_mode="rgb_array").unwrapped
    fixed = gym.make(task_id).unwrapped
    actions = np.random.default_rng(1).uniform(-1.1, 1.1, (fixed.task.horizon, fixed.task.control_dim))
    steps = _episode(env, actions.astype(np.float32), seed=5, options={"goal": np.asarray(env.params.cost.goal)})
    ref = _episode(fixed, actions.astype(np.float32), seed=5)
    np.testing.assert_array_equal(steps[0][0]["observation"], ref[0][0])
    for (obs, r, term, trunc, _), (o, r_ref, term_ref, trunc_ref, _) in zip(steps[1:], ref[1:]):
        np.testing.assert_allclose(obs["observation"], o, rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(r, r_ref, rtol=1e-5, atol=1e-6)
        assert (term, trunc) == (term_ref, trunc_ref)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[-1] == 3


@pytest.mark.parametrize("task_id", TASKS)
def test_compute_reward_vectorized_equals_per_sample_and_relabels_exactly(task_id):
    """A batch of transitions with relabeled goals: the batched reward equals the per-sample one exactly, whatever the
    batch size, and each equals minus the task's cost of that transition with the relabeled goal."""
    env = gym.make(GOAL_IDS[task_id]).unwrapped
    task, params = env.task, env.params
    actions = np.random.default_rng(2).uniform(-1, 1, (task.horizon, task.control_dim)).astype(np.float32)
    steps = _episode(env, actions, seed=7)[1:]
    achieved = np.stack([s[0]["achieved_goal"] for s in steps])
    infos = np.array([s[4] for s in steps])  # an object array, as HerReplayBuffer passes them
    relabeled = achieved[np.random.default_rng(3).integers(0, len(steps), len(steps))]  # goals from the episode
    batch = env.compute_reward(achieved, relabeled, infos)
    assert batch.shape == (len(steps),) and batch.dtype == np.float64
    single = np.array([env.compute_reward(a, g, i) for a, g, i in zip(achieved, relabeled, infos)])
    np.testing.assert_array_equal(batch, single)
    for size in (1, 3, 65):
        np.testing.assert_array_equal(
            env.compute_reward(achieved[:size], relabeled[:size], list(infos[:size])), batch[:size]
        )
    last = len(steps) - 1
    for k in (1, 57, last):  # the task's own cost of transition k with the relabeled goal g
        g, p_prev = relabeled[k], infos[k]["previous_achieved_goal"]
        np.testing.assert_array_equal(p_prev, achieved[k - 1])
        expected = _state_cost(params, p_prev, g) + infos[k]["control_cost"]
        expected = expected + (_state_cost(params, achieved[k], g) if k == last else 0.0)
        np.testing.assert_allclose(batch[k], -float(expected), rtol=1e-5, atol=1e-6)
    # the split: the terminal cost is the state cost of the task's terminal hook
    x = jnp.asarray(env.state)
    np.testing.assert_allclose(
        _state_cost(params, achieved[-1], relabeled[0]),
        jax.jit(task.terminal_cost)(x, goal.with_goal(params, relabeled[0])),
        rtol=1e-6,
    )


def test_compute_reward_rejects_bad_input():
    env = gym.make("CactoPointMassGoal-v0").unwrapped
    obs, _ = env.reset(seed=0)
    obs, r, *_, info = env.step(np.zeros(2, np.float32))
    ag, dg = obs["achieved_goal"], obs["desired_goal"]
    assert env.compute_reward(ag, dg, info) == r
    with pytest.raises(KeyError, match="copy_info_dict=True"):
        env.compute_reward(ag[None], dg[None], [{}])
    with pytest.raises(ValueError, match="shape"):
        env.compute_reward(ag, dg[None], info)
    with pytest.raises(ValueError, match="2 info dicts"):
        env.compute_reward(np.stack([ag, ag]), np.stack([dg, dg]), [info])
    with pytest.raises(TypeError, match="one info dict"):
        env.compute_reward(ag, dg, [info])
    assert env.compute_truncated(ag, dg, info) is False
    np.testing.assert_array_equal(env.compute_truncated(ag[None], dg[None], [info]), [False])


def test_reset_options_goal_and_x0_are_validated():
    env = gym.make("CactoPointMassGoal-v0").unwrapped
    obs, _ = env.reset(seed=0, options={"goal": [-7.0, 0.0], "x0": [10.0, 1.0, 0.0, 0.0, 0.0]})
    np.testing.assert_array_equal(obs["desired_goal"], [-7.0, 0.0])
    np.testing.assert_array_equal(obs["achieved_goal"], [10.0, 1.0])
    np.testing.assert_array_equal(env.goal, [-7.0, 0.0])
    for bad, match in (
        ({"goal": [1.0, 2.0, 3.0]}, re.escape("options['goal'] must have shape (2,)")),
        ({"goal": [np.nan, 0.0]}, "NaN"),
        ({"goal": [-2.0, 0.0]}, "inside an obstacle"),
        ({"x0": [0.0, 1.0]}, re.escape("options['x0'] must have shape (5,)")),
        ({"target": [0.0, 0.0]}, "unknown reset options"),
    ):
        with pytest.raises(ValueError, match=match):
            env.reset(options=bad)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([np.nan, 0.0]))


def test_goals_are_feasible_seeded_and_the_start_state_is_the_fixed_envs():
    env = gym.make("CactoPointMassGoal-v0").unwrapped
    fixed = gym.make("CactoPointMass-v0").unwrapped
    goals = []
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(obs["observation"], fixed.reset(seed=seed)[0])
        goals.append(obs["desired_goal"])
        assert bool(_goal_is_feasible(env.params, obs["desired_goal"]))
        assert np.all(np.abs(obs["desired_goal"]) <= 15.0)
        assert not np.array_equal(obs["desired_goal"], obs["achieved_goal"])
    np.testing.assert_array_equal(env.reset(seed=4)[0]["desired_goal"], goals[4])
    assert len({tuple(g) for g in goals}) == 20
    clone = pickle.loads(pickle.dumps(env))
    a = np.array([0.3, -0.2], np.float32)
    np.testing.assert_array_equal(clone.step(a)[0]["observation"], env.step(a)[0]["observation"])


@pytest.mark.parametrize("task_id", TASKS)
def test_gymnasium_and_stable_baselines3_checkers(task_id):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make(GOAL_IDS[task_id]).unwrapped)
        sb3_check_env(gym.make(GOAL_IDS[task_id]).unwrapped, warn=True)
    unexpected = [str(w.message) for w in caught if not any(re.search(p, str(w.message)) for p in ALLOWED)]
    assert not unexpected, unexpected


@pytest.mark.slow
@pytest.mark.parametrize("task_id", list(GOAL_IDS))
def test_the_policys_achieved_goal_is_read_from_the_observation(task_id):
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    assert goal.position_reads_observation(task, params)
    env = gym.make(GOAL_IDS[task_id]).unwrapped
    obs = np.stack([env.reset(seed=s)[0]["observation"] for s in range(3)])
    achieved = np.stack([env.reset(seed=s)[0]["achieved_goal"] for s in range(3)])
    np.testing.assert_allclose(goal.achieved_goal_of_observations(task, params, obs), achieved, rtol=1e-6, atol=1e-6)
