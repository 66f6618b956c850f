"""The reference optimum of the evaluation grid: the best TO cost that many diverse warm starts reach, per point.

    python -m benchmarks.reference_optimum [--tasks CactoPointMass-v0 ...] [--in-process] [--plot-only]

For each feasible Hard-Region grid point (cacto_algo.evaluate.hard_region_grid) iLQR (solve_batch, float32)
runs from many warm starts, and the lowest cost any of them reaches is that point's best known cost J_best,i,
the yardstick of the best-basin rate R and the gap closed G (cacto_algo.evaluate). The warm-start families,
all written as Gymnasium actions in [-1, 1]^2 held or switched over the episode (``family_actions``):

  reference rows  naive (zero), constant push (0, +1), side push (0, sign p_y): solved with the evaluation's
                  own settings (``evaluate.default_config``, the naive p99 budget) -- their costs are the rows
                  every provider is compared with, and they are candidates for the best too;
  constant        one action held for the whole episode: 16 directions x 2 magnitudes (1, 0.5), i.e. around
                  either side of the obstacles, into the gap, away from the goal, ...;
  two-phase       one action for a fraction of the episode, then another: point masses go up or down first
                  (to clear the C-shaped group), then towards the goal side; the car turns while speeding up,
                  then holds its heading;
  heading         (the car only) per start heading: turn in place to one of 8 compass headings, then speed
                  up and cruise; or up/down first, then turn towards the goal side (``car_heading_actions``);
  random smooth   a few random smooth sequences per point (3 cosine modes per axis, seeded);
  neighbours      the best TO controls of the 8 adjacent grid points used as warm starts here (for a point
                  mass the same controls from a shifted start give the shifted path), repeated for a few rounds
                  with the points whose best improved, until none improves; a best that stopped at the cap is
                  also continued from itself.
The search solves run with a larger cap than the evaluation, since a best known cost should not be limited by
the cap: 2x the naive budget on the point mass, 4x on the single integrator (whose budget of 61 stopped 12% of
the search solves at 2x), 1x on the car (550 already). The problems go in batches of 1024-2048, each padded
to one of iLQR's bucket sizes so that the solves share compilations.

Recorded per task: per point the best cost, the family whose solution it is (the lowest cost wins, however
small the margin: "neighbours" often wins by last-digit differences of an equivalent solution), the costs
and scores (mean cost, R, G) of the reference rows; per family, its per-point best scored like a provider
(how strong each family is alone); each held constant action scored as a provider on its own (the best single
constant control; solved with the search cap); problem counts, capped solves and timings.

Writes cacto_algo/data/reference_optimum.json (package data; merged per task: ``--tasks`` updates only those entries,
atomically) and benchmarks/results/reference_optimum.png (per task: the grid coloured by J_best and by
J_naive - J_best). By default every task runs in its own process (compiled programs of several tasks in one
process exhaust LLVM's memory mappings, see benchmarks/trajopt.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import cacto_envs
from cacto_algo import evaluate
from cacto_algo.config import ILQRConfig
from cacto_algo.provenance import provenance
from cacto_envs import functional

RESULTS = Path(__file__).parent / "results"
OUT_JSON = Path(__file__).resolve().parent.parent / "cacto_algo" / "data" / "reference_optimum.json"
OUT_PNG = RESULTS / "reference_optimum.png"
DEFAULT_TASKS = ("CactoPointMass-v0", "CactoSingleIntegrator-v0", "CactoDubinsCar-v0")

#: per task: the largest batch of a search solve, the search cap (x the naive budget), and the
#: number of random smooth sequences per point. The car solves ~15-40 problems/s here (mean ~160 iterations;
#: the range is the load of the shared 2 cores), the point mass ~25-135/s at a cap of 354.
SEARCH = {
    "CactoPointMass-v0": dict(chunk=2048, cap_factor=2.0, n_random=16),
    "CactoSingleIntegrator-v0": dict(chunk=2048, cap_factor=4.0, n_random=16),
    "CactoDubinsCar-v0": dict(chunk=1024, cap_factor=1.0, n_random=8),
}
NEIGHBOUR_ROUNDS = 6
IMPROVE_RTOL = 1e-5  # a point counts as improved (its neighbours re-solved) when its best drops by more (rel., floor 1)


# ---- the warm-start families (Gymnasium actions) ------------------------------------------------------------


def _hold(action, horizon: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(action, np.float32), (horizon, 2)).copy()


def _switch(a1, a2, at: int, horizon: int) -> np.ndarray:
    seq = _hold(a2, horizon)
    seq[:at] = a1
    return seq


def constant_actions(horizon: int, n_directions: int = 16, magnitudes=(1.0, 0.5)) -> np.ndarray:
    """[F, T, 2]: each of n_directions unit directions (from +x, counter-clockwise) times each magnitude."""
    angles = 2 * np.pi * np.arange(n_directions) / n_directions
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return np.stack([_hold(m * d, horizon) for m in magnitudes for d in dirs])


def two_phase_actions(task, horizon: int) -> np.ndarray:
    """[F, T, 2] two-phase pushes. Point masses: (0, s) first (s = +-1: up or down, to clear the obstacle
    group), then (-1, 0) or (-0.71, -0.71 s) (towards the goal at (-7, 0), or down/up back to its axis),
    switching at 20%, 35% or 50% of the episode. The car: turn (omega = +-1 or +-0.5) while speeding up
    (jerk +0.5), then hold the heading (omega 0) with jerk 0 or -0.5, switching at 10%, 20% or 30%."""
    seqs = []
    if task.id.startswith("CactoDubinsCar"):
        for omega in (1.0, -1.0, 0.5, -0.5):
            for frac in (0.1, 0.2, 0.3):
                for jerk in (0.0, -0.5):
                    seqs.append(_switch((omega, 0.5), (0.0, jerk), int(frac * horizon), horizon))
    else:
        for s in (1.0, -1.0):
            for frac in (0.2, 0.35, 0.5):
                for a2 in ((-1.0, 0.0), (-0.7071, -0.7071 * s)):
                    seqs.append(_switch((0.0, s), a2, int(frac * horizon), horizon))
    return np.stack(seqs)


def random_smooth_actions(rng: np.random.Generator, n_points: int, n_seq: int, horizon: int) -> np.ndarray:
    """[K, F, T, 2]: a_i(t) = clip(c_0 + sum_{j=1..3} c_j cos(pi j t / T + phi_j), -1, 1), c ~ N(0, 0.6^2)."""
    t = np.arange(horizon) / horizon
    c = rng.normal(0.0, 0.6, size=(n_points, n_seq, 2, 4))
    phi = rng.uniform(0.0, 2 * np.pi, size=(n_points, n_seq, 2, 3))
    modes = np.cos(np.pi * np.arange(1, 4)[:, None] * t[None, :] + phi[..., None])  # [K, F, 2, 3, T]
    a = c[..., :1] + np.sum(c[..., 1:, None] * modes, axis=-2)  # [K, F, 2, T]
    return np.clip(np.moveaxis(a, -2, -1), -1.0, 1.0).astype(np.float32)


def _turn(delta: float, rate: float) -> np.ndarray:
    """The omega actions (+-1 full rate, a fraction on the last step) that turn the heading by delta (rad),
    at ``rate`` rad per step of a full action."""
    n_full, rest = divmod(abs(delta), rate)
    return np.sign(delta) * np.concatenate([np.ones(int(n_full)), [rest / rate] if rest > 1e-9 else []])


def car_heading_actions(task, params, x0s: np.ndarray) -> np.ndarray:
    """[K, F, T, 2] warm starts for the car that use each start's heading theta_0 (the car turns in place at
    zero speed): turn at full rate to a compass heading psi (8 directions), then jerk +1 for n steps and -1
    for n steps (speed n^2 dt^2, acceleration back to 0), n in {30, 50}; and two-phase ones: the same to
    psi = +-90 deg, then at step 80 or 110 a full-rate turn to 180 deg (towards the goal side)."""
    t = task.horizon
    rate = float(params.u_max[0]) * task.dt  # rad per step at omega action 1
    wrap = lambda a: (a + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
    out = []
    for theta0 in np.asarray(x0s)[:, 2]:
        seqs = []

        def drive(psi: float, n: int, switch: int | None = None, theta0=theta0) -> np.ndarray:
            a = np.zeros((t, 2), np.float32)
            turn = _turn(wrap(psi - theta0), rate)
            a[: turn.size, 0] = turn
            a[turn.size : turn.size + n, 1] = 1.0
            a[turn.size + n : turn.size + 2 * n, 1] = -1.0
            if switch is not None:
                second = _turn(wrap(np.pi - psi), rate)
                a[switch : switch + second.size, 0] = second
            return a

        for n in (30, 50):
            seqs += [drive(psi, n) for psi in 2 * np.pi * np.arange(8) / 8]
            seqs += [drive(psi, n, sw) for psi in (np.pi / 2, -np.pi / 2) for sw in (80, 110)]
        out.append(np.stack(seqs))
    return np.stack(out)


def family_actions(task, params, grid, rng: np.random.Generator, n_random: int) -> dict[str, np.ndarray]:
    """Every searched family's warm starts as actions [K, F, T, 2] (the reference rows are solved apart)."""
    k, t = grid.points.shape[0], task.horizon
    per_point = lambda a: np.broadcast_to(a[None], (k, *a.shape))  # noqa: E731
    families = {
        "constant": per_point(constant_actions(t)),
        "two-phase": per_point(two_phase_actions(task, t)),
    }
    if task.id.startswith("CactoDubinsCar"):
        families["heading"] = car_heading_actions(task, params, grid.x0s)
    families["random smooth"] = random_smooth_actions(rng, k, n_random, t)
    return families


