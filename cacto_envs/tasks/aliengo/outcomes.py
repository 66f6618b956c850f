"""What a plan of the AlienGO planner achieved: collisions along the CoM's path, reaching the target, and the
receding-horizon walk that the hierarchy runs.

A plan (xs [P+1, n], us [P, m]) reaches the target when the CoM ends a phase within ``tolerance`` of it, and
collides when the trunk touches the obstacle or a wall anywhere along the CoM's continuous path: each phase is
checked at ``PATH_SAMPLES`` instants, with the feasibility test of the task (room.collision_free, squared
shapes). A plan succeeds when it reaches the target before any collision and its CoM speed never blows up
(the LIPM falls: speed above ``FALL_SPEED``).

The walk: the 10-phase task horizon is a planning window, shorter than many rooms need (the CoM walks about
0.7 m/s at most, and starts up to 9 m from the target). A planner is therefore used as the hierarchy uses it, in
receding horizon: at every phase j it sees the current state with its phase index set to j mod 2 (the start of
a fresh 10-phase window with the right stance pair) and its first control is applied. ``walk`` runs any such
controller in closed loop; ``walk_outcome`` scores the walk with the rules above.

Everything here reads the task through its hooks (dynamics, split, cop_and_duration, is_feasible); pure numpy /
JAX, no solver: the solvers that make controllers live in cacto_algo and benchmarks.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from cacto_envs.tasks.aliengo import lipm, room

#: Instants per phase at which the path is checked for collisions (the phase end included).
PATH_SAMPLES = 8
#: A CoM speed [m/s] beyond which the LIPM has fallen (10 times the forward velocity limit).
FALL_SPEED = 7.0
#: Default distance [m] from the target at which it counts as reached.
TOLERANCE = 0.15
#: The fixed evaluation rooms: this many start states drawn with this seed (never a training run's draw).
EVAL_ROOMS = 100
EVAL_SEED = 1000


def evaluation_rooms(task, params, n: int = EVAL_ROOMS, seed: int = EVAL_SEED) -> np.ndarray:
    """The planner's evaluation set: ``n`` start states [n, state_dim] from the task's distribution, ``seed``."""
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    return np.asarray(jax.vmap(lambda k: task.sample_initial_state(k, params))(keys))


def at_rest(task, params, x0s) -> np.ndarray:
    """The start states x0s [B, n] with the robot standing at rest where they put it, as the hierarchy env resets
    (``hierarchy.AlienGoHierarchyEnv.reset``): the CoM velocity and the four offsets 0 (the home pose's feet; the
    env measures them within 1.5 mm of 0), everything else (the CoM, the room, the target, the velocities of the
    target and the obstacle, k) kept."""
    x0s = jnp.asarray(x0s)

    def one(x):
        s = task.split(x, params)
        zero = jnp.zeros(2, x.dtype)
        return task.join(s._replace(com_velocity=zero, front_offset=zero, rear_offset=zero))

    return np.asarray(jax.vmap(one)(x0s))


def phase_path(task, params, x: jax.Array, u: jax.Array, samples: int = PATH_SAMPLES):
    """The CoM [S, 2] and obstacle [S, 2] at S evenly spaced instants of the phase from x under u (its end
    included, its start not)."""
    s = task.split(x, params)
    w = lipm.omega(params.gravity, params.com_height)
    cop, duration = task.cop_and_duration(s, u)
    fractions = jnp.arange(1, samples + 1, dtype=x.dtype) / samples

    def at(f):
        com, _ = lipm.phase_map(s.com, s.com_velocity, cop, f * duration, w)
        return com, s.obstacle + s.obstacle_velocity * f * duration

    return jax.vmap(at)(fractions)


def plan_collisions(task, params, xs: jax.Array, us: jax.Array) -> jax.Array:
    """[P + 1] bools: whether the start state (index 0) or the path of phase j (index j + 1) collides."""
    walls = task.split(xs[0], params).walls
    start = ~task.is_feasible(xs[0], params)

    def phase(x, u):
        coms, obstacles = phase_path(task, params, x, u)
        free = jax.vmap(lambda c, o: room.collision_free(c, o, walls))(coms, obstacles)
        return ~jnp.all(free)

    return jnp.concatenate([start[None], jax.vmap(phase)(xs[:-1], us)])


@dataclasses.dataclass(frozen=True)
class Outcome:
    """The scores of a batch of plans or walks (numpy arrays with a leading batch axis B).

    Attributes:
      success: reached the target before any collision, without falling.
      reached: the CoM ended some phase within the tolerance of the target.
      collided: the trunk touched the obstacle or a wall somewhere.
      fell: the CoM speed exceeded FALL_SPEED (or the state stopped being finite).
      phases_to_target: the first phase at whose end the target was reached (-1: never).
      final_distance: the CoM's distance to the target at the end.
    """

    success: np.ndarray
    reached: np.ndarray
    collided: np.ndarray
    fell: np.ndarray
    phases_to_target: np.ndarray
    final_distance: np.ndarray

    def summary(self) -> dict:
        """Rates and medians as plain floats (for JSON)."""
        reached = self.phases_to_target[self.phases_to_target >= 0]
        return {
            "success_rate": float(np.mean(self.success)),
            "reached_rate": float(np.mean(self.reached)),
            "collision_rate": float(np.mean(self.collided)),
            "fall_rate": float(np.mean(self.fell)),
            # never reached the target, never collided, never fell: it stopped short (a local minimum)
            "stopped_short_rate": float(np.mean(~self.reached & ~self.collided & ~self.fell)),
            "median_phases_to_target": float(np.median(reached)) if len(reached) else None,
            "median_final_distance": float(np.median(self.final_distance)),
            "n": int(len(self.success)),
        }


def overlap(successes: dict[str, np.ndarray]) -> dict:
    """Which planners succeed in which rooms: ``successes`` maps a planner's name to its per-room success [B].

    Returns (plain numbers, for JSON):
      any_rate / all_rate: the share of rooms where at least one / every planner succeeds;
      only: per planner, the rooms where it is the only one to succeed;
      without: per ordered pair "A without B", the rooms A succeeds in and B does not;
      per_room: the successes themselves, as lists of bools.
    Raises ValueError when the arrays are not 1-D bools of one length, or when there are none.
    """
    if not successes:
        raise ValueError("overlap: no planners given")
    rows = {k: np.asarray(v) for k, v in successes.items()}
    shapes = {v.shape for v in rows.values()}
    if len(shapes) != 1 or len(next(iter(shapes))) != 1 or any(v.dtype != np.bool_ for v in rows.values()):
        got = {k: (v.shape, str(v.dtype)) for k, v in rows.items()}
        raise ValueError(f"overlap: expected 1-D bool arrays of one length, got {got}")
    stack = np.stack(list(rows.values()))
    alone = np.sum(stack, axis=0) == 1  # rooms exactly one planner succeeds in
    return {
        "any_rate": float(np.mean(np.any(stack, axis=0))),
        "all_rate": float(np.mean(np.all(stack, axis=0))),
        "only": {k: int(np.sum(v & alone)) for k, v in rows.items()},
        "without": {f"{a} without {b}": int(np.sum(rows[a] & ~rows[b])) for a in rows for b in rows if a != b},
        "per_room": {k: v.tolist() for k, v in rows.items()},
    }


def outcome(task, params, xs, us, tolerance: float = TOLERANCE) -> Outcome:
    """Score plans or walks xs [B, P+1, n], us [B, P, m] (see the module docstring)."""
    xs, us = jnp.asarray(xs), jnp.asarray(us)

    def one(xs, us):
        parts = jax.vmap(lambda x: task.split(x, params))(xs)
        distance = jnp.linalg.norm(parts.com - parts.target, axis=-1)  # [P+1]
        speed = jnp.linalg.norm(parts.com_velocity, axis=-1)
        collisions = plan_collisions(task, params, xs, us)  # [P+1]
        bad = ~jnp.all(jnp.isfinite(xs), axis=-1) | (speed > FALL_SPEED)
        at_target = (distance <= tolerance) & ~bad
        first_hit = jnp.where(jnp.any(at_target), jnp.argmax(at_target), -1)
        # a collision or a fall counts when it happens at or before the phase that reaches the target
        upto = jnp.where(first_hit >= 0, first_hit, xs.shape[0] - 1)
        index = jnp.arange(xs.shape[0])
        collided_before = jnp.any(collisions & (index <= upto))
        fell_before = jnp.any(bad & (index <= upto))
        return dict(
            success=(first_hit >= 0) & ~collided_before & ~fell_before,
            reached=first_hit >= 0,
            collided=jnp.any(collisions),
            fell=jnp.any(bad),
            phases_to_target=first_hit,
            final_distance=distance[-1],
        )

    scores = jax.jit(jax.vmap(one))(xs, us)
    return Outcome(**{k: np.asarray(v) for k, v in scores.items()})


def window_state(task, x: jax.Array, phase: int) -> jax.Array:
    """x with its phase index set to ``phase mod 2``: the start of a fresh planning window, same stance pair."""
    return x.at[..., -1].set(jnp.asarray(phase % 2, x.dtype))


Controller = Callable[[jax.Array, int], jax.Array]


def settled(task, params, x, tolerance: float = TOLERANCE) -> jax.Array:
    """Whether a walk at state x [n] is over, its success decided: at the target (within ``tolerance``),
    infeasible (a collision at a phase end), not finite, or faster than ``FALL_SPEED``."""
    s = task.split(x, params)
    live = (
        jnp.all(jnp.isfinite(x))
        & (jnp.linalg.norm(s.com_velocity) <= FALL_SPEED)
        & task.is_feasible(x, params)
        & (jnp.linalg.norm(s.com - s.target) > tolerance)
    )
    return ~live


def walk(
    task, params, x0s, controller: Controller, phases: int, hold_settled: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Run ``controller`` in receding horizon for ``phases`` phases from x0s [B, n].

    Args:
      controller: (window states [B, n], phase j) -> physical controls [B, m]; it sees the state with its phase
        index set to j mod 2 (``window_state``) and its output is clipped into the control bounds.
      phases: how many phases to walk.
      hold_settled: a walk that is over (``settled``) stays where it is: its state is kept as it is (its phase
        index too) and its control recorded as the task's naive first control, the planners' standing still (a
        phase of zero duration, so that its path is its state). Its success is the same as without (decided when
        it settles); what it would have hit after is not walked.

    Returns:
      (xs [B, phases + 1, n], us [B, phases, m]) with the TRUE phase index in xs[..., -1] (0, 1, 2, ...).
    """
    low, high = task.control_bounds(params)
    step = jax.jit(jax.vmap(lambda x, u: task.dynamics(x, u, params)))
    hold = jax.jit(
        jax.vmap(lambda x: (settled(task, params, x), jnp.asarray(task.naive_controls(x, params)[0], x.dtype)))
    )
    x = jnp.asarray(x0s)
    xs, us = [x], []
    for j in range(phases):
        u = jnp.clip(jnp.asarray(controller(window_state(task, x, j), j), x.dtype), low, high)
        if hold_settled:
            done, naive = hold(x)
            u = jnp.where(done[:, None], naive, u)
            x = jnp.where(done[:, None], x, step(x, u))
        else:
            x = step(x, u)
        xs.append(x)
        us.append(u)
    return np.stack([np.asarray(a) for a in xs], axis=1), np.stack([np.asarray(a) for a in us], axis=1)


