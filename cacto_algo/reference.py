"""The reference optimum of the evaluation grid: the best TO cost that many diverse warm starts reach, per point.

For each feasible Hard-Region grid point (cacto_algo.evaluate.hard_region_grid) iLQR (solve_batch, float32)
runs from many warm starts, and the lowest cost any of them reaches is that point's best known cost J_best,i,
the yardstick of the best-basin rate R and the gap closed G (cacto_algo.evaluate). The warm-start families,
all written as Gymnasium actions in [-1, 1]^m held or switched over the episode (``cacto_algo.warm_start_families``):

  reference rows  the task's fixed rows (``evaluate.fixed_rows``): naive (zero), and in 2-D constant push (0, +1)
                  and side push (0, sign p_y); the manipulator (3 joint torques) has naive alone. Solved with the
                  evaluation's own settings (``evaluate.default_config``, the naive p99 budget) -- their costs are
                  the rows every provider is compared with, and they are candidates for the best too;
  constant        one action held for the whole episode: 16 directions x 2 magnitudes (1, 0.5); in 3-D (the
                  manipulator) the 26 directions of {-1, 0, 1}^3 x the same magnitudes;
  two-phase       one action for a fraction of the episode, then another (the manipulator: accelerate, brake);
  heading         (the car only) per start heading: turn in place to a compass heading, then speed up;
  via point       (the manipulator only) an end-effector path out, round the obstacles (above or below) and in to
                  the goal, by ``manipulator_ik`` to joint targets, tracked by a PD law in closed loop;
  random smooth   a few random smooth sequences per point (3 cosine modes per axis, seeded);
  neighbours      the best TO controls of the 8 adjacent grid points used as warm starts here (for a point
                  mass the same controls from a shifted start give the shifted path), repeated for a few rounds
                  (``NEIGHBOUR_ROUNDS``) with the points whose best improved (by more than ``IMPROVE_RTOL``),
                  until none improves; a best that stopped at the cap is also continued from itself.
The search solves run with a larger cap than the evaluation, since a best known cost should not be limited by
the cap (``SEARCH``): 2x the naive budget on the point mass, 4x on the single integrator (whose budget of 61
stopped 12% of the search solves at 2x), 1x on the car (550 already) and on the manipulator (221: 178 of its
12 374 search solves, 1.4%, stopped at the cap, and a best that did is continued from itself in the neighbour
rounds; a cap up to 255 shares the rows' compilations, a larger one compiles every bucket again, ~8 min on one
core). The problems go in batches of 1024-2048, each padded to one of iLQR's bucket sizes so that the solves
share compilations.

Recorded per task (:func:`search_task`): per point the best cost, the family whose solution it is (the lowest
cost wins, however small the margin: "neighbours" often wins by last-digit differences of an equivalent
solution), the costs and scores (mean cost, R, G) of the reference rows; per family, its per-point best scored
like a provider (how strong each family is alone); each held constant action scored as a provider on its own
(the best single constant control; solved with the search cap); problem counts, capped solves and timings.

Two more reference rows come from the held constants (32 in 2-D, 52 in 3-D), solved at the ROWS' budget
(``evaluate.default_config``, like every row; with the search cap where it is the same, else solved again,
:func:`held_constant_rows`):
  best constant            the one held constant action whose TO cost, averaged over the grid, is lowest: a
                           provider (one fixed action for every point, chosen once per task);
  best constant per point  per point the lowest TO cost over the held constants: an ORACLE, not a provider (it
                           picks per point with knowledge of the TO results), so it is an upper bound of what a
                           constant warm start can reach at each point, shown next to the rows, never one to beat.
:func:`constant_rows` builds them from the constants' costs; :func:`update_constant_rows` solves them for a task
that is already searched and merges them into its entry (``python -m benchmarks.reference_optimum --rows-only``).
:func:`merge_task` writes one task's entry into the package data file (``evaluate.reference_path()``) that
``evaluate.load_reference`` reads; ``python -m benchmarks.reference_optimum`` runs the search per task.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np

import cacto_envs
from cacto_algo import evaluate
from cacto_algo.config import ILQRConfig
from cacto_algo.provenance import provenance
from cacto_algo.run import write_json
from cacto_algo.warm_start_families import CAR_PREFIX, MANIPULATOR_PREFIX, constant_actions, family_actions
from cacto_envs import functional

#: per task: the largest batch of a search solve, the search cap (x the naive budget), and the
#: number of random smooth sequences per point. The car solves ~15-40 problems/s on 2 CPU cores (mean ~160
#: iterations), the point mass ~25-135/s at a cap of 354, the manipulator ~16/s on one core (its 10 080 family
#: problems in 644 s, compilations loaded from JAX's persistent cache; compiling its 13 buckets takes ~8 min).
SEARCH = {
    "CactoPointMass-v0": dict(chunk=2048, cap_factor=2.0, n_random=16),
    "CactoSingleIntegrator-v0": dict(chunk=2048, cap_factor=4.0, n_random=16),
    "CactoDubinsCar-v0": dict(chunk=1024, cap_factor=1.0, n_random=8),
    "CactoManipulator-v0": dict(chunk=1024, cap_factor=1.0, n_random=8),
}
DEFAULT_SEARCH = dict(chunk=1024, cap_factor=1.0, n_random=8)  #: the settings of a task not in ``SEARCH``
NEIGHBOUR_ROUNDS = 6  #: at most this many rounds of neighbour warm starts
#: a point counts as improved (its neighbours re-solved) when its best drops by more (relative, floor 1)
IMPROVE_RTOL = 1e-5


class Best:
    """The best TO solution known at each of K grid points.

    Attributes:
      cost: [K], the lowest cost offered so far (inf before any finite offer).
      us: [K, T, m] float32, the controls that reached it.
      family: [K] object, the name of the family that offered it ("none" before any offer).
      converged: [K] bool, that solve's iLQR success flag.
    """

    def __init__(self, k: int, horizon: int, m: int):
        self.cost = np.full(k, np.inf)
        self.us = np.zeros((k, horizon, m), np.float32)
        self.family = np.array(["none"] * k, dtype=object)
        self.converged = np.zeros(k, bool)

    def offer(self, idx: np.ndarray, result: evaluate.WarmStartResult, family: str) -> np.ndarray:
        """Offer solutions: point ``idx[j]`` gets row j of ``result`` when its cost is lower (a non-finite cost
        never is), so afterwards every best is <= every finite offer to it.

        Args:
          idx: [N], the point of each offered row (a point may appear several times).
          result: the N solves (``cost``, ``us``, ``success`` are read).
          family: the name recorded with an accepted offer.

        Returns:
          [K] bool: the points whose best dropped by more than ``IMPROVE_RTOL`` relative to the old best (floor 1;
          any finite offer improves an infinite best): worth propagating to the neighbours.
        """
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
    """For each grid point, the indices of its 8-connected neighbours among ``points`` (the feasible ones)."""
    index = {(round(float(p[0])), round(float(p[1]))): i for i, p in enumerate(points)}
    out = []
    for p in points:
        x, y = round(float(p[0])), round(float(p[1]))
        near = [index.get((x + dx, y + dy)) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if (dx, dy) != (0, 0)]
        out.append(np.asarray([j for j in near if j is not None], int))
    return out


def neighbour_pairs(points: np.ndarray, changed: np.ndarray, converged: np.ndarray) -> list[tuple[int, int]]:
    """The problems of one neighbour round, as (target point, source point) pairs: the target is solved from
    the source's best controls.

    Args:
      points: [K, 2], the grid points (integer coordinates; 8-connected neighbours differ by at most 1 in each).
      changed: [K] bool, the points whose best improved in the last round (all, before the first).
      converged: [K] bool, whether each point's best solve converged.

    Returns:
      First, for each point i in order, (i, j) for every neighbour j of i that changed (in the order dx, then
      dy, from -1 to 1); then (i, i) for each changed point whose best stopped at the cap (not converged), so it
      goes on from there. Empty when nothing changed.
    """
    near = _neighbours(points)
    pairs = [(i, j) for i in range(len(near)) for j in near[i] if changed[j]]
    pairs += [(i, i) for i in range(len(near)) if changed[i] and not converged[i]]
    return pairs


def _row_entry(result: evaluate.WarmStartResult, reference: evaluate.ReferenceOptimum) -> dict:
    max_iter = evaluate.default_config(cacto_envs.make_task(reference.task_id)).max_iter
    return _costs_entry(result.cost, result.success, reference, max_iter)


def _costs_entry(cost, success, reference: evaluate.ReferenceOptimum, max_iter: int) -> dict:
    """A row's JSON entry: its costs [K] and success flags [K], its scores and the budget they were solved with."""
    cost, success = np.asarray(cost, float), np.asarray(success, bool)
    s = evaluate.score(SimpleNamespace(cost=cost, success=success), reference)
    return {
        "cost": [float(c) for c in cost],
        "success": [bool(v) for v in success],
        "mean_cost": s.mean_cost,
        "best_basin_rate": s.best_basin_rate,
        "gap_closed": s.gap_closed,
        "success_rate": s.success_rate,
        "max_iter": int(max_iter),
    }


