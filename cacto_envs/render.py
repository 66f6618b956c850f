"""Pictures of a task and a trajectory (matplotlib, headless). Never imported by the core modules.

``render_trajectory`` is what ``CactoEnv.render()`` returns in ``render_mode="rgb_array"``: for tasks with an
MJCF model, MuJoCo's offscreen picture of the current state; for navigation tasks the obstacle ellipses, the goal
and the path of the point the cost looks at; for other tasks every state component against time.
"""

from __future__ import annotations

import jax
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse

from cacto_envs.task import Params, Task


def draw_navigation_field(ax, cost) -> None:
    """Draw the obstacle ellipses and the goal of a ``costs.NavigationCost`` on a matplotlib Axes."""
    for (xc, yc), (a, b) in zip(np.asarray(cost.obstacle_centers), np.asarray(cost.obstacle_axes)):
        ax.add_patch(Ellipse((xc, yc), a, b, facecolor="0.75", edgecolor="0.3"))
    gx, gy = np.asarray(cost.goal)
    ax.plot([gx], [gy], marker="*", markersize=14, color="tab:green", linestyle="none", label="goal")


def draw_trajectory(ax, task: Task, params: Params, xs: np.ndarray, **line_kwargs) -> None:
    """Draw one trajectory xs [K, n] of ``task`` on ``ax`` (navigation: the path of ``task.position``)."""
    xs = np.asarray(xs)
    if len(xs) == 0:
        return
    if task.navigation:
        ps = np.asarray(jax.vmap(lambda x: task.position(x, params))(xs))
        ax.plot(ps[:, 0], ps[:, 1], **{"color": "tab:blue", **line_kwargs})
        ax.plot(ps[:1, 0], ps[:1, 1], marker="o", color="tab:blue", linestyle="none")
    else:
        t = xs[:, -1]
        for i in range(xs.shape[1] - 1):
            ax.plot(t, xs[:, i], label=f"x[{i}]", **line_kwargs)


def render_trajectory(task: Task, params: Params, xs: np.ndarray, size: tuple[int, int] = (480, 480)) -> np.ndarray:
    """An RGB picture (uint8 [H, W, 3]) of the task and the trajectory xs [K, n].

    Tasks with an MJCF model (a ``mjcf_asset`` class attribute) are drawn by MuJoCo at the last state.
    """
    if getattr(task, "footstep_planner", False) and len(xs):
        from cacto_envs.planner_render import render_plan

        return render_plan(task, params, np.asarray(xs), size=size)
    if getattr(task, "mjcf_asset", None) and len(xs):
        from cacto_envs.mujoco_render import render_mjcf

        return render_mjcf(task, params, np.asarray(xs)[-1], size=size)
    dpi = 80
    fig = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    if task.navigation:
        draw_navigation_field(ax, params.cost)
        ax.set_xlim(-20, 20)
        ax.set_ylim(-20, 20)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    else:
        ax.set_xlabel("t [s]")
        ax.set_xlim(0.0, task.horizon * task.dt)
    draw_trajectory(ax, task, params, xs)
    ax.set_title(task.id)
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()
