"""How the model-based tracker (``cacto_envs.tasks.aliengo.model_tracker.ModelTracker``) is measured, in the CaT
tracker's units so that the numbers compare.

* :func:`random_plan_walks`: the tracker in MuJoCo (``AlienGoTrackingEnv``) on random trot plans, seeded as the
  CaT tracker's foot-placement evaluation seeds them (``tracker_eval.foot_placement``: one plan per seed,
  ``seed``, ``seed + 1``, ...): the touch-down errors (|foothold of the phase - foot xy| of a foot whose contact
  begins, the observation's ``foot_errors``), falls (a hard violation: trunk or thigh on the floor, upside down,
  or a diverged state), and the time it takes on the machine's core: the real-time factor (simulated seconds per
  wall second, tracker and physics and the env's evaluation together) and the tracker's own milliseconds per
  control step.
* :func:`hierarchy_walks`: CactoAlienGo-v0 with the tracker, a high-level controller deciding each phase
  (:mod:`cacto_algo.aliengo.episodes`), summarized as the hierarchy benchmark summarizes its episodes (touch-down
  errors against the planned footholds, success, collisions, falls), plus the real-time factor of the whole loop
  (the planner's solves included) and the same quantiles.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from cacto_algo.aliengo import episodes
from cacto_algo.aliengo.tracker import FOOT_ERRORS, plan_steps
from cacto_envs.tasks.aliengo import hierarchy, model_tracker, tracking, tracking_env

#: The touch-down error quantiles reported (the CaT tracker's, and the 95th percentile of the target).
QUANTILES = (0.1, 0.25, 0.5, 0.75, 0.9, 0.95)


def error_summary(errors) -> dict:
    """Count, quantiles, mean, share under 3 and 5 cm of touch-down errors (m)."""
    errors = np.asarray(errors, float)
    if not errors.size:
        return {"touchdowns": 0}
    return {
        "touchdowns": int(errors.size),
        "touchdown_error_quantiles": {str(q): float(np.quantile(errors, q)) for q in QUANTILES},
        "touchdown_error_mean": float(errors.mean()),
        "touchdown_fraction_under_3cm": float(np.mean(errors < 0.03)),
        "touchdown_fraction_under_5cm": float(np.mean(errors < 0.05)),
    }


def random_plan_walks(
    config: model_tracker.ModelTrackerConfig | None = None, episodes_: int = 16, seed: int = 20_000, progress=False
) -> dict:
    """The tracker on ``episodes_`` random plans (seeds ``seed`` ...) in MuJoCo (module docstring).

    Returns:
      the error summary (:func:`error_summary`), ``fell`` (count) and ``fell_fraction``, ``fell_seeds``, the mean
      episode and plan lengths (control steps), ``real_time_factor``, ``tracker_ms_per_step`` (mean and max) and
      ``qp_status`` (OSQP's final statuses, counted).
    """
    env = tracking_env.AlienGoTrackingEnv()
    tracker = model_tracker.ModelTracker(config, env=env)
    touchdowns, lengths, plan_lengths, fell_seeds = [], [], [], []
    tracker_seconds, step_count, wall, statuses = [], 0, 0.0, {}
    for episode in tqdm(range(episodes_), desc="random plans", file=sys.stderr, disable=not progress):
        obs, _ = env.reset(seed=seed + episode)
        contact = np.ones(4, bool)
        plan_lengths.append(float(np.ceil(float(np.sum(env.plan.durations)) / env.control_dt)))
        length = 0
        start = time.perf_counter()
        while length < plan_steps(env.config):
            length += 1
            t = time.perf_counter()
            action = tracker(obs)
            tracker_seconds.append(time.perf_counter() - t)
            statuses[tracker.mpc.last_status] = statuses.get(tracker.mpc.last_status, 0) + 1
            obs, _, terminated, truncated, info = env.step(action)
            now = np.asarray(tracking.readings_from_mujoco(env.ids, env.data).foot_contact, bool)
            errors = np.linalg.norm(obs[FOOT_ERRORS].reshape(4, 2), axis=-1)
            touchdowns.extend(errors[now & ~contact].tolist())
            contact = now
            if terminated or truncated:
                if info["trunk_or_thigh_contact"] or info["upside_down"] or info["diverged"]:
                    fell_seeds.append(seed + episode)
                break
        wall += time.perf_counter() - start
        step_count += length
        lengths.append(length)
    ms = 1e3 * np.asarray(tracker_seconds)
    return {
        **error_summary(touchdowns),
        "episodes": episodes_,
        "seeds": [seed, seed + episodes_ - 1],
        "fell": len(fell_seeds),
        "fell_fraction": len(fell_seeds) / episodes_,
        "fell_seeds": fell_seeds,
        "episode_length_mean": float(np.mean(lengths)),
        "plan_length_mean": float(np.mean(plan_lengths)),
        "real_time_factor": step_count * env.control_dt / wall,
        "tracker_ms_per_step": {"mean": float(ms.mean()), "max": float(ms.max())},
        "qp_status": statuses,
    }


def hierarchy_walks(agent, rooms, config: hierarchy.HierarchyConfig, tracker_config=None, progress=False) -> dict:
    """CactoAlienGo-v0 walked by the model-based tracker from each room of ``rooms`` [B, n], ``agent`` deciding
    each phase (``controllers.env_controller``).

    Returns:
      ``episodes.summary`` of the episodes, with the error summary (:func:`error_summary`, which adds the 95th
      percentile) over it, ``real_time_factor`` (simulated seconds per wall second of the episodes after the
      first, whose wall time holds the compilations; the planner's solves included), ``simulated_seconds``,
      ``fell_rooms``, and ``_episodes`` (the episodes, for JSON after stripping their ``_`` keys).
    """
    env = hierarchy.AlienGoHierarchyEnv(tracking_policy=model_tracker.ModelTracker(tracker_config), config=config)
    steps = [0]
    step = env.tracker.step

    def counted(action):
        steps[0] += 1
        return step(action)

    env.tracker.step = counted  # count the control steps, to know the simulated time
    rows, episode_steps = [], []
    for x0 in tqdm(rooms, desc="hierarchy", file=sys.stderr, disable=not progress):
        before = steps[0]
        rows.append(episodes.run_episode(env, agent, x0))
        episode_steps.append(steps[0] - before)
    errors = [e for ep in rows for e in ep["_touchdown_errors"]]
    dt = env.tracker.control_dt
    # the first episode's wall time holds the compilations (the planner's iLQR, the tracker's references)
    later = slice(1, None) if len(rows) > 1 else slice(None)
    return {
        **episodes.summary(rows),
        **error_summary(errors),
        "fell_rooms": [i for i, ep in enumerate(rows) if ep["fell"]],
        "real_time_factor": sum(episode_steps[later]) * dt / sum(ep["seconds"] for ep in rows[later]),
        "simulated_seconds": sum(episode_steps) * dt,
        "_episodes": rows,
    }


def ending(episode: dict) -> str:
    """How a hierarchy episode ended, as a word: success, collided, fell or "timed out" (truncated)."""
    if episode["success"]:
        return "success"
    return "collided" if episode["collided"] else "fell" if episode["fell"] else "timed out"


def record_episodes(
    agent, rooms, indices, config: hierarchy.HierarchyConfig, out_dir, tracker_config=None, fps_divisor: int = 4
) -> list[dict]:
    """Videos of hierarchy episodes: room ``rooms[i]`` for each i of ``indices`` walked as :func:`hierarchy_walks`
    walks it (the same agent, config and tracker; rendered, ``config.size`` per view), every ``fps_divisor``-th
    picture written to ``out_dir/room<i>_<ending>.gif`` (:func:`ending`, spaces as underscores).

    Returns: per room its index, ending, phases and the file's name.
    """
    out_dir = Path(out_dir)
    env = hierarchy.AlienGoHierarchyEnv(
        tracking_policy=model_tracker.ModelTracker(tracker_config), config=config, render_mode="rgb_array_list"
    )
    written = []
    try:
        for i in indices:
            episode = episodes.run_episode(env, agent, rooms[i], record=True)
            name = f"room{i}_{ending(episode).replace(' ', '_')}.gif"
            fps = max(1, env.metadata["render_fps"] // fps_divisor)
            hierarchy.write_video(out_dir / name, episode["_frames"][::fps_divisor], fps=fps)
            written.append({"room": int(i), "ending": ending(episode), "phases": episode["phases"], "file": name})
    finally:
        env.close()
    return written


__all__ = ["QUANTILES", "ending", "error_summary", "hierarchy_walks", "random_plan_walks", "record_episodes"]
