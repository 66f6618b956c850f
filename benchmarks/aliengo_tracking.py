"""CaT-PPO on the AlienGO tracking task (issue 12 item 5, first half): the MJX env, a wall-time budget, checkpoints.

    python -m benchmarks.aliengo_tracking --minutes 30 --out runs/aliengo-tracking [--resume] [--backend mujoco]

Trains ``cacto_algo.cat.brax_ppo`` (Brax PPO's pieces with CaT's delta in the advantage and the reward) on
``AlienGoTrackingBraxEnv`` (MJX, random trot plans, a fresh plan every episode), with the CaT spec of the env's
eight constraints (``tracking.CONSTRAINTS``: six soft with max_p 0.25, two hard with max_p 1). Training stops when
the wall-time budget (``--minutes``, counted over all resumed runs, compiles included) is spent.

``--backend mujoco`` trains the same learner (``cacto_algo.cat.host_ppo``) on ``AlienGoTrackingVectorEnv`` instead:
``--num-envs`` MuJoCo (C) simulations stepped on the host, one batched evaluation of the task; the evaluations run
in MuJoCo too (``make_mujoco_evaluator``), and the results go to aliengo_tracking_mujoco_cpu.json and
plots/aliengo_tracking_mujoco/. On a CPU it does several times more env steps per second than MJX (measured
rates in the results' curve: env_steps against wall_s). Its resume restarts the env's episodes.
``--plan-pool FILE`` (mujoco) draws ``--pool-fraction`` of the training episodes' plans from a pool of the step
planner's walks (``benchmarks.aliengo_plan_pool``) instead of random plans; the evaluations stay on random plans.
``--init-from DIR`` starts a new run directory from DIR's checkpoint (policy, value, optimizer, normalizer):
fine-tuning, e.g. a random-plan tracker on the planner's plans.

After every epoch (``--epoch-steps`` training steps) the run writes, atomically (a temporary file, then
``os.replace``), ``OUT/checkpoint.pkl``: the learner, the batched env state (with CaT's running maxima), the PRNG
key, the env-step count, the elapsed wall time, the config and the learning curve so far; ``--resume`` goes on
from it bit-for-bit (the config must match). Every ``--eval-every`` epochs the deterministic policy runs one episode
on each of ``--eval-envs`` fresh random plans (no auto-reset, up to the longest plan) and the curve gets a row:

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
import dataclasses
import json
import os
import pickle
import platform
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from brax.training.agents.ppo import networks as ppo_networks

from cacto_algo.cat import host_ppo
from cacto_algo.cat.brax_ppo import CaTPPOConfig, CaTPPOSnapshot, make_networks, train
from cacto_algo.cat.core import CaTSpec
from cacto_envs.tasks.aliengo import plan_pool, tracking, tracking_env
from cacto_envs.tasks.aliengo.tracking_vector import AlienGoTrackingVectorEnv

RESULTS = Path(__file__).resolve().parent / "results"
CHECKPOINT = "checkpoint.pkl"


def _field(name: str) -> slice:
    start = 0
    for field, size in tracking.OBSERVATION_FIELDS:
        if field == name:
            return slice(start, start + size)
        start += size
    raise KeyError(name)


FOOT_ERRORS, STANCE = _field("foot_errors"), _field("stance")


def cat_spec() -> CaTSpec:
    """The tracking env's constraints, in its order and with its kinds (six soft, two hard)."""
    return CaTSpec.create(dict(tracking.CONSTRAINTS))


def ppo_config(args) -> CaTPPOConfig:
    """CaT-PPO's settings: epochs of ``epoch_steps`` training steps, as many as the budget allows."""
    per_step = args.batch_size * args.num_minibatches * args.unroll_length
    max_epochs = 100_000  # the wall-time budget stops training long before
    return CaTPPOConfig(
        num_timesteps=max_epochs * args.epoch_steps * per_step,
        num_evals=max_epochs + 1,
        episode_length=plan_steps(),
        num_envs=args.num_envs,
        batch_size=args.batch_size,
        num_minibatches=args.num_minibatches,
        unroll_length=args.unroll_length,
        num_updates_per_batch=args.updates_per_batch,
        learning_rate=args.learning_rate,
        entropy_cost=args.entropy_cost,
        discounting=0.99,
        gae_lambda=0.95,
        clipping_epsilon=0.2,
        max_grad_norm=1.0,
        policy_hidden_layer_sizes=(256, 128, 128),
        value_hidden_layer_sizes=(256, 128, 128),
        activation="elu",
    )


