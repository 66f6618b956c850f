"""The AlienGO hierarchy application: the step planner's controllers and walks, the tracker, their evaluation.

The tasks live in ``cacto_envs.tasks.aliengo`` (the LIPM step planner CactoAlienGoPlanner-v0/v1, the tracking
task CactoAlienGoTracking-v0, the hierarchy env CactoAlienGo-v0); this package is what runs on them:

- :mod:`~cacto_algo.aliengo.controllers`: the planner's three high-level controllers, once (the policy alone, TO
  warm-started by the policy and naive TO as MPC, with the planning window as a parameter);
- :mod:`~cacto_algo.aliengo.walks`: the controllers walked on the planner's LIPM in receding horizon, scored;
  naive MPC with longer windows;
- :mod:`~cacto_algo.aliengo.plan_pool`: a planner policy's walks as trot plans, to train the tracker on;
- :mod:`~cacto_algo.aliengo.planner_eval`: the window plans compared (naive TO, policy-warm TO, the policy), and
  a planner run's training curve;
- :mod:`~cacto_algo.aliengo.actor_diagnosis`: why CACTO-BIC's actor does not learn the planner's gait (one TO
  dataset, three learners);
- :mod:`~cacto_algo.aliengo.episodes`: episodes of the hierarchy env CactoAlienGo-v0 and their summary;
- :mod:`~cacto_algo.aliengo.tracker`: the tracker's CaT spec, PPO settings and networks;
- :mod:`~cacto_algo.aliengo.tracker_train`: its training (epochs under a wall-time budget, checkpoints, resume);
- :mod:`~cacto_algo.aliengo.tracker_runs`: its run directories (checkpoints) and :func:`load_policy`;
- :mod:`~cacto_algo.aliengo.tracker_eval`: its evaluations (MJX, MuJoCo, the touch-down errors);
- :mod:`~cacto_algo.aliengo.model_tracker_eval`: the same measurements of the model-based tracker
  (``cacto_envs.tasks.aliengo.model_tracker``, no learning; the hierarchy env's default tracker).

The hierarchy with a trained tracker::

    import gymnasium as gym
    import cacto_envs
    from cacto_algo.aliengo import load_policy

    env = gym.make("CactoAlienGo-v0", tracking_policy=load_policy("runs/aliengo-tracking"))
    env = gym.make("CactoAlienGo-v0")  # the model-based tracker (no learning)

Submodules load on first use: importing this package imports none of them.
"""

from __future__ import annotations

from typing import Any


def __getattr__(name: str) -> Any:
    if name == "load_policy":
        from cacto_algo.aliengo.tracker_runs import load_policy

        return load_policy
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["load_policy"]