def _families_stage(task, params, x0s, families: dict, best: Best, config: ILQRConfig, chunk: int):
    """Solve every family's warm starts in one stream of batches and offer them to ``best``.

    Returns:
      (name -> [K, F] TO costs from each of the family's warm starts, name -> [K, F] their iLQR success flags,
      name -> problem count, capped solves).
    """
    to_control = jax.jit(jax.vmap(lambda a: functional.action_to_control(task, params, a)))
    k, t = x0s.shape[0], task.horizon
    idx, labels, actions, problems = [], [], [], {}
    for name, a in families.items():
        f = a.shape[1]
        idx.append(np.repeat(np.arange(k), f))
        labels += [name] * (k * f)
        actions.append(a.reshape(k * f, t, a.shape[-1]))
        problems[name] = k * f
    idx, labels, actions = np.concatenate(idx), np.asarray(labels, object), np.concatenate(actions)
    us = np.asarray(to_control(jnp.asarray(actions)))
    result = _solve_padded(task, x0s[idx], us, config, chunk)
    capped = int(np.sum(result.iterations >= config.max_iter))
    family_costs, family_success = {}, {}
    for name in families:
        sel = labels == name
        family_costs[name] = result.cost[sel].reshape(k, -1)
        family_success[name] = result.success[sel].reshape(k, -1)
        sub = evaluate.WarmStartResult(
            cost=result.cost[sel], success=result.success[sel], warm_start_cost=result.warm_start_cost[sel],
            xs=result.xs, us=result.us[sel], iterations=result.iterations[sel], seconds=0.0,
        )  # fmt: skip
        best.offer(idx[sel], sub, name)
    return family_costs, family_success, problems, capped


