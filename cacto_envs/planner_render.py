"""Drawings of the AlienGO step planner (CactoAlienGoPlanner-v0/-v1): the room, the obstacle, the CoM path and
the footholds of each stance pair; a frame-by-frame animation of one plan (GIF or MP4 through imageio).

matplotlib only, never imported by the core (render.py calls it for tasks that set ``footstep_planner``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import jax
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from cacto_envs.tasks.aliengo import lipm, outcomes, room

PAIR_COLORS = ("tab:orange", "tab:purple")  # even phases (FL + RR), odd phases (FR + RL)


def _superellipse(center, radius_x, radius_y, power, n=120):
    t = np.linspace(0.0, 2.0 * np.pi, n)
    c, s = np.cos(t), np.sin(t)
    x = radius_x * np.sign(c) * np.abs(c) ** (2.0 / power)
    y = radius_y * np.sign(s) * np.abs(s) ** (2.0 / power)
    return center[0] + x, center[1] + y


def draw_room(ax, walls, obstacle, target, obstacle_end=None) -> None:
    """The walls (slabs of thickness 0.5 on the room's sides), the obstacle (its cost shape, 4th power) and the
    target; for a moving obstacle also its final position (dashed)."""
    x_plus, y_plus, x_minus, y_minus = np.asarray(walls)
    t = room.WALL_HALF_THICKNESS
    style = dict(facecolor="0.55", edgecolor="0.25", alpha=0.8)
    ax.add_patch(Rectangle((x_minus - t, y_minus - t), x_plus - x_minus + 2 * t, 2 * t, **style))
    ax.add_patch(Rectangle((x_minus - t, y_plus - t), x_plus - x_minus + 2 * t, 2 * t, **style))
    ax.add_patch(Rectangle((x_minus - t, y_minus - t), 2 * t, y_plus - y_minus + 2 * t, **style))
    ax.add_patch(Rectangle((x_plus - t, y_minus - t), 2 * t, y_plus - y_minus + 2 * t, **style))
    r = room.OBSTACLE_RADIUS
    ax.fill(*_superellipse(np.asarray(obstacle), r, r, 4), color="tab:red", alpha=0.55, label="obstacle")
    if obstacle_end is not None:
        ax.plot(*_superellipse(np.asarray(obstacle_end), r, r, 4), color="tab:red", linestyle="--", linewidth=1)
    ax.plot(*np.asarray(target), marker="*", markersize=14, color="tab:green", linestyle="none", label="target")
    ax.set_xlim(x_minus - 0.5, x_plus + 0.5)
    ax.set_ylim(y_minus - 0.5, y_plus + 0.5)
    ax.set_aspect("equal")


def trunk_patch(com, **style) -> Rectangle:
    """The trunk's collision rectangle (+-0.31 x +-0.15 m around the CoM, no yaw) as a matplotlib patch."""
    return Rectangle(
        (com[0] - lipm.BODY_HALF_LENGTH, com[1] - lipm.BODY_HALF_WIDTH),
        2 * lipm.BODY_HALF_LENGTH,
        2 * lipm.BODY_HALF_WIDTH,
        **style,
    )


def plan_geometry(task, params, xs, us) -> dict:
    """The drawable parts of a plan xs [P+1, n], us [P, m]: the CoM's continuous path [S, 2], the CoM at the phase
    ends [P+1, 2], the stance feet of each phase [P, 2, 2] (front, rear), the CoP of each phase [P, 2]."""
    xs, us = np.asarray(xs), np.asarray(us)
    paths = [np.asarray(task.split(xs[0], params).com)[None]]
    feet, cops = [], []
    for x, u in zip(xs[:-1], us):
        s = task.split(x, params)
        front, rear = lipm.stance_feet(s.com, s.front_offset, s.rear_offset, s.k)
        cop, _ = task.cop_and_duration(s, u)
        feet.append(np.stack([np.asarray(front), np.asarray(rear)]))
        cops.append(np.asarray(cop))
        paths.append(np.asarray(outcomes.phase_path(task, params, x, u, samples=12)[0]))
    coms = np.asarray(jax.vmap(lambda x: task.split(x, params).com)(xs))
    return {"path": np.concatenate(paths), "coms": coms, "feet": np.asarray(feet), "cops": np.asarray(cops)}


def draw_plan(ax, task, params, xs, us, color="tab:blue", label=None, feet=True, trunk=True) -> None:
    """One plan on ``ax``: the CoM path, the footholds of each pair (colour by pair, a line joins a pair), the
    trunk rectangle at the start and at the end."""
    g = plan_geometry(task, params, xs, us)
    ax.plot(g["path"][:, 0], g["path"][:, 1], color=color, linewidth=1.8, label=label)
    ax.plot(g["coms"][:, 0], g["coms"][:, 1], marker=".", color=color, linestyle="none")
    if feet:
        for j, pair in enumerate(g["feet"]):
            c = PAIR_COLORS[int(round(float(np.asarray(xs)[j, -1]))) % 2]
            ax.plot(pair[:, 0], pair[:, 1], color=c, linewidth=0.8, alpha=0.7)
            ax.plot(pair[:, 0], pair[:, 1], marker="o", markersize=3, color=c, linestyle="none", alpha=0.9)
    if trunk:
        for com, alpha in ((g["coms"][0], 0.35), (g["coms"][-1], 0.8)):
            ax.add_patch(trunk_patch(com, facecolor="none", edgecolor=color, alpha=alpha))


def draw_scene(ax, task, params, plans: Sequence[tuple[np.ndarray, np.ndarray, str, str]], title="") -> None:
    """The room of the first plan's start state and every plan (xs, us, colour, label) over it."""
    xs0 = np.asarray(plans[0][0])
    s0, s_end = task.split(xs0[0], params), task.split(xs0[-1], params)
    moving = bool(np.any(np.asarray(s0.obstacle_velocity) != 0))
    draw_room(ax, s0.walls, s0.obstacle, s0.target, obstacle_end=s_end.obstacle if moving else None)
    for xs, us, color, label in plans:
        draw_plan(ax, task, params, xs, us, color=color, label=label)
    ax.set_title(title, fontsize=9)


def render_plan(task, params, xs, size=(480, 480), us=None) -> np.ndarray:
    """An RGB picture (uint8 [H, W, 3]) of the plan xs (with us: footholds too) in its room."""
    dpi = 80
    fig = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    xs = np.asarray(xs)
    if us is None:  # no controls known (a Gymnasium render): the CoM path through the phase ends only
        s0 = task.split(xs[0], params)
        draw_room(ax, s0.walls, s0.obstacle, s0.target)
        coms = np.asarray(jax.vmap(lambda x: task.split(x, params).com)(xs))
        ax.plot(coms[:, 0], coms[:, 1], marker=".", color="tab:blue")
    else:
        draw_scene(ax, task, params, [(xs, us, "tab:blue", None)])
    ax.set_title(task.id, fontsize=9)
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def animation_frames(task, params, xs, us, frames_per_phase: int = 6, size=(480, 480)) -> list[np.ndarray]:
    """Frames of one plan: the trunk moving along the CoM path, the stance pair of the current phase drawn."""
    xs, us = np.asarray(xs), np.asarray(us)
    g = plan_geometry(task, params, xs, us)
    s0 = task.split(xs[0], params)
    dpi = 80
    frames = []
    for j, (x, u) in enumerate(zip(xs[:-1], us)):
        coms, obstacles = outcomes.phase_path(task, params, x, u, samples=frames_per_phase)
        for com, obstacle in zip(np.asarray(coms), np.asarray(obstacles)):
            fig = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
            canvas = FigureCanvasAgg(fig)
            ax = fig.add_subplot(1, 1, 1)
            draw_room(ax, s0.walls, obstacle, task.split(x, params).target)
            ax.plot(g["path"][:, 0], g["path"][:, 1], color="0.6", linewidth=1)
            pair = g["feet"][j]
            color = PAIR_COLORS[int(round(float(x[-1]))) % 2]
            ax.plot(pair[:, 0], pair[:, 1], color=color, marker="o", linewidth=1.2)
            ax.plot(*g["cops"][j], marker="x", color="black")
            ax.add_patch(trunk_patch(com, facecolor="tab:blue", alpha=0.5))
            ax.set_title(f"{task.id}  phase {j + 1}/{len(us)}", fontsize=9)
            fig.tight_layout()
            canvas.draw()
            frames.append(np.asarray(canvas.buffer_rgba())[..., :3].copy())
    return frames


def write_animation(path: str | Path, frames: Sequence[np.ndarray], fps: int = 12) -> Path:
    """Write frames as a GIF (or MP4 when the suffix says so and imageio's ffmpeg plugin is installed)."""
    import imageio.v3 as iio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".gif":
        iio.imwrite(path, np.stack(frames), duration=1000.0 / fps, loop=0)
    else:
        iio.imwrite(path, np.stack(frames), fps=fps)
    return path
