"""The model-based tracker's evaluation helpers: how an episode's ending is named, and the recorded videos."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_algo.aliengo import model_tracker_eval
from cacto_envs import mujoco_render
from cacto_envs.tasks.aliengo import hierarchy


def _quiet_room(task, params):
    """A planner state at rest in a 10 m room, the target 3 m ahead, the obstacle out of the way, nothing moving."""
    s = task.split(task.sample_initial_state(jax.random.PRNGKey(0), params), params)
    zero = jnp.zeros(2)
    return task.join(
        s._replace(
            com=zero,
            com_velocity=zero,
            walls=jnp.asarray([5.0, 5.0, -5.0, -5.0]),
            obstacle=jnp.asarray([-3.0, 3.0]),
            obstacle_velocity=zero,
            target=jnp.asarray([3.0, 0.0]),
            target_velocity=zero,
        )
    )


@pytest.mark.parametrize(
    ("flags", "word"),
    [
        ({"success": True, "collided": False, "fell": False}, "success"),
        ({"success": False, "collided": True, "fell": False}, "collided"),
        ({"success": False, "collided": False, "fell": True}, "fell"),
        ({"success": False, "collided": False, "fell": False}, "timed out"),
    ],
)
def test_ending_names_how_an_episode_ended(flags, word):
    assert model_tracker_eval.ending(flags) == word


@pytest.mark.slow  # ~15 s: the tracker's and the renderer's start, two phases; the default run is near 10 minutes
def test_record_episodes_writes_one_gif_per_room_named_for_its_ending(tmp_path):
    try:
        mujoco_render.gl_backend()
    except RuntimeError as err:
        pytest.skip(f"no headless OpenGL backend here: {err}")
    task = cacto_envs.make_task(hierarchy.PLANNER_ID)
    params = task.default_params()
    room = _quiet_room(task, params)
    config = hierarchy.HierarchyConfig(max_phases=2, size=(64, 48))
    written = model_tracker_eval.record_episodes(
        lambda obs: np.zeros(6, np.float32), np.asarray(room)[None], [0], config, tmp_path, fps_divisor=2
    )
    assert written == [{"room": 0, "ending": "timed out", "phases": 2, "file": "room0_timed_out.gif"}]
    assert (tmp_path / "room0_timed_out.gif").stat().st_size > 0
    json.dumps(written)  # (what the benchmark writes)


@pytest.mark.slow  # ~15 s: the tracker's start and two phases; the default run is near its 10-minute budget
def test_phase_drift_records_every_phase_against_the_lipm():
    from benchmarks.aliengo_phase_drift import drift_episode

    env = hierarchy.AlienGoHierarchyEnv(config=hierarchy.HierarchyConfig(max_phases=2))
    task, params = env.task, env.params
    x0 = _quiet_room(task, params)
    # a small step forward each phase (physical controls: offsets 0.05 m, dt 0.375 s)
    episode = drift_episode(env, lambda xs: jnp.asarray([[0.05, 0.0, 0.05, 0.0, 0.0, 0.0]]), np.asarray(x0))
    assert episode["ending"] == "timed out" and episode["phases"] == len(episode["per_phase"]) == 2
    for phase in episode["per_phase"]:
        assert phase["saturated"] == 0
        assert 0.0 <= phase["tracking_error"] < 0.05  # the tracker follows its reference within centimetres
        assert 0.0 <= phase["com_error"] < 0.1 and np.isfinite(phase["velocity_error"])
    assert env.tracker.step.__name__ == "step"  # the recording hook is removed again
