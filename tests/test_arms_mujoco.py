"""The arms' analytic JAX dynamics against MuJoCo (our MJCF twins and Gymnasium's own Reacher), and MuJoCo renders.

MuJoCo is the independent reference: its composite-rigid-body mass matrix, recursive-Newton-Euler bias forces
and passive damping, from models written separately from the JAX code. All comparisons in float64.
"""

from __future__ import annotations

import pathlib

import gymnasium
import jax
import jax.flatten_util
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import cacto_envs
from cacto_envs import mujoco_render
from cacto_envs.tasks import planar_arm

N_STATES = 20
ARM_IDS = ("CactoManipulator-v0", "CactoReacher-v0")
EE_SITE = {"CactoManipulator-v0": "end_effector", "CactoReacher-v0": "fingertip"}
GYM_REACHER_XML = pathlib.Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets" / "reacher.xml"


def _relative_error(ours: np.ndarray, reference: np.ndarray) -> float:
    """|ours - reference|_inf / |reference|_inf."""
    return float(np.max(np.abs(ours - reference)) / np.max(np.abs(reference)))


def _random_arm_states(task, n_joints: int, seed: int):
    """N_STATES (q, qd, tau): q ~ U[-pi, pi], qd ~ U[-3, 3] (large, so Coriolis terms matter), tau within bounds."""
    rng = np.random.default_rng(seed)
    bound = float(task.torque_max)
    q = rng.uniform(-np.pi, np.pi, (N_STATES, n_joints))
    qd = rng.uniform(-3.0, 3.0, (N_STATES, n_joints))
    tau = rng.uniform(-bound, bound, (N_STATES, n_joints))
    return q, qd, tau


@pytest.fixture(scope="module")
def x64():
    with jax.enable_x64(True):
        yield


@pytest.fixture(scope="module", params=ARM_IDS)
def arm_case(request, x64):
    """Task, float64 params, our MJCF model and the analytic functions, jitted once per task."""
    task = cacto_envs.make_task(request.param)
    params = task.default_params()
    assert params.arm.masses.dtype == jnp.float64
    model = mujoco_render.load_model(task)
    fns = {
        "qdd": jax.jit(jax.vmap(planar_arm.joint_accelerations, in_axes=(None, 0, 0, 0))),
        "mass": jax.jit(jax.vmap(planar_arm.mass_matrix, in_axes=(None, 0))),
        "bias": jax.jit(jax.vmap(planar_arm.bias_torques, in_axes=(None, 0, 0))),
        "dynamics": jax.jit(jax.vmap(task.dynamics, in_axes=(0, 0, None))),
        "position": jax.jit(jax.vmap(lambda x: planar_arm.end_effector(params.arm, x[: model.nq]))),
    }
    return task, params, model, fns


def _mujoco_terms(model, q, qd, tau, *, applied: bool = False):
    """MuJoCo's qacc, full M, qfrc_bias, qfrc_passive and the end-effector site at (q, qd, tau) after mj_forward."""
    data = mujoco.MjData(model)
    out = {"qacc": [], "mass": [], "bias": [], "passive": [], "xpos": []}
    for qi, qdi, ti in zip(q, qd, tau):
        data.qpos[: len(qi)] = qi
        data.qvel[: len(qdi)] = qdi
        if applied:
            data.qfrc_applied[: len(ti)] = ti
        else:
            data.ctrl[:] = ti
        mujoco.mj_forward(model, data)
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        out["qacc"].append(data.qacc.copy())
        out["mass"].append(full)
        out["bias"].append(data.qfrc_bias.copy())
        out["passive"].append(data.qfrc_passive.copy())
        out["xpos"].append(data.site_xpos.copy())
    return {k: np.asarray(v) for k, v in out.items()}


