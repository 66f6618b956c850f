"""The pictures of a training run, written into ``<run_dir>/plots/`` (matplotlib, headless, no pyplot state).

    paths = write_run_plots(result)            # result: a TrainResult (``train`` or ``load_run``)

What is drawn (each only where it applies to the task):
  value_map.png      navigation tasks: the critic's value V(x) of the state at rest at each point p of the x-y
                     plane, t = 0 (CACTO-SL Fig. 9), with the obstacles and the goal;
  trajectories.png   navigation tasks: the TO solutions on the evaluation set from the naive (zero) warm start
                     and from the policy's warm start, side by side;
  bic/iteration_NNN.png  CACTO-BIC on navigation tasks (written by ``train`` in each biased TO phase): the
                     std-critic's variance map with the candidates and the selected start states;
  curves.png         every task: the policy's evaluation score (mean TO cost, and R, G when known) against the
                     TO problems solved and against the wall time, next to the reference rows (horizontal lines).

Nothing here names a task: a task is drawn in the x-y plane when it declares ``navigation`` and implements
``rest_state_at`` (the hook the Hard Region grid uses too).
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cacto_algo import evaluate, networks
from cacto_envs import render

#: The square of the value map, [-VALUE_MAP_EXTENT, VALUE_MAP_EXTENT]^2 (the start-position range of the papers).
VALUE_MAP_EXTENT = 15.0
#: Grid points per axis of the value map.
VALUE_MAP_POINTS = 121
#: The view of the trajectory panels (the obstacle field and the goal lie well inside it).
FIELD_LIMITS = (-20.0, 20.0)
#: The reference rows (``evaluate.REFERENCE_ROWS``) drawn as horizontal lines, and their colours.
REFERENCE_STYLES = {
    "naive": "tab:gray",
    "constant push": "tab:orange",
    "side push": "tab:green",
    "best constant": "tab:purple",
    "best constant per point": "tab:brown",
}
#: Their line styles in the benchmarks' plots of several runs (all grey there); the oracle's is dense dots.
REFERENCE_LINESTYLES = {
    "naive": ":",
    "constant push": "--",
    "side push": "-.",
    "best constant": (0, (5, 1, 1, 1, 1, 1)),
    "best constant per point": (0, (1, 1)),
}


def reference_label(name: str) -> str:
    """A reference row's legend label: an oracle row (``evaluate.ORACLE_ROWS``) says it is one."""
    return f"{name} (oracle)" if name in evaluate.ORACLE_ROWS else name


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def is_planar(task) -> bool:
    """Whether the task's states can be placed at a point of the x-y plane (the value map, the paths)."""
    return bool(getattr(task, "navigation", False)) and hasattr(task, "rest_state_at")


def _field_axes(ax, params, title: str) -> None:
    render.draw_navigation_field(ax, params.cost)
    ax.set_aspect("equal")
    ax.set_xlim(*FIELD_LIMITS)
    ax.set_ylim(*FIELD_LIMITS)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)


# ---- the critic's value map ----------------------------------------------------------------------------------


@functools.partial(jax.jit, static_argnames=("task", "net"))
def _rest_values(layers, normalizer, params, ps, keys, *, task, net):
    """The network ``layers`` (a critic-shaped net) at the state at rest at each point p; NaN off the task."""
    states = jax.vmap(lambda p, k: task.rest_state_at(p, k, params))(ps, keys)
    placed = jax.vmap(lambda x: task.position(x, params))(states)
    v = jax.vmap(lambda x: networks.state_value(net, layers, normalizer, task, params, x))(states)
    reached = jnp.linalg.norm(placed - ps, axis=1) <= 1e-3
    return jnp.where(reached & jnp.isfinite(v), v, jnp.nan)


def rest_map(task, params, net, layers, normalizer, points: int = VALUE_MAP_POINTS, extent: float = VALUE_MAP_EXTENT):
    """A critic-shaped network's output at rest_state_at(p), t = 0, on a points x points grid of [-extent, extent]^2.

    Returns:
      (xs [points], ys [points], values [points (y), points (x)]); NaN where the task cannot place a state at
      p (its position differs from p, e.g. outside a manipulator's reach) or the value is not finite.
    """
    axis = np.linspace(-extent, extent, points)
    gx, gy = np.meshgrid(axis, axis, indexing="xy")
    ps = jnp.asarray(np.stack([gx.ravel(), gy.ravel()], axis=1), jnp.float32)
    keys = jax.random.split(jax.random.PRNGKey(0), ps.shape[0])
    values = _rest_values(layers, normalizer, params, ps, keys, task=task, net=net)
    return axis, axis, np.asarray(values).reshape(points, points)


