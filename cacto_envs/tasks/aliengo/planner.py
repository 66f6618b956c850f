"""The AlienGO step planner of CACTO-BIC (section V-D): a LIPM trot through a walled room past an obstacle.

Two registered versions: CactoAlienGoPlanner-v0 (a fixed target at the origin and a fixed obstacle, the paper's
task) and CactoAlienGoPlanner-v1 (a moving target and a moving obstacle, the variant the hierarchy uses).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from cacto_envs import costs
from cacto_envs.task import Task, rejection_sample
from cacto_envs.tasks.aliengo import lipm, room

#: Smallest squared distance under the square root of the state's distance features (keeps their derivative
#: finite at zero distance; shifts the value by at most 1e-6 m).
_DISTANCE_EPS = 1e-12


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PlannerWeights:
    """The cost weights of reference/aliengo.md; the whole cost is multiplied by ``scale``."""

    w_com: jax.Array  # wc: 2 wc log(|c - c*|^2 + 1)
    w_velocity: jax.Array  # wdc: |c'|^2
    w_offsets: jax.Array  # wp: |u[0:4]|^2
    w_cop: jax.Array  # wa: u4^2
    w_duration: jax.Array  # wdt: u5^2
    w_obstacle: jax.Array  # w_obs: softplus_50 of the obstacle shape at the 4 corners
    w_wall: jax.Array  # w_wall: softplus_50 of the wall shapes at the 4 corners
    w_barrier: jax.Array  # w_b: the velocity barrier and the control barrier (8th powers)
    w_peak: jax.Array  # w_peak: the goal valley
    scale: jax.Array  # 1e-2

    @classmethod
    def paper(cls) -> PlannerWeights:
        return cls(
            w_com=jnp.asarray(200.0),
            w_velocity=jnp.asarray(10.0),
            w_offsets=jnp.asarray(500.0),
            w_cop=jnp.asarray(100.0),
            w_duration=jnp.asarray(100.0),
            w_obstacle=jnp.asarray(5000.0),
            w_wall=jnp.asarray(1000.0),
            w_barrier=jnp.asarray(100.0),
            w_peak=jnp.asarray(5000.0),
            scale=jnp.asarray(1e-2),
        )


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PlannerParams:
    """Parameters of the planner tasks.

    Attributes:
      weights: the cost weights.
      u_max: the control bounds [6] (symmetric: u in [-u_max, u_max]).
      velocity_limit: (vx_max, vy_max) [2] of the smooth velocity barrier (c'_i / v_max,i)^8.
      target: c* [2] (v0: the target; v1: where the target starts).
      gravity, com_height: g and h of the LIPM (omega = sqrt(g / h)).
    """

    weights: PlannerWeights
    u_max: jax.Array
    velocity_limit: jax.Array
    target: jax.Array
    gravity: jax.Array
    com_height: jax.Array


class PlanState(NamedTuple):
    """A planner state split into named parts (every field [2] unless said otherwise)."""

    front_offset: jax.Array
    rear_offset: jax.Array
    com: jax.Array
    com_velocity: jax.Array
    obstacle: jax.Array
    walls: jax.Array  # [4]: x+, y+, x-, y-
    target: jax.Array
    target_velocity: jax.Array
    obstacle_velocity: jax.Array
    k: jax.Array  # [] the phase index (the time component)


@dataclasses.dataclass(frozen=True)
class AlienGoPlanner(Task):
    """CactoAlienGoPlanner-v0: plan 10 trot phases of the AlienGO's CoM to a target in a room past an obstacle.

    The high-level model of CACTO-BIC section V-D (reference/aliengo.md): a linear inverted pendulum whose stance
    pair alternates (even phases FL + RR, odd FR + RL), steered by where the next pair lands, where the centre of
    pressure sits between the stance feet and how long the phase lasts. One step of the task is one contact phase.

    State (n = 17); offsets are stance-foot positions relative to their shoulders, subtracted
    (foot = c + shoulder - offset):
      | index | name                 | unit | start distribution                                   |
      |-------|----------------------|------|------------------------------------------------------|
      | 0-1   | front-foot offset    | m    | U(+-0.1) x U(+-0.05)                                 |
      | 2-3   | rear-foot offset     | m    | U(+-0.1) x U(+-0.05)                                 |
      | 4-5   | CoM c                | m    | uniform in the room                                  |
      | 6-7   | CoM velocity c'      | m/s  | U(+-0.7) x U(+-0.3)                                  |
      | 8-9   | obstacle centre o    | m    | uniform in the room                                  |
      | 10-13 | walls x+, y+, x-, y- | m    | see room.walls_from_uniforms (sides 2-10 m, >= 1 m from c*) |
      | 14    | |c - o|              | m    | (derived)                                            |
      | 15    | |c - c*|             | m    | (derived)                                            |
      | 16    | k (phase index)      | -    | 0; the time component, dt = 1 phase                  |

    Observation (18): the state, then the stance pair's sign cos(pi k) (+1 in even phases, FL + RR; -1 in odd
    ones, FR + RL). Which pair stands flips the lateral geometry (the shoulders' y = +-0.051 m, more than the
    +-0.05 m an offset may move a foot), so a policy must know it; as a parity of k it would be a zigzag that an
    MLP learns poorly from k itself.

    Action (m = 6), physical units (Gymnasium: Box(-1, 1) mapped linearly to these bounds):
      | index | name                        | bounds        | meaning                                  |
      |-------|-----------------------------|---------------|------------------------------------------|
      | 0-1   | next front-foot offset      | +-0.1, +-0.05 | the next stance pair's front foot         |
      | 2-3   | next rear-foot offset       | +-0.1, +-0.05 | the next stance pair's rear foot          |
      | 4     | u4: CoP fraction - 0.5      | +-0.1         | alpha = u4 + 0.5 (0 front foot, 1 rear)   |
      | 5     | u5: phase duration - 0.375  | +-0.125       | dt = u5 + 0.375 s, in [0.25, 0.5]         |

    Dynamics (lipm.py), exact over a phase: the stance feet from c and the offsets, the CoP
    p = front + alpha (rear - front), then c' = cosh(w dt) c + sinh(w dt) c'/w + (1 - cosh(w dt)) p and
    c'' = w sinh(w dt)(c - p) + cosh(w dt) c', w = sqrt(g / h) = 4.429 (g 9.81, h 0.5); offsets <- u[0:4];
    obstacle and walls kept; distances recomputed; k += 1.

    Cost, times 1e-2 (weights wc 200, wdc 10, wp 500, wa 100, wdt 100, w_obs 5000, w_wall 1000, w_b 100,
    w_peak 5000; c* = (0, 0)):
      l(x, u) = 2 wc log(|c - c*|^2 + 1) + wdc |c'|^2 + w_b [(c'_x / 0.7)^8 + (c'_y / 0.3)^8] - w_peak peak(c)
                + w_obs sum_corners softplus_50(q_o) + w_wall sum_corners sum_walls softplus_50(q_w)
                + wp |u[0:4]|^2 + wa u4^2 + wdt u5^2 + |w^2 (c - p)|^2 + w_b sum_i (u_i / (0.9 u_max,i))^8
      (q_o, q_w: room.py's 4th-power shapes at the trunk corners c + (+-0.31, +-0.15); peak: the goal valley of
      costs.py centred on c*, 0.2627 there). l_T(x) = l(x, 0).

    Episode: 10 phases, then terminated (a true end). Feasible (room.collision_free, squared shapes): the CoM
    inside the room and outside the obstacle, the 4 corners outside the obstacle and every wall.

    Decisions on the authors' code (reference/aliengo.md flags each):
      * naive warm start (``naive_controls``): the authors' choice is kept, u = 0 but u5 = -0.375, phases of zero
        duration (outside the bound): the robot stands still, its cost finite. The LIPM is unstable, so the zero
        controls of every other task (dt = 0.375 s in every phase) diverge: measured on 256 start states, CoM
        speeds of 10^4 m/s after 10 phases and 0% iLQR success, against 100% from the standing-still plan.
      * the extra control barrier w_b sum (u_i / (0.9 u_max,i))^8 is kept: iLQR is unconstrained, and this soft
        wall is what keeps its plans inside the bounds that the Gymnasium env clips to.
      * the goal valley uses the correct sign in y (the authors' typo changes nothing at c* = 0, but would for
        the moving target of v1).
      * start states ARE feasibility-filtered (the contract: ``sample_initial_state`` is feasible). Also redrawn:
        rooms whose obstacle leaves no collision-free pose at the target (the trunk at c* inside the obstacle's
        keep-out): no plan can succeed there.
      * the second room half mirrors the first (room.walls_from_uniforms).
      * distances are sqrt(|d|^2 + 1e-12), so that their derivative stays finite at zero distance.

    Version history: v0 -- the numbers of the authors' code (reference/aliengo.md), decisions above.
    """

    id: str = "CactoAlienGoPlanner-v0"
    state_dim: int = 17
    control_dim: int = 6
    horizon: int = 10
    dt: float = 1.0  # one phase; the physical duration is a control (u5)
    #: v1: the target and the obstacle move at constant velocities drawn at reset
    moving: bool = False
    target_spread: float = 0.25  # v1: target start ~ c* + U(+-target_spread)^2 [m]
    target_speed: float = 0.1  # v1: target velocity ~ U(+-target_speed)^2 [m/s]
    obstacle_speed: float = 0.2  # v1: obstacle velocity ~ U(+-obstacle_speed)^2 [m/s]
    nominal_cop: float = 0.5  # alpha = u4 + nominal_cop
    nominal_duration: float = 0.375  # dt = u5 + nominal_duration [s]

    footstep_planner = True  # drawn by cacto_envs.planner_render

    # ---- layout -------------------------------------------------------------------------------------
    def split(self, x: jax.Array, params: PlannerParams) -> PlanState:
        """The named parts of a state x [n] (v0: the target is params.target and nothing moves)."""
        if self.moving:
            target, target_velocity, obstacle_velocity = x[14:16], x[16:18], x[18:20]
        else:
            target = params.target.astype(x.dtype)
            target_velocity = obstacle_velocity = jnp.zeros(2, x.dtype)
        return PlanState(
            x[0:2], x[2:4], x[4:6], x[6:8], x[8:10], x[10:14], target, target_velocity, obstacle_velocity, x[-1]
        )

    def join(self, s: PlanState) -> jax.Array:
        """The state x [n] of named parts, its distance features recomputed from them."""
        distances = jnp.stack([_distance(s.com, s.obstacle), _distance(s.com, s.target)])
        moving = [s.target, s.target_velocity, s.obstacle_velocity] if self.moving else []
        parts = [s.front_offset, s.rear_offset, s.com, s.com_velocity, s.obstacle, s.walls, *moving, distances]
        return jnp.concatenate([*parts, jnp.reshape(s.k, (1,))])

    # ---- hooks ---------------------------------------------------------------------------------------
    def default_params(self) -> PlannerParams:
        return PlannerParams(
            weights=PlannerWeights.paper(),
            u_max=jnp.asarray([0.1, 0.05, 0.1, 0.05, 0.1, 0.125]),
            velocity_limit=jnp.asarray([0.7, 0.3]),
            target=jnp.zeros(2),
            gravity=jnp.asarray(9.81),
            com_height=jnp.asarray(0.5),
        )

    def control_bounds(self, params):
        return -params.u_max, params.u_max

    def restart_state(self, x, params):
        """x as a start state (k = 0) of the same problem: a state of an odd phase (FR + RL stand) is mirrored in y
        about the target's line y = c*_y (params.target), which swaps left and right and so makes its stance pair
        FL + RR, the even phases' pair. Every y coordinate is mirrored (CoM, obstacle, v1's target), every y
        velocity and y offset negated, and the walls y+ and y- swap; the rollout of the mirrored state under the
        mirrored controls (u1, u3 negated) is the mirror image of x's, with the same costs. An even phase's state
        only gets k = 0."""
        s = self.split(x, params)
        line = params.target[1].astype(x.dtype)
        flip = jnp.asarray([1.0, -1.0], x.dtype)

        def mirror(point):
            return point.at[1].set(2.0 * line - point[1])

        y_plus, y_minus = s.walls[1], s.walls[3]
        mirrored = s._replace(
            front_offset=s.front_offset * flip,
            rear_offset=s.rear_offset * flip,
            com=mirror(s.com),
            com_velocity=s.com_velocity * flip,
            obstacle=mirror(s.obstacle),
            walls=s.walls.at[1].set(2.0 * line - y_minus).at[3].set(2.0 * line - y_plus),
            target=mirror(s.target),
            target_velocity=s.target_velocity * flip,
            obstacle_velocity=s.obstacle_velocity * flip,
        )
        odd = lipm.pair_sign(s.k) < 0.0
        restarted = jnp.where(odd, self.join(mirrored), self.join(s))
        return restarted.at[-1].set(0.0)

    def observation(self, x, params):
        """The state and the stance pair's sign cos(pi k) (+1: FL + RR stand, -1: FR + RL), appended last."""
        del params
        return jnp.concatenate([x, jnp.reshape(lipm.pair_sign(x[-1]), (1,))])

    def naive_controls(self, x0, params):
        """Standing still: zero controls but phases of zero duration (u5 = -nominal_duration), see the decisions."""
        del params
        us = jnp.zeros((self.horizon, self.control_dim), jnp.result_type(x0, float))
        return us.at[:, 5].set(-self.nominal_duration)

    def cop_and_duration(self, s: PlanState, u: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(p [2], dt []) of the phase that starts in s under u."""
        front, rear = lipm.stance_feet(s.com, s.front_offset, s.rear_offset, s.k)
        return lipm.center_of_pressure(front, rear, u[4] + self.nominal_cop), u[5] + self.nominal_duration

    def dynamics(self, x, u, params):
        s = self.split(x, params)
        w = lipm.omega(params.gravity, params.com_height)
        cop, duration = self.cop_and_duration(s, u)
        com, velocity = lipm.phase_map(s.com, s.com_velocity, cop, duration, w)
        return self.join(
            s._replace(
                front_offset=u[0:2],
                rear_offset=u[2:4],
                com=com,
                com_velocity=velocity,
                obstacle=s.obstacle + s.obstacle_velocity * duration,
                target=self.move_target(s.target, s.target_velocity, s.walls, duration),
                k=s.k + self.dt,
            )
        )

    def move_target(self, target, velocity, walls, duration):
        """Where the target [2] is after ``duration`` seconds at ``velocity`` in the room ``walls``: straight on
        (v0's target has zero velocity). The hierarchy env moves its target with this too."""
        del walls
        return target + velocity * duration

    def running_cost(self, x, u, params):
        wts = params.weights
        s = self.split(x, params)
        w = lipm.omega(params.gravity, params.com_height)
        cop, _ = self.cop_and_duration(s, u)
        v = s.com_velocity / params.velocity_limit
        bounds = u / (0.9 * params.u_max)
        total = (
            2.0 * wts.w_com * jnp.log1p(self.target_distance_sq(s))
            + wts.w_velocity * jnp.sum(s.com_velocity**2)
            + wts.w_barrier * jnp.sum(v**8)
            - wts.w_peak * costs.goal_valley(s.com, s.target)
            + wts.w_obstacle * room.obstacle_cost(s.com, s.obstacle)
            + wts.w_wall * room.wall_cost(s.com, s.walls)
            + wts.w_offsets * jnp.sum(u[0:4] ** 2)
            + wts.w_cop * u[4] ** 2
            + wts.w_duration * u[5] ** 2
            + jnp.sum(lipm.com_acceleration(s.com, cop, w) ** 2)
            + wts.w_barrier * jnp.sum(bounds**8)
        )
        return wts.scale * total

    def target_distance_sq(self, s: PlanState) -> jax.Array:
        """The squared distance [] from the CoM to the target that the cost's wc term reads: |c - c*|^2."""
        return jnp.sum((s.com - s.target) ** 2)

    def terminal_cost(self, x, params):
        return self.running_cost(x, jnp.zeros(self.control_dim, x.dtype), params)

    def is_feasible(self, x, params):
        s = self.split(x, params)
        return room.collision_free(s.com, s.obstacle, s.walls)

    def target_is_clear(self, x, params) -> jax.Array:
        """Whether the trunk at the target (zero offsets) is collision-free: otherwise no plan can succeed."""
        s = self.split(x, params)
        return room.collision_free(s.target, s.obstacle, s.walls)

    def sample_initial_state(self, key, params):
        u_max = params.u_max

        def draw(k):
            # every number from one PRNG call (each call is a threefry kernel to compile: 9 of them took 3 s)
            z = jax.random.uniform(k, (room.WALL_UNIFORMS + 18,))
            walls = room.walls_from_uniforms(z[: room.WALL_UNIFORMS])
            z = z[room.WALL_UNIFORMS :]
            vlim = params.velocity_limit
            zero = jnp.zeros(2, walls.dtype)

            def between(zi, bound):  # U(-bound, bound)
                return (2.0 * zi - 1.0) * bound

            moving = self.moving
            return self.join(
                PlanState(
                    front_offset=between(z[0:2], u_max[0:2]),
                    rear_offset=between(z[2:4], u_max[2:4]),
                    com=room.point_in_room(z[4:6], walls),
                    com_velocity=between(z[6:8], vlim),
                    obstacle=room.point_in_room(z[8:10], walls),
                    walls=walls,
                    target=params.target.astype(walls.dtype)
                    + (between(z[10:12], self.target_spread) if moving else 0.0),
                    target_velocity=between(z[12:14], self.target_speed) if moving else zero,
                    obstacle_velocity=between(z[14:16], self.obstacle_speed) if moving else zero,
                    k=jnp.zeros((), walls.dtype),
                )
            )

        def accept(x):
            return self.is_feasible(x, params) & self.target_is_clear(x, params)

        return rejection_sample(key, draw, accept)


@dataclasses.dataclass(frozen=True)
class AlienGoPlannerMoving(AlienGoPlanner):
    """CactoAlienGoPlanner-v1: CactoAlienGoPlanner-v0 with a moving target and a moving obstacle.

    The variant the AlienGO hierarchy uses. The target starts at c* + U(+-0.25 m)^2 and moves at a constant
    velocity drawn at reset, U(+-0.1 m/s)^2 (so it stays inside the room over the 10 phases, at most 5 s: every
    wall is at least 1 m from c*); the obstacle moves at U(+-0.2 m/s)^2. Both advance by velocity x phase
    duration in each phase, as the CoM does; the walls stay.

    State (n = 23): v0's indices 0-13, then
      | index | name                  | unit | start distribution |
      |-------|-----------------------|------|--------------------|
      | 14-15 | target c*             | m    | c* + U(+-0.25)^2   |
      | 16-17 | target velocity       | m/s  | U(+-0.1)^2         |
      | 18-19 | obstacle velocity     | m/s  | U(+-0.2)^2         |
      | 20    | |c - o|               | m    | (derived)          |
      | 21    | |c - c*|              | m    | (derived)          |
      | 22    | k (phase index)       | -    | 0                  |

    Observation (24): the state and the stance pair's sign, as in v0. Action, cost, episode and decisions: those
    of v0, with c* the moving target (the goal valley and the
    distance term follow it; the feasibility check follows the obstacle).

    Version history: v1 -- v0 with a moving target and obstacle.
    """

    id: str = "CactoAlienGoPlanner-v1"
    state_dim: int = 23
    moving: bool = True


def _distance(a, b) -> jax.Array:
    return jnp.sqrt(jnp.sum((a - b) ** 2) + _DISTANCE_EPS)