def test_mjcf_matches_task_numbers(arm_case):
    """Our MJCF holds the task's dt, masses, inertias (about z), armature and damping; gravity off, no contacts."""
    task, params, model, _ = arm_case
    arm = params.arm
    assert model.opt.timestep == pytest.approx(task.dt)
    assert np.all(model.opt.gravity == 0.0)
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    np.testing.assert_allclose(model.dof_armature, np.asarray(arm.armature))
    np.testing.assert_allclose(model.dof_damping, np.asarray(arm.damping))
    np.testing.assert_allclose(model.actuator_ctrlrange, np.stack([-params.u_max, params.u_max], axis=1))


def test_qacc_matches_mujoco(arm_case):
    """At 20 random states and torques, MuJoCo's qacc (mj_forward) equals our analytic qdd to 1e-6 relative."""
    task, params, model, fns = arm_case
    q, qd, tau = _random_arm_states(task, model.nv, seed=ARM_IDS.index(task.id))
    ref = _mujoco_terms(model, q, qd, tau)
    ours = np.asarray(fns["qdd"](params.arm, q, qd, tau))
    errors = [_relative_error(a, b) for a, b in zip(ours, ref["qacc"])]
    print(f"{task.id}: max relative qacc error over {N_STATES} states = {max(errors):.2e}")
    assert max(errors) < 1e-6
    # The parts, for a diagnosis when the above fails: M(q), C(q, qd) qd, damping.
    np.testing.assert_allclose(np.asarray(fns["mass"](params.arm, q)), ref["mass"], rtol=1e-9, atol=1e-12)
    bias = np.asarray(fns["bias"](params.arm, q, qd))
    np.testing.assert_allclose(bias, ref["bias"], rtol=1e-7, atol=1e-9 * np.max(np.abs(ref["bias"])))
    np.testing.assert_allclose(-np.asarray(params.arm.damping) * qd, ref["passive"], atol=1e-12)


def test_task_dynamics_is_euler_with_mujoco_qacc(arm_case):
    """task.dynamics: q' = q + dt qd and qd' = qd + dt qacc_MuJoCo (the velocity part to 1e-6 relative in qacc)."""
    task, params, model, fns = arm_case
    nv = model.nv
    q, qd, tau = _random_arm_states(task, nv, seed=7)
    ref = _mujoco_terms(model, q, qd, tau)
    rest = np.full((N_STATES, task.state_dim - 2 * nv), 0.05)  # the Reacher's target and error, and t
    x0s = np.concatenate([q, qd, rest], axis=1)
    x1s = np.asarray(fns["dynamics"](x0s, tau, params))
    np.testing.assert_allclose(x1s[:, :nv], q + task.dt * qd, rtol=1e-12, atol=1e-12)
    qdd_from_step = (x1s[:, nv : 2 * nv] - qd) / task.dt
    assert max(_relative_error(a, b) for a, b in zip(qdd_from_step, ref["qacc"])) < 1e-6
    np.testing.assert_allclose(x1s[:, -1], x0s[:, -1] + task.dt)


def test_end_effector_site_matches_position(arm_case):
    """MuJoCo's end-effector site (x, y) equals our forward kinematics (the task's `position` / fingertip)."""
    task, params, model, fns = arm_case
    q, qd, tau = _random_arm_states(task, model.nv, seed=3)
    ref = _mujoco_terms(model, q, qd, tau)
    site = model.site(EE_SITE[task.id]).id
    xs = np.concatenate([q, qd, np.zeros((N_STATES, task.state_dim - 2 * model.nv))], axis=1)
    np.testing.assert_allclose(np.asarray(fns["position"](xs)), ref["xpos"][:, site, :2], atol=1e-10)
    if task.navigation:
        ee = np.asarray(jax.vmap(task.position, in_axes=(0, None))(xs, params))
        np.testing.assert_allclose(ee, ref["xpos"][:, site, :2], atol=1e-10)