def _neighbours_stage(task, grid, x0s, best: Best, config: ILQRConfig, chunk: int):
    """Up to ``NEIGHBOUR_ROUNDS`` rounds of neighbours' best controls as warm starts, until no point improves.

    Returns:
      (per round {"problems", "improved_points"}, capped solves).
    """
    changed = np.ones(x0s.shape[0], bool)
    rounds, capped = [], 0
    for r in range(NEIGHBOUR_ROUNDS):
        pairs = neighbour_pairs(grid.points, changed, best.converged)
        if not pairs:
            break
        tgt, src = np.asarray(pairs).T
        result = _solve_padded(task, x0s[tgt], best.us[src], config, chunk)
        capped += int(np.sum(result.iterations >= config.max_iter))
        changed = best.offer(tgt, result, "neighbours")
        rounds.append({"problems": int(tgt.size), "improved_points": int(changed.sum())})
        print(f"{task.id}: neighbour round {r}: {tgt.size} problems, {changed.sum()} points improved", flush=True)
    return rounds, capped


def _family_descriptions(task_id: str, has_heading: bool, n_random: int, seed: int) -> dict[str, str]:
    if task_id.startswith(MANIPULATOR_PREFIX):
        return {
            "reference rows": "naive (evaluate.reference_warm_starts; the pushes are 2-D rows), rows' budget",
            "constant": "the 26 directions of {-1, 0, 1}^3 normalised x magnitudes (1, 0.5), held",
            "two-phase": "a for 25/40/50% of the episode, then -a as long, then 0; a = +-(1, 0, 0), +-(1, b, b), "
            "b = +-0.5",
            "via point": "end-effector out to r_out (none, 18, 24 m), round the base half way (above or below), in "
            "to the goal, 2 schedules; manipulator_ik joint targets tracked by a computed-torque PD law, clipped",
            "random smooth": f"{n_random} per point, 3 cosine modes per axis (3 axes), seed {seed}",
            "neighbours": f"best controls of the 8 adjacent points, up to {NEIGHBOUR_ROUNDS} rounds",
        }
    car = task_id.startswith(CAR_PREFIX)
    return {
        "reference rows": "naive, constant push, side push (evaluate.reference_warm_starts), rows' budget",
        "constant": "16 directions x magnitudes (1, 0.5), held",
        "two-phase": (
            "car: (omega +-1 or +-0.5, jerk 0.5) for 10/20/30% of the episode, then (0, 0 or -0.5)"
            if car
            else "(0, +-1) for 20/35/50% of the episode, then (-1, 0) or (-0.71, -+0.71)"
        ),
        **(
            {"heading": "car: turn in place to 8 compass headings, then speed up; +-90 deg, then turn to 180 deg"}
            if has_heading
            else {}
        ),
        "random smooth": f"{n_random} per point, 3 cosine modes per axis, seed {seed}",
        "neighbours": f"best controls of the 8 adjacent points, up to {NEIGHBOUR_ROUNDS} rounds",
    }