def plan_steps(config: tracking.TrackingConfig | None = None) -> int:
    """Control steps of the longest random plan (every phase at its longest) plus one."""
    config = tracking.TrackingConfig() if config is None else config
    plan = config.plan
    return int(np.ceil(plan.n_phases * plan.duration_range[1] / config.control_dt)) + 1


def make_policy_fn(cfg: CaTPPOConfig):
    """Brax's ``make_policy(params, deterministic)`` for the networks ``train`` builds under ``cfg``."""
    return ppo_networks.make_inference_fn(make_networks(cfg, tracking.OBSERVATION_DIM, tracking.ACTION_DIM))


def load_policy(checkpoint: str | Path):
    """The deterministic tracking policy of a run's checkpoint (``OUT/checkpoint.pkl`` of this script, or its run
    directory): a jitted ``observation [69] -> action [12]`` for CactoAlienGoTracking-v0 and the hierarchy."""
    checkpoint = Path(checkpoint)
    if checkpoint.is_dir():
        checkpoint = checkpoint / CHECKPOINT
    if not checkpoint.exists():
        raise FileNotFoundError(f"no CaT-PPO checkpoint at {checkpoint} (train one with python -m {__name__})")
    with open(checkpoint, "rb") as f:
        saved = pickle.load(f)
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in saved["settings"]["ppo"].items()}
    ts = saved["snapshot"].training_state
    policy = make_policy_fn(CaTPPOConfig(**fields))((ts.normalizer_params, ts.params.policy), deterministic=True)
    key = jax.random.PRNGKey(0)  # (a deterministic policy ignores it)
    act = jax.jit(lambda obs: policy(obs, key)[0])

    def tracking_policy(observation):
        return np.asarray(act(jnp.asarray(observation, jnp.float32)))

    tracking_policy.env_steps = int(saved["snapshot"].env_steps)
    return tracking_policy


def make_evaluator(env: tracking_env.AlienGoTrackingBraxEnv, cfg: CaTPPOConfig, n_envs: int):
    """A jitted ``evaluate(normalizer_params, policy_params, key) -> dict`` of the deterministic policy (module
    docstring), one episode per env on fresh random plans."""
    make_policy = make_policy_fn(cfg)
    reset, step = jax.vmap(env.reset), jax.vmap(env.step)
    steps = plan_steps(env.config)

    @jax.jit
    def evaluate(normalizer_params, policy_params, key):
        policy = make_policy((normalizer_params, policy_params), deterministic=True)
        state = reset(jax.random.split(key, n_envs))

        def body(carry, key):
            state, alive, ever_done = carry
            action, _ = policy(state.obs, key)
            state = step(state, action)
            stance = state.obs[:, STANCE]
            errors = jnp.linalg.norm(state.obs[:, FOOT_ERRORS].reshape(-1, 4, 2), axis=-1)
            foot_error = jnp.sum(errors * stance, axis=-1) / jnp.maximum(jnp.sum(stance, axis=-1), 1.0)
            fell = (
                state.metrics["trunk_or_thigh_contact"] + state.metrics["upside_down"] + state.metrics["diverged"]
            ) > 0
            row = {"alive": alive, "reward": state.reward * alive, "foot_error": foot_error * alive}
            done = state.done > 0
            new_alive = alive * (1.0 - done)
            fell_now = alive * done * fell
            return (state, new_alive, ever_done + fell_now), row

        alive = jnp.ones(n_envs)
        (state, _, fell), rows = jax.lax.scan(body, (state, alive, jnp.zeros(n_envs)), jax.random.split(key, steps))
        length = jnp.sum(rows["alive"], axis=0)  # [n_envs] control steps until the episode ended
        plan_length = jnp.ceil(jax.vmap(lambda p: p.total_duration())(state.pipeline_state.plan) / env.control_dt)
        return {
            "eval_reward": jnp.mean(jnp.sum(rows["reward"], axis=0) / length),
            "eval_episode_length": jnp.mean(length),
            "eval_plan_length": jnp.mean(plan_length),
            "eval_fell": jnp.mean(fell),
            "eval_foot_error": jnp.sum(rows["foot_error"]) / jnp.sum(rows["alive"]),
        }

    return evaluate


