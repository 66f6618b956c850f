"""The step planner's evaluation besides its walks: its plans over one planning window compared (naive TO, TO
warm-started by the policy, the policy alone), and a planner run's training curve.

:func:`plans` solves every start with iLQR twice under the same budget (the naive p99,
``cacto_algo.evaluate.default_config``): from the naive warm start and from the policy's closed-loop rollout; the
policy's own rollout is the third plan. Each is scored by its TO cost and its outcome
(``cacto_envs.tasks.aliengo.outcomes``: collisions along the CoM path, the target reached).

:func:`training_curve` reads a CACTO run's ``metrics.jsonl``: the evaluation costs against wall time and the time
to a converged policy.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np

from cacto_algo import evaluate
from cacto_envs import functional
from cacto_envs.tasks.aliengo import outcomes

NAIVE, WARM, ALONE = "naive TO", "policy-warm-started TO", "policy alone"


def plans(task, params, policy, x0s) -> dict:
    """The window plans of naive TO, policy-warm-started TO and the policy alone from x0s [B, n], with outcomes.

    Returns:
      name -> {mean_cost, median_cost, the outcome's summary}; also ``better_than_naive_share`` (policy-warm
      TO's cost below naive TO's by more than 1e-3) and ``to_success_rate`` for the two TO rows; and, under keys
      starting with ``_``, the arrays: ``_trajectories`` (xs [B, T + 1, n], us [B, T, m]) and ``_costs`` [B].
    """
    config = evaluate.default_config(task)
    naive = evaluate.solve_from_warm_starts(task, x0s, None, params, config=config)
    warm = evaluate.warmstart_costs(task, policy, x0s, params, config=config)
    us_policy = np.asarray(evaluate.policy_rollout(task, policy, x0s, params))
    xs_policy = np.asarray(jax.vmap(lambda x0, us: functional.rollout(task, params, x0, us))(x0s, us_policy))
    rows = {}
    for name, xs, us, cost in (
        (NAIVE, naive.xs, naive.us, naive.cost),
        (WARM, warm.xs, warm.us, warm.cost),
        (ALONE, xs_policy, us_policy, warm.warm_start_cost),
    ):
        o = outcomes.outcome(task, params, xs, us)
        rows[name] = {"mean_cost": float(np.mean(cost)), "median_cost": float(np.median(cost)), **o.summary()}
        rows[name]["_trajectories"] = (np.asarray(xs), np.asarray(us))
        rows[name]["_costs"] = np.asarray(cost)
    rows[WARM]["better_than_naive_share"] = float(np.mean(warm.cost < naive.cost - 1e-3))
    rows[NAIVE]["to_success_rate"] = float(np.mean(naive.success))
    rows[WARM]["to_success_rate"] = float(np.mean(warm.success))
    return rows


def training_curve(run_dir: str | Path) -> dict:
    """The evaluation rows of a CACTO run directory's ``metrics.jsonl``, and the time to a converged policy.

    Converged: the first evaluation whose policy-alone cost is within 5% of the way from the naive TO cost (of the
    last evaluation) to the run's best policy-alone cost. A non-finite cost (a rollout that fell) is stored as
    null and never counts.

    Returns:
      wall_seconds, updates, policy_alone_cost, policy_to_cost (one entry per evaluation), naive_to_cost,
      seconds_to_converged_policy (None without evaluations), total_seconds and total_updates (the last row's).
    """
    run_dir = Path(run_dir)
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    evals = [r for r in rows if r.get("eval")]
    t = [r["wall_seconds"] for r in evals]
    alone = [r["eval"]["policy"]["policy_alone_cost"] for r in evals]
    to_cost = [r["eval"]["policy"]["mean_cost"] for r in evals]
    naive = evals[-1]["eval"]["naive"]["mean_cost"] if evals else None
    finite = [a for a in alone if a is not None]
    converged_at = None
    if finite and naive is not None:
        best = min(finite)
        threshold = best + 0.05 * abs(naive - best)
        converged_at = next(ti for ti, a in zip(t, alone) if a is not None and a <= threshold)
    return {
        "wall_seconds": t,
        "updates": [r["updates"] for r in evals],
        "policy_alone_cost": alone,
        "policy_to_cost": to_cost,
        "naive_to_cost": naive,
        "seconds_to_converged_policy": converged_at,
        "total_seconds": rows[-1]["wall_seconds"] if rows else None,
        "total_updates": rows[-1]["updates"] if rows else None,
    }


__all__ = ["plans", "training_curve"]
