"""Goal-conditioned views of the navigation tasks: the goal drawn at reset, the reward split for hindsight relabeling.

A navigation task (``tasks.navigation.NavigationTask``: the point masses, the car, the manipulator) carries its goal
as a parameter, ``params.cost.goal``; its goal-conditioned view is the same task with that parameter drawn at each
reset. Nothing here is a new formula: the dynamics, termination and costs are the task's hooks evaluated with
``params.cost.goal`` replaced (:func:`with_goal`), and the reward is split into the part that HER relabels and the
part it keeps. The Gymnasium ``GoalEnv`` over these functions is ``cacto_envs.adapters.goal_env``.

Notation (reference/tasks.md, costs.py):
  p_k = task.position(x_k)     the point the cost looks at: the achieved goal of state x_k
  g                            the desired goal (2-D), in place of the task's p_g
  s(p; g) = costs.navigation_state_cost(p, cost with goal g)
          = w_d |p - g|^2 - w_p peak(p; g) + w_ob sum_k obs_k(p)     (= l_T of a state at p: the task's own code)
  c_k = l(x_k, u_k; g) - l_T(x_k; g)                                 (the control terms: independent of g)

Reward of step k of an episode of horizon T (the fixed-goal env's, with goal g):
  r_k = -(s(p_k; g) + c_k + [k = T - 1] s(p_{k+1}; g))  =  -(l(x_k, u_k; g) + [k = T - 1] l_T(x_T; g)).
The gymnasium-robotics / Stable-Baselines3 convention computes a transition's reward from the achieved goal AFTER
the step (``compute_reward(next achieved_goal, desired_goal, info)``), while the running cost looks at p_k, the
point BEFORE it. So the step's info carries what the reward needs beyond (p_{k+1}, g): p_k
(``"previous_achieved_goal"``), c_k (``"control_cost"``) and whether the terminal cost is due (``"horizon_end"``).
:func:`goal_reward` is then the one formula of the reward, exact for any relabeled goal: the env's own reward, the
vectorized ``compute_reward`` and HER's relabeled rewards all call it.

The goal distribution (:func:`sample_goal`): the position of a state drawn from the task's own start distribution,
``position(sample_initial_state(key))``. It is feasible by construction (start states are outside every obstacle)
and reachable (it is where the system can be): for the point masses and the car, p ~ U[-15, 15]^2 outside the three
ellipses; for the manipulator, the end-effector of q ~ U[-pi, pi]^3 outside them (a disc of radius 30 m around the
base, at (-7, 0)). The papers' goals, (-7, 0) and the manipulator's (-20, 0), lie in these supports.
"""

from __future__ import annotations

import dataclasses
import functools
import re

import jax
import jax.numpy as jnp
import numpy as np

from cacto_envs import costs, functional
from cacto_envs.task import Params, Task
from cacto_envs.tasks.navigation import NavigationTask

#: the goal's dimension (a 2-D point of the obstacle field)
GOAL_DIM = 2
#: the goal's key is ``fold_in(episode key, GOAL_KEY)`` ("goal" in ASCII): independent of the start state's key
#: (``fold_in(key, 1)`` would be the same key as ``split(key)[1]``, the start state's)
GOAL_KEY = 0x676F616C
#: rewards are computed in padded batches of a multiple of this many rows (see :func:`goal_reward`)
_PAD = 64


def is_goal_task(task: Task) -> bool:
    """Whether ``task`` has a goal-conditioned view: a navigation task whose params carry ``cost.goal``."""
    return isinstance(task, NavigationTask)


def goal_view_id(task_id: str) -> str:
    """The id of the goal-conditioned view of ``task_id``: ``Name-vN`` -> ``NameGoal-vN``.

    Raises:
      ValueError: ``task_id`` is not of the form ``Name-vN``.
    """
    match = re.fullmatch(r"(.+)-(v\d+)", task_id)
    if match is None:
        raise ValueError(f"a goal view needs a task id of the form Name-vN, got {task_id!r}")
    return f"{match.group(1)}Goal-{match.group(2)}"


