"""CaT-PPO on the AlienGO tracking task: the MJX env, a wall-time budget, checkpoints.

    python -m benchmarks.aliengo_tracking --minutes 30 --out runs/aliengo-tracking [--resume] [--backend mujoco]

Trains the tracker (``cacto_algo.aliengo.tracker_train.train``: ``cacto_algo.cat.brax_ppo``, Brax PPO's pieces
with CaT's delta in the advantage and the reward) on ``AlienGoTrackingBraxEnv`` (MJX, random trot plans, a fresh
plan every episode), with the CaT spec of the env's eight constraints (``tracking.CONSTRAINTS``: six soft with
max_p 0.25, two hard with max_p 1). Training stops when the wall-time budget (``--minutes``, counted over all
resumed runs, compiles included) is spent.

``--backend mujoco`` trains the same learner (``cacto_algo.cat.host_ppo``) on ``AlienGoTrackingVectorEnv`` instead:
``--num-envs`` MuJoCo (C) simulations stepped on the host, one batched evaluation of the task; the evaluations run
in MuJoCo too, and the results go to aliengo_tracking_mujoco_cpu.json and plots/aliengo_tracking_mujoco/. On a
CPU it does several times more env steps per second than MJX (measured rates in the results' curve: env_steps
against wall_s). Its resume restarts the env's episodes.
``--plan-pool FILE`` (mujoco) draws ``--pool-fraction`` of the training episodes' plans from a pool of the step
planner's walks (``benchmarks.aliengo_plan_pool``) instead of random plans; the evaluations stay on random plans.
``--init-from DIR`` starts a new run directory from DIR's checkpoint (policy, value, optimizer, normalizer):
fine-tuning, e.g. a random-plan tracker on the planner's plans.

After every epoch (``--epoch-steps`` training steps) the run writes a checkpoint, atomically, to
``OUT/checkpoints/`` (``cacto_algo.aliengo.tracker_runs``: the learner, the batched env state with CaT's running
maxima, the PRNG key as arrays; the env-step count, the elapsed wall time, the settings and the learning curve so
far in its manifest); ``--resume`` goes on from it bit-for-bit (the settings must match; a run directory of the
older ``OUT/checkpoint.pkl`` layout resumes too). Every ``--eval-every`` epochs the deterministic policy runs one
episode on each of ``--eval-envs`` fresh random plans (no auto-reset, up to the longest plan) and the curve gets
a row (``cacto_algo.aliengo.tracker_eval``):

* ``eval_reward``: the mean per-step task reward (in [0, 1]; 1 is perfect tracking) until each episode ends;
* ``eval_episode_length``: control steps until the episode ends (the plan's end or a hard violation), and
  ``eval_plan_length`` the steps the plans last; ``eval_fell``: the fraction ended by a hard violation or divergence;
* ``eval_foot_error``: the foot-placement error (m): |foothold of the phase - foot xy| over the feet that should
  stand (the observation's ``foot_errors`` where ``stance`` is 1), averaged over alive steps;
* ``mean_delta``: the mean CaT delta over the epoch's training transitions; ``shaped_reward`` its mean shaped
  reward; ``policy_loss``, ``v_loss``, ``entropy_loss``.

The result JSON (``--results``, default benchmarks/results/aliengo_tracking_cpu.json) holds the config, the curve,
the device, the versions and the git commit; the plot goes to ``--plots`` (learning_curve.png).
``benchmarks/gpu_aliengo_tracking.sh`` runs this with GPU-sized batches.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from cacto_algo.aliengo.tracker_eval import foot_placement
from cacto_algo.aliengo.tracker_train import TrackerOptions, start_point, train
from cacto_algo.provenance import provenance
from cacto_algo.run import write_json
from cacto_envs.tasks.aliengo import tracking

RESULTS = Path(__file__).resolve().parent / "results"


def plot(curve: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([row["env_steps"] for row in curve]) / 1e6
    panels = [
        ("eval_reward", "per-step task reward (eval)"),
        ("eval_episode_length", "episode length (control steps, eval)"),
        ("mean_delta", "mean CaT delta (training)"),
        ("eval_foot_error", "stance-foot placement error (m, eval)"),
    ]
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.2))
    for ax, (key, title) in zip(axes, panels):
        ys = np.array([row.get(key, np.nan) for row in curve], float)
        ax.plot(steps, ys, marker=".")
        if key == "eval_episode_length":
            ax.plot(steps, [row.get("eval_plan_length", np.nan) for row in curve], "--", label="plan length")
            ax.legend()
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("env steps (M)")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, required=True, help="wall-time budget over all resumed runs")
    parser.add_argument("--out", required=True, help="run directory (checkpoints/)")
    parser.add_argument("--resume", action="store_true", help="go on from OUT's newest checkpoint if it has one")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--backend",
        choices=("mjx", "mujoco"),
        default="mjx",
        help="mjx: the Brax env in MJX, rollouts inside jit (runs unchanged on GPU); mujoco: the MuJoCo (C) vector "
        "env, rollouts on the host (faster on a CPU), evaluation in MuJoCo",
    )
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--batch-size", type=int, default=64, help="unrolls per minibatch")
    parser.add_argument("--num-minibatches", type=int, default=4)
    parser.add_argument("--unroll-length", type=int, default=20)
    parser.add_argument("--updates-per-batch", type=int, default=4)
    parser.add_argument("--learning-rate", type=float, default=3e-4)
    parser.add_argument(
        "--sigma-feet",
        type=float,
        help=f"the feet reward kernel's width (m; default the task's {tracking.RewardConfig().sigma_feet})",
    )
    parser.add_argument("--entropy-cost", type=float, default=1e-3)
    parser.add_argument("--epoch-steps", type=int, default=2, help="training steps per epoch (one checkpoint each)")
    parser.add_argument("--eval-every", type=int, default=5, help="epochs between evaluations")
    parser.add_argument("--eval-envs", type=int, default=16)
    parser.add_argument("--results", help="default benchmarks/results/aliengo_tracking[_mujoco]_cpu.json")
    parser.add_argument("--plots", help="default benchmarks/results/plots/aliengo_tracking[_mujoco]/")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument(
        "--foot-placement",
        type=int,
        default=0,
        metavar="N",
        help="no training: evaluate the policy of OUT (with --resume) in MuJoCo on N random plans into --results",
    )
    parser.add_argument(
        "--plan-pool",
        help="a plan pool (.npz, benchmarks.aliengo_plan_pool: the step planner's walks) to draw training plans from "
        "(mujoco backend)",
    )
    parser.add_argument(
        "--pool-fraction", type=float, default=0.5, help="the share of training episodes whose plan is from the pool"
    )
    parser.add_argument(
        "--init-from",
        metavar="DIR",
        help="start a fresh run (OUT) from the policy, value, optimizer and normalizer of DIR's checkpoint "
        "(fine-tuning; its env-step count carries on)",
    )
    args = parser.parse_args(argv)
    if args.plan_pool and args.backend != "mujoco":
        parser.error("--plan-pool needs --backend mujoco")
    if not 0.0 < args.pool_fraction <= 1.0:
        parser.error("--pool-fraction must be in (0, 1]")
    suffix = "" if args.backend == "mjx" else f"_{args.backend}"
    args.results = args.results or str(RESULTS / f"aliengo_tracking{suffix}_cpu.json")
    args.plots = args.plots or str(RESULTS / "plots" / f"aliengo_tracking{suffix}")
    options = TrackerOptions(
        minutes=args.minutes,
        seed=args.seed,
        backend=args.backend,
        num_envs=args.num_envs,
        batch_size=args.batch_size,
        num_minibatches=args.num_minibatches,
        unroll_length=args.unroll_length,
        updates_per_batch=args.updates_per_batch,
        learning_rate=args.learning_rate,
        entropy_cost=args.entropy_cost,
        epoch_steps=args.epoch_steps,
        sigma_feet=args.sigma_feet,
        eval_every=args.eval_every,
        eval_envs=args.eval_envs,
        plan_pool=args.plan_pool,
        pool_fraction=args.pool_fraction,
        init_from=args.init_from,
    )
    out = Path(args.out)
    if args.foot_placement:
        try:
            point = start_point(out, options, resume=args.resume, log=lambda line: print(line, flush=True))
        except (ValueError, FileNotFoundError) as e:
            raise SystemExit(str(e)) from e
        if point.snapshot is None:
            raise SystemExit("--foot-placement needs --resume and a checkpoint in OUT")
        snapshot = point.snapshot
        rows = foot_placement(
            snapshot.training_state, snapshot.env_steps, options.ppo_config(), args.foot_placement, 20_000 + args.seed
        )
        results = Path(args.results)
        report_json = json.loads(results.read_text()) if results.exists() else {}
        report_json["foot_placement"] = rows
        write_json(results, report_json, indent=2)
        print(json.dumps(rows, indent=1))
        return 0

    def report(row: dict) -> None:
        if not args.no_progress:
            fraction = min(1.0, row["wall_s"] / (args.minutes * 60.0))
            bar = "#" * int(30 * fraction) + "." * (30 - int(30 * fraction))
            print(
                f"[{bar}] {row['wall_s'] / 60:5.1f}/{args.minutes:g} min  steps {row['env_steps']:>9,d}  "
                f"reward {row['eval_reward']:.3f}  "
                f"len {row['eval_episode_length']:5.1f}/{row['eval_plan_length']:.0f}  "
                f"fell {row['eval_fell']:.2f}  foot {row['eval_foot_error'] * 100:4.1f} cm  "
                f"delta {row.get('mean_delta', float('nan')):.3f}",
                flush=True,
            )

    try:
        outcome = train(out, options, resume=args.resume, on_eval=report, log=lambda line: print(line, flush=True))
    except (ValueError, FileNotFoundError) as e:
        raise SystemExit(str(e)) from e
    result, curve, wall, spec, settings = outcome.result, outcome.curve, outcome.wall_s, outcome.spec, outcome.settings
    results = Path(args.results)
    previous = json.loads(results.read_text()) if results.exists() else {}
    report_json = {
        "what": "CaT-PPO (cacto_algo.cat.brax_ppo) on AlienGoTrackingBraxEnv (MJX), random trot plans"
        if args.backend == "mjx"
        else "CaT-PPO (cacto_algo.cat.host_ppo) on AlienGoTrackingVectorEnv (MuJoCo C), random trot plans",
        "command": " ".join([Path(sys.executable).name, "-m", "benchmarks.aliengo_tracking", *(argv or sys.argv[1:])]),
        "settings": settings,
        "cat_spec": {"names": list(spec.names), "kinds": list(spec.kinds), "max_p": [float(p) for p in spec.max_p]},
        "env_steps": int(result.env_steps),
        "wall_s": round(wall, 1),
        "epochs": outcome.epochs,
        "curve": curve,
        "environment": {**provenance(), "omp_num_threads": os.environ.get("OMP_NUM_THREADS")},
    }
    if "foot_placement" in previous:
        report_json["foot_placement"] = previous["foot_placement"]  # written by --foot-placement, kept
    results.parent.mkdir(parents=True, exist_ok=True)
    write_json(results, report_json, indent=2)
    plot(curve, Path(args.plots) / "learning_curve.png")
    first, last = curve[0], curve[-1]
    print(
        json.dumps(
            {
                "env_steps": result.env_steps,
                "wall_min": round(wall / 60, 1),
                "start": {k: first.get(k) for k in ("eval_reward", "eval_episode_length", "eval_foot_error")},
                "end": {
                    k: last.get(k) for k in ("eval_reward", "eval_episode_length", "eval_foot_error", "mean_delta")
                },
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