#: The grid step [m] of ``passable``'s search for a collision-free way.
PASSABLE_RESOLUTION = 0.02


def passable(task, params, x0, resolution: float = PASSABLE_RESOLUTION) -> bool:
    """Whether a collision-free way exists from the start CoM of x0 [n] to the target, the obstacle held where it
    starts (the trunk never turns: no yaw).

    A grid search: the CoM positions of a ``resolution`` grid over the room that pass the task's feasibility test
    (room.collision_free against the start obstacle and the walls), 4-connected, and whether the cells nearest the
    start CoM and the target lie in one connected set. A room where this is False cannot be walked by any planner
    while the obstacle stays put: its moving obstacle (v1, v2) may open or close a way later, which this does not
    model. (The room's free space is an intersection of smooth shapes; a gap narrower than ``resolution`` may be
    missed or seen.)
    """
    from scipy import ndimage

    s = task.split(jnp.asarray(x0), params)
    walls = np.asarray(s.walls, np.float64)
    cells = _passable_grid_cells(resolution)
    xs, ys = walls[2] + resolution * np.arange(cells), walls[3] + resolution * np.arange(cells)
    free = np.array(_free_grid(resolution, cells, s.obstacle, s.walls))
    free &= (xs <= walls[0])[:, None] & (ys <= walls[1])[None, :]
    labels, _ = ndimage.label(free)

    def cell(point, origin):
        return int(np.clip(np.rint((float(point) - origin) / resolution), 0, cells - 1))

    a = labels[cell(s.com[0], xs[0]), cell(s.com[1], ys[0])]
    b = labels[cell(s.target[0], xs[0]), cell(s.target[1], ys[0])]
    return bool(a != 0 and a == b)