def value_map(result, task, params, points: int = VALUE_MAP_POINTS, extent: float = VALUE_MAP_EXTENT):
    """The critic's V(rest_state_at(p)) on the grid of :func:`rest_map` (same returns)."""
    nets = result.state.nets
    return rest_map(task, params, result.config.network, nets.critic, nets.normalizer, points, extent)


def plot_value_map(result, task, params, path: Path) -> Path:
    """The critic's value map (see :func:`value_map`) with the obstacles, the goal and a colorbar."""
    xs, ys, v = value_map(result, task, params)
    fig = _figure(6.4, 5.4)
    ax = fig.add_subplot(1, 1, 1)
    mesh = ax.pcolormesh(xs, ys, v, shading="auto", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="V(x) (critic, cost-to-go)")
    render.draw_navigation_field(ax, params.cost)
    ax.set_aspect("equal")
    ax.set_xlim(xs[0], xs[-1])
    ax.set_ylim(ys[0], ys[-1])
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{result.task_id}: critic value at rest, t = 0\n{_run_label(result)}")
    fig.tight_layout()
    fig.savefig(path)
    return path


# ---- CACTO-BIC: the std-critic's variance map and the biased start states -------------------------------------


def plot_variance_map(task, params, net, nets, pick, path: Path, points: int = 81, note: str = "") -> Path:
    """The std-critic's predicted variance exp(s(x)) at rest over the x-y plane (log colour scale), with the
    candidates of a biased draw (``sampling.BiasedSample``) as small grey dots and the selected start states
    as red ones. It should light up along the boundaries between basins of attraction."""
    from matplotlib.colors import LogNorm

    xs, ys, s = rest_map(task, params, net, nets.std_critic, nets.normalizer, points=points)
    variance = np.exp(np.clip(s, -60.0, 60.0))
    fig = _figure(6.4, 5.4)
    ax = fig.add_subplot(1, 1, 1)
    finite = variance[np.isfinite(variance)]
    norm = LogNorm(vmin=max(finite.min(), 1e-12), vmax=max(finite.max(), 1e-11)) if finite.size else None
    mesh = ax.pcolormesh(xs, ys, variance, shading="auto", cmap="magma", norm=norm)
    fig.colorbar(mesh, ax=ax, label="exp(s(x)): predicted squared TD error of the critic")
    render.draw_navigation_field(ax, params.cost)
    cand = np.asarray(jax.vmap(lambda x: task.position(x, params))(jnp.asarray(pick.candidates)))
    sel = np.asarray(jax.vmap(lambda x: task.position(x, params))(jnp.asarray(pick.selected)))
    ax.scatter(cand[:, 0], cand[:, 1], s=2, color="0.75", label=f"candidates ({len(cand)})")
    ax.scatter(sel[:, 0], sel[:, 1], s=9, color="tab:red", label=f"selected ({len(sel)})")
    ax.set_aspect("equal")
    ax.set_xlim(xs[0], xs[-1])
    ax.set_ylim(ys[0], ys[-1])
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="lower left", fontsize=7)
    ax.set_title(f"{task.id}: std-critic variance (state at rest, t = 0)\nand the biased start states {note}".strip())
    fig.tight_layout()
    fig.savefig(path)
    return path


# ---- TO trajectories on the evaluation set ---------------------------------------------------------------------


def plot_trajectories(result, task, params, naive, policy, path: Path) -> Path:
    """Two panels: the TO solutions from the naive warm start and from the policy's (``WarmStartResult``s)."""
    fig = _figure(12.0, 6.0)
    panels = [("naive (zero) warm start", naive, "tab:gray"), ("policy warm start", policy, "tab:blue")]
    for i, (name, solved, color) in enumerate(panels):
        ax = fig.add_subplot(1, 2, i + 1)
        _field_axes(ax, params, f"TO from the {name}: mean cost {np.mean(solved.cost):.2f}")
        for xs in solved.xs:
            render.draw_trajectory(ax, task, params, xs, linewidth=0.7, color=color)
    fig.suptitle(f"{result.task_id}: TO solutions on the evaluation set ({_run_label(result)})")
    fig.tight_layout()
    fig.savefig(path)
    return path


# ---- learning curves -------------------------------------------------------------------------------------------


def _number(value) -> float:
    """A metrics value as a float (None, the JSON form of a non-finite number, is NaN)."""
    return float("nan") if value is None else float(value)


