"""cacto_envs: control tasks written once in pure JAX, viewed as Gymnasium, vector, Brax and CasADi envs.

import gymnasium as gym
import cacto_envs  # registers the Cacto* ids
env = gym.make("CactoPointMass-v0")
task = cacto_envs.make_task("CactoPointMass-v0")  # the pure-JAX hooks
goal_env = gym.make("CactoPointMassGoal-v0")  # its goal-conditioned view (a gymnasium-robotics GoalEnv)
"""

import gymnasium as _gymnasium

from cacto_envs.goal import goal_view_id
from cacto_envs.registry import TaskSpec, list_goal_views, list_tasks, make_task, register_task, task_spec
from cacto_envs.task import Task
from cacto_envs.tasks.aliengo import AlienGoPlanner, AlienGoPlannerDetour, AlienGoPlannerMoving
from cacto_envs.tasks.dubins_car import DubinsCar
from cacto_envs.tasks.manipulator import Manipulator
from cacto_envs.tasks.point_mass import PointMass, SingleIntegrator
from cacto_envs.tasks.reacher import Reacher
from cacto_envs.tasks.toy1d import Toy1D

for _task in (
    PointMass,
    SingleIntegrator,
    Toy1D,
    DubinsCar,
    Manipulator,
    Reacher,
    AlienGoPlanner,
    AlienGoPlannerMoving,
    AlienGoPlannerDetour,
):
    register_task(_task)
del _task

# The AlienGO tracking task is a MuJoCo env, not a Task (no pure-JAX dynamics): a plain Gymnasium id, outside
# list_tasks() and the Task suites (entry point as a string: mujoco/mjx load on gym.make only).
_gymnasium.register(
    id="CactoAlienGoTracking-v0", entry_point="cacto_envs.tasks.aliengo.tracking_env:AlienGoTrackingEnv"
)
# The hierarchy (the planner's phases walked in MuJoCo by a tracking policy): also a plain Gymnasium id.
_gymnasium.register(id="CactoAlienGo-v0", entry_point="cacto_envs.tasks.aliengo.hierarchy:AlienGoHierarchyEnv")
# v1: planning with CactoAlienGoPlanner-v2 (the detour distance, a target held reachable) and 120 phases, which
# the walks across a room need (docs/aliengo.md, "-v2")
_gymnasium.register(
    id="CactoAlienGo-v1",
    entry_point="cacto_envs.tasks.aliengo.hierarchy:AlienGoHierarchyEnv",
    kwargs={"planner_id": "CactoAlienGoPlanner-v2", "max_phases": 120},
)

__all__ = [
    "Task",
    "TaskSpec",
    "list_tasks",
    "list_goal_views",
    "goal_view_id",
    "make_task",
    "register_task",
    "task_spec",
    "PointMass",
    "SingleIntegrator",
    "Toy1D",
    "DubinsCar",
    "Manipulator",
    "Reacher",
    "AlienGoPlanner",
    "AlienGoPlannerMoving",
    "AlienGoPlannerDetour",
]