# ---- the search -----------------------------------------------------------------------------------------------


class Best:
    """The best TO solution known at each grid point: cost, controls, family, converged."""

    def __init__(self, k: int, horizon: int, m: int):
        self.cost = np.full(k, np.inf)
        self.us = np.zeros((k, horizon, m), np.float32)
        self.family = np.array(["none"] * k, dtype=object)
        self.converged = np.zeros(k, bool)

    def offer(self, idx: np.ndarray, result: evaluate.WarmStartResult, family: str) -> np.ndarray:
        """Offer solutions (point index idx[j] <- result row j). Any lower cost is kept (so the best is <= every
        offer); returns the points whose best dropped by more than IMPROVE_RTOL (worth propagating)."""
        improved = np.zeros(self.cost.shape[0], bool)
        cost = np.where(np.isfinite(result.cost), result.cost, np.inf)
        for j in np.argsort(cost, kind="stable"):  # lowest first: the first offer per point is its best here
            i = idx[j]
            if cost[j] < self.cost[i]:
                margin = IMPROVE_RTOL * max(1.0, abs(self.cost[i])) if np.isfinite(self.cost[i]) else 0.0
                improved[i] |= cost[j] < self.cost[i] - margin
                self.cost[i], self.us[i], self.family[i] = cost[j], result.us[j], family
                self.converged[i] = bool(result.success[j])
        return improved


