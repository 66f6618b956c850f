"""MuJoCo pictures of the tasks that have an MJCF twin (the arms). Offscreen and headless; never imported by the core.

``render_mjcf(task, params, x)`` poses the task's model (``cacto_envs/assets/<task.mjcf_asset>``) at the state x
and renders it from the model's ``top`` camera with ``mujoco.Renderer``. Conventions a task with an
``mjcf_asset`` follows:
  * its state starts with the model's qpos, then its qvel: x[:nq] = qpos, x[nq:nq + nv] = qvel;
  * optionally ``task.mjcf_markers(x, params) -> {mocap_body_name: xy}`` places mocap markers (the Reacher's
    target);
  * navigation tasks (``task.navigation``) get their obstacle ellipses and goal, read from ``params.cost``,
    drawn as extra scene geoms (pictures only; the physics has no obstacles).

Why a worker process. The OpenGL work runs in a child process (this file run as a script, importing only
numpy and mujoco), never in the caller's process: headless GL on a machine without a GPU is Mesa, whose
LLVM crashes the process when PyTorch's Triton (with its own LLVM) is imported after it -- which happens in
any session that renders and then uses SB3 or TorchRL. The child also makes the backend choice clean:
MuJoCo reads MUJOCO_GL once, at import, and PyOpenGL fixes its platform once per process.

Backend choice: the user's MUJOCO_GL if set; otherwise EGL, then OSMesa -- the first with which a worker can
render. When neither works, a RuntimeError names both and says why each failed. The caller's environment is
not modified.
"""

from __future__ import annotations

import functools
import os
import pathlib
import pickle
import subprocess
import sys
import tempfile
import weakref
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # keep this module's imports light: the worker runs it as a script
    from cacto_envs.task import Params, Task

ASSETS = pathlib.Path(__file__).parent / "assets"
HEADLESS_BACKENDS = ("egl", "osmesa")
CAMERA = "top"

OBSTACLE_RGBA = (0.55, 0.55, 0.55, 1.0)
GOAL_RGBA = (0.17, 0.63, 0.17, 1.0)
TRAIL_RGBA = (0.85, 0.33, 0.1, 0.9)

_PROBE_XML = '<mujoco><worldbody><geom type="sphere" size="1"/></worldbody></mujoco>'
_STARTUP_TIMEOUT_S = 120


# ---- the worker (runs in the child process) ----------------------------------------------------------------


def _render_request(mujoco, cache: dict, request: dict) -> np.ndarray:
    """Render one request in the worker (models and renderers cached per (xml, width, height))."""
    key = (request["xml"], request["width"], request["height"])
    if key not in cache:
        model = mujoco.MjModel.from_xml_path(request["xml"])
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, request["width"])
        model.vis.global_.offheight = max(model.vis.global_.offheight, request["height"])
        cache[key] = (model, mujoco.Renderer(model, height=request["height"], width=request["width"]))
    model, renderer = cache[key]
    data = mujoco.MjData(model)
    data.qpos[:] = request["qpos"]
    if len(request["qvel"]):
        data.qvel[:] = request["qvel"]
    for name, xy in request["mocap"].items():
        data.mocap_pos[model.body_mocapid[model.body(name).id], :2] = xy
    mujoco.mj_forward(model, data)
    camera = request["camera"]
    if isinstance(camera, dict):  # a free camera: lookat, distance, azimuth, elevation
        free = mujoco.MjvCamera()
        free.type = mujoco.mjtCamera.mjCAMERA_FREE
        free.lookat[:] = camera["lookat"]
        free.distance, free.azimuth, free.elevation = camera["distance"], camera["azimuth"], camera["elevation"]
        camera = free
    renderer.update_scene(data, camera=camera)
    scene = renderer.scene
    for geom_type, size, pos, rgba in request["geoms"]:
        if scene.ngeom < scene.maxgeom:
            mujoco.mjv_initGeom(
                scene.geoms[scene.ngeom],
                getattr(mujoco.mjtGeom, geom_type),
                np.asarray(size),
                np.asarray(pos),
                np.eye(3).ravel(),
                np.asarray(rgba, dtype=np.float32),
            )
            scene.ngeom += 1
    for width, start, end, rgba in request["segments"]:
        if scene.ngeom < scene.maxgeom:
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(
                geom,
                mujoco.mjtGeom.mjGEOM_CAPSULE,
                np.zeros(3),
                np.zeros(3),
                np.eye(3).ravel(),
                np.asarray(rgba, dtype=np.float32),
            )
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, width, np.asarray(start), np.asarray(end))
            scene.ngeom += 1
    return np.ascontiguousarray(renderer.render()[..., :3], dtype=np.uint8)


