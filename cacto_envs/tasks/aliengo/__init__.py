"""The AlienGO quadruped tasks and their envs, the pieces of the hierarchy.

- the step planner (planner.py, on lipm.py and room.py): CactoAlienGoPlanner-v0 / -v1, a LIPM trot through a
  walled room past an obstacle, as cacto Tasks, and -v2 (planner_v2.py: v1 whose distance walks around the
  obstacle); outcomes.py scores its plans and walks them in receding horizon;
- the robot (robot.py: the MJCF, its layout, its standing pose and PD law);
- tracking (tracking.py, the one definition; tracking_env.py, its Gymnasium env CactoAlienGoTracking-v0 on MuJoCo
  and a Brax env on MJX; tracking_vector.py, a vector env of MuJoCo simulations), following trot plans
  (trot_plan.py; plan_pool.py: plans from the planner's own walks);
- the model-based tracker (model_tracker.py: convex MPC on the single rigid body, srb_mpc.py, and swing curves,
  swing.py; no learning): a tracking "policy" bound to a tracking env, the hierarchy's default;
- the hierarchy env CactoAlienGo-v0 (hierarchy.py): the planner decides each phase, a tracking policy walks it.

What runs on them (the controllers, the CaT tracker's training, policy loading, the evaluations) is in
cacto_algo.aliengo. The model-based tracker lives here rather than there because the hierarchy env walks with it
by default, and cacto_envs imports nothing from cacto_algo.
"""

from cacto_envs.tasks.aliengo.planner import AlienGoPlanner, AlienGoPlannerMoving
from cacto_envs.tasks.aliengo.planner_v2 import AlienGoPlannerDetour

__all__ = ["AlienGoPlanner", "AlienGoPlannerDetour", "AlienGoPlannerMoving"]
