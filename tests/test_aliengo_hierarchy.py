"""CactoAlienGo-v0, the AlienGO hierarchy: the measured planner state, the phase plans, the episode's ends, the
pictures and the video writer."""

from __future__ import annotations

import dataclasses

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import cacto_envs
from cacto_envs import functional, mujoco_render
from cacto_envs.tasks.aliengo import hierarchy, model_tracker, outcomes, trot_plan

TASK = cacto_envs.make_task(hierarchy.PLANNER_ID)
PARAMS = TASK.default_params()


def _states(n, seed=0):
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    return jax.vmap(lambda k: TASK.sample_initial_state(k, PARAMS))(keys)


def _controls(n, seed=1):
    low, high = TASK.control_bounds(PARAMS)
    return jax.random.uniform(jax.random.PRNGKey(seed), (n, TASK.control_dim), minval=low, maxval=high)


def _quiet_room(com=(0.0, 0.0), target=(3.0, 0.0), obstacle=(-3.0, 3.0), obstacle_velocity=(0.0, 0.0)):
    """A planner state in a 10 m room: the CoM, target and obstacle where asked, nothing else moving."""
    x = _states(1)[0]
    s = TASK.split(x, PARAMS)
    return np.asarray(
        TASK.join(
            s._replace(
                com=jnp.asarray(com),
                com_velocity=jnp.zeros(2),
                walls=jnp.asarray([5.0, 5.0, -5.0, -5.0]),
                obstacle=jnp.asarray(obstacle),
                obstacle_velocity=jnp.asarray(obstacle_velocity),
                target=jnp.asarray(target),
                target_velocity=jnp.zeros(2),
                k=jnp.zeros(()),
            )
        )
    )


def test_stance_offsets_invert_the_phase_plans_footholds():
    @jax.jit
    @jax.vmap
    def check(x, u):
        s0 = TASK.split(x, PARAMS)
        s1 = TASK.split(TASK.dynamics(x, u, PARAMS), PARAMS)
        plan = hierarchy.phase_plan(TASK, PARAMS, x, u, jnp.zeros((4, 2)), 0.32)
        # the pair landing at the phase end stands in phase k + 1 on feet[1]: its offsets are the control's
        landed = hierarchy.stance_offsets(s1.com, plan.feet[1], s1.k)
        # and the pair standing now, placed as from_lipm places it, gives back the state's offsets
        standing = trot_plan.from_lipm(
            jnp.stack([s0.com, s1.com]),
            jnp.stack([s0.com_velocity, s1.com_velocity]),
            jnp.stack([s0.front_offset, s1.front_offset]),
            jnp.stack([s0.rear_offset, s1.rear_offset]),
            jnp.ones(1) * 0.375,
            jnp.zeros((1, 2)),
            4.429,
            s0.k,
        )
        now = hierarchy.stance_offsets(s0.com, standing.feet[0], s0.k)
        return jnp.concatenate(landed), jnp.concatenate(now), jnp.concatenate([s0.front_offset, s0.rear_offset])

    xs, us = _states(16), _controls(16)
    xs = xs.at[8:, -1].set(1.0)  # odd phases too: the other pair stands
    landed, now, offsets = check(xs, us)
    np.testing.assert_allclose(landed, us[:, 0:4], atol=2e-6)
    np.testing.assert_allclose(now, offsets, atol=2e-6)