def search_task(task_id: str, seed: int = 0) -> dict:
    """The reference-optimum search of one task (prints each stage's progress).

    Args:
      task_id: a registered navigation task (settings from ``SEARCH``, else ``DEFAULT_SEARCH``).
      seed: the seed of the random smooth family.

    Returns:
      The task's JSON entry: "points", "x0s", "skipped" (the grid); "best", "best_family", "best_converged" (per
      point); "rows" (per reference row: its costs, success flags, scores and budget); "mean_best"; "families"
      (what each family is); "best_found_by" (points per winning family); "family_scores" (each family's per-point
      best scored as a provider); "constant_actions" (each held constant action scored alone, best G first,
      at the search cap); "constant_rows" (the held constants at the rows' budget, see :func:`constant_rows`; the
      rows "best constant" and "best constant per point" are among "rows"); "problems", "problems_total",
      "search_capped", "neighbour_rounds", "config", "seconds_by_stage", "seconds".
    """
    t_start = time.perf_counter()
    task = cacto_envs.make_task(task_id)
    params = task.default_params()
    settings = SEARCH.get(task_id, DEFAULT_SEARCH)
    chunk = settings["chunk"]
    grid = evaluate.hard_region_grid(task, params)
    x0s = np.asarray(grid.x0s, np.float32)
    k, t, m = x0s.shape[0], task.horizon, task.control_dim
    row_config = evaluate.default_config(task)
    search_config = ILQRConfig.for_task(
        task_id, warm_start="naive", max_iter=int(round(settings["cap_factor"] * row_config.max_iter))
    )
    best = Best(k, t, m)
    stages = {}

    # 1. the reference rows, with the evaluation's own settings
    t0 = time.perf_counter()
    rows = {}
    for name, us in evaluate.reference_warm_starts(task, grid, params, rows=evaluate.fixed_rows(task)).items():
        rows[name] = evaluate.solve_from_warm_starts(task, x0s, us, params, row_config)
        best.offer(np.arange(k), rows[name], name)
    stages["reference rows"] = time.perf_counter() - t0
    print(f"{task_id}: rows {stages['reference rows']:.0f} s", flush=True)

    # 2. the searched families, in one stream of fixed-size batches
    families = family_actions(task, params, grid, np.random.default_rng(seed), settings["n_random"])
    t0 = time.perf_counter()
    family_costs, family_success, family_problems, capped = _families_stage(
        task, params, x0s, families, best, search_config, chunk
    )
    stages["families"] = time.perf_counter() - t0
    print(f"{task_id}: {sum(family_problems.values())} family problems, {stages['families']:.0f} s", flush=True)

    # 3. neighbours' best controls, until no point improves
    t0 = time.perf_counter()
    rounds, neighbour_capped = _neighbours_stage(task, grid, x0s, best, search_config, chunk)
    capped += neighbour_capped
    stages["neighbours"] = time.perf_counter() - t0
    n_neighbours = int(sum(r["problems"] for r in rounds))
    problems = {"reference rows": len(rows) * k, **family_problems, "neighbours": n_neighbours}

    # 4. the held constants at the rows' budget (the two constant rows): the search's own solves where its
    # settings are the rows' (the car), else solved again with the rows' budget (and offered to the best too)
    t0 = time.perf_counter()
    constant = constant_actions(t, dim=m)[:, 0]
    if search_config == row_config:
        held_cost, held_success = family_costs["constant"], family_success["constant"]
        source = "the search's constant family (its settings are the rows')"
    else:
        result = solve_held_actions(task, x0s, constant, row_config, chunk, params)
        best.offer(np.repeat(np.arange(k), constant.shape[0]), result, "constant")
        held_cost, held_success = result.cost.reshape(k, -1), result.success.reshape(k, -1)
        source = "solved again at the rows' budget"
        problems["constant rows"] = int(held_cost.size)
    stages["constant rows"] = time.perf_counter() - t0

    reference = evaluate.ReferenceOptimum(
        task_id=task_id, points=grid.points, x0s=x0s, best=best.cost, naive=rows["naive"].cost,
        rows={name: r.cost for name, r in rows.items()},
    )  # fmt: skip
    held_rows = constant_rows(held_cost, held_success, constant, reference, row_config.max_iter)
    held_rows["constant_rows"]["source"] = source
    summary = lambda c: {**dataclasses.asdict(evaluate.score(c, reference)), "n_per_point": 1}  # noqa: E731
    family_scores = {
        name: {**summary(np.nanmin(np.where(np.isfinite(c), c, np.nan), axis=1)), "n_per_point": c.shape[1]}
        for name, c in family_costs.items()
    }
    held = [
        {"action": [round(float(v), 4) + 0.0 for v in constant[j]], **summary(family_costs["constant"][:, j])}
        for j in range(constant.shape[0])
    ]
    return {
        "points": grid.points.tolist(),
        "x0s": x0s.tolist(),
        "skipped": grid.n_skipped,
        "best": best.cost.tolist(),
        "best_family": list(best.family),
        "best_converged": best.converged.tolist(),
        "rows": {**{name: _row_entry(r, reference) for name, r in rows.items()}, **held_rows["rows"]},
        "constant_rows": held_rows["constant_rows"],
        "mean_best": float(best.cost.mean()),
        "families": _family_descriptions(task_id, "heading" in families, settings["n_random"], seed),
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
        "seconds": time.perf_counter() - t_start,
    }


