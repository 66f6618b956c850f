"""MuJoCo pictures of the tasks that have an MJCF twin (the arms). Offscreen and headless; never imported by the core.

``render_mjcf(task, params, x)`` poses the task's model (``cacto_envs/assets/<task.mjcf_asset>``) at the state x
and renders it from the model's ``top`` camera with ``mujoco.Renderer``. Conventions a task with an
``mjcf_asset`` follows:
  * its state starts with the model's qpos, then its qvel: x[:nq] = qpos, x[nq:nq + nv] = qvel;
  * optionally ``task.mjcf_markers(x, params) -> {mocap_body_name: xy}`` places mocap markers (the Reacher's
    target);
  * navigation tasks (``task.navigation``) get their obstacle ellipses and goal, read from ``params.cost``,
    drawn as extra scene geoms (pictures only; the physics has no obstacles).

OpenGL backend. MuJoCo picks its GL context class from the MUJOCO_GL variable when ``mujoco`` is imported.
If the user has set MUJOCO_GL, it is used as is. Otherwise the first of EGL and OSMesa that can render is
chosen (each is tried in a short subprocess, because PyOpenGL fixes its platform once per process), MUJOCO_GL
is set to it, and -- when ``mujoco`` was imported earlier with the variable unset, i.e. bound to GLFW, which
needs a display -- MuJoCo's context class is re-bound to the chosen backend. When neither works, a
RuntimeError names both and says why each failed.
"""

from __future__ import annotations

import functools
import importlib
import os
import pathlib
import subprocess
import sys

import numpy as np

from cacto_envs.task import Params, Task

ASSETS = pathlib.Path(__file__).parent / "assets"
HEADLESS_BACKENDS = ("egl", "osmesa")

_PROBE = """
import mujoco
model = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom type="sphere" size="1"/></worldbody></mujoco>')
with mujoco.Renderer(model, 8, 8) as renderer:
    renderer.update_scene(mujoco.MjData(model))
    renderer.render()
"""

OBSTACLE_RGBA = (0.55, 0.55, 0.55, 1.0)
GOAL_RGBA = (0.17, 0.63, 0.17, 1.0)
TRAIL_RGBA = (0.85, 0.33, 0.1, 0.9)


def _probe(backend: str) -> str | None:
    """None when a subprocess can render with ``backend``, else the reason it could not."""
    env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=120
        )
    except (OSError, subprocess.TimeoutExpired) as err:
        return f"{type(err).__name__}: {err}"
    if proc.returncode == 0:
        return None
    lines = [line for line in proc.stderr.strip().splitlines() if line.strip()]
    return lines[-1] if lines else f"exit status {proc.returncode}"


@functools.cache
def gl_backend() -> str:
    """The OpenGL backend MuJoCo renders with in this process (chosen once; see the module docstring).

    Raises:
      RuntimeError: MUJOCO_GL is unset and neither EGL nor OSMesa can render here.
    """
    user_choice = os.environ.get("MUJOCO_GL", "").strip().lower()
    if user_choice:
        return user_choice
    reasons = {}
    for backend in HEADLESS_BACKENDS:
        reason = _probe(backend)
        if reason is None:
            os.environ["MUJOCO_GL"] = backend
            _bind_mujoco_context(backend)
            return backend
        reasons[backend] = reason
    detail = "; ".join(f"{name}: {why}" for name, why in reasons.items())
    raise RuntimeError(
        "MuJoCo offscreen rendering needs a headless OpenGL backend, and neither EGL nor OSMesa works here "
        f"({detail}). Install an EGL driver (e.g. libegl1 with a GPU or Mesa) or OSMesa (libosmesa6), or set "
        "MUJOCO_GL to a backend that works before importing mujoco."
    )


def _bind_mujoco_context(backend: str) -> None:
    """Make MuJoCo's Renderer use ``backend`` even if ``mujoco`` was imported before MUJOCO_GL was set."""
    gl_context = sys.modules.get("mujoco.rendering.classic.gl_context")
    if gl_context is None:  # mujoco not imported yet: it will read MUJOCO_GL itself
        return
    os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    context_class = importlib.import_module(f"mujoco.{backend}").GLContext
    if getattr(gl_context, "GLContext", None) is not context_class:
        gl_context.GLContext = context_class


def _mujoco():
    """``import mujoco`` after the GL backend is settled."""
    gl_backend()
    import mujoco

    return mujoco


def load_model(task: Task):
    """The task's MJCF model (``mujoco.MjModel``), compiled from cacto_envs/assets/<task.mjcf_asset>."""
    asset = getattr(task, "mjcf_asset", None)
    if not asset:
        raise ValueError(f"{type(task).__name__} has no mjcf_asset; render it with cacto_envs.render instead")
    import mujoco

    return mujoco.MjModel.from_xml_path(str(ASSETS / asset))