def _padded_size(n: int) -> int:
    """The smallest 2^k or 1.5 * 2^k >= n (at least 16): the sizes of iLQR's compaction buckets, so a padded
    batch reuses the buckets an earlier, larger batch compiled on its way down."""
    size = 1 << (max(n, 16) - 1).bit_length()
    return 3 * size // 4 if 3 * size // 4 >= max(n, 16) else size


def _solve_padded(task, x0s, us, config, chunk: int) -> evaluate.WarmStartResult:
    """solve_from_warm_starts in batches of at most ``chunk`` problems, each padded (with copies of its own
    problems) to a bucket size (``_padded_size``): few distinct shapes, so few compilations."""
    parts = []
    for lo in range(0, x0s.shape[0], chunk):
        xb, ub = x0s[lo : lo + chunk], us[lo : lo + chunk]
        n = xb.shape[0]
        pad = np.arange(_padded_size(n) - n) % n
        xb, ub = np.concatenate([xb, xb[pad]]), np.concatenate([ub, ub[pad]])
        r = evaluate.solve_from_warm_starts(task, xb, ub, config=config)
        parts.append({f: getattr(r, f)[:n] for f in ("cost", "success", "warm_start_cost", "us", "iterations")})
    cat = {f: np.concatenate([p[f] for p in parts]) for f in parts[0]}
    return evaluate.WarmStartResult(xs=np.zeros((0,)), seconds=0.0, **cat)


