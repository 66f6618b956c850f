"""CactoAlienGoPlanner-v2: the moving-target planner (v1) with a cost whose minimum is the target from any room.

Why a new version (measured, docs/aliengo.md "What bounds the walks"): naive MPC on v1, solved from scratch at
every phase with the task's 10-phase window, reaches the target in 67 % of the evaluation rooms and STOPS SHORT,
touching nothing, in 22 %; longer windows move that (72 % at 20 phases, 79 % at 30), so the failures are local
minima of the window's cost, not of the walk. Their cause is the distance term 2 wc log(|c - c*|^2 + 1): with the
obstacle between the CoM and the target, every path around it first increases |c - c*|, so a window too short to
get past the obstacle sees its minimum in front of it, held there by the obstacle's cost.
"""

from __future__ import annotations

import dataclasses

import jax

from cacto_envs.tasks.aliengo import lipm, room
from cacto_envs.tasks.aliengo.planner import AlienGoPlannerMoving, PlanState

#: The radius [m] of the disc around the obstacle's centre that v2's distance walks around: the keep-out
#: radius of the CoM (the obstacle's 0.5 m plus the trunk's half-diagonal, 0.344 m), plus a 0.156 m margin.
DETOUR_RADIUS = 1.0


def keep_out_radius() -> float:
    """The smallest CoM distance [m] from the obstacle's centre at which no trunk corner can touch it (P = 2)."""
    half_length, half_width = lipm.BODY_CORNERS[0]
    return room.OBSTACLE_RADIUS + (half_length**2 + half_width**2) ** 0.5


@dataclasses.dataclass(frozen=True)
class AlienGoPlannerDetour(AlienGoPlannerMoving):
    """CactoAlienGoPlanner-v2: CactoAlienGoPlanner-v1 whose distance term walks around the obstacle.

    Everything is v1's (state n = 23, observation 24, action 6, the LIPM map, the start distribution, the
    10-phase episode, the weights, feasibility and the decisions of v0), except ONE term of the cost:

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

    Version history: v2 -- v1 with the detour distance in the wc term.
    """

    id: str = "CactoAlienGoPlanner-v2"
    detour_radius: float = DETOUR_RADIUS

    def target_distance_sq(self, s: PlanState) -> jax.Array:
        """g(c, c*, o)^2: the squared length of the shortest path to the target around the obstacle's disc."""
        return room.detour_distance(s.com, s.target, s.obstacle, self.detour_radius) ** 2
