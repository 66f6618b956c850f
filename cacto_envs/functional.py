"""Episode semantics, decided once: reset, step, autoreset, the action map, rollouts and the TO objective.

This is the ONLY module that says what an episode is; the Gymnasium, vector and Brax adapters call these pure
functions and only convert types. All functions are unbatched and jittable (``task`` is static).

  * Reward r_k = -l(x_k, u_k); at the last step (k = T - 1) it also includes -l_T(x_T). Hence the sum of the
    rewards of a control sequence equals minus its TO objective J = sum_k l(x_k, u_k) + l_T(x_T).
  * The horizon end is a true end (terminated): the state is time-augmented, nothing is left to bootstrap.
  * Policy actions a live in [-1, 1]^m and map linearly to the physical bounds; out-of-range actions are clipped.
  * A non-finite next state (diverged dynamics) terminates the episode with ``diverged = True``; the state and
    observation stay at the last finite state, so no NaN ever reaches a policy. So does a step whose cost is
    beyond the float range; its reward is then minus the largest finite float, never -inf.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from cacto_envs.task import Params, Task


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class EpisodeState:
    """The state of one episode (a pytree).

    Attributes:
      x: the task state, shape [n].
      step: the number of steps taken, int32 scalar.
      key: the PRNG key used for the next reset (advanced at each reset).
    """

    x: jax.Array
    step: jax.Array
    key: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class StepResult:
    """What one step returns (a pytree).

    Attributes:
      state: the episode state after the step.
      observation: ``task.observation`` of the new state.
      reward: -l(x_k, u_k), minus l_T(x_T) on the last step.
      terminated: True at the horizon end or when the dynamics diverged.
      diverged: True when the dynamics returned a non-finite state (the state is then kept) or the cost
        overflowed the float range.
      cost: l(x_k, u_k) (+ l_T on the last step), i.e. -reward.
    """

    state: EpisodeState
    observation: jax.Array
    reward: jax.Array
    terminated: jax.Array
    diverged: jax.Array
    cost: jax.Array


def action_to_control(task: Task, params: Params, action: jax.Array) -> jax.Array:
    """Map a policy action in [-1, 1]^m (clipped) linearly to the physical control bounds.

    The gradient with respect to the action is the map's slope inside [-1, 1] including its ends, and 0 outside
    (where the action was clipped). An action exactly at a bound (a saturated float32 tanh is 1.0) keeps the full
    slope: ``jnp.clip`` alone would halve it there (JAX splits the gradient of max/min at ties).
    """
    low, high = task.control_bounds(params)
    a = jnp.where(jnp.abs(action) <= 1.0, action, jnp.clip(action, -1.0, 1.0))
    return low + 0.5 * (a + 1.0) * (high - low)


def control_to_action(task: Task, params: Params, u: jax.Array) -> jax.Array:
    """The inverse of :func:`action_to_control` (no clipping)."""
    low, high = task.control_bounds(params)
    return 2.0 * (u - low) / (high - low) - 1.0


def reset(task: Task, params: Params, key: jax.Array) -> tuple[EpisodeState, jax.Array]:
    """Start an episode: split ``key``, draw x0 with one half, keep the other for the next reset.

    Returns:
      (state, observation).
    """
    key, subkey = jax.random.split(key)
    x0 = task.sample_initial_state(subkey, params)
    state = EpisodeState(x=x0, step=jnp.zeros((), jnp.int32), key=key)
    return state, task.observation(x0, params)


def step(task: Task, params: Params, state: EpisodeState, u: jax.Array) -> StepResult:
    """Apply the physical control u for one step (see the module docstring for the semantics)."""
    x = state.x
    x_next = task.dynamics(x, u, params)
    diverged = jnp.logical_not(jnp.all(jnp.isfinite(x_next)))
    x_next = jnp.where(diverged, x, x_next)
    k_next = state.step + 1
    at_end = k_next >= task.horizon
    cost = task.running_cost(x, u, params)
    cost = cost + jnp.where(at_end & ~diverged, task.terminal_cost(x_next, params), 0.0)
    # A cost beyond the float range (an unstable system driven far out, e.g. the AlienGO planner's LIPM under
    # random footsteps) is a divergence too: the episode ends, with the worst finite reward rather than -inf.
    overflow = jnp.logical_not(jnp.isfinite(cost))
    cost = jnp.where(overflow, jnp.finfo(jnp.result_type(cost)).max, cost)
    diverged = diverged | overflow
    new_state = EpisodeState(x=x_next, step=k_next, key=state.key)
    return StepResult(
        state=new_state,
        observation=task.observation(x_next, params),
        reward=-cost,
        terminated=at_end | diverged,
        diverged=diverged,
        cost=cost,
    )


def step_autoreset(task: Task, params: Params, state: EpisodeState, u: jax.Array) -> tuple[StepResult, jax.Array]:
    """:func:`step`, then -- in the SAME step -- reset the episode if it ended (Gymnasium's SAME_STEP mode).

    Returns:
      (result, final_observation): ``result.state`` / ``result.observation`` are those of the new episode when
      it ended (reward and flags still describe the step that ended it); ``final_observation`` is the
      observation reached by the step, before any reset.
    """
    result = step(task, params, state, u)
    fresh_state, fresh_obs = reset(task, params, result.state.key)
    done = result.terminated
    pick = lambda new, old: jnp.where(done, new, old)  # noqa: E731
    state = jax.tree_util.tree_map(pick, fresh_state, result.state)
    obs = pick(fresh_obs, result.observation)
    return dataclasses.replace(result, state=state, observation=obs), result.observation


def rollout(task: Task, params: Params, x0: jax.Array, us: jax.Array) -> jax.Array:
    """States xs [T+1, n] of the control sequence us [T, m] (physical units) from x0 [n]."""

    def body(x, u):
        x_next = task.dynamics(x, u, params)
        return x_next, x_next

    _, xs = jax.lax.scan(body, x0, us)
    return jnp.concatenate([x0[None], xs], axis=0)


def trajectory_cost(task: Task, params: Params, xs: jax.Array, us: jax.Array) -> jax.Array:
    """J = sum_k l(x_k, u_k) + l_T(x_T) for xs [T+1, n], us [T, m]."""
    running = jax.vmap(task.running_cost, in_axes=(0, 0, None))(xs[:-1], us, params)
    return jnp.sum(running) + task.terminal_cost(xs[-1], params)


def objective(task: Task, params: Params, x0: jax.Array, us: jax.Array) -> jax.Array:
    """The TO objective J(x0, us) = trajectory_cost(rollout(x0, us), us)."""
    return trajectory_cost(task, params, rollout(task, params, x0, us), us)
