"""The AlienGO quadruped tasks and their envs, the pieces of the hierarchy.

- the step planner (planner.py, on lipm.py and room.py): CactoAlienGoPlanner-v0 / -v1, a LIPM trot through a
  walled room past an obstacle, as cacto Tasks; outcomes.py scores its plans and walks them in receding horizon;
- the robot (robot.py: the MJCF, its layout, its standing pose and PD law);
- tracking (tracking.py, the one definition; tracking_env.py, its Gymnasium env CactoAlienGoTracking-v0 on MuJoCo
  and a Brax env on MJX; tracking_vector.py, a vector env of MuJoCo simulations), following trot plans
  (trot_plan.py; plan_pool.py: plans from the planner's own walks);
- the hierarchy env CactoAlienGo-v0 (hierarchy.py): the planner decides each phase, a tracking policy walks it.

What runs on them (the controllers, the tracker's training, policy loading) is in cacto_algo.aliengo.
"""

from cacto_envs.tasks.aliengo.planner import AlienGoPlanner, AlienGoPlannerMoving

__all__ = ["AlienGoPlanner", "AlienGoPlannerMoving"]
