"""The AlienGO quadruped tasks: the LIPM step planner (planner.py, on lipm.py and room.py)."""

from cacto_envs.tasks.aliengo.planner import AlienGoPlanner, AlienGoPlannerMoving

__all__ = ["AlienGoPlanner", "AlienGoPlannerMoving"]