def pose_model(task: Task, params: Params, model, x):
    """A ``mujoco.MjData`` of ``model`` posed at the task state x (qpos, qvel, markers), after mj_forward."""
    import mujoco

    x = np.asarray(x, dtype=np.float64)
    data = mujoco.MjData(model)
    data.qpos[:] = x[: model.nq]
    data.qvel[:] = x[model.nq : model.nq + model.nv]
    markers = getattr(task, "mjcf_markers", None)
    if markers is not None:
        for name, xy in markers(x, params).items():
            mocap_id = model.body_mocapid[model.body(name).id]
            data.mocap_pos[mocap_id, :2] = np.asarray(xy, dtype=np.float64)
    mujoco.mj_forward(model, data)
    return data


def _add_geom(mujoco, scene, geom_type, size, pos, rgba) -> None:
    if scene.ngeom >= scene.maxgeom:
        return
    mujoco.mjv_initGeom(
        scene.geoms[scene.ngeom],
        geom_type,
        np.asarray(size, dtype=np.float64),
        np.asarray(pos, dtype=np.float64),
        np.eye(3).ravel(),
        np.asarray(rgba, dtype=np.float32),
    )
    scene.ngeom += 1


def _add_navigation_field(mujoco, scene, cost, scale: float) -> None:
    """Obstacle ellipses (flat ellipsoids below the arm) and the goal (a sphere) as scene geoms."""
    for (xc, yc), (a, b) in zip(np.asarray(cost.obstacle_centers), np.asarray(cost.obstacle_axes)):
        _add_geom(mujoco, scene, mujoco.mjtGeom.mjGEOM_ELLIPSOID, (a / 2, b / 2, 0.01 * scale),
                  (xc, yc, -0.05 * scale), OBSTACLE_RGBA)
    gx, gy = np.asarray(cost.goal)
    _add_geom(mujoco, scene, mujoco.mjtGeom.mjGEOM_SPHERE, (0.03 * scale,) * 3, (gx, gy, 0.02 * scale), GOAL_RGBA)


def _add_trail(mujoco, scene, points: np.ndarray, width: float) -> None:
    """A polyline through points [K, 2] (e.g. the path of the end-effector)."""
    for p, q in zip(points[:-1], points[1:]):
        if scene.ngeom >= scene.maxgeom:
            return
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.eye(3).ravel(),
                            np.asarray(TRAIL_RGBA, dtype=np.float32))
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, width, np.array([p[0], p[1], 0.0]),
                             np.array([q[0], q[1], 0.0]))
        scene.ngeom += 1


class MjcfRenderer:
    """A reusable offscreen renderer of one task's MJCF model (keeps the GL context between frames).

    ``render_mjcf`` builds one per picture; hold one of these (and ``close()`` it, or use ``with``) to draw many
    frames of the same task quickly.

    Args:
      task: a task with an ``mjcf_asset``.
      size: (width, height) in pixels.
    """

    def __init__(self, task: Task, size: tuple[int, int] = (480, 480)):
        mujoco = _mujoco()
        self.task = task
        width, height = int(size[0]), int(size[1])
        self.model = load_model(task)
        self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, width)
        self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, height)
        self._renderer = mujoco.Renderer(self.model, height=height, width=width)

    def render(self, params: Params, x, trail=None) -> np.ndarray:
        """The picture (uint8 [H, W, 3]) of the model posed at state x; see :func:`render_mjcf`."""
        import mujoco

        task, renderer = self.task, self._renderer
        data = pose_model(task, params, self.model, x)
        scale = float(self.model.stat.extent)
        renderer.update_scene(data, camera="top")
        if task.navigation:
            _add_navigation_field(mujoco, renderer.scene, params.cost, scale)
            if trail is not None and len(trail) > 1:
                import jax

                points = np.asarray(jax.vmap(lambda s: task.position(s, params))(np.asarray(trail)))
                _add_trail(mujoco, renderer.scene, points, 0.005 * scale)
        image = renderer.render()
        return np.ascontiguousarray(image[..., :3], dtype=np.uint8)

    def close(self) -> None:
        """Free the GL context."""
        self._renderer.close()

    def __enter__(self) -> "MjcfRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def render_mjcf(
    task: Task, params: Params, x, size: tuple[int, int] = (480, 480), trail=None
) -> np.ndarray:
    """An RGB picture (uint8 [H, W, 3]) of the task's MJCF model posed at state x, seen from above.

    Args:
      task: a task with an ``mjcf_asset`` (CactoManipulator-v0, CactoReacher-v0).
      params: its parameters (navigation tasks: obstacles and goal are drawn from ``params.cost``).
      x: the state, shape [n].
      size: (width, height) in pixels.
      trail: optional states xs [K, n] whose ``task.position`` path is drawn (navigation tasks).

    Raises:
      RuntimeError: no headless OpenGL backend works (see :func:`gl_backend`).
    """
    with MjcfRenderer(task, size) as renderer:
        return renderer.render(params, x, trail=trail)