def make_mujoco_evaluator(cfg: CaTPPOConfig, n_envs: int, seed: int, config: tracking.TrackingConfig | None = None):
    """``make_evaluator``'s evaluation in MuJoCo (C) instead of MJX: the deterministic policy, one episode on each
    of ``n_envs`` random plans (the same plans at every call: the vector env is reset with ``seed``), the same
    metrics."""
    make_policy = make_policy_fn(cfg)
    env = AlienGoTrackingVectorEnv(n_envs, config)
    steps = plan_steps(env.config)
    act = jax.jit(
        lambda normalizer, policy, obs, key: make_policy((normalizer, policy), deterministic=True)(obs, key)[0]
    )

    def evaluate(normalizer_params, policy_params, key):
        obs, _ = env.reset(seed=seed)
        plan_length = np.ceil(np.sum(env.plans.durations, axis=-1) / env.control_dt)
        alive, fell = np.ones(n_envs, bool), np.zeros(n_envs, bool)
        length, reward, error_sum = np.zeros(n_envs), np.zeros(n_envs), 0.0
        for _ in range(steps):
            action = np.asarray(act(normalizer_params, policy_params, jnp.asarray(obs), key))
            obs, r, terminated, truncated, info = env.step(action)
            seen = np.where(info["_final_obs"][:, None], info["final_obs"], obs)  # this episode's observation
            stance = seen[:, STANCE]
            errors = np.linalg.norm(seen[:, FOOT_ERRORS].reshape(-1, 4, 2), axis=-1)
            foot_error = np.sum(errors * stance, axis=-1) / np.maximum(np.sum(stance, axis=-1), 1.0)
            length += alive
            reward += r * alive
            error_sum += float(np.sum(foot_error * alive))
            done = terminated | truncated
            hard = info["trunk_or_thigh_contact"] | info["upside_down"] | info["diverged"]
            fell |= alive & done & hard
            alive &= ~done
            if not alive.any():
                break
        return {
            "eval_reward": float(np.mean(reward / length)),
            "eval_episode_length": float(np.mean(length)),
            "eval_plan_length": float(np.mean(plan_length)),
            "eval_fell": float(np.mean(fell)),
            "eval_foot_error": error_sum / float(np.sum(length)),
        }

    return evaluate


def foot_placement(snapshot: CaTPPOSnapshot, cfg: CaTPPOConfig, episodes: int, seed: int) -> dict:
    """The trained (deterministic) policy in MuJoCo (``AlienGoTrackingEnv``) on ``episodes`` random plans: the
    foot-placement error of every touch-down (|foothold of the phase - foot xy| of a foot whose contact begins, from
    the observation's ``foot_errors``), its distribution, and how the episodes ended."""
    ts = snapshot.training_state
    policy = jax.jit(make_policy_fn(cfg)((ts.normalizer_params, ts.params.policy), deterministic=True))
    env = tracking_env.AlienGoTrackingEnv()
    key = jax.random.PRNGKey(0)
    touchdowns, lengths, plan_lengths, fell, stance_errors = [], [], [], 0, []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        contact = np.ones(4, bool)
        plan_lengths.append(float(np.ceil(float(np.sum(env.plan.durations)) / env.control_dt)))
        length = 0
        while length < plan_steps(env.config):
            length += 1
            action, _ = policy(jnp.asarray(obs), key)
            obs, _, terminated, truncated, info = env.step(np.asarray(action))
            now = np.asarray(tracking.readings_from_mujoco(env.ids, env.data).foot_contact, bool)
            errors = np.linalg.norm(obs[FOOT_ERRORS].reshape(4, 2), axis=-1)
            touchdowns.extend(errors[now & ~contact].tolist())
            stance = obs[STANCE] > 0.5
            if stance.any():
                stance_errors.append(float(errors[stance].mean()))
            contact = now
            if terminated or truncated:
                fell += int(info["trunk_or_thigh_contact"] or info["upside_down"] or info["diverged"])
                break
        lengths.append(length)
    errors = np.asarray(touchdowns)
    quantiles = (0.1, 0.25, 0.5, 0.75, 0.9)
    return {
        "what": "trained policy (deterministic) in MuJoCo on random plans: foot-placement error at touch-down (m)",
        "episodes": episodes,
        "seeds": [seed, seed + episodes - 1],
        "env_steps_trained": int(snapshot.env_steps),
        "touchdowns": int(errors.size),
        "touchdown_error_quantiles": {str(q): float(np.quantile(errors, q)) for q in quantiles} if errors.size else {},
        "touchdown_error_mean": float(errors.mean()) if errors.size else None,
        "touchdown_fraction_under_5cm": float(np.mean(errors < 0.05)) if errors.size else None,
        "touchdown_histogram_cm": np.histogram(errors * 100, bins=np.arange(0, 32, 2))[0].tolist()
        if errors.size
        else [],
        "histogram_bins_cm": np.arange(0, 32, 2).tolist(),
        "stance_foot_error_mean": float(np.mean(stance_errors)) if stance_errors else None,
        "episode_length_mean": float(np.mean(lengths)),
        "plan_length_mean": float(np.mean(plan_lengths)),
        "fell_fraction": fell / episodes,
    }


