"""Trot plans from the step planner's own walks: a pool to train the tracker on the phases the hierarchy asks of it.

The tracker trained on ``trot_plan.random_plan`` alone falls on the planner's phases in the hierarchy (38-40% of
the episodes, where it never falls on random plans: docs/aliengo.md, "The quadruped"). A pool holds plans of what
the planner does from the hierarchy's start:

  1. a start state of the planner task (its room), the robot at rest at the home pose with its trunk at the CoM:
     CoM velocity 0 and the stance offsets of the home feet (``hierarchy.measured_state``, as the hierarchy's
     reset measures it);
  2. a receding-horizon walk of ``n_phases`` phases of a controller on the planner's LIPM (``outcomes.walk``: the
     planner policy, or TO), each phase a fresh window with the right stance pair, as in the hierarchy;
  3. the walk as a TrotPlan (``trot_plan.from_planner_rollout``: the exact LIPM flow as the trunk reference, the
     planned footholds), moved so that it starts at the origin (where the tracking env resets the robot);
  4. walks whose LIPM fell (``outcomes.outcome``: the CoM speed past FALL_SPEED, or not finite) are dropped;
     collisions are kept (the tracker knows no room).

A pool is a TrotPlan with a leading plan axis [N, ...]; ``save`` / ``load`` write and read it as one .npz;
``AlienGoTrackingVectorEnv(plan_pool=..., pool_fraction=...)`` draws its plans from it.
"""

from __future__ import annotations

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np

from cacto_envs.tasks.aliengo import hierarchy, outcomes, trot_plan


def at_rest(task, params, x0: jax.Array) -> jax.Array:
    """The planner state of the robot standing at rest at the home pose with its trunk at x0's CoM, in x0's room
    (the hierarchy's reset)."""
    com = task.split(jnp.asarray(x0), params).com
    scene = hierarchy.scene_of(task, params, x0)
    return hierarchy.measured_state(task, params, com, jnp.zeros(2, com.dtype), trot_plan.home_feet(com), scene, 0)


def shifted(plan: trot_plan.TrotPlan, offset) -> trot_plan.TrotPlan:
    """The plan moved by ``offset`` [2] (every xy: base, feet, CoP; velocities and durations unchanged)."""
    offset = jnp.asarray(offset, plan.base.dtype)
    return dataclasses.replace(plan, base=plan.base + offset, feet=plan.feet + offset, cop=plan.cop + offset)


def planner_plans(task, params, controller, x0s, n_phases: int) -> tuple[trot_plan.TrotPlan, np.ndarray]:
    """Plans of ``controller``'s walks from the rooms of ``x0s`` [B, n] (see the module docstring).

    Args:
      task, params: a step-planner task (CactoAlienGoPlanner-v0 or -v1) and its params.
      controller: as for ``outcomes.walk``: (window states [B, n], phase j) -> physical controls [B, m].
      x0s: planner start states [B, n] (their rooms and CoMs; velocities and offsets are replaced by rest).
      n_phases: phases per plan (the tracking env's ``config.plan.n_phases``, so pool and random plans share
        their shapes).

    Returns:
      (the kept plans [K, ...] starting at the origin, kept [B] bool: the walk did not fall).
    """
    if n_phases < 1:
        raise ValueError(f"n_phases must be >= 1, got {n_phases}")
    x0s = jnp.asarray(x0s)
    if x0s.ndim != 2 or x0s.shape[1] != task.state_dim:
        raise ValueError(f"x0s must have shape [B, {task.state_dim}], got {x0s.shape}")
    starts = jnp.stack([at_rest(task, params, x) for x in x0s])
    xs, us = outcomes.walk(task, params, starts, controller, n_phases)
    fell = np.asarray(outcomes.outcome(task, params, jnp.asarray(xs), jnp.asarray(us)).fell)
    plans = jax.vmap(lambda x, u: trot_plan.from_planner_rollout(task, x, u, params))(jnp.asarray(xs), jnp.asarray(us))
    plans = jax.vmap(lambda p, c: shifted(p, -c))(plans, plans.base[:, 0])
    finite = np.all(
        np.stack([np.all(np.isfinite(np.asarray(a)).reshape(a.shape[0], -1), axis=1) for a in jax.tree.leaves(plans)]),
        axis=0,
    )
    kept = ~fell & finite
    return jax.tree.map(lambda a: a[np.nonzero(kept)[0]], plans), kept


def size(pool: trot_plan.TrotPlan) -> int:
    """The number of plans in a pool."""
    return int(pool.durations.shape[0])


def save(path: str | os.PathLike, pool: trot_plan.TrotPlan) -> None:
    """Write a pool as one .npz (atomically: a temporary file, then a rename)."""
    path = os.fspath(path)
    tmp = path + ".tmp.npz"
    np.savez(tmp, **{f.name: np.asarray(getattr(pool, f.name)) for f in dataclasses.fields(pool)})
    os.replace(tmp, path)


def load(path: str | os.PathLike) -> trot_plan.TrotPlan:
    """Read a pool written by :func:`save`."""
    with np.load(os.fspath(path)) as data:
        fields = {f.name: np.asarray(data[f.name]) for f in dataclasses.fields(trot_plan.TrotPlan)}
    if fields["durations"].ndim != 2:
        raise ValueError(f"{path}: not a plan pool (durations of shape {fields['durations'].shape}, expected [N, P])")
    return trot_plan.TrotPlan(**fields)


__all__ = ["at_rest", "load", "planner_plans", "save", "shifted", "size"]