def check_goal_task(task: Task) -> None:
    """Raise a TypeError naming the task when it has no goal-conditioned view (:func:`is_goal_task`)."""
    if not is_goal_task(task):
        raise TypeError(
            f"{task.id} ({type(task).__name__}) is not a navigation task: only tasks built on "
            "cacto_envs.tasks.navigation.NavigationTask have a goal-conditioned view"
        )


def with_goal(params: Params, goal: jax.Array) -> Params:
    """``params`` with ``params.cost.goal`` replaced by ``goal`` [2] (every other field shared)."""
    return dataclasses.replace(params, cost=dataclasses.replace(params.cost, goal=jnp.asarray(goal, float)))


def sample_goal(task: Task, params: Params, key: jax.Array) -> jax.Array:
    """A goal [2] from the view's distribution: the position of a state from the task's start distribution."""
    return task.position(task.sample_initial_state(key, params), params)


def goal_is_feasible(params: Params, goal: jax.Array) -> jax.Array:
    """True when ``goal`` [2] is outside every obstacle ellipse (reachability is not checked: a far goal is a
    legal goal that the system cannot reach)."""
    c = params.cost
    return costs.outside_obstacles(jnp.asarray(goal, float), c.obstacle_centers, c.obstacle_axes)


def state_cost(params: Params, p: jax.Array, goal: jax.Array) -> jax.Array:
    """s(p; g): the navigation state cost of the point p [2] with goal g [2] (the task's terminal cost at p)."""
    return costs.navigation_state_cost(p, with_goal(params, goal).cost)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class GoalStep:
    """What one step of the goal view returns (a pytree).

    Attributes:
      result: the fixed-goal step (``functional.step`` with the episode's goal): next state, observation,
        terminated, diverged, reward and cost.
      achieved_goal: p_{k+1}, the position of the next state, shape [2].
      previous_achieved_goal: p_k, the position before the step, shape [2].
      control_cost: c_k = l(x_k, u_k; g) - l_T(x_k; g), the goal-independent part of the running cost.
      horizon_end: whether the terminal cost l_T(x_T; g) is part of this step's cost (the last step, not diverged).
    """

    result: functional.StepResult
    achieved_goal: jax.Array
    previous_achieved_goal: jax.Array
    control_cost: jax.Array
    horizon_end: jax.Array


def reset(task: Task, params: Params, key: jax.Array, goal: jax.Array | None = None):
    """Start an episode of the goal view: the fixed-goal reset (``functional.reset``), then a goal.

    The goal is drawn with :func:`sample_goal` unless given, from ``fold_in(key, GOAL_KEY)``: the episode chain and the
    start state are the fixed-goal env's for the same key.

    Returns:
      (state, observation, goal): the ``functional.EpisodeState``, ``task.observation(x0)`` and the goal [2].
    """
    state, obs = functional.reset(task, params, key)
    if goal is None:
        goal = sample_goal(task, params, jax.random.fold_in(key, GOAL_KEY))
    return state, obs, jnp.asarray(goal, float)


def step(task: Task, params: Params, state: functional.EpisodeState, u: jax.Array, goal: jax.Array) -> GoalStep:
    """One step of the goal view with the physical control u: ``functional.step`` of the task with goal ``goal``,
    plus the pieces of the reward split (module docstring)."""
    pg = with_goal(params, goal)
    x = state.x
    result = functional.step(task, pg, state, u)
    control = task.running_cost(x, u, pg) - task.terminal_cost(x, pg)
    horizon_end = (result.state.step >= task.horizon) & ~result.diverged
    return GoalStep(
        result=result,
        achieved_goal=task.position(result.state.x, pg),
        previous_achieved_goal=task.position(x, pg),
        control_cost=control,
        horizon_end=horizon_end,
    )


