"""Episodes of CactoAlienGo-v0, the hierarchy: the planner's controllers decide each phase, the tracker walks it in
MuJoCo; and how a set of episodes is summarized.

An episode is scored as the env scores it (``cacto_envs.tasks.aliengo.hierarchy``): success = the trunk within the
tolerance of the moving target at a phase end with no collision and no fall. Next to it, the touch-down
foot-placement errors (|planned foothold - foot xy| when a foot's contact begins) and the tracker's reward.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Mapping, Sequence

import numpy as np
from tqdm import tqdm

from cacto_algo.aliengo.controllers import BatchController
from cacto_envs.tasks.aliengo import outcomes

#: A hierarchy agent: the env's observation [n + 1] -> its Gymnasium action [m].
Agent = Callable[[np.ndarray], np.ndarray]

QUANTILES = (0.1, 0.25, 0.5, 0.75, 0.9)


def run_episode(env, agent: Agent, x0, record: bool = False) -> dict:
    """One episode of the hierarchy env from planner state x0 [n] (``reset(seed=0, options={"planner_state"})``).

    Args:
      env: an ``AlienGoHierarchyEnv`` (``render_mode="rgb_array_list"`` when ``record``).
      agent: observation -> action (``controllers.env_controller``).
      x0: the planner start state (its room).
      record: keep the rendered frames.

    Returns:
      success, collided, fell, phases, final_distance, seconds, mean_tracking_reward; and ``_path`` (the trunk's
      xy after each phase, [phases + 1, 2]), ``_touchdown_errors`` (m) and ``_frames`` (arrays, not for JSON).
    """
    obs, _ = env.reset(seed=0, options={"planner_state": x0})
    path, errors, tracking_rewards = [env.tracker.data.qpos[0:2].copy()], [], []
    frames = env.render() if record else []
    start = time.perf_counter()
    while True:
        obs, _, terminated, truncated, info = env.step(agent(obs))
        path.append(env.tracker.data.qpos[0:2].copy())
        errors.extend(info["touchdown_errors"].tolist())
        tracking_rewards.append(info["tracking_reward"])
        if record:
            frames.extend(env.render())
        if terminated or truncated:
            break
    return {
        "success": bool(info["success"]),
        "collided": bool(info["collided"]),
        "fell": bool(info["fell"]),
        "phases": int(info["phase"]),
        "final_distance": float(info["distance"]),
        "seconds": time.perf_counter() - start,
        "mean_tracking_reward": float(np.mean(tracking_rewards)),
        "_path": np.asarray(path),
        "_touchdown_errors": errors,
        "_frames": frames,
    }


def run_episodes(env, agents: Mapping[str, Agent], rooms: Sequence, progress: bool = False) -> dict[str, list[dict]]:
    """:func:`run_episode` of every agent from every room: name -> the episodes, in room order."""
    rows: dict[str, list[dict]] = {}
    bar = tqdm(total=len(agents) * len(rooms), desc="episodes", file=sys.stderr, disable=not progress)
    for name, agent in agents.items():
        rows[name] = []
        for x0 in rooms:
            rows[name].append(run_episode(env, agent, x0))
            bar.update()
    bar.close()
    return rows


def summary(episodes: list[dict]) -> dict:
    """The rates and means of :func:`run_episode` results: success, collision and fall rates, mean phases, the
    median final distance, the mean tracking reward, the touch-down errors' count, quantiles and share under 5 cm,
    the seconds and the count ``n``."""
    errors = np.asarray([e for ep in episodes for e in ep["_touchdown_errors"]])
    return {
        "success_rate": float(np.mean([ep["success"] for ep in episodes])),
        "collision_rate": float(np.mean([ep["collided"] for ep in episodes])),
        "fall_rate": float(np.mean([ep["fell"] for ep in episodes])),
        "mean_phases": float(np.mean([ep["phases"] for ep in episodes])),
        "median_final_distance": float(np.median([ep["final_distance"] for ep in episodes])),
        "mean_tracking_reward": float(np.mean([ep["mean_tracking_reward"] for ep in episodes])),
        "touchdowns": int(errors.size),
        "touchdown_error_quantiles": {str(q): float(np.quantile(errors, q)) for q in QUANTILES} if errors.size else {},
        "touchdown_fraction_under_5cm": float(np.mean(errors < 0.05)) if errors.size else None,
        "seconds": float(sum(ep["seconds"] for ep in episodes)),
        "n": len(episodes),
    }


def perfect_tracking(task, params, controller: BatchController, rooms, phases: int) -> dict:
    """The controller walked on the planner's own LIPM from the same rooms for the same phases: what the
    hierarchy would reach if the tracker followed every phase perfectly (``outcomes.outcome(...).summary()``)."""
    xs, us = outcomes.walk(task, params, rooms, lambda window, j: controller(window), phases)
    return outcomes.outcome(task, params, xs, us).summary()


__all__ = ["Agent", "perfect_tracking", "run_episode", "run_episodes", "summary"]