# ---- the rows of the held constant actions --------------------------------------------------------------------

BEST_CONSTANT, BEST_CONSTANT_PER_POINT = evaluate.CONSTANT_ROWS


def constant_rows(costs, success, actions, reference: evaluate.ReferenceOptimum, max_iter: int) -> dict:
    """The two rows of the held constant actions, from their TO costs on the grid.

    With J_ij the TO cost at point i from action j held for the whole episode (a non-finite J_ij enters the means
    with the naive cost of point i, as in ``evaluate.score``):
      best constant            the single action j* = argmin_j mean_i J_ij (the first on a tie): row costs J_ij*;
      best constant per point  per point i, min_j J_ij over the finite costs (the first on a tie; a point where
                               none is finite gets action 0 and its cost). An ORACLE: it picks per point with
                               knowledge of the results, so it is an upper bound of what a constant warm start can
                               reach at each point, not a warm-start provider.

    Args:
      costs: [K, F], J_ij.
      success: [K, F], iLQR's success flag of each solve.
      actions: [F, m], the held Gymnasium actions.
      reference: the task's reference (its ``best`` and ``naive`` score the rows).
      max_iter: the iLQR budget the costs were solved with (recorded in the rows; the evaluation's, for rows).

    Returns:
      {"rows": {"best constant": entry, "best constant per point": entry}, "constant_rows": summary}. An entry is
      a reference row's (cost, success, mean_cost, best_basin_rate, gap_closed, success_rate, max_iter) plus
      "oracle" (bool) and the held actions: "action" [m] and "constant_index" j* for the best constant, "actions"
      [K, m] and "constant_index" [K] per point. The summary: "actions" [F, m] and per action its "mean_cost",
      "best_basin_rate", "gap_closed", "success_rate" [F], and "max_iter".
    """
    costs, success = np.asarray(costs, float), np.asarray(success, bool)
    actions = np.asarray(actions, np.float32)
    k, f = costs.shape
    if success.shape != costs.shape or actions.ndim != 2 or actions.shape[0] != f or reference.best.shape != (k,):
        raise ValueError(
            f"costs [K, F] {costs.shape}, success {success.shape}, actions [F, m] {actions.shape} and "
            f"{reference.best.shape[0]} reference points do not fit"
        )
    scores = [evaluate.score(SimpleNamespace(cost=costs[:, j], success=success[:, j]), reference) for j in range(f)]
    means = np.asarray([sc.mean_cost for sc in scores])
    best_j = int(np.argmin(means))
    per_point = np.argmin(np.where(np.isfinite(costs), costs, np.inf), axis=1)
    at = np.arange(k)
    return {
        "rows": {
            BEST_CONSTANT: {
                **_costs_entry(costs[:, best_j], success[:, best_j], reference, max_iter),
                "oracle": False,
                "action": actions[best_j].tolist(),
                "constant_index": best_j,
            },
            BEST_CONSTANT_PER_POINT: {
                **_costs_entry(costs[at, per_point], success[at, per_point], reference, max_iter),
                "oracle": True,
                "actions": actions[per_point].tolist(),
                "constant_index": per_point.tolist(),
            },
        },
        "constant_rows": {
            "actions": actions.tolist(),
            "mean_cost": means.tolist(),
            "best_basin_rate": [sc.best_basin_rate for sc in scores],
            "gap_closed": [sc.gap_closed for sc in scores],
            "success_rate": [sc.success_rate for sc in scores],
            "max_iter": int(max_iter),
        },
    }