@pytest.mark.slow  # ~4.5 s of compiles; the default run is near its 10-minute budget
def test_phase_plan_follows_the_planners_lipm_phase():
    feet = jnp.arange(8.0).reshape(4, 2)

    @jax.jit
    @jax.vmap
    def check(x, u):
        plan = hierarchy.phase_plan(TASK, PARAMS, x, u, feet, 0.3)
        s1 = TASK.split(TASK.dynamics(x, u, PARAMS), PARAMS)
        end = trot_plan.reference(plan, plan.durations[0] * (1 - 1e-6))
        return plan, end, s1

    xs, us = _states(8, seed=3), _controls(8, seed=4)
    plan, end, s1 = check(xs, us)
    np.testing.assert_allclose(plan.durations[:, 0], us[:, 5] + TASK.nominal_duration, rtol=1e-6)
    np.testing.assert_allclose(end.base, s1.com, atol=2e-4)
    np.testing.assert_allclose(end.base_velocity, s1.com_velocity, atol=2e-3)
    np.testing.assert_array_equal(plan.feet[:, 0], np.broadcast_to(feet, (8, 4, 2)))  # where the feet are now
    np.testing.assert_allclose(plan.base_height, 0.3)
    np.testing.assert_array_equal(plan.lipm_phase[:, 0], 1.0)


@pytest.mark.slow  # ~3.5 s: the env's compiles; the default run is near its 10-minute budget
def test_reset_measures_the_standing_robot_as_the_planner_state():
    env = hierarchy.AlienGoHierarchyEnv()
    x0 = np.asarray(_states(1, seed=7)[0])
    obs, info = env.reset(seed=0, options={"planner_state": x0})
    assert obs.shape == (TASK.state_dim + 1,) and obs.dtype == np.float32
    s, s0 = TASK.split(jnp.asarray(obs[:-1]), PARAMS), TASK.split(jnp.asarray(x0), PARAMS)
    np.testing.assert_allclose(s.com, s0.com, atol=1e-5)  # the trunk stands at the CoM
    np.testing.assert_allclose(s.com_velocity, 0.0, atol=1e-6)
    # the home feet are the planner's zero offsets (up to the MJCF's hip x 0.2399 against the planner's 0.2407)
    np.testing.assert_allclose(np.concatenate([s.front_offset, s.rear_offset]), 0.0, atol=1.5e-3)
    for name in ("obstacle", "walls", "target", "target_velocity", "obstacle_velocity"):
        np.testing.assert_allclose(getattr(s, name), getattr(s0, name), atol=1e-5, err_msg=name)
    assert float(s.k) == 0.0 and obs[-1] == 1.0  # even phase: FL + RR stand
    # the LIPM walks that the hierarchy is compared with start from the same state (outcomes.at_rest)
    np.testing.assert_allclose(obs[:-1], outcomes.at_rest(TASK, PARAMS, x0[None])[0], atol=1.5e-3)
    assert info["phase"] == 0 and not info["success"]


@pytest.mark.slow  # ~3 s of MuJoCo phases; the default run is near its 10-minute budget
def test_standing_still_moves_the_target_and_obstacle_and_truncates():
    env = hierarchy.AlienGoHierarchyEnv(
        tracking_policy=hierarchy.stand_still, config=hierarchy.HierarchyConfig(max_phases=2)
    )
    x0 = _quiet_room(obstacle_velocity=(0.2, -0.1))
    x0 = np.asarray(TASK.join(TASK.split(jnp.asarray(x0), PARAMS)._replace(target_velocity=jnp.asarray([0.0, 0.1]))))
    obs, _ = env.reset(seed=0, options={"planner_state": x0})
    action = np.zeros(6, np.float32)  # dt = 0.375 s: 19 control steps of 0.02 s
    obs, reward, terminated, truncated, info = env.step(action)
    assert info["phase"] == 1 and info["control_steps"] == 19 and not (terminated or truncated)
    assert np.isfinite(reward)
    s = TASK.split(jnp.asarray(obs[:-1]), PARAMS)
    elapsed = 19 * 0.02
    np.testing.assert_allclose(s.obstacle, np.array([-3.0, 3.0]) + elapsed * np.array([0.2, -0.1]), atol=1e-5)
    np.testing.assert_allclose(s.target, np.array([3.0, elapsed * 0.1]), atol=1e-5)
    assert float(s.k) == 1.0 and obs[-1] == -1.0  # the other pair stands in phase 1
    obs, reward, terminated, truncated, info = env.step(action)
    assert truncated and not terminated and info["phase"] == 2
    assert not info["fell"]  # holding the home pose, the robot stands