@functools.cache
def _reward_kernel(task: Task):
    def one(params, achieved, desired, previous, control, horizon_end):
        terminal = jnp.where(horizon_end, state_cost(params, achieved, desired), 0.0)
        return -(state_cost(params, previous, desired) + control + terminal)

    return jax.jit(jax.vmap(one, in_axes=(None, 0, 0, 0, 0, 0)))


def goal_reward(
    task: Task, params: Params, achieved_goal, desired_goal, previous_achieved_goal, control_cost, horizon_end
):
    """The reward r = -(s(p_prev; g) + c + [horizon_end] s(p; g)) of a batch of transitions (numpy in and out).

    Args:
      task, params: the navigation task and its params (the goal field is ignored: ``desired_goal`` replaces it).
      achieved_goal: p, the achieved goal after the step, [B, 2].
      desired_goal: g, [B, 2].
      previous_achieved_goal: p_prev, the achieved goal before the step, [B, 2].
      control_cost: c, [B].
      horizon_end: whether the terminal cost is due, [B] (bool).

    Returns:
      float64 [B] (computed in float32, the envs' precision). The batch is padded to a multiple of 64 rows: XLA's CPU
      kernels vectorize over the rows, and a bare ``vmap`` over batches of different sizes can differ in the last
      bit for the same row (measured); with the padding a transition's reward is the same number whatever the batch
      it is computed in (the checkers compare them exactly).
    """
    cols = [np.asarray(a, np.float32) for a in (achieved_goal, desired_goal, previous_achieved_goal, control_cost)]
    cols.append(np.asarray(horizon_end, bool))
    n = cols[0].shape[0]
    size = _PAD * max(1, -(-n // _PAD))
    padded = [np.concatenate([c, np.zeros((size - n, *c.shape[1:]), c.dtype)]) for c in cols]
    return np.asarray(_reward_kernel(task)(params, *padded), np.float64)[:n]


def position_reads_observation(task: Task, params: Params, samples: int = 8, seed: int = 0) -> bool:
    """Whether ``task.position`` applied to an observation gives the position of the state it observes, on
    ``samples`` start states (true for every navigation task here: their observations begin with the state
    components the position reads). A policy that is given observations only (the evaluation's rollouts) can then
    build its own achieved goal (:func:`achieved_goal_of_observations`)."""
    if task.observation_dim < task.state_dim:
        return False
    from_state, from_obs = _positions_both_ways(task, params, jax.random.split(jax.random.PRNGKey(seed), samples))
    return bool(jnp.allclose(from_state, from_obs, rtol=1e-5, atol=1e-5))


@functools.partial(jax.jit, static_argnames=("task",))
def _positions_both_ways(task: Task, params: Params, keys: jax.Array):
    xs = jax.vmap(task.sample_initial_state, in_axes=(0, None))(keys, params)
    obs = jax.vmap(task.observation, in_axes=(0, None))(xs, params)
    position = jax.vmap(task.position, in_axes=(0, None))
    return position(xs, params), position(obs[:, : task.state_dim], params)


def achieved_goal_of_observations(task: Task, params: Params, obs: np.ndarray) -> np.ndarray:
    """The achieved goals [B, 2] of observations [B, obs_dim] (``task.position`` of their first n components; valid
    where :func:`position_reads_observation` holds)."""
    obs = jnp.asarray(obs, jnp.float32)[:, : task.state_dim]
    return np.asarray(_positions(task, params, obs), np.float32)


@functools.partial(jax.jit, static_argnames=("task",))
def _positions(task: Task, params: Params, xs: jax.Array) -> jax.Array:
    return jax.vmap(task.position, in_axes=(0, None))(xs, params)


__all__ = [
    "GOAL_DIM",
    "GoalStep",
    "is_goal_task",
    "goal_view_id",
    "check_goal_task",
    "with_goal",
    "sample_goal",
    "goal_is_feasible",
    "state_cost",
    "reset",
    "step",
    "goal_reward",
    "position_reads_observation",
    "achieved_goal_of_observations",
]