def _write_atomic(path: Path, payload: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(payload)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _environment() -> dict:
    def git(*cmd):
        try:
            return subprocess.run(["git", *cmd], capture_output=True, text=True, check=True).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return None

    import brax
    import mujoco

    return {
        "device": str(jax.devices()[0]),
        "backend": jax.default_backend(),
        "cpu": platform.processor() or platform.machine(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "versions": {
            "python": platform.python_version(),
            "jax": jax.__version__,
            "brax": brax.__version__,
            "mujoco": mujoco.__version__,
        },
        "git_commit": git("rev-parse", "HEAD"),
        "git_dirty": bool(git("status", "--porcelain", "--untracked-files=no")),
    }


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
    parser.add_argument("--out", required=True, help="run directory (checkpoint.pkl)")
    parser.add_argument("--resume", action="store_true", help="go on from OUT/checkpoint.pkl if it exists")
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
        help="no training: evaluate OUT/checkpoint.pkl's policy in MuJoCo on N random plans into --results",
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
        help="start a fresh run (OUT) from the policy, value, optimizer and normalizer of DIR/checkpoint.pkl "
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
    wall_start = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    spec, cfg = cat_spec(), ppo_config(args)
    settings = {
        "ppo": dataclasses.asdict(cfg),
        "seed": args.seed,
        "eval_envs": args.eval_envs,
        "epoch_steps": args.epoch_steps,
        "eval_every": args.eval_every,
    }
    if args.backend != "mjx":  # (absent for mjx: the checkpoints written before the option stay resumable)
        settings["backend"] = args.backend
    task_config = tracking.TrackingConfig()
    if args.sigma_feet is not None:  # (absent at the default, likewise)
        settings["sigma_feet"] = args.sigma_feet
        reward = dataclasses.replace(task_config.reward, sigma_feet=args.sigma_feet)
        task_config = dataclasses.replace(task_config, reward=reward)

    if args.plan_pool:  # (absent without a pool, likewise)
        settings["plan_pool"] = {"file": args.plan_pool, "fraction": args.pool_fraction}
    if args.init_from:
        settings["init_from"] = args.init_from

    resume, curve, elapsed_before, epochs_done = None, [], 0.0, 0
    checkpoint = out / CHECKPOINT
    if args.init_from and not checkpoint.exists():
        source = Path(args.init_from) / CHECKPOINT
        if not source.exists():
            raise SystemExit(f"--init-from: no {source}")
        with open(source, "rb") as f:
            resume = pickle.load(f)["snapshot"]
        print(f"initialized from {source}: {resume.env_steps} env steps", flush=True)
    if args.resume and checkpoint.exists():
        with open(checkpoint, "rb") as f:
            saved = pickle.load(f)
        if saved["settings"] != json.loads(json.dumps(settings)):
            raise SystemExit(f"{checkpoint}: saved with other settings; use another --out or the same options")
        resume, curve = saved["snapshot"], saved["curve"]
        elapsed_before, epochs_done = saved["elapsed_s"], saved["epochs"]
        print(f"resumed from {checkpoint}: {resume.env_steps} env steps, {elapsed_before / 60:.1f} min", flush=True)
    if args.foot_placement:
        if resume is None:
            raise SystemExit("--foot-placement needs --resume and OUT/checkpoint.pkl")
        rows = foot_placement(resume, cfg, args.foot_placement, seed=20_000 + args.seed)
        results = Path(args.results)
        report_json = json.loads(results.read_text()) if results.exists() else {}
        report_json["foot_placement"] = rows
        _write_atomic(results, (json.dumps(report_json, indent=2) + "\n").encode())
        print(json.dumps(rows, indent=1))
        return 0
    budget_s = args.minutes * 60.0
    eval_key = jax.random.PRNGKey(10_000 + args.seed)  # the same plans at every evaluation
    if args.backend == "mjx":
        env = tracking_env.AlienGoTrackingBraxEnv(task_config)
        evaluate = make_evaluator(env, cfg, args.eval_envs)
    else:
        pool = None if not args.plan_pool else plan_pool.load(args.plan_pool)
        env = AlienGoTrackingVectorEnv(
            args.num_envs, task_config, plan_pool=pool, pool_fraction=args.pool_fraction if pool else 0.0
        )
        evaluate = make_mujoco_evaluator(cfg, args.eval_envs, seed=10_000 + args.seed, config=task_config)
    state = {"epochs": epochs_done, "last_metrics": {}}

    def elapsed() -> float:
        return elapsed_before + time.perf_counter() - wall_start

    def evaluate_row(snapshot: CaTPPOSnapshot, metrics: dict) -> dict:
        ts = snapshot.training_state
        t = time.perf_counter()
        row = {
            k: float(v) for k, v in jax.device_get(evaluate(ts.normalizer_params, ts.params.policy, eval_key)).items()
        }
        row.update(
            env_steps=int(snapshot.env_steps),
            epoch=state["epochs"],
            wall_s=round(elapsed(), 1),
            eval_s=round(time.perf_counter() - t, 2),
        )
        for name in ("mean_delta", "shaped_reward", "policy_loss", "v_loss", "entropy_loss", "epoch_seconds"):
            if f"training/{name}" in metrics:
                row[name] = metrics[f"training/{name}"]
        return row

    def report(row: dict) -> None:
        if not args.no_progress:
            fraction = min(1.0, row["wall_s"] / budget_s)
            bar = "#" * int(30 * fraction) + "." * (30 - int(30 * fraction))
            print(
                f"[{bar}] {row['wall_s'] / 60:5.1f}/{args.minutes:g} min  steps {row['env_steps']:>9,d}  "
                f"reward {row['eval_reward']:.3f}  "
                f"len {row['eval_episode_length']:5.1f}/{row['eval_plan_length']:.0f}  "
                f"fell {row['eval_fell']:.2f}  foot {row['eval_foot_error'] * 100:4.1f} cm  "
                f"delta {row.get('mean_delta', float('nan')):.3f}",
                flush=True,
            )

    def snapshot_fn(snapshot: CaTPPOSnapshot, metrics: dict) -> bool:
        state["epochs"] += 1
        stop = elapsed() >= budget_s
        if state["epochs"] % args.eval_every == 0 or stop or not curve:
            curve.append(evaluate_row(snapshot, metrics))
            report(curve[-1])
        host = type(snapshot)(*jax.device_get(tuple(snapshot[:3])), int(snapshot.env_steps))
        payload = {
            "snapshot": host,
            "curve": curve,
            "elapsed_s": elapsed(),
            "epochs": state["epochs"],
            "settings": json.loads(json.dumps(settings)),
        }
        _write_atomic(checkpoint, pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL))
        return stop

    if resume is None:
        print(
            f"CaT-PPO on {type(env).__name__}: {args.num_envs} envs, {cfg.env_steps_per_training_step} env "
            f"steps per training step, budget {args.minutes:g} min (first epoch includes the compile)",
            flush=True,
        )
    if args.backend == "mjx":
        result = train(env, spec, cfg, seed=args.seed, resume=resume, snapshot_fn=snapshot_fn)
    else:
        result = host_ppo.train(
            env, spec, cfg, seed=args.seed, resume=resume, snapshot_fn=snapshot_fn, steps_per_epoch=args.epoch_steps
        )
    wall = elapsed()
    # the untrained policy's row, for the curve's start (the same evaluation on the initial parameters)
    initial = result.initial_params if resume is None else None
    start_row = None
    if initial is not None:
        start_row = {k: float(v) for k, v in jax.device_get(evaluate(initial[0], initial[1], eval_key)).items()}
        start_row.update(env_steps=0, epoch=0)
        if not curve or curve[0]["env_steps"] != 0:
            curve.insert(0, start_row)
        with open(checkpoint, "rb") as f:  # the checkpoint keeps it, for a later --resume
            saved = pickle.load(f)
        saved["curve"] = curve
        _write_atomic(checkpoint, pickle.dumps(saved, protocol=pickle.HIGHEST_PROTOCOL))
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
        "epochs": state["epochs"],
        "curve": curve,
        "environment": _environment(),
    }
    if "foot_placement" in previous:
        report_json["foot_placement"] = previous["foot_placement"]  # written by --foot-placement, kept
    results.parent.mkdir(parents=True, exist_ok=True)
    _write_atomic(results, (json.dumps(report_json, indent=2) + "\n").encode())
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
