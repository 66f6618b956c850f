"""CactoAlienGoPlanner-v2: the moving-target planner (v1) with a cost whose minimum is the target from any room, and
a target that stays where the trunk can reach it.

Why a new version (measured, docs/aliengo.md "-v2"): naive MPC on v1, solved from scratch at every phase with
the task's 10-phase window, reaches the target in 67 % of the evaluation rooms in 60-phase walks and stops short,
touching nothing, in 22 %. Longer windows move that a little (79 % at 30 phases); what the walks' failures are,
room by room (benchmarks.aliengo_reference_walker), is mostly the room outgrowing the walk and the target
drifting into a wall, and in some rooms the obstacle standing in the straight way, where the distance term
2 wc log(|c - c*|^2 + 1) only grows along every path around it. v2 takes on the last two; the walks grow
to 120 phases for the first (an evaluation setting: the task's episode stays 10 phases).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from cacto_envs.tasks.aliengo import lipm, room
from cacto_envs.tasks.aliengo.planner import AlienGoPlannerMoving, PlanState

#: The radius [m] of the disc around the obstacle's centre that v2's distance walks around: the keep-out
#: radius of the CoM (the obstacle's 0.5 m plus the trunk's half-diagonal, 0.344 m), plus a 0.156 m margin.
DETOUR_RADIUS = 1.0


#: How far [m] inside the CoM's reachable box v2 keeps its target (``reachable_box``).
TARGET_MARGIN = 0.05


def reachable_box(walls, margin: float = 0.0) -> tuple[jax.Array, jax.Array]:
    """(low [2], high [2]): the CoM positions whose trunk clears every wall's slab (walls x+, y+, x-, y- [4];
    slabs of half-thickness room.WALL_HALF_THICKNESS, the trunk's half-length in x and half-width in y), shrunk by
    ``margin``. Conservative: the wall shapes thin towards the room's corners; the box ignores that."""
    half_length, half_width = lipm.BODY_CORNERS[0]
    inset = jnp.asarray([half_length, half_width], walls.dtype) + room.WALL_HALF_THICKNESS + margin
    return walls[2:4] + inset, walls[0:2] - inset


def keep_out_radius() -> float:
    """The smallest CoM distance [m] from the obstacle's centre at which no trunk corner can touch it (P = 2)."""
    half_length, half_width = lipm.BODY_CORNERS[0]
    return room.OBSTACLE_RADIUS + (half_length**2 + half_width**2) ** 0.5


@dataclasses.dataclass(frozen=True)
class AlienGoPlannerDetour(AlienGoPlannerMoving):
    """CactoAlienGoPlanner-v2: CactoAlienGoPlanner-v1 whose target stays reachable and whose distance term walks
    around the obstacle.

    Everything is v1's (state n = 23, observation 24, action 6, the LIPM map, the start distribution, the
    10-phase episode, the weights, feasibility and the decisions of v0), except two things.

    1. The target stays reachable. v1's target moves straight on at its velocity (up to 0.1 m/s an axis), which
       the 10-phase episode (5 s at most) allows, every wall being >= 1 m from c*; but a walk that needs more
       phases (lateral walking is held near 0.25 m/s by the velocity barrier, and a room is up to 9 m across) sees
       the target walk into a wall, where no trunk can reach it (naive MPC's "stopped short" rooms in 120-phase
       walks on v2 without this, benchmarks/results/aliengo_reference_walker_*_target_unheld_cpu.json). In v2 the
       target moves as in v1 but is held in the box of CoM positions whose trunk clears the walls' slabs, 0.05 m
       inside it (``reachable_box``, ``move_target``): it slides along the wall instead. The start targets are
       inside that box already (c* + U(+-0.25 m)^2, walls >= 1 m away; the box's inset is 0.61 m at most).
    2. ONE term of the cost:

      2 wc log(|c - c*|^2 + 1)   becomes   2 wc log(g(c, c*, o)^2 + 1)

    where g is the length of the shortest path from the CoM c to the target c* outside the disc of radius
    ``detour_radius`` (1.0 m) around the obstacle's centre o (``room.detour_distance``): the straight distance
    whenever the segment c-c* clears that disc, the tangent-arc-tangent length around it otherwise. The
    state's distance features (|c - o|, |c - c*|) and the goal valley stay Euclidean; the terminal cost is
    still l(x, 0).

    Decision (a terminal value rather than a longer window): the room is a convex rectangle, so the walls never
    make the straight path longer; the obstacle is the only thing a path must go around, and g is the exact
    cost-to-go of walking around a disc. With g, the distance term decreases along a collision-free path from
    any CoM outside the disc to the target, so the window's minimum no longer sits in front of the obstacle. A
    longer window would need more TO time in every training phase and at every MPC step (naive MPC at 30
    phases: 1.4x the wall time of 10 phases, and still 10 % stopped short). The radius: the CoM's keep-out
    radius (0.844 m: the obstacle's 0.5 m and the trunk's half-diagonal, ``keep_out_radius``) plus a margin of
    0.156 m, so that the path the term pulls along keeps clear of the obstacle for a tracker that drifts.

    Version history: v2 -- v1 with the detour distance in the wc term and a target held where the trunk can
    reach it.
    """

    id: str = "CactoAlienGoPlanner-v2"
    detour_radius: float = DETOUR_RADIUS

    def move_target(self, target, velocity, walls, duration):
        """v1's straight motion, held inside the reachable box (``reachable_box``): the target slides along a
        wall's keep-out line instead of moving into the wall."""
        low, high = reachable_box(walls, TARGET_MARGIN)
        return jnp.clip(target + velocity * duration, low, high)

    def target_distance_sq(self, s: PlanState) -> jax.Array:
        """g(c, c*, o)^2: the squared length of the shortest path to the target around the obstacle's disc."""
        return room.detour_distance(s.com, s.target, s.obstacle, self.detour_radius) ** 2
