"""The Task contract: one control problem, written once as pure JAX functions.

A task is a frozen (hashable) object with static fields and a ``params`` pytree (weights, masses, obstacle
arrays) that can be batched or differentiated. Every method is pure, jittable and UNBATCHED: batch with
``jax.vmap``. Everything else in cacto -- the Gymnasium env, the vector env, the Brax env, the CasADi
functions, iLQR, the CACTO actor and critic targets -- is a view of these functions.

Notation:
  n = state_dim (the last state component is the time t), m = control_dim, T = horizon (steps), dt (seconds).
  x [n], u [m] (physical units), xs [T+1, n], us [T, m].

To add a task, subclass :class:`Task` (a frozen dataclass), implement the abstract methods, and call
``cacto_envs.register_task(MyTask)``; see docs/envs.md.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any, ClassVar

import jax
import jax.numpy as jnp

Params = Any  # any pytree of arrays


@dataclasses.dataclass(frozen=True)
class Task(abc.ABC):
    """Base class of every cacto task.

    Subclasses are frozen dataclasses whose fields are the static description of the task. The five static
    fields below must be given (as dataclass fields with defaults) by each concrete task:

    Attributes:
      id: the registered Gymnasium id, e.g. ``"CactoPointMass-v0"``.
      state_dim: n, the state dimension, time t included (t is the last component).
      control_dim: m, the control dimension.
      horizon: T, the number of control steps of an episode (a true end: the state is time-augmented).
      dt: the time step in seconds.
    """

    id: str
    state_dim: int
    control_dim: int
    horizon: int
    dt: float

    #: Tasks whose cost looks at a 2-D point in the CACTO obstacle field set this to True and implement
    #: :meth:`position`; render.py then draws obstacles, goal and the point's path.
    navigation: ClassVar[bool] = False
    #: Tasks with an MJCF model of their own (cacto_envs/assets/<name>) set this; render.py then draws the state
    #: with MuJoCo (see cacto_envs/mujoco_render.py for the qpos/qvel convention).
    mjcf_asset: ClassVar[str | None] = None

    # ---- the hooks -------------------------------------------------------------------------------------
    @abc.abstractmethod
    def default_params(self) -> Params:
        """The task's default parameter pytree."""

    @abc.abstractmethod
    def dynamics(self, x: jax.Array, u: jax.Array, params: Params) -> jax.Array:
        """Discrete-time dynamics x_{k+1} = f(x_k, u_k); the state ends with t and t' = t + dt."""

    @abc.abstractmethod
    def running_cost(self, x: jax.Array, u: jax.Array, params: Params) -> jax.Array:
        """l(x, u), a scalar. The reward of a step is -l."""

    @abc.abstractmethod
    def terminal_cost(self, x: jax.Array, params: Params) -> jax.Array:
        """l_T(x_T), a scalar, paid once at the horizon end."""

    @abc.abstractmethod
    def sample_initial_state(self, key: jax.Array, params: Params) -> jax.Array:
        """A start state x0 from the task's start distribution; always feasible (see :meth:`is_feasible`)."""

    @abc.abstractmethod
    def control_bounds(self, params: Params) -> tuple[jax.Array, jax.Array]:
        """(low, high), each shape [m], in physical units."""

    def is_feasible(self, x: jax.Array, params: Params) -> jax.Array:
        """Whether x is an admissible state (e.g. outside every obstacle). Default: always."""
        del x, params
        return jnp.asarray(True)

    def naive_controls(self, x0: jax.Array, params: Params) -> jax.Array:
        """The naive warm start of TO from x0: the controls [T, m] a solver starts from when nothing better is
        known (no policy, no heuristic). Default: zero controls. A task overrides it only where the zero rollout
        is useless (the AlienGO planner: its LIPM diverges under zero controls, so it stands still instead)."""
        del params
        return jnp.zeros((self.horizon, self.control_dim), jnp.result_type(x0, float))

    def restart_state(self, x: jax.Array, params: Params) -> jax.Array:
        """A state x met along a trajectory, as the equivalent start state at time 0 (CACTO's start states from the
        actor's visited states, ``CactoConfig.start_source == "actor"``). Default: x with its time set to 0. A task
        whose dynamics or cost read the time's value overrides it with a state at time 0 that is the same problem
        (the AlienGO planner: the stance pair's parity, by mirroring the room)."""
        del params
        return x.at[-1].set(0.0)

    def observation(self, x: jax.Array, params: Params) -> jax.Array:
        """What a policy sees of x. Default: x itself."""
        del params
        return x

    def position(self, x: jax.Array, params: Params) -> jax.Array:
        """The 2-D point the cost looks at (navigation tasks only)."""
        raise NotImplementedError(f"{type(self).__name__} is not a navigation task")

    # ---- derived, never overridden ---------------------------------------------------------------------
    @property
    def observation_dim(self) -> int:
        """Length of :meth:`observation`'s output (found by tracing, no computation)."""
        shape = jax.eval_shape(
            self.observation, jax.ShapeDtypeStruct((self.state_dim,), jnp.float32), self.default_params()
        ).shape
        return int(shape[0])


def rejection_sample(key: jax.Array, draw, accept, max_tries: int = 64) -> jax.Array:
    """Draw ``draw(key)`` until ``accept(x)``, inside jit (a bounded ``while_loop``).

    Used by tasks whose start distribution is "uniform, infeasible ones rejected". The loop stops after
    ``max_tries`` draws; with the tasks here the acceptance rate is above 50%, so the chance of returning an
    infeasible draw is below 2^-64. The returned state is the last draw.
    """

    def cond(carry):
        _, x, tries = carry
        return jnp.logical_and(jnp.logical_not(accept(x)), tries < max_tries)

    def body(carry):
        key, _, tries = carry
        key, subkey = jax.random.split(key)
        return key, draw(subkey), tries + 1

    key, subkey = jax.random.split(key)
    _, x, _ = jax.lax.while_loop(cond, body, (key, draw(subkey), jnp.asarray(1)))
    return x