def _neighbours(points: np.ndarray) -> list[np.ndarray]:
    """For each grid point, the indices of its feasible 8-connected neighbours."""
    index = {(round(float(p[0])), round(float(p[1]))): i for i, p in enumerate(points)}
    out = []
    for p in points:
        x, y = round(float(p[0])), round(float(p[1]))
        near = [index.get((x + dx, y + dy)) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if (dx, dy) != (0, 0)]
        out.append(np.asarray([j for j in near if j is not None], int))
    return out


def _row_entry(result: evaluate.WarmStartResult, reference: evaluate.ReferenceOptimum) -> dict:
    s = evaluate.score(result, reference)
    return {
        "cost": [float(c) for c in result.cost],
        "success": [bool(v) for v in result.success],
        "mean_cost": s.mean_cost,
        "best_basin_rate": s.best_basin_rate,
        "gap_closed": s.gap_closed,
        "success_rate": s.success_rate,
        "max_iter": evaluate.default_config(cacto_envs.make_task(reference.task_id)).max_iter,
    }


def search_task(task_id: str, seed: int = 0) -> dict:
    """The reference optimum of one task (the JSON entry)."""
    t_start = time.perf_counter()
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    settings = SEARCH.get(task_id, dict(chunk=1024, cap_factor=1.0, n_random=8))
    chunk = settings["chunk"]
    grid = evaluate.hard_region_grid(task, params)
    x0s = np.asarray(grid.x0s, np.float32)
    k, t, m = x0s.shape[0], task.horizon, task.control_dim
    row_config = evaluate.default_config(task)
    search_config = ILQRConfig.for_task(
        task_id, warm_start="naive", max_iter=int(round(settings["cap_factor"] * row_config.max_iter))
    )
    to_control = jax.jit(jax.vmap(lambda a: functional.action_to_control(task, params, a)))
    best = Best(k, t, m)
    stages, problems, capped = {}, {}, 0

    # 1. the reference rows, with the evaluation's own settings
    t0 = time.perf_counter()
    rows = {}
    for name, us in evaluate.reference_warm_starts(task, grid, params).items():
        rows[name] = evaluate.solve_from_warm_starts(task, x0s, us, params, row_config)
        best.offer(np.arange(k), rows[name], name)
    stages["reference rows"] = time.perf_counter() - t0
    problems["reference rows"] = 3 * k
    print(f"{task_id}: rows {stages['reference rows']:.0f} s", flush=True)

    # 2. the searched families, in one stream of fixed-size batches
    rng = np.random.default_rng(seed)
    families = family_actions(task, params, grid, rng, settings["n_random"])
    idx, labels, actions = [], [], []
    for name, a in families.items():
        f = a.shape[1]
        idx.append(np.repeat(np.arange(k), f))
        labels += [name] * (k * f)
        actions.append(a.reshape(k * f, t, 2))
        problems[name] = k * f
    idx, labels, actions = np.concatenate(idx), np.asarray(labels, object), np.concatenate(actions)
    t0 = time.perf_counter()
    us = np.asarray(to_control(jnp.asarray(actions)))
    result = _solve_padded(task, x0s[idx], us, search_config, chunk)
    capped += int(np.sum(result.iterations >= search_config.max_iter))
    family_costs = {}  # name -> [K, F], the TO cost from each of the family's warm starts
    for name in families:
        sel = labels == name
        family_costs[name] = result.cost[sel].reshape(k, -1)
        sub = evaluate.WarmStartResult(
            cost=result.cost[sel], success=result.success[sel], warm_start_cost=result.warm_start_cost[sel],
            xs=result.xs, us=result.us[sel], iterations=result.iterations[sel], seconds=0.0,
        )  # fmt: skip
        best.offer(idx[sel], sub, name)
    stages["families"] = time.perf_counter() - t0
    print(f"{task_id}: {idx.size} family problems, {stages['families']:.0f} s", flush=True)

    # 3. neighbours' best controls, until no point improves
    near = _neighbours(grid.points)
    changed = np.ones(k, bool)
    rounds = []
    t0 = time.perf_counter()
    for r in range(NEIGHBOUR_ROUNDS):
        pairs = [(i, j) for i in range(k) for j in near[i] if changed[j]]
        # a point whose best stopped at the cap goes on from there (its own best as the warm start)
        pairs += [(i, i) for i in range(k) if changed[i] and not best.converged[i]]
        if not pairs:
            break
        tgt, src = np.asarray(pairs).T
        result = _solve_padded(task, x0s[tgt], best.us[src], search_config, chunk)
        capped += int(np.sum(result.iterations >= search_config.max_iter))
        changed = best.offer(tgt, result, "neighbours")
        rounds.append({"problems": int(tgt.size), "improved_points": int(changed.sum())})
        print(f"{task_id}: neighbour round {r}: {tgt.size} problems, {changed.sum()} points improved", flush=True)
    stages["neighbours"] = time.perf_counter() - t0
    problems["neighbours"] = int(sum(r["problems"] for r in rounds))

    reference = evaluate.ReferenceOptimum(
        task_id=task_id, points=grid.points, x0s=x0s, best=best.cost, naive=rows["naive"].cost,
        rows={name: r.cost for name, r in rows.items()},
    )  # fmt: skip
    summary = lambda c: {**dataclasses.asdict(evaluate.score(c, reference)), "n_per_point": 1}  # noqa: E731
    family_scores = {
        name: {**summary(np.nanmin(np.where(np.isfinite(c), c, np.nan), axis=1)), "n_per_point": c.shape[1]}
        for name, c in family_costs.items()
    }
    constant = constant_actions(t)[:, 0]
    held = [
        {"action": [round(float(v), 4) + 0.0 for v in constant[j]], **summary(family_costs["constant"][:, j])}
        for j in range(constant.shape[0])
    ]
    seconds = time.perf_counter() - t_start
    return {
        "points": grid.points.tolist(),
        "x0s": x0s.tolist(),
        "skipped": grid.n_skipped,
        "best": best.cost.tolist(),
        "best_family": list(best.family),
        "best_converged": best.converged.tolist(),
        "rows": {name: _row_entry(r, reference) for name, r in rows.items()},
        "mean_best": float(best.cost.mean()),
        "families": {
            "reference rows": "naive, constant push, side push (evaluate.reference_warm_starts), rows' budget",
            "constant": "16 directions x magnitudes (1, 0.5), held",
            "two-phase": (
                "car: (omega +-1 or +-0.5, jerk 0.5) for 10/20/30% of the episode, then (0, 0 or -0.5)"
                if task_id.startswith("CactoDubinsCar")
                else "(0, +-1) for 20/35/50% of the episode, then (-1, 0) or (-0.71, -+0.71)"
            ),
            **(
                {"heading": "car: turn in place to 8 compass headings, then speed up; +-90 deg, then turn to 180 deg"}
                if "heading" in families
                else {}
            ),
            "random smooth": f"{settings['n_random']} per point, 3 cosine modes per axis, seed {seed}",
            "neighbours": f"best controls of the 8 adjacent points, up to {NEIGHBOUR_ROUNDS} rounds",
        },
        "best_found_by": {f: int(np.sum(best.family == f)) for f in sorted(set(best.family))},
        "family_scores": family_scores,
        "constant_actions": sorted(held, key=lambda h: -h["gap_closed"]),
        "problems": problems,
        "problems_total": int(sum(problems.values())),
        "search_capped": capped,
        "neighbour_rounds": rounds,
        "config": {
            "dtype": "float32",
            "rows_max_iter": row_config.max_iter,
            "search_max_iter": search_config.max_iter,
            "batch": chunk,
        },
        "seconds_by_stage": stages,
        "seconds": seconds,
    }


