"""A Brax view of every cacto Task, so Brax's own PPO/SAC trainers and TorchRL's BraxWrapper accept it.

No maths here: ``cacto_envs.functional`` gives the episode semantics; this module wraps them in
``brax.envs.State``. Importing this module registers every cacto task with Brax's registry
(``brax.envs.get_environment("CactoPointMass-v0")``), and tasks registered later are added too.

Actions are in [-1, 1]^m (what Brax's tanh-squashed policies emit), mapped linearly to the physical bounds.
``pipeline_state`` holds the ``functional.EpisodeState``; ``done`` is 1.0 at the horizon end or on divergence;
``metrics`` carry the step's ``cost`` and ``diverged`` flag.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax import envs as brax_envs
from brax.envs.base import Env, State

from cacto_envs import functional
from cacto_envs.registry import list_tasks, make_task
from cacto_envs.task import Params, Task


class CactoBraxEnv(Env):
    """A cacto Task as a ``brax.envs.Env``.

    Args:
      task_id: a registered id or a Task instance.
      params: the task's parameter pytree (default: ``task.default_params()``).
      **task_kwargs: passed to the task's factory.
    """

    def __init__(self, task_id: Task | str = "CactoPointMass-v0", params: Params | None = None, **task_kwargs):
        self.task = task_id if isinstance(task_id, Task) else make_task(task_id, **task_kwargs)
        self.params = self.task.default_params() if params is None else params

    def reset(self, rng: jax.Array) -> State:
        episode, obs = functional.reset(self.task, self.params, rng)
        zero = jnp.zeros((), jnp.float32)
        return State(
            pipeline_state=episode,
            obs=obs.astype(jnp.float32),
            reward=zero,
            done=zero,
            metrics={"cost": zero, "diverged": zero},
        )

    def step(self, state: State, action: jax.Array) -> State:
        u = functional.action_to_control(self.task, self.params, action)
        result = functional.step(self.task, self.params, state.pipeline_state, u)
        return state.replace(
            pipeline_state=result.state,
            obs=result.observation.astype(jnp.float32),
            reward=result.reward.astype(jnp.float32),
            done=result.terminated.astype(jnp.float32),
            metrics={  # update, not replace: Brax's wrappers add their own metrics
                **state.metrics,
                "cost": result.cost.astype(jnp.float32),
                "diverged": result.diverged.astype(jnp.float32),
            },
        )

    @property
    def observation_size(self) -> int:
        return self.task.observation_dim

    @property
    def action_size(self) -> int:
        return self.task.control_dim

    @property
    def backend(self) -> str:
        return "jax"  # pure-JAX task functions, no Brax physics pipeline

    @property
    def dt(self) -> float:
        return self.task.dt


def _factory(task_id: str):
    def make(**kwargs) -> CactoBraxEnv:
        return CactoBraxEnv(task_id, **kwargs)

    make.__name__ = f"CactoBraxEnv[{task_id}]"
    return make


def register_with_brax(task_id: str) -> None:
    """Add (or replace) ``task_id`` in Brax's environment registry."""
    brax_envs.register_environment(task_id, _factory(task_id))


for _task_id in list_tasks():
    register_with_brax(_task_id)
del _task_id