def test_reacher_matches_gymnasium_reacher_model(x64):
    """Gymnasium's own reacher.xml (inertia from its geoms, MuJoCo's formulas) gives our link numbers and qacc."""
    task = cacto_envs.make_task("CactoReacher-v0")
    params = task.default_params()
    model = mujoco.MjModel.from_xml_path(str(GYM_REACHER_XML))
    capsule = model.body("body0").id
    np.testing.assert_allclose(model.body_mass[capsule], params.arm.masses[0], rtol=1e-12)
    np.testing.assert_allclose(model.body_inertia[capsule, :2], params.arm.inertias[0], rtol=1e-12)
    np.testing.assert_allclose(
        model.body_mass[model.body("body1").id] + model.body_mass[model.body("fingertip").id],
        params.arm.masses[1],
        rtol=1e-12,
    )
    # Its elbow is limited to +-3 rad and its motors have gear 200: stay inside the limit, apply torques directly.
    q, qd, tau = _random_arm_states(task, 2, seed=11)
    q[:, 1] = np.clip(q[:, 1], -2.9, 2.9)
    pad = np.zeros((N_STATES, 2))
    ref = _mujoco_terms(model, np.hstack([q, pad]), np.hstack([qd, pad]), np.hstack([tau, pad]), applied=True)
    ours = np.asarray(jax.vmap(planar_arm.joint_accelerations, in_axes=(None, 0, 0, 0))(params.arm, q, qd, tau))
    assert max(_relative_error(a, b) for a, b in zip(ours, ref["qacc"][:, :2])) < 1e-6
    mass = np.asarray(jax.vmap(planar_arm.mass_matrix, in_axes=(None, 0))(params.arm, q))
    np.testing.assert_allclose(mass, ref["mass"][:, :2, :2], rtol=1e-9)
    tip = model.body("fingertip").id
    data = mujoco.MjData(model)
    for qi in q[:3]:
        data.qpos[:2] = qi
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(planar_arm.end_effector(params.arm, jnp.asarray(qi)), data.xpos[tip, :2], atol=1e-12)


# ---- rendering -------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def gl():
    try:
        return mujoco_render.gl_backend()
    except RuntimeError as err:
        pytest.skip(f"no headless OpenGL backend here: {err}")


def _pixel(image: np.ndarray, xy, center, extent: float) -> np.ndarray:
    """The pixel showing world point xy in a top-down orthographic picture (vertical extent ``extent``)."""
    h, w, _ = image.shape
    col = w / 2 + (xy[0] - center[0]) * h / extent
    row = h / 2 - (xy[1] - center[1]) * h / extent
    return image[int(round(row)), int(round(col))].astype(int)


def test_render_manipulator_shows_arm_goal_and_obstacles(gl):
    task = cacto_envs.make_task("CactoManipulator-v0")
    params = task.default_params()
    model = mujoco_render.load_model(task)
    extent, center = float(model.cam("top").fovy[0]), model.cam("top").pos[:2]
    x = jnp.asarray([-1.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0])  # the arm below the field
    image = mujoco_render.render_mjcf(task, params, x, size=(400, 300))
    assert image.shape == (300, 400, 3) and image.dtype == np.uint8
    goal = _pixel(image, np.asarray(params.cost.goal), center, extent)
    assert goal[1] > goal[0] + 60 and goal[1] > goal[2] + 60, goal  # green
    obstacle = _pixel(image, np.asarray(params.cost.obstacle_centers[1]), center, extent)
    assert np.ptp(obstacle) < 20 and 80 < obstacle[0] < 200, obstacle  # grey, darker than the floor
    tip = _pixel(image, np.asarray(task.position(x, params)), center, extent)
    assert tip[0] > tip[2] + 80, tip  # the orange end-effector site


def test_render_reacher_shows_target(gl):
    task = cacto_envs.make_task("CactoReacher-v0")
    params = task.default_params()
    model = mujoco_render.load_model(task)
    extent, center = float(model.cam("top").fovy[0]), model.cam("top").pos[:2]
    x = task.sample_initial_state(jax.random.PRNGKey(2), params)
    x = x.at[4:6].set(jnp.asarray([-0.12, 0.09]))
    image = mujoco_render.render_mjcf(task, params, x)
    assert image.shape == (480, 480, 3)
    target = _pixel(image, np.asarray(x[4:6]), center, extent)
    assert target[0] > target[1] + 80 and target[0] > target[2] + 80, target  # red