def _serve() -> None:
    """The worker loop: pickled requests on stdin, pickled replies on a private copy of stdout."""
    replies = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # stray prints of GL drivers go to stderr, never into the replies
    requests = sys.stdin.buffer

    def reply(message) -> None:
        pickle.dump(message, replies)
        replies.flush()

    try:
        import mujoco

        model = mujoco.MjModel.from_xml_string(_PROBE_XML)
        with mujoco.Renderer(model, 8, 8) as probe:
            probe.update_scene(mujoco.MjData(model))
            probe.render()
    except Exception as err:  # noqa: BLE001 -- reported to the parent, which raises
        reply(("error", f"{type(err).__name__}: {err}"))
        return
    reply(("ready", os.environ.get("MUJOCO_GL", "")))
    cache: dict = {}
    while True:
        try:
            request = pickle.load(requests)
        except EOFError:
            break
        if request is None:
            break
        try:
            reply(("ok", _render_request(mujoco, cache, request)))
        except Exception as err:  # noqa: BLE001
            reply(("error", f"{type(err).__name__}: {err}"))
    for _, renderer in cache.values():
        renderer.close()


# ---- the parent side -------------------------------------------------------------------------------------


class _Worker:
    """One render worker process with a given MUJOCO_GL backend."""

    def __init__(self, backend: str):
        env = {**os.environ, "MUJOCO_GL": backend}
        if backend in HEADLESS_BACKENDS:
            env.setdefault("PYOPENGL_PLATFORM", backend)
        self._stderr = tempfile.TemporaryFile()
        self._proc = subprocess.Popen(
            [sys.executable, "-P", str(pathlib.Path(__file__).resolve()), "--serve"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            env=env,
        )
        self._finalizer = weakref.finalize(self, _stop, self._proc, self._stderr)
        status, detail = self._receive()
        if status != "ready":
            self.close()
            raise RuntimeError(detail)
        self.backend = backend

    def _receive(self):
        try:
            return pickle.load(self._proc.stdout)
        except (EOFError, pickle.UnpicklingError):
            self._proc.wait(timeout=_STARTUP_TIMEOUT_S)
            self._stderr.seek(0)
            lines = [ln for ln in self._stderr.read().decode(errors="replace").splitlines() if ln.strip()]
            last = lines[-1] if lines else ""
            return "error", f"the render worker exited with status {self._proc.returncode} {last}".strip()

    def render(self, request: dict) -> np.ndarray:
        if self._proc.poll() is not None:
            raise RuntimeError("the render worker has exited")
        pickle.dump(request, self._proc.stdin)
        self._proc.stdin.flush()
        status, payload = self._receive()
        if status != "ok":
            raise RuntimeError(f"MuJoCo rendering failed: {payload}")
        return payload

    def close(self) -> None:
        self._finalizer()


def _stop(proc: subprocess.Popen, stderr) -> None:
    """Ask the worker to exit (close its stdin), then make sure it did."""
    try:
        if proc.stdin and not proc.stdin.closed:
            proc.stdin.close()
        proc.wait(timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        proc.kill()
        proc.wait()
    finally:
        if proc.stdout:
            proc.stdout.close()
        stderr.close()


def _probe(backend: str) -> str | None:
    """None when a worker can render with ``backend``, else the reason it could not."""
    try:
        _Worker(backend).close()
    except (RuntimeError, OSError) as err:
        return str(err)
    return None


@functools.cache
def gl_backend() -> str:
    """The OpenGL backend the render workers use (chosen once per process; see the module docstring).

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
            return backend
        reasons[backend] = reason
    detail = "; ".join(f"{name}: {why}" for name, why in reasons.items())
    raise RuntimeError(
        "MuJoCo offscreen rendering needs a headless OpenGL backend, and neither EGL nor OSMesa works here "
        f"({detail}). Install an EGL driver (a GPU driver, or Mesa's libegl1) or OSMesa (libosmesa6), or set "
        "MUJOCO_GL to a backend that works."
    )


def load_model(task: Task):
    """The task's MJCF model (``mujoco.MjModel``), compiled from cacto_envs/assets/<task.mjcf_asset>."""
    asset = getattr(task, "mjcf_asset", None)
    if not asset:
        raise ValueError(f"{type(task).__name__} has no mjcf_asset; render it with cacto_envs.render instead")
    import mujoco

    return mujoco.MjModel.from_xml_path(str(ASSETS / asset))


def _navigation_geoms(cost, scale: float) -> list:
    """Obstacle ellipses (flat ellipsoids below the arm) and the goal (a sphere) as extra scene geoms."""
    geoms = []
    centers = np.asarray(cost.obstacle_centers, dtype=np.float64)
    axes = np.asarray(cost.obstacle_axes, dtype=np.float64)
    for (xc, yc), (a, b) in zip(centers, axes):
        geoms.append(("mjGEOM_ELLIPSOID", (a / 2, b / 2, 0.01 * scale), (xc, yc, -0.05 * scale), OBSTACLE_RGBA))
    gx, gy = np.asarray(cost.goal, dtype=np.float64)
    geoms.append(("mjGEOM_SPHERE", (0.03 * scale,) * 3, (gx, gy, 0.02 * scale), GOAL_RGBA))
    return geoms


class SceneRenderer:
    """A reusable offscreen renderer of any MJCF file (one worker process, kept between frames).

    Args:
      xml: the MJCF file's path.
      size: (width, height) in pixels.

    Raises:
      RuntimeError: no headless OpenGL backend works (see :func:`gl_backend`).
    """

    def __init__(self, xml: str | os.PathLike, size: tuple[int, int] = (480, 480)):
        self.xml = str(pathlib.Path(xml).resolve())
        self.width, self.height = int(size[0]), int(size[1])
        if self.width < 1 or self.height < 1:
            raise ValueError(f"the picture size must be positive, got {size}")
        self._worker = _Worker(gl_backend())

    def render(self, qpos, qvel=None, *, camera: str | dict = CAMERA, mocap=None, geoms=(), segments=()):
        """The picture (uint8 [H, W, 3]) of the model posed at qpos (and qvel, default zeros).

        Args:
          camera: a camera of the model by name, or a free camera as a dict with ``lookat`` [3], ``distance``,
            ``azimuth`` and ``elevation`` (degrees).
          mocap: {mocap body name: xy} to place mocap bodies.
          geoms: extra scene geoms (pictures only), each (mjtGeom name, size [3], pos [3], rgba [4]).
          segments: extra capsules (width, start [3], end [3], rgba [4]).
        """
        qpos = np.asarray(qpos, np.float64)
        request = {
            "xml": self.xml,
            "width": self.width,
            "height": self.height,
            "camera": camera,
            "qpos": qpos,
            "qvel": np.zeros(0) if qvel is None else np.asarray(qvel, np.float64),
            "mocap": {} if mocap is None else dict(mocap),
            "geoms": list(geoms),
            "segments": list(segments),
        }
        return self._worker.render(request)

    def close(self) -> None:
        """Stop the worker process."""
        self._worker.close()

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class MjcfRenderer:
    """A reusable offscreen renderer of one task's MJCF model (one worker process, kept between frames).

    ``render_mjcf`` builds one per picture (about a second, mostly the worker's start); hold one of these --
    and ``close()`` it, or use ``with`` -- to draw many frames quickly.

    Args:
      task: a task with an ``mjcf_asset``.
      size: (width, height) in pixels.

    Raises:
      RuntimeError: no headless OpenGL backend works (see :func:`gl_backend`).
    """

    def __init__(self, task: Task, size: tuple[int, int] = (480, 480)):
        self.task = task
        self.width, self.height = int(size[0]), int(size[1])
        self.model = load_model(task)
        self._scene = SceneRenderer(ASSETS / task.mjcf_asset, size)

    def render(self, params: Params, x, trail=None) -> np.ndarray:
        """The picture (uint8 [H, W, 3]) of the model posed at state x; see :func:`render_mjcf`."""
        task, model = self.task, self.model
        x = np.asarray(x, dtype=np.float64)
        markers = getattr(task, "mjcf_markers", None)
        mocap = {} if markers is None else {k: np.asarray(v, np.float64) for k, v in markers(x, params).items()}
        scale = float(model.stat.extent)
        geoms, segments = [], []
        if task.navigation:
            geoms = _navigation_geoms(params.cost, scale)
            if trail is not None and len(trail) > 1:
                import jax

                points = np.asarray(jax.vmap(lambda s: task.position(s, params))(np.asarray(trail)), np.float64)
                width = 0.005 * scale
                segments = [
                    (width, np.append(p, 0.0), np.append(q, 0.0), TRAIL_RGBA) for p, q in zip(points[:-1], points[1:])
                ]
        return self._scene.render(
            x[: model.nq], x[model.nq : model.nq + model.nv], camera=CAMERA, mocap=mocap, geoms=geoms, segments=segments
        )

    def close(self) -> None:
        """Stop the worker process."""
        self._scene.close()

    __enter__ = SceneRenderer.__enter__
    __exit__ = SceneRenderer.__exit__


def render_mjcf(task: Task, params: Params, x, size: tuple[int, int] = (480, 480), trail=None) -> np.ndarray:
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


if __name__ == "__main__" and sys.argv[1:] == ["--serve"]:
    _serve()
