"""The ``cacto`` command line: ``cacto train``, ``cacto eval``, ``cacto snapshot``, ``cacto list``, ``cacto demo``.

    cacto train TASK [--algo cacto-bic] [--seed 0] [--minutes M] [--updates N] [--out DIR] [--resume]
                                    # train a CACTO-family policy; prints the evaluation table (the policy's
                                    # warm-start score next to the naive / constant-push / side-push rows and,
                                    # where the reference optimum has them, the best held constant and the
                                    # per-point best constant, an oracle),
                                    # writes metrics.jsonl, eval.json, checkpoints/ and plots/ into DIR
                                    # (default runs/<task>-<algo>-s<seed>)
    cacto train TASK --init-from SNAPSHOT --out DIR   # continue a snapshot in a new run dir
    cacto eval RUN_DIR [--plots]    # re-evaluate a run's policy: the same table, eval.json (and the plots)
    cacto snapshot RUN_DIR OUT      # the run without its replay buffer (compact: to commit or carry)
    cacto list                      # the registered tasks and their sizes
    cacto demo [--out out/demo]     # roll out every task, print costs, save a picture; then iLQR from the
                                    # naive warm start on CactoPointMass-v0's Hard Region grid (the TO baseline)

A bad argument (an unknown task, a non-positive budget, a directory that is not a run, training into a run
without ``--resume``, a bad config value) ends with one line ``cacto: error: ...`` on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import sys
from pathlib import Path

from cacto_algo import run
from cacto_algo.config import DEFAULT_ALGO


class CliError(Exception):
    """A user error: printed as one line ``cacto: error: <message>``, exit code 2."""


@contextlib.contextmanager
def _user_errors():
    """Turn the errors a bad argument causes into a CliError (one line, exit 2, no traceback).

    Only the setup steps run under it (looking up the task, building the config, finding or loading the run):
    an error inside training itself keeps its traceback.
    """
    import gymnasium

    from cacto_algo.checkpoint import CheckpointError

    try:
        yield
    except (gymnasium.error.Error, ValueError, FileExistsError, FileNotFoundError, CheckpointError) as e:
        raise CliError(" ".join(str(e).split())) from e


def _cmd_demo(args: argparse.Namespace) -> int:
    from cacto_algo.demo import cmd_demo

    return cmd_demo(args)


def _cmd_list(args: argparse.Namespace) -> int:
    import cacto_envs

    print(f"{'id':<28} {'n':>3} {'m':>3} {'T':>5} {'dt':>6}")
    for task_id in cacto_envs.list_tasks():
        t = cacto_envs.make_task(task_id)
        print(f"{task_id:<28} {t.state_dim:>3} {t.control_dim:>3} {t.horizon:>5} {t.dt:>6.3f}")
    return 0


# ---- cacto train / cacto eval ---------------------------------------------------------------------------------

#: CLI flag (argparse dest) -> CactoConfig field, for the config overrides of ``cacto train``.
CONFIG_FLAGS = {
    "updates": "total_updates",
    "minutes": "max_minutes",
    "to_problems": "to_problems",
    "batch_size": "batch_size",
    "buffer_size": "buffer_size",
    "td_n": "td_n",
    "chunk": "chunk",
    "eval_every": "eval_every",
    "updates_schedule": "updates_schedule",
}
#: The reference rows of the table, in order (those present in the evaluation are printed): ``evaluate.REFERENCE_ROWS``.
TABLE_ROWS = ("naive", "constant push", "side push", "best constant", "best constant per point")
#: The rows that are oracles, not providers (``evaluate.ORACLE_ROWS``): labelled so in the table.
ORACLE_ROWS = ("best constant per point",)


def _positive_budgets(args: argparse.Namespace) -> None:
    for flag in ("updates", "minutes", "to_problems", "batch_size", "buffer_size", "td_n", "chunk", "eval_every"):
        value = getattr(args, flag, None)
        if value is not None and not value > 0:
            raise CliError(f"--{flag.replace('_', '-')} must be positive, got {value}")
    if args.seed is not None:
        try:
            run.check_seed(args.seed)
        except ValueError as e:
            raise CliError(f"--seed: {e}") from None
    if args.updates_schedule is not None and min(args.updates_schedule) < 1:
        raise CliError(f"--updates-schedule must hold positive integers, got {args.updates_schedule}")


def _int_list(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def _train_config(args: argparse.Namespace, task, out: Path, resuming: bool):
    """The run's CactoConfig and seed: from the flags, or on ``--resume`` of an existing run from its
    config.json with only the flags of the fields a resume may change (``run.RESUMABLE_FIELDS``) applied."""
    from cacto_algo.config import CactoConfig

    overrides = {field: getattr(args, flag) for flag, field in CONFIG_FLAGS.items() if getattr(args, flag) is not None}
    if not resuming:
        return CactoConfig.for_task(task.id, args.algo or DEFAULT_ALGO, **overrides), args.seed or 0
    saved = json.loads((out / "config.json").read_text())
    base = CactoConfig.from_dict(saved["config"])
    if saved["task"] != task.id:
        raise CliError(f"{out} holds a run of {saved['task']}, not {task.id}")
    if args.seed is not None and args.seed != saved["seed"]:
        raise CliError(f"{out} holds a run of seed {saved['seed']}, not seed {args.seed}")
    if args.algo is not None and args.algo != base.algo:
        raise CliError(f"{out} holds a {base.algo} run, not {args.algo}")
    for field, value in overrides.items():
        if field not in run.RESUMABLE_FIELDS and value != getattr(base, field):
            flag = next(f for f, name in CONFIG_FLAGS.items() if name == field).replace("_", "-")
            raise CliError(f"--{flag} cannot change when resuming (the run has {getattr(base, field)}, got {value})")
    budget = {k: v for k, v in overrides.items() if k in run.RESUMABLE_FIELDS}
    if "total_updates" in budget and "max_minutes" not in budget:
        budget["max_minutes"] = None  # a new update budget lifts the old time limit
    return base.replace(**budget), saved["seed"]


def _evaluation_kind(task) -> str:
    """What ``train.evaluation_set`` evaluates on, in words (the same rule)."""
    from cacto_algo import evaluate

    planar = evaluate.has_hard_region_grid(task)
    return "Hard Region grid" if planar else "sampled start states"


def _fmt(value, spec: str, width: int) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return f"{'n/a':>{width}}"
    return f"{value:>{width}{spec}}"


def _duration(seconds: float) -> str:
    minutes, sec = divmod(float(seconds), 60.0)
    return f"{int(minutes)} min {sec:.1f} s" if minutes else f"{sec:.1f} s"


def print_table(result, rows: dict, kind: str, file=None) -> None:
    """The evaluation table: the policy's TO-from-warm-start scores next to the reference rows (``TABLE_ROWS``,
    those in ``rows``; an oracle row labelled "(oracle)" with a note), the budget."""
    file = sys.stdout if file is None else file
    pol = rows.get("policy", {})
    n = pol.get("n")
    print(f"\n{result.task_id} | {result.config.algo} | seed {result.seed} | {kind}, {n} start states", file=file)
    header = f"  {'warm start for TO':<32}{'mean cost':>12}{'best-basin R':>15}{'gap closed G':>15}{'TO success':>12}"
    print(header, file=file)
    names = [("policy", f"policy ({result.config.algo})")]
    if "newest policy" in rows:  # the train command scored the best and the newest actor
        names = [("policy", f"best policy ({result.config.algo})"), ("newest policy", "newest policy")]
    names += [(r, f"{r} (oracle)" if r in ORACLE_ROWS else r) for r in TABLE_ROWS if r in rows]
    for key, label in names:
        row = rows[key]
        print(
            f"  {label:<32}{_fmt(row.get('mean_cost'), '.3f', 12)}{_fmt(row.get('best_basin_rate'), '.3f', 15)}"
            f"{_fmt(row.get('gap_closed'), '.3f', 15)}{_fmt(row.get('success_rate'), '.0%', 12)}",
            file=file,
        )
    if any(r in rows for r in ORACLE_ROWS):
        print(
            "  (oracle: per point the best of the 32 held constant actions, picked knowing the TO results: an upper "
            "bound of constant warm starts, not a provider)",
            file=file,
        )
    if pol.get("policy_alone_cost") is not None:
        print(f"  (the policy's own rollout, without TO: mean cost {pol['policy_alone_cost']:.3f})", file=file)
    if pol.get("which"):
        print(f"  (policy: {pol['which']})", file=file)
    r = pol.get("best_basin_rate")
    if r is None or not math.isfinite(r):
        why = "defined on the Hard Region grid of navigation tasks"
        if kind == "Hard Region grid":
            why = "no reference optimum of this task in cacto_algo/data/reference_optimum.json"
        print(f"  R and G: n/a ({why})", file=file)
    prog = result.progress
    print(
        f"wall time {_duration(prog.wall_seconds)} | {prog.updates} updates in {prog.iteration} iterations | "
        f"{prog.to_problems} TO problems solved ({prog.to_failed} failed)",
        file=file,
    )


def _which(result, policy: str) -> str:
    """Which actor a table scores, in words."""
    best, n = result.best, result.progress.iteration
    if best is None:
        return f"the newest actor (after iteration {n}; the run kept no best policy)"
    if policy == "last" or best.iteration == n:
        also = ", also the best on the validation set" if best.iteration == n else ""
        return f"the newest actor (after iteration {n}{also})"
    return (
        f"the best actor on the validation set (after iteration {best.iteration} of {n}, validation cost "
        f"{best.validation_cost:.3f}); --policy last scores the newest"
    )


def _write_eval_json(result, rows: dict, kind: str, path: Path) -> None:
    doc = {
        "task": result.task_id,
        "algo": result.config.algo,
        "seed": result.seed,
        "evaluation_set": kind,
        "progress": dataclasses.asdict(result.progress),
        "rows": rows,
        "oracle_rows": [r for r in ORACLE_ROWS if r in rows],  # rows that are upper bounds, not providers
    }
    run.write_json(path, doc)


def _report_files(run_dir: Path, plot_paths: list) -> None:
    if plot_paths:
        print(f"plots:   {', '.join(str(p) for p in plot_paths)}")
    bic = sorted((run_dir / "plots" / "bic").glob("iteration_*.png"))
    if bic:  # CACTO-BIC: the std-critic's variance map and the biased start states of each later TO phase
        print(f"         {run_dir / 'plots' / 'bic'}/ ({len(bic)} variance maps with the selected start states)")
    print(f"metrics: {run_dir / 'metrics.jsonl'}")
    print(f"eval:    {run_dir / 'eval.json'}")


def _cmd_train(args: argparse.Namespace) -> int:
    import cacto_envs
    from cacto_algo import checkpoint, plots, training

    _positive_budgets(args)
    with _user_errors():
        task = cacto_envs.make_task(args.task)
        out = Path(args.out or f"runs/{task.id}-{args.algo or DEFAULT_ALGO}-s{args.seed or 0}")
        if out.exists() and not out.is_dir():
            raise CliError(f"--out {out} is a file, not a directory")
        has_run = bool(checkpoint.list_checkpoints(out / "checkpoints"))
        if args.init_from is not None:
            from cacto_algo import snapshot

            if has_run or args.resume:
                raise CliError(
                    "--init-from starts a new run dir from a snapshot: it takes no --resume or existing --out"
                )
            snapshot.restore(args.init_from, out)
            has_run = args.resume = True
        if has_run and not args.resume:
            raise CliError(f"{out} already holds a run: pass --resume to continue it, or choose another --out")
        config, seed = _train_config(args, task, out, resuming=has_run)
    limit = f"{config.total_updates} updates" + (f" or {config.max_minutes:g} min" if config.max_minutes else "")
    verb = f"continuing {args.init_from} as" if args.init_from else "resuming" if has_run else "training"
    print(
        f"cacto: {verb} {config.algo} on {task.id}, seed {seed}, into {out} ({limit}; the first iteration also "
        f"compiles)",
        flush=True,
    )
    try:
        result = training.train(task, config, seed=seed, run_dir=out, resume=has_run, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"\ncacto: interrupted; the last checkpoint is in {out}: continue with --resume", file=sys.stderr)
        return 130
    params = task.default_params()
    rows, policy_solution, evalset = result.final_eval, None, None
    if not rows:  # no evaluation in the metrics (a run resumed at its budget from old files): evaluate now
        evalset = training.evaluation_set(task, params)
        rows, policy_solution = training.evaluate_policy(task, params, config, result.state.nets, evalset)
    kind = _evaluation_kind(task)
    if result.best is not None and result.best.iteration != result.progress.iteration:  # a user gets the best
        rows = {**rows, "policy": dict(rows["policy"])}
        rows["policy"]["which"] = _which(result, "last")
        evalset = training.evaluation_set(task, params) if evalset is None else evalset
        best_rows, policy_solution = training.evaluate_actor(task, params, config, result.policy("best"), evalset)
        rows = {
            "policy": {**best_rows["policy"], "which": _which(result, "best")},
            "newest policy": rows["policy"],
            **{k: v for k, v in rows.items() if k != "policy"},
        }
    elif result.best is not None:
        rows = {**rows, "policy": {**rows["policy"], "which": _which(result, "best")}}
    _write_eval_json(result, rows, kind, out / "eval.json")
    plot_paths = [] if args.no_plots else plots.write_run_plots(result, policy_solution=policy_solution)
    print_table(result, rows, kind)
    _report_files(out, plot_paths)
    return 0


def _cmd_snapshot(args: argparse.Namespace) -> int:
    from cacto_algo import snapshot

    with _user_errors():
        out = snapshot.write(args.run_dir, args.out)
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    meta = json.loads((out / snapshot.MANIFEST).read_text())
    print(
        f"cacto: snapshot of {args.run_dir} at iteration {meta['progress']['iteration']} "
        f"({meta['progress']['updates']} updates) in {out}: {size / 1e6:.2f} MB; dropped {meta['dropped']}"
    )
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    import cacto_envs
    from cacto_algo import plots, training

    with _user_errors():
        result = training.load_run(args.run_dir)
    task = cacto_envs.make_task(result.task_id)
    params = task.default_params()
    evalset = training.evaluation_set(task, params)
    rows, solved = training.evaluate_actor(task, params, result.config, result.policy(args.policy), evalset)
    rows["policy"]["which"] = _which(result, args.policy)
    run_dir = Path(args.run_dir)
    kind = _evaluation_kind(task)
    _write_eval_json(result, rows, kind, run_dir / "eval.json")
    plot_paths = plots.write_run_plots(result, policy_solution=solved) if args.plots else []
    print_table(result, rows, kind)
    _report_files(run_dir, plot_paths)
    return 0


# ---- the parser ------------------------------------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error message (and exit code 2, as argparse's own)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from cacto_algo.config import ALGORITHMS

    parser = _Parser(prog="cacto", description="Trajectory-optimization-guided RL (CACTO, CACTO-SL, CACTO-BIC).")
    sub = parser.add_subparsers(dest="command", required=True)

    train = sub.add_parser(
        "train",
        help="train a CACTO-family policy on a task",
        description="Train a policy with the CACTO loop (TO phase, TD(n) targets, update phase), evaluate its "
        "warm starts on the task's evaluation set and print them next to the reference rows. The run directory "
        "gets config.json, provenance.json, metrics.jsonl, eval.json, checkpoints/ and plots/.",
    )
    train.add_argument("task", help="a registered task id (see `cacto list`)")
    train.add_argument("--algo", choices=ALGORITHMS, default=None, help=f"the configuration (default {DEFAULT_ALGO})")
    train.add_argument("--seed", type=int, default=None, help="the run's seed (default 0)")
    train.add_argument("--updates", type=int, help="the run's update budget (default: the task's, e.g. 30000)")
    train.add_argument(
        "--minutes", type=float, help="the run's wall-time budget, compilation and earlier sessions included"
    )
    train.add_argument("--out", help="the run directory (default runs/<task>-<algo>-s<seed>)")
    train.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its last checkpoint (a fresh run if there is none); only "
        "--updates, --minutes and --eval-every may change; --updates alone lifts the old --minutes",
    )
    train.add_argument(
        "--init-from",
        metavar="SNAPSHOT",
        help="continue a snapshot (`cacto snapshot`): copy it into --out (which must hold no run) and resume it "
        "there; only --updates, --minutes and --eval-every may change",
    )
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.add_argument("--no-plots", action="store_true", help="do not write plots/")
    tuning = train.add_argument_group("config overrides (default: the task's row of cacto_algo.algo_defaults)")
    tuning.add_argument("--to-problems", type=int, help="TO problems solved per iteration")
    tuning.add_argument("--batch-size", type=int, help="samples per gradient step")
    tuning.add_argument("--buffer-size", type=int, help="replay-buffer capacity (samples)")
    tuning.add_argument("--td-n", type=int, help="n of the TD(n) targets")
    tuning.add_argument("--updates-schedule", type=_int_list, help="updates per iteration, e.g. 1000,4000,7000")
    tuning.add_argument("--chunk", type=int, help="gradient steps per compiled call")
    tuning.add_argument("--eval-every", type=int, help="evaluate every this many iterations (and at the end)")
    train.set_defaults(func=_cmd_train)

    ev = sub.add_parser(
        "eval",
        help="re-evaluate a run's policy",
        description="Load a run (its newest good checkpoint), evaluate the policy's warm starts on the task's "
        "evaluation set, print the table and write RUN_DIR/eval.json (and RUN_DIR/plots/ with --plots). By default "
        "it scores the run's best policy on its validation set (cacto_algo.selection), and says which it is.",
    )
    ev.add_argument("run_dir", help="a directory written by `cacto train`")
    ev.add_argument("--plots", action="store_true", help="also write the plots into RUN_DIR/plots/")
    ev.add_argument(
        "--policy",
        choices=("best", "last"),
        default="best",
        help="which actor to score: the best on the run's validation set (default; the newest if the run kept none) "
        "or the newest",
    )
    ev.set_defaults(func=_cmd_eval)

    snap = sub.add_parser(
        "snapshot",
        help="write a run's compact snapshot (no replay buffer) to commit or carry",
        description="Write RUN_DIR's newest good checkpoint with its replay buffer emptied (networks, optimizer "
        "states, RNG key, counters, config, metrics) into OUT, compressed; `cacto train TASK --init-from OUT "
        "--out NEW` continues it (cacto_algo.snapshot).",
    )
    snap.add_argument("run_dir", help="a directory written by `cacto train`")
    snap.add_argument("out", help="the snapshot directory (absent or empty)")
    snap.set_defaults(func=_cmd_snapshot)

    sub.add_parser("list", help="list the registered tasks").set_defaults(func=_cmd_list)
    demo = sub.add_parser("demo", help="roll out every task and save a picture")
    demo.add_argument("--out", default="out/demo")
    demo.add_argument("--tasks", nargs="*", help="task ids (default: every built-in Cacto* task)")
    demo.add_argument("--starts", type=int, default=16)
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument(
        "--to-task",
        default="CactoPointMass-v0",
        help="also solve TO (iLQR, naive warm start) on this task's Hard Region grid ('' to skip)",
    )
    demo.set_defaults(func=_cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (2 for a bad argument, with one line on stderr)."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:  # argparse's --help (0) and its errors (2), as a return value for in-process callers
        return e.code if isinstance(e.code, int) else 0
    try:
        return args.func(args)
    except CliError as e:
        print(f"cacto: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