def solve_held_actions(task, x0s, actions, config: ILQRConfig, chunk: int, params=None) -> evaluate.WarmStartResult:
    """TO from each of F held actions at each of K start states.

    Args:
      task: any task.
      x0s: start states [K, n].
      actions: [F, m] Gymnasium actions, each held for the whole episode.
      config: the iLQR settings (the rows': ``evaluate.default_config``).
      chunk: the largest batch of one solve (batches padded to bucket sizes, as in the search).
      params: task params (default ``task.default_params()``).

    Returns:
      The K * F solves (no states kept), point-major: problem i * F + j is point i from action j, so
      ``cost.reshape(K, F)`` is J_ij.
    """
    params = task.default_params() if params is None else params
    x0s, actions = np.asarray(x0s, np.float32), np.asarray(actions, np.float32)
    k, f, t = x0s.shape[0], actions.shape[0], task.horizon
    to_control = jax.jit(jax.vmap(lambda a: functional.action_to_control(task, params, a)))
    us = np.asarray(to_control(jnp.asarray(actions)))  # [F, m]
    us = np.broadcast_to(us[None, :, None, :], (k, f, t, us.shape[-1])).reshape(k * f, t, -1)
    return _solve_padded(task, x0s[np.repeat(np.arange(k), f)], us, config, chunk)