def eval_curves(metrics: list) -> dict:
    """The evaluated rows of a run's metrics as arrays.

    Returns:
      {"to_problems": [E], "wall_seconds": [E], "policy": {score: [E]}, "rows": {name: {score: value}}} where
      score is mean_cost, best_basin_rate or gap_closed, E the evaluated iterations, and "rows" the reference
      rows of the last evaluation (they do not change during a run).
    """
    rows = [r for r in metrics if r.get("eval")]
    scores = ("mean_cost", "best_basin_rate", "gap_closed")
    curves = {
        "to_problems": np.asarray([_number(r.get("to_problems")) for r in rows]),
        "wall_seconds": np.asarray([_number(r.get("wall_seconds")) for r in rows]),
        "policy": {s: np.asarray([_number(r["eval"]["policy"].get(s)) for r in rows]) for s in scores},
        "rows": {},
    }
    if rows:
        last = rows[-1]["eval"]
        curves["rows"] = {
            name: {s: _number(row.get(s)) for s in scores} for name, row in last.items() if name != "policy"
        }
    return curves


def plot_curves(result, path: Path) -> Path | None:
    """Mean cost (and R, G when known) against TO problems solved and wall time; None without evaluations."""
    curves = eval_curves(result.metrics)
    if curves["to_problems"].size == 0:
        return None
    labels = {"mean_cost": "mean TO cost", "best_basin_rate": "R (best-basin rate)", "gap_closed": "G (gap closed)"}
    shown = ["mean_cost"] + [s for s in ("best_basin_rate", "gap_closed") if np.isfinite(curves["policy"][s]).any()]
    axes_x = [("to_problems", "TO problems solved"), ("wall_seconds", "wall time [s]")]
    fig = _figure(11.0, 3.4 * len(shown))
    for r, score_name in enumerate(shown):
        for c, (x_name, x_label) in enumerate(axes_x):
            ax = fig.add_subplot(len(shown), 2, 2 * r + c + 1)
            x = curves[x_name]
            ax.plot(x, curves["policy"][score_name], marker="o", markersize=3, color="tab:blue", label="policy")
            for name, row in curves["rows"].items():
                value = row[score_name]
                if math.isfinite(value):
                    color = REFERENCE_STYLES.get(name)
                    ax.axhline(value, linestyle="--", linewidth=1, color=color, label=reference_label(name))
            ax.set_xlabel(x_label)
            ax.set_ylabel(labels[score_name])
            ax.grid(alpha=0.3)
            if r == 0 and c == 0:
                ax.legend(fontsize=8)
    fig.suptitle(f"{result.task_id}: evaluation during training ({_run_label(result)})")
    fig.tight_layout()
    fig.savefig(path)
    return path


# ---- all of them -----------------------------------------------------------------------------------------------


def _run_label(result) -> str:
    return f"{result.config.algo}, seed {result.seed}, {result.progress.updates} updates"


def write_run_plots(
    result,
    out_dir: str | Path | None = None,
    policy_solution: evaluate.WarmStartResult | None = None,
    naive_solution: evaluate.WarmStartResult | None = None,
    params=None,
) -> list[Path]:
    """Write the run's plots (see the module docstring) and return their paths.

    Args:
      result: a TrainResult.
      out_dir: default ``result.run_dir / "plots"``.
      policy_solution, naive_solution: the TO solutions on the evaluation set from the policy's and from the
        naive warm start (``evaluate.warmstart_costs`` / ``solve_from_warm_starts``), if already at hand;
        otherwise they are solved here on the Hard Region grid (navigation tasks only).
      params: task params (default ``task.default_params()``).

    Raises:
      ValueError: no out_dir and the run has no run_dir.
    """
    import cacto_envs

    if out_dir is None:
        if result.run_dir is None:
            raise ValueError("the run has no run_dir: pass out_dir")
        out_dir = Path(result.run_dir) / "plots"
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    task = cacto_envs.make_task(result.task_id)
    params = task.default_params() if params is None else params
    written = []
    if is_planar(task):
        written.append(plot_value_map(result, task, params, out_dir / "value_map.png"))
        if policy_solution is None or naive_solution is None:
            x0s = evaluate.hard_region_grid(task, params).x0s
            if policy_solution is None:
                policy_solution = evaluate.warmstart_costs(task, result.policy(), x0s, params)
            if naive_solution is None:
                naive_solution = evaluate.solve_from_warm_starts(task, x0s, None, params)
        written.append(
            plot_trajectories(result, task, params, naive_solution, policy_solution, out_dir / "trajectories.png")
        )
    curves = plot_curves(result, out_dir / "curves.png")
    if curves is not None:
        written.append(curves)
    return written


__all__ = [
    "write_run_plots",
    "value_map",
    "rest_map",
    "plot_variance_map",
    "eval_curves",
    "plot_value_map",
    "plot_trajectories",
    "plot_curves",
]
