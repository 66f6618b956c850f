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
    s = task.split(task.sample_initial_state(jax.random.PRNGKey(0), params), params)
    zero = jnp.zeros(2)
    room = task.join(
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
    config = hierarchy.HierarchyConfig(max_phases=2, size=(64, 48))
    written = model_tracker_eval.record_episodes(
        lambda obs: np.zeros(6, np.float32), np.asarray(room)[None], [0], config, tmp_path, fps_divisor=2
    )
    assert written == [{"room": 0, "ending": "timed out", "phases": 2, "file": "room0_timed_out.gif"}]
    assert (tmp_path / "room0_timed_out.gif").stat().st_size > 0
    json.dumps(written)  # (what the benchmark writes)