def test_renderer_reuses_context(gl):
    task = cacto_envs.make_task("CactoReacher-v0")
    params = task.default_params()
    xs = np.zeros((2, task.state_dim))
    xs[1, :2] = (1.0, -0.5)
    with mujoco_render.MjcfRenderer(task, size=(96, 64)) as renderer:
        a, b = renderer.render(params, xs[0]), renderer.render(params, xs[1])
    assert a.shape == b.shape == (64, 96, 3)
    assert np.any(a != b)
    np.testing.assert_array_equal(a, mujoco_render.render_mjcf(task, params, xs[0], size=(96, 64)))


def test_no_backend_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(mujoco_render, "_probe", lambda backend: f"{backend} is not installed")
    mujoco_render.gl_backend.cache_clear()
    try:
        with pytest.raises(RuntimeError, match="neither EGL nor OSMesa") as info:
            mujoco_render.gl_backend()
        assert "egl is not installed" in str(info.value) and "osmesa is not installed" in str(info.value)
    finally:
        mujoco_render.gl_backend.cache_clear()


def _reference_accelerations(arm, q, qd, tau):
    """qdd by a dense LAPACK solve of the stacked mass matrix (a different path from the unrolled Cholesky)."""
    rhs = tau - planar_arm.bias_torques(arm, q, qd) - arm.damping * qd
    return jnp.linalg.solve(planar_arm.mass_matrix(arm, q), rhs)


@pytest.mark.slow  # ~25 s a case (compiling jacrev and the Hessian); the default run checks the dynamics' gradients
# against central differences in tests/test_conformance_task.py
@pytest.mark.parametrize("task_id", ARM_IDS)
def test_the_implicit_derivative_of_the_forward_dynamics_is_exact(x64, task_id):
    """joint_accelerations' custom jvp (dqdd = -M^-1 dr at fixed qdd) equals central finite differences in q, qd,
    tau and the arm's parameters, forward and reverse, and its second derivative in q equals that of a LAPACK
    solve."""
    task = cacto_envs.make_task(task_id)
    arm = task.default_params().arm
    # nonzero armature and damping, so that their terms are checked too
    arm = jax.tree_util.tree_map(lambda a: a + 0.05 * (1.0 + jnp.arange(a.size, dtype=a.dtype).reshape(a.shape)), arm)
    n = arm.lengths.shape[0]
    q, qd, tau = (s[0] for s in _random_arm_states(task, n, seed=7))
    q, qd, tau = jnp.asarray(q), jnp.asarray(qd), jnp.asarray(tau)
    args = (arm, q, qd, tau)
    flat, unravel = jax.flatten_util.ravel_pytree(args)
    f = lambda v: planar_arm.joint_accelerations(*unravel(v))  # noqa: E731
    f_ref = lambda v: _reference_accelerations(*unravel(v))  # noqa: E731
    h = 1e-6
    steps = h * jnp.eye(flat.size)

    @jax.jit
    def everything(v):
        return dict(
            value=f(v),
            value_ref=f_ref(v),
            fwd=jax.jacfwd(f)(v),
            rev=jax.jacrev(f)(v),
            fd=(jax.vmap(f)(v + steps) - jax.vmap(f)(v - steps)).T / (2 * h),
            hess=jax.hessian(lambda q: jnp.sum(planar_arm.joint_accelerations(arm, q, qd, tau) ** 2))(q),
            hess_ref=jax.hessian(lambda q: jnp.sum(_reference_accelerations(arm, q, qd, tau) ** 2))(q),
        )

    out = {k: np.asarray(v) for k, v in everything(flat).items()}
    np.testing.assert_allclose(out["value"], out["value_ref"], rtol=1e-12)
    np.testing.assert_allclose(out["fwd"], out["rev"], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(out["fwd"], out["fd"], rtol=1e-5, atol=1e-6 * np.max(np.abs(out["fd"])))
    np.testing.assert_allclose(out["hess"], out["hess_ref"], rtol=1e-8, atol=1e-10 * np.max(np.abs(out["hess_ref"])))