@pytest.mark.slow  # 10-25 s, mostly compiling: in the slow run so that the default run fits 10 minutes
def test_an_obstacle_running_into_the_trunk_ends_the_episode():
    env = hierarchy.AlienGoHierarchyEnv(tracking_policy=hierarchy.stand_still)
    env.reset(seed=0, options={"planner_state": _quiet_room(obstacle=(1.2, 0.0), obstacle_velocity=(-3.0, 0.0))})
    _, _, terminated, truncated, info = env.step(np.zeros(6, np.float32))
    assert terminated and not truncated
    assert info["collided"] and not info["success"] and not info["reached"]
    assert info["control_steps"] < 19  # it stopped at the control step of the collision


@pytest.mark.slow
def test_standing_at_the_target_is_a_success():
    env = hierarchy.AlienGoHierarchyEnv(tracking_policy=hierarchy.stand_still)
    env.reset(seed=0, options={"planner_state": _quiet_room(target=(0.1, 0.0))})
    _, _, terminated, _, info = env.step(np.zeros(6, np.float32))
    assert terminated and info["success"] and info["reached"] and not info["collided"] and not info["fell"]
    assert info["distance"] < 0.15


@pytest.mark.slow  # ~5 s: two envs' compiles and a phase each; the default run is near its 10-minute budget
def test_the_planner_state_after_a_phase_has_the_planned_or_the_measured_velocity():
    x0 = _quiet_room()
    action = np.asarray([0.5, 0.0, 0.5, 0.0, 0.0, 0.0], np.float32)  # offsets of 0.05 m, dt = 0.375 s
    velocities = {}
    for source in hierarchy.VELOCITY_SOURCES:
        env = hierarchy.AlienGoHierarchyEnv(tracking_policy=hierarchy.stand_still, velocity_source=source)
        assert env.config.velocity_source == source
        obs, _ = env.reset(seed=0, options={"planner_state": x0})
        u = functional.action_to_control(TASK, PARAMS, jnp.asarray(action))
        for _ in range(2):  # (in the first phase the pair that stands is at the home pose: the CoM stays)
            x = jnp.asarray(obs[:-1])
            planned = np.asarray(TASK.split(TASK.dynamics(x, u, PARAMS), PARAMS).com_velocity)
            obs, _, terminated, _, _ = env.step(action)
            assert not terminated
        s = TASK.split(jnp.asarray(obs[:-1]), PARAMS)
        np.testing.assert_allclose(s.com, env.tracker.data.qpos[0:2], atol=1e-5)  # the position is measured
        expected = planned if source == "planned" else env.tracker.data.qvel[0:2]
        np.testing.assert_allclose(s.com_velocity, expected, atol=1e-5, err_msg=source)
        velocities[source] = np.asarray(s.com_velocity)
    # standing still, the trunk barely moves while the plan's second phase walks forward: the two sources differ
    assert abs(velocities["planned"][0]) > 0.1 and abs(velocities["measured"][0]) < 0.05


def test_the_tracking_policy_is_called_with_tracking_observations():
    seen = []

    def policy(obs):
        seen.append(np.asarray(obs).shape)
        return np.zeros(12)

    env = gymnasium.make("CactoAlienGo-v0", tracking_policy=policy)
    env.reset(seed=1)
    env.step(env.action_space.sample())
    assert seen and all(shape == (69,) for shape in seen)


def test_the_default_tracker_is_the_model_based_one_bound_to_the_tracking_env():
    env = gymnasium.make("CactoAlienGo-v0").unwrapped
    assert isinstance(env.tracking_policy, model_tracker.ModelTracker)
    assert env.tracking_policy.env is env.tracker
    bound = []

    class Bindable:
        def bind(self, tracking_env):
            bound.append(tracking_env)

        def __call__(self, obs):
            return np.zeros(12)

    env = hierarchy.AlienGoHierarchyEnv(tracking_policy=Bindable())
    assert bound == [env.tracker]
    np.testing.assert_array_equal(hierarchy.stand_still(np.zeros(69)), np.zeros(12))


