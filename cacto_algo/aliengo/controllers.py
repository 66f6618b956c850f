"""The AlienGO step planner's three high-level controllers, written once: the policy alone, TO warm-started by the
policy and naive TO, the two TO controllers re-solved at every phase (model-predictive control).

A controller here is a BATCH feedback law on the planner's states: ``controller(xs [B, n]) -> us [B, m]``, the
physical controls of the phase to come (the planner's first control). Who calls it decides what a phase is:

* the planner's own LIPM walks (``cacto_envs.tasks.aliengo.outcomes.walk``, :mod:`cacto_algo.aliengo.walks`)
  pass the window states (the phase index set to j mod 2) as ``lambda xs, j: controller(xs)``;
* the hierarchy env CactoAlienGo-v0 (:mod:`cacto_algo.aliengo.episodes`) wants one Gymnasium action per
  observation: :func:`env_controller` adapts a batch controller to ``observation [n + 1] -> action [m]``.

The controllers (names as the benchmarks' result files spell them, :data:`CONTROLLERS`):

* "policy alone": u = action_to_control(clip(policy(observation(x)), -1, 1));
* "policy-warm-started TO": iLQR on the planner task from x, warm-started by the policy's closed-loop rollout over
  the planning window, its first control applied;
* "naive TO": the same from the naive warm start (the task's standing still).

Both TO controllers solve with the task's calibrated naive budget (``ILQRConfig.for_task(id, warm_start="naive")``)
unless given another config. The planning window is the task's horizon (10 phases for the planner tasks);
``horizon`` builds the same task with a longer (or shorter) window for the solves, which is how the longer-window
walks of ``benchmarks.aliengo_planner_window`` are this same code.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

import cacto_envs
from cacto_algo import evaluate, multistart
from cacto_algo.config import ILQRConfig
from cacto_algo.trajopt import ILQRSolution, solve_batch
from cacto_envs import functional

#: states [B, n] -> physical controls [B, m]
BatchController = Callable[[jax.Array], jax.Array]

POLICY_ALONE = "policy alone"
POLICY_WARM_TO = "policy-warm-started TO"
NAIVE_TO = "naive TO"
#: The three controllers' names, in the hierarchy benchmark's order.
CONTROLLERS = (POLICY_ALONE, POLICY_WARM_TO, NAIVE_TO)


def policy_alone(task, params, policy) -> BatchController:
    """The policy as a batch controller: a jitted states [B, n] -> physical controls [B, m]
    (``cacto_algo.evaluate.policy_controls``: one step of the policy's closed-loop rollout).

    Args:
      task: the planner task.
      params: its parameters.
      policy: a JAX policy, observations [B, obs_dim] -> actions [B, m] (e.g. ``TrainResult.policy()``).
    """
    return evaluate.policy_controls(task, params, policy)


class MPCController:
    """iLQR from the current states at every call, its first control returned (receding horizon).

    Args:
      task: the planner task (its dynamics and costs; its horizon is the planning window unless ``horizon``).
      params: its parameters.
      policy: warm-start every solve with this policy's closed-loop rollout over the window
        (``cacto_algo.evaluate.policy_rollout``); None: the naive warm start.
      horizon: the planning window in phases; None keeps the task's. Another value solves on
        ``cacto_envs.make_task(task.id, horizon=horizon)`` (the same dynamics and costs, a longer window).
      config: the iLQR settings; None: the task's calibrated naive budget.
      explore: also solve each state from this many random-prefix warm starts of its warm start
        (``cacto_algo.multistart``, the same iLQR settings) and keep the cheapest successful plan; 0: none.
      seed: the explorations' PRNG seed (advanced at every call).

    Attributes:
      window_task: the task the solves use.
      config: the iLQR settings in use.
      success_rates: after each call, the share of the batch's solves that succeeded (host floats).
    """

    def __init__(
        self,
        task,
        params,
        policy=None,
        horizon: int | None = None,
        config: ILQRConfig | None = None,
        explore: int = 0,
        seed: int = 0,
    ):
        if horizon is not None and (isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1):
            raise ValueError(f"horizon must be a positive int or None, got {horizon!r}")
        if isinstance(explore, bool) or not isinstance(explore, int) or explore < 0:
            raise ValueError(f"explore must be an int >= 0, got {explore!r}")
        self.explore = explore
        self._key = jax.random.PRNGKey(seed)
        same = horizon is None or horizon == task.horizon
        self.window_task = task if same else cacto_envs.make_task(task.id, horizon=horizon)
        self.params, self.policy = params, policy
        self.config = ILQRConfig.for_task(task.id, warm_start="naive") if config is None else config
        self.success_rates: list[float] = []

    def solve(self, xs: jax.Array) -> ILQRSolution:
        """The window's plans from states xs [B, n] (the whole iLQR solution)."""
        task, params = self.window_task, self.params
        us_init = None if self.policy is None else evaluate.policy_rollout(task, self.policy, xs, params)
        if self.explore:
            self._key, key = jax.random.split(self._key)
            solution, _ = multistart.solve_explored(
                task, params, xs, us_init, self.config, count=self.explore, key=key, explore_config=self.config
            )
        else:
            solution = solve_batch(task, xs, us_init, params=params, config=self.config)
        self.success_rates.append(float(np.mean(np.asarray(solution.success))))
        return solution

    def __call__(self, xs: jax.Array) -> jax.Array:
        """The first control of each plan, [B, m]."""
        return self.solve(xs).us[:, 0]


def high_level_controllers(
    task, params, policy, horizon: int | None = None, config: ILQRConfig | None = None
) -> dict[str, BatchController]:
    """The three controllers of the module docstring, by name (:data:`CONTROLLERS` order).

    Args:
      task: the planner task.
      params: its parameters.
      policy: the planner's JAX policy (observations [B, obs_dim] -> actions [B, m]).
      horizon: the TO controllers' planning window (see :class:`MPCController`).
      config: the TO controllers' iLQR settings (see :class:`MPCController`).
    """
    return {
        POLICY_ALONE: policy_alone(task, params, policy),
        POLICY_WARM_TO: MPCController(task, params, policy, horizon=horizon, config=config),
        NAIVE_TO: MPCController(task, params, None, horizon=horizon, config=config),
    }


def env_controller(task, params, controller: BatchController) -> Callable[[np.ndarray], np.ndarray]:
    """A batch controller as a CactoAlienGo-v0 agent: observation [n + 1] -> Gymnasium action [m] (numpy).

    The env's observation is the planner's observation of the measured state: the state is ``obs[:-1]``; the
    controller's control is mapped back to the action space with ``functional.control_to_action``.
    """
    to_action = jax.jit(lambda u: functional.control_to_action(task, params, u))

    def act(observation: np.ndarray) -> np.ndarray:
        return np.asarray(to_action(controller(jnp.asarray(observation[None, :-1]))[0]))

    return act


__all__ = [
    "CONTROLLERS",
    "NAIVE_TO",
    "POLICY_ALONE",
    "POLICY_WARM_TO",
    "BatchController",
    "MPCController",
    "env_controller",
    "high_level_controllers",
    "policy_alone",
]