def _passable_grid_cells(resolution: float) -> int:
    """Grid cells per side that cover the largest room (10 m, ``room.walls_from_uniforms``) at ``resolution``."""
    return int(np.ceil(10.0 / resolution)) + 2


@functools.partial(jax.jit, static_argnums=(0, 1))
def _free_grid(resolution: float, cells: int, obstacle, walls) -> jax.Array:
    """[cells, cells] bools: room.collision_free at the CoM positions (x-, y-) + resolution * (i, j); one
    compilation for every room (cells past the room's far walls are cut by the caller)."""
    steps = resolution * jnp.arange(cells, dtype=walls.dtype)
    grid = jnp.stack(jnp.meshgrid(walls[2] + steps, walls[3] + steps, indexing="ij"), axis=-1)
    free = jax.vmap(lambda c: room.collision_free(c, obstacle, walls))(grid.reshape(-1, 2))
    return free.reshape(cells, cells)


#: The classes of a walk's ending (``classify``), in the order they are tested.
WALK_CLASSES = ("success", "impassable", "fell", "collided", "timed out", "stopped short")


def classify(task, params, xs, us, scores: Outcome, window: int = 10, approach: float = 0.1) -> list[str]:
    """Why each walk of xs [B, P+1, n], us [B, P, m] (scored as ``scores``) ended as it did: one of
    ``WALK_CLASSES`` per walk, the first that applies:

      success: reached the target before any collision, without falling;
      impassable: no collision-free way from the start to the target with the obstacle where it starts
        (``passable``): no planner could have walked it while the obstacle stays put;
      fell / collided: the walk fell, or touched the obstacle or a wall, whichever happened first;
      timed out: still approaching at the end (its distance to the target shrank by more than ``approach`` m over
        its last ``window`` phases): a longer walk might have reached it;
      stopped short: none of these: it stopped, touching nothing, away from the target (a local minimum).
    """
    xs = np.asarray(xs)
    classes = []
    for b in range(xs.shape[0]):
        if scores.success[b]:
            classes.append("success")
            continue
        if not passable(task, params, xs[b, 0]):
            classes.append("impassable")
            continue
        if scores.fell[b] or scores.collided[b]:  # whichever came first
            classes.append(_first_failure(task, params, xs[b], us[b]))
            continue
        parts = [task.split(jnp.asarray(xs[b, j]), params) for j in (-1 - min(window, xs.shape[1] - 1), -1)]
        before, after = (float(jnp.linalg.norm(p.com - p.target)) for p in parts)
        classes.append("timed out" if before - after > approach else "stopped short")
    return classes


def _first_failure(task, params, xs, us) -> str:
    """ "collided" or "fell": which came first in one walk xs [P+1, n], us [P, m] (a tie: collided)."""
    collisions = np.asarray(plan_collisions(task, params, jnp.asarray(xs), jnp.asarray(us)))
    speed = np.linalg.norm(np.asarray(jax.vmap(lambda x: task.split(x, params).com_velocity)(jnp.asarray(xs))), axis=-1)
    bad = ~np.all(np.isfinite(xs), axis=-1) | (speed > FALL_SPEED)
    first = lambda flags: int(np.argmax(flags)) if flags.any() else len(flags)  # noqa: E731
    return "collided" if first(collisions) <= first(bad) else "fell"