def test_bad_input_is_a_clear_error():
    env = hierarchy.AlienGoHierarchyEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(6))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(6, np.nan))
    with pytest.raises(ValueError, match="planner_state"):
        env.reset(options={"planner_state": np.zeros(3)})
    with pytest.raises(ValueError, match="render_mode"):
        hierarchy.AlienGoHierarchyEnv(render_mode="human")
    with pytest.raises(TypeError, match="callable"):
        hierarchy.AlienGoHierarchyEnv(tracking_policy="runs/x")
    with pytest.raises(ValueError, match="max_phases"):
        hierarchy.HierarchyConfig(max_phases=0)
    with pytest.raises(ValueError, match="planner_id"):
        hierarchy.HierarchyConfig(planner_id="CactoAlienGoPlanner-v0")  # no moving target: another state layout
    with pytest.raises(ValueError, match="velocity_source"):
        hierarchy.HierarchyConfig(velocity_source="estimated")


def test_v1_plans_with_the_planner_v2_for_120_phases():
    env = gymnasium.make("CactoAlienGo-v1").unwrapped
    assert env.config.planner_id == "CactoAlienGoPlanner-v2" and env.config.max_phases == 120
    assert env.task.id == "CactoAlienGoPlanner-v2" and env.observation_space.shape == (24,)
    # the target moves as the planner moves it: held inside the reachable box near a wall
    walls = np.asarray([1.2, 3.0, -2.0, -1.5])
    held = np.asarray(env._move_target(np.asarray([0.5, 0.0]), np.asarray([0.1, 0.0]), walls, 5.0))
    np.testing.assert_allclose(held, [1.2 - 0.25 - 0.31 - 0.05, 0.0], atol=1e-6)
    v0 = gymnasium.make("CactoAlienGo-v0").unwrapped
    assert v0.config.planner_id == hierarchy.PLANNER_ID and v0.config.max_phases == 60
    np.testing.assert_allclose(v0._move_target(np.asarray([0.5, 0.0]), np.asarray([0.1, 0.0]), walls, 5.0), [1.0, 0.0])


def test_gymnasium_checker_passes():
    env = gymnasium.make("CactoAlienGo-v0").unwrapped
    check_env(env, skip_render_check=True)


@pytest.fixture
def gl():
    try:
        return mujoco_render.gl_backend()
    except RuntimeError as err:
        pytest.skip(f"no headless OpenGL backend here: {err}")


@pytest.mark.slow  # ~4 s: a render worker and its pictures; the default run is near its 10-minute budget
def test_pictures_and_video(gl, tmp_path):
    config = hierarchy.HierarchyConfig(size=(64, 48), render_every=5)
    env = hierarchy.AlienGoHierarchyEnv(config=config, render_mode="rgb_array_list")
    env.reset(seed=0, options={"planner_state": _quiet_room()})
    env.step(np.zeros(6, np.float32))  # 19 control steps: a picture at steps 5, 10, 15
    frames = env.render()
    assert len(frames) == 1 + 3
    assert all(f.shape == (48, 128, 3) and f.dtype == np.uint8 for f in frames)
    assert env.render() == []  # handed out once
    assert np.any(frames[0] != frames[-1])  # the trail and the footholds appear
    path = hierarchy.write_video(tmp_path / "episode.gif", frames, fps=10)
    import imageio.v3 as iio

    assert iio.imread(path, index=None).shape[0] == len(frames)
    with pytest.raises(ValueError, match="no frames"):
        hierarchy.write_video(tmp_path / "none.gif", [])
    env.close()
    single = hierarchy.AlienGoHierarchyEnv(config=dataclasses.replace(config), render_mode="rgb_array")
    single.reset(seed=0)
    assert single.render().shape == (48, 128, 3)
    single.close()