# ---- the files --------------------------------------------------------------------------------------------------


def _write_json_atomic(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


def merge_task(task_id: str, entry: dict, path: Path = OUT_JSON) -> None:
    """Write one task's entry into the JSON file (other tasks' entries kept)."""
    data = json.loads(path.read_text()) if path.is_file() else {}
    data["benchmark"] = "reference_optimum"
    data["description"] = __doc__.split("\n\n")[1].strip().replace("\n", " ")
    data.setdefault("tasks", {})[task_id] = {**entry, "provenance": provenance()}
    data["tasks"] = dict(sorted(data["tasks"].items()))
    _write_json_atomic(path, data)


def plot(path: Path = OUT_JSON, out: Path = OUT_PNG) -> None:
    """Per task: the grid coloured by J_best and by J_naive - J_best (obstacle outlines drawn)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse

    from cacto_envs import costs

    tasks = json.loads(path.read_text())["tasks"]
    fig, axes = plt.subplots(len(tasks), 2, figsize=(11, 3.6 * len(tasks)), squeeze=False)
    for row, (task_id, e) in zip(axes, tasks.items(), strict=True):
        p, best, naive = np.asarray(e["points"]), np.asarray(e["best"]), np.asarray(e["rows"]["naive"]["cost"])
        for ax, values, title, cmap in (
            (row[0], best, "best known TO cost $J_{best}$", "viridis"),
            (row[1], naive - best, "$J_{naive} - J_{best}$", "magma"),
        ):
            sc = ax.scatter(p[:, 0], p[:, 1], c=values, cmap=cmap, marker="s", s=110)
            fig.colorbar(sc, ax=ax)
            for c, a in zip(costs.PAPER_OBSTACLE_CENTERS, costs.PAPER_OBSTACLE_AXES, strict=True):
                ax.add_patch(Ellipse(c, a[0], a[1], fill=False, color="0.4"))
            ax.set_xlim(-1, 16)
            ax.set_ylim(-6, 6)
            ax.set_aspect("equal")
            rows = e["rows"]
            sub = ", ".join(
                f"{n}: R {rows[n]['best_basin_rate']:.2f} G {rows[n]['gap_closed']:.2f}"
                for n in ("constant push", "side push")
            )
            ax.set_title(f"{task_id}: {title}\n{sub}", fontsize=9)
    fig.tight_layout()
    tmp = out.with_name(out.stem + f".tmp{os.getpid()}" + out.suffix)
    fig.savefig(tmp, dpi=90)
    os.replace(tmp, out)
    print(f"wrote {out}")


def _summary(task_id: str, e: dict) -> str:
    rows = " | ".join(
        f"{n}: mean {r['mean_cost']:.2f} R {r['best_basin_rate']:.2f} G {r['gap_closed']:.2f}"
        for n, r in e["rows"].items()
    )
    return f"{task_id}: best mean {e['mean_best']:.2f}, {e['problems_total']} problems, {e['seconds']:.0f} s | {rows}"


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="*", default=list(DEFAULT_TASKS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--in-process", action="store_true", help="run the tasks in this process")
    parser.add_argument("--plot-only", action="store_true", help="only redraw the PNG from the JSON")
    parser.add_argument("--no-plot", action="store_true", help="do not redraw the PNG")
    parser.add_argument("--out", type=Path, default=OUT_JSON)
    args = parser.parse_args(argv)
    if not args.plot_only:
        for task_id in args.tasks:
            if args.in_process or len(args.tasks) == 1:
                entry = search_task(task_id, args.seed)
                merge_task(task_id, entry, args.out)
                print(_summary(task_id, entry), flush=True)
            else:
                cmd = [sys.executable, "-m", "benchmarks.reference_optimum", "--tasks", task_id]
                cmd += ["--seed", str(args.seed), "--out", str(args.out), "--no-plot"]
                subprocess.run(cmd, check=True, cwd=Path(__file__).resolve().parent.parent)
    data = json.loads(args.out.read_text())
    if not args.no_plot:
        plot(args.out, args.out.with_suffix(".png"))
    return data


if __name__ == "__main__":
    main()