def held_constant_rows(task_id: str, reference: evaluate.ReferenceOptimum) -> dict:
    """The constant rows of a searched task (:func:`constant_rows`), the held constants
    (``warm_start_families.constant_actions``) solved on its grid at the rows' budget (``evaluate.default_config``).

    Args:
      task_id: the task.
      reference: its reference (the grid's start states, the best and naive costs that score the rows).

    Returns:
      :func:`constant_rows`'s dict; its "constant_rows" also holds "source", "problems", "seconds" and
      "beats_best" (the points where a constant reached a cost below the stored best by more than
      ``IMPROVE_RTOL``). The constants were among the search's warm starts, but these solves run in other batches
      than the search's, and float32 iLQR does not repeat itself bit for bit across batches: the point masses'
      costs agree to ~1e-5 relative, while on the car (550 iterations, sensitive) a few points end in a slightly
      different place of the same basin, so a row may lie a little below the stored best (10 car points, by at most
      0.008 in the committed file). The best is left as the search wrote it; R counts such a cost as in the basin.
    """
    t0 = time.perf_counter()
    task = cacto_envs.make_task(task_id)
    config = evaluate.default_config(task)
    constant = constant_actions(task.horizon, dim=task.control_dim)[:, 0]
    chunk = SEARCH.get(task_id, DEFAULT_SEARCH)["chunk"]
    k, f = reference.x0s.shape[0], constant.shape[0]
    result = solve_held_actions(task, reference.x0s, constant, config, chunk)
    costs, success = result.cost.reshape(k, f), result.success.reshape(k, f)
    out = constant_rows(costs, success, constant, reference, config.max_iter)
    per_point = np.asarray(out["rows"][BEST_CONSTANT_PER_POINT]["cost"])
    margin = IMPROVE_RTOL * np.maximum(1.0, np.abs(reference.best))
    out["constant_rows"].update(
        source="solved at the rows' budget",
        problems=int(costs.size),
        beats_best=int(np.sum(per_point < reference.best - margin)),
        seconds=time.perf_counter() - t0,
    )
    return out


def update_constant_rows(task_id: str, path: Path | str | None = None) -> dict:
    """Solve a searched task's constant rows (:func:`held_constant_rows`) and merge them into its entry.

    The entry's "rows" get "best constant" and "best constant per point" (replacing older ones) and its
    "constant_rows" the summary with its own provenance; the rest of the entry (the search, its provenance) is
    kept. The file is replaced atomically, as by :func:`merge_task`.

    Args:
      task_id: a task with an entry in the file (the search has run).
      path: the JSON file (default ``evaluate.reference_path()``).

    Returns:
      :func:`held_constant_rows`'s dict.

    Raises:
      ValueError: the file has no entry of the task, or it is stale (``evaluate.load_reference``).
    """
    path = evaluate.reference_path() if path is None else Path(path)
    reference = evaluate.load_reference(task_id, path)
    if reference is None:
        raise ValueError(
            f"{path} has no entry of {task_id}: run the search first (python -m benchmarks.reference_optimum)"
        )
    out = held_constant_rows(task_id, reference)

    def update(tasks: dict) -> None:
        entry = tasks[task_id]
        entry["rows"] = {**entry["rows"], **out["rows"]}
        entry["constant_rows"] = {**out["constant_rows"], "provenance": provenance()}

    _update_file(path, update)
    return out


# ---- the file -------------------------------------------------------------------------------------------------


def _update_file(path: Path, update) -> Path:
    """Read the file (or start one), apply ``update(tasks)`` to its task entries, write it back atomically."""
    data = json.loads(path.read_text()) if path.is_file() else {}
    data["benchmark"] = "reference_optimum"
    data["description"] = " ".join(__doc__.split("\n\n")[0].split())
    update(data.setdefault("tasks", {}))
    data["tasks"] = dict(sorted(data["tasks"].items()))
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_json(path, data)


def merge_task(task_id: str, entry: dict, path: Path | str | None = None) -> Path:
    """Write one task's entry into the reference-optimum JSON file, keeping the other tasks' entries.

    The file holds {"benchmark": "reference_optimum", "description": this module's summary line, "tasks": task id
    -> entry (sorted by id)}; the entry gets the current ``provenance()``. The file is replaced atomically
    (``cacto_algo.run.write_json``): a reader never sees half of it.

    Args:
      task_id: the task the entry belongs to (its old entry, if any, is replaced).
      entry: the task's entry (:func:`search_task`'s result).
      path: the JSON file (default ``evaluate.reference_path()``, the package data file); created with its
        directory when absent.

    Returns:
      The path written.
    """
    path = evaluate.reference_path() if path is None else Path(path)
    return _update_file(path, lambda tasks: tasks.__setitem__(task_id, {**entry, "provenance": provenance()}))
