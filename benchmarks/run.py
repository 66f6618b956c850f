"""The benchmark runner: one cell (task, algorithm, seed, budget) -> one JSON result; suites of cells, resumable.

    python -m benchmarks.run --suite pointmass-paper --seeds 5 [--workers 1] [--ray-address auto]
    python -m benchmarks.run --suite pointmass-paper --list          # the cells and which are done
    python -m benchmarks.run --suite pointmass-paper --seeds 1 --algorithms cacto-bic sb3-ppo naive

A cell trains one method under the suite's budget (``benchmarks.suites``) and evaluates it along training with the
papers' protocol, on the task's evaluation set (``cacto_algo.training.evaluation_set``: the Hard Region grid of a
navigation task, scored against the committed reference optimum; else a fixed sample of start states):
  (a) the warm-start provider: TO (iLQR, the naive p99 budget, the same for every method) warm-started by the
      policy's closed-loop rollout -> the mean TO cost, the best-basin rate R and the gap closed G;
  (b) the standalone policy: the mean episode cost of the rollout alone (``policy_alone_cost``).
Every curve row holds the training wall time (evaluations excluded) and the samples spent (env steps for RL, TO
problems for CACTO) at that checkpoint. CACTO's ``max_minutes`` budget counts its own per-iteration evaluations,
so a CACTO cell trains a little less than its nominal budget (the rows report training time without them).

Cells are stored in ``benchmarks/results/runs/<suite>/<cell>.json`` (atomically: a temporary file, then a
rename) with provenance (git commit and dirty flag, package versions, device, load) and the resolved config or
hyperparameters. A stored cell is never run again (delete its JSON to rerun it). A killed cell left nothing in the
results, and the same command continues it from its scratch directory under ``out/run/<suite>/<cell>/``:
  - a CACTO cell resumes from its run's checkpoints (the same run bit for bit);
  - a baseline whose backend is resumable (``Baseline.resumable``: SB3 PPO, SAC, SAC + HER; TorchRL PPO, SAC)
    resumes from the training state it saved at its last checkpoint (``baselines.api``), with the curve rows
    evaluated so far (``curve.json`` in the scratch directory, written atomically at each checkpoint, before the
    baseline saves its state; the rows past the state's env steps are dropped and evaluated again), so the stored
    curve is the whole run's;
  - a Brax cell (not resumable: Brax's ``train`` owns its loop) restarts from scratch, its scratch directory wiped
    first, and says so.
A finished cell's scratch directory is removed; its final policy is kept beside its JSON, ``<cell>.policy/``,
when it is at most ``KEEP_POLICY_BYTES`` (a baseline's ``Policy.save_compact``, in its backend's format; a CACTO
cell's actor, :func:`save_cacto_actor`; the JSON's ``policy`` entry names it, or says why not; a Ray cell's comes
back with its result), and ``--reevaluate`` evaluates the stored cells again from it:

    python -m benchmarks.run --suite pointmass-paper --reevaluate    # stored vs re-evaluated final scores

Cells run in fresh subprocesses; a cell whose budget names ``cores`` is pinned to that many cores of its own (CPU
affinity), as many cells at once as the cores allow, so a wall-time budget buys the same compute in every cell
(``--workers`` may lower that; cells without a core budget run one per 2 cores, unpinned), or as Ray tasks on a cluster
when ``--ray-address`` is given (each reserving its core budget; ``pip install "cacto[ray]"``; the checkout is shipped
as the working directory, results come back to this machine). Each cell prints a progress line at each checkpoint.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import json
import os
import queue
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from benchmarks import cells, suites
from benchmarks.suites import CACTO_ALGOS, REFERENCE_ALGOS, TORCHRL_CACTO, CellBudget

RESULTS = Path(__file__).resolve().parent / "results" / "runs"
WORK = Path("out/run")
#: a resumable baseline cell's curve rows so far, in its scratch directory
CURVE_FILE = "curve.json"
#: a finished cell's final policy is kept beside its JSON when it is at most this big (else the JSON says so)
KEEP_POLICY_BYTES = 1_000_000
#: writes a finished cell's final policy into a directory (:func:`_keep_policy`)
SavePolicy = Callable[[Path], object]


@dataclasses.dataclass(frozen=True)
class Cell:
    """One unit of a benchmark."""

    suite: str
    task: str
    algorithm: str
    seed: int
    budget: CellBudget
    overrides: dict = dataclasses.field(default_factory=dict)

    @property
    def kind(self) -> str:
        if self.algorithm in CACTO_ALGOS:
            return "cacto"
        if self.algorithm in REFERENCE_ALGOS:
            return "reference"
        return "baseline"

    @property
    def name(self) -> str:
        algo = self.algorithm.replace(" ", "-")
        if self.kind == "reference":
            return f"{self.task}__{algo}"
        return f"{self.task}__{algo}__s{self.seed}__{self.budget.tag()}"

    def to_json(self) -> str:
        return json.dumps({**dataclasses.asdict(self), "budget": dataclasses.asdict(self.budget)})

    @classmethod
    def from_json(cls, text: str) -> Cell:
        d = json.loads(text)
        d["budget"] = CellBudget(**d["budget"])
        return cls(**d)


def cells_of(suite: suites.Suite, seeds: int | None = None) -> list[Cell]:
    """The suite's cells, seeds outermost (so a partial run covers every algorithm); one cell per reference row that
    the task has (``cacto_algo.evaluate.task_rows``)."""
    import cacto_envs
    from cacto_algo import evaluate

    seeds = suite.seeds if seeds is None else seeds
    out = []
    for seed in range(seeds):
        for task_id in suite.tasks:
            rows = evaluate.task_rows(cacto_envs.make_task(task_id))  # e.g. the manipulator has no pushes
            for algo in suite.algorithms:
                if algo in REFERENCE_ALGOS and (seed > 0 or algo not in rows):
                    continue
                over = suite.overrides.get(algo, {})
                out.append(Cell(suite.name, task_id, algo, seed, suite.budget(algo), over))
    return out


# ---- evaluation ---------------------------------------------------------------------------------------------------


def _row(scores, result, wall_seconds: float, samples: int, **extra) -> dict:
    return {
        "wall_seconds": wall_seconds,
        "samples": samples,
        **dataclasses.asdict(scores),
        "policy_alone_cost": float(np.mean(result.warm_start_cost)),
        **extra,
    }


def evaluate_policy(task, params, evalset, policy):
    """(scores, WarmStartResult) of a baseline's policy: TO from its rollouts on the evaluation set."""
    from cacto_algo import evaluate

    ilqr = evaluate.default_config(task, compact=False)  # as cacto_algo.training evaluates
    jax_policy = getattr(policy, "jax_policy", None)  # a JAX policy is rolled out in one jitted scan
    host = jax_policy is None
    rollout_policy = policy if host else jax_policy()
    result = evaluate.warmstart_costs(task, rollout_policy, evalset.x0s, params, config=ilqr, host=host)
    return evaluate.score(result, evalset.reference), result


# ---- the three kinds of cell ----------------------------------------------------------------------------------------


def _progress(cell: Cell, row: dict) -> None:
    r, g = row.get("best_basin_rate"), row.get("gap_closed")
    rg = "" if r is None or not np.isfinite(r) else f", R {r:.2f}, G {g:.2f}"
    print(
        f"[{cell.name}] {row['wall_seconds']:.0f}/{cell.budget.minutes * 60:.0f} s, {row['samples']} samples: "
        f"TO cost {row['mean_cost']:.2f}, alone {row['policy_alone_cost']:.2f}{rg}",
        flush=True,
    )


def _run_reference(cell: Cell, task, params, evalset) -> tuple[list, dict, None]:
    from cacto_algo import evaluate

    ilqr = evaluate.default_config(task, compact=False)
    us = None
    if cell.algorithm != "naive":
        grid = evaluate.hard_region_grid(task, params)
        us = evaluate.reference_warm_starts(task, grid, params)[cell.algorithm]
    result = evaluate.solve_from_warm_starts(task, evalset.x0s, us, params, ilqr)
    return [_row(evaluate.score(result, evalset.reference), result, 0.0, 0)], {}, None  # no policy to keep


def _cacto_row(m: dict, pol: dict, eval_seconds: float) -> dict:
    """The curve row of a CACTO metrics row ``m`` whose evaluation is ``pol`` (``eval_seconds``: the evaluations'
    time so far, taken out of the training time)."""
    row = {
        "wall_seconds": m["wall_seconds"] - eval_seconds,
        "samples": m["to_problems"],
        **{k: pol[k] for k in ("mean_cost", "best_basin_rate", "gap_closed", "success_rate", "n")},
        "policy_alone_cost": pol["policy_alone_cost"],
        "updates": m["updates"],
    }
    return {k: (np.nan if v is None else v) for k, v in row.items()}


def _run_cacto(cell: Cell, task, params, evalset, work: Path) -> tuple[list, dict, SavePolicy]:
    from cacto_algo.config import CactoConfig
    from cacto_algo.training import train

    overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in cell.overrides.items()}
    algo = "cacto-bic" if cell.algorithm == TORCHRL_CACTO else cell.algorithm
    config = CactoConfig.for_task(cell.task, algo, max_minutes=cell.budget.minutes, **overrides)
    if cell.algorithm == TORCHRL_CACTO:
        from cacto_algo.torchrl import trainer

        train = trainer.train  # noqa: F811 -- the same loop, composed from the TorchRL components
    result = train(cell.task, config, seed=cell.seed, run_dir=work, resume=True, progress=False)
    rows, eval_seconds = [], 0.0
    for m in result.metrics:
        if "eval" not in m:
            continue
        pol = m["eval"]["policy"]
        eval_seconds += pol.get("seconds") or 0.0
        rows.append(_cacto_row(m, pol, eval_seconds))
        _progress(cell, rows[-1])
    if cell.algorithm == TORCHRL_CACTO:  # the TorchRL actor's weights as the JAX path's layers (the same policy)
        actor = result.components.actor
        layers, normalizer = actor.jax_layers(), actor.jax_normalizer()
    else:
        layers, normalizer = result.state.nets.actor, result.state.nets.normalizer
    last = result.metrics[-1]

    def save(out: Path) -> None:
        save_cacto_actor(out, cell.task, cell.seed, config, layers, normalizer, last["iteration"], last["updates"])

    return rows, config.to_dict(), save


def _run_baseline(cell: Cell, task, params, evalset, work: Path) -> tuple[list, dict, SavePolicy]:
    from baselines import registry
    from baselines.api import Budget, saved_progress

    baseline = registry.get(cell.algorithm)
    rows = []
    saved = saved_progress(work) if baseline.resumable else None
    if saved is not None:  # the rows of the checkpoints the saved state has passed (a later one is evaluated again)
        rows = [r for r in json.loads((work / CURVE_FILE).read_text()) if r["samples"] <= saved.env_steps]
        print(
            f"[{cell.name}] resuming from its state at {saved.env_steps} env steps, {saved.wall_seconds:.0f} s "
            f"({len(rows)} rows kept)",
            flush=True,
        )

    def on_checkpoint(ckpt, policy):
        scores, result = evaluate_policy(task, params, evalset, policy)
        rows.append(_row(scores, result, ckpt.wall_seconds, ckpt.env_steps, updates=ckpt.updates, final=ckpt.final))
        _progress(cell, rows[-1])
        if baseline.resumable:  # before the baseline saves its state (which comes after this callback)
            cells.write_json(work / CURVE_FILE, rows)

    budget = Budget(
        env_steps=cell.budget.env_steps, wall_seconds=cell.budget.minutes * 60.0, checkpoints=cell.budget.checkpoints
    )
    policy = baseline.train(
        cell.task, cell.seed, budget, callback=on_checkpoint, run_dir=work, resume=baseline.resumable
    )
    return rows, baseline.hyperparameters(cell.task), policy.save_compact


def _resumes(cell: Cell) -> tuple[bool, str]:
    """Whether a killed cell continues from its scratch directory, and if not why."""
    if cell.kind == "cacto":
        return True, ""
    if cell.kind == "reference":
        return False, "a reference row has no training to resume"
    from baselines import registry

    baseline = registry.get(cell.algorithm)
    if baseline.resumable:
        return True, ""
    return False, f"{baseline.name} cannot resume ({type(baseline).__module__}: its library owns the training loop)"


# ---- the kept policy of a finished cell -----------------------------------------------------------------------------


def save_cacto_actor(
    out: Path, task_id: str, seed: int, config, layers, normalizer, iteration: int, updates: int
) -> Path:
    """Write a CACTO actor (its layers and input scale, the JAX path's; a TorchRL run's exported) into ``out``, a
    ``cacto_algo.checkpoint`` directory as the run's best policy is (``cacto_algo.selection``), compressed, with
    the task, the seed and the config in its manifest: :func:`load_cacto_policy` reads it."""
    from cacto_algo import checkpoint

    extra = {"kind": "cacto actor", "task": task_id, "seed": int(seed), "config": config.to_dict()}
    progress = checkpoint.Progress(iteration=int(iteration), updates=int(updates))
    tree = {"actor": layers, "normalizer": normalizer}
    return checkpoint.save(out, tree, progress, keep=1, extra=extra, compress=True)


def load_cacto_policy(root: Path):
    """(config, the batched JAX policy) of an actor that :func:`save_cacto_actor` wrote into ``root``."""
    import cacto_envs
    from cacto_algo import checkpoint, networks, training
    from cacto_algo.config import CactoConfig

    extra = checkpoint.read_manifest(checkpoint.list_checkpoints(root)[-1])["extra"]
    config = CactoConfig.from_dict(extra["config"])
    task = cacto_envs.make_task(extra["task"])
    nets = training.init_state(task, task.default_params(), config, extra["seed"]).nets  # the template
    tree, _, _, _ = checkpoint.load_latest(root, {"actor": nets.actor, "normalizer": nets.normalizer})
    return config, networks.make_policy(config.network, tree["actor"], tree["normalizer"])


def _keep_policy(cell: Cell, save: SavePolicy | None, dest: Path) -> dict:
    """Keep the finished cell's final policy in ``dest`` (the results' ``<cell>.policy/``), if small enough.

    ``save(directory)`` writes it: a baseline's ``Policy.save_compact`` (its backend's format, read by
    ``Baseline.load_policy``; SB3 SAC: the actor alone), a CACTO cell's :func:`save_cacto_actor` (the actor alone:
    ``cacto snapshot``'s networks with their optimizers are 1.5 MB on the point mass). Returns the cell's
    ``policy`` entry: {"path": the directory's name beside the cell's JSON, or None when not kept, "bytes", "why"}.
    """
    if save is None:
        return {"path": None, "bytes": 0, "why": "a reference row has no policy"}
    tmp = dest.with_name(f".{dest.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    save(tmp)
    size = sum(f.stat().st_size for f in tmp.rglob("*") if f.is_file())
    if size > KEEP_POLICY_BYTES:
        shutil.rmtree(tmp)
        return {"path": None, "bytes": size, "why": f"{size} bytes, over the {KEEP_POLICY_BYTES} kept"}
    shutil.rmtree(dest, ignore_errors=True)
    dest.parent.mkdir(parents=True, exist_ok=True)
    os.replace(tmp, dest)
    return {"path": dest.name, "bytes": size, "why": ""}


def run_cell(cell: Cell, work_root: Path | None = None, keep_policy: Path | None = None) -> dict:
    """Run one cell in this process and return its result; its scratch directory is ``work_root`` (default
    ``WORK``, read at the call) / suite / cell. A killed cell's scratch directory is resumed when the cell's method
    can (CACTO, and the resumable baselines), else wiped. ``keep_policy``: where the finished cell's final policy
    goes (:func:`_keep_policy`; the results' ``<cell>.policy``); None: nowhere (nothing is written to the
    results)."""
    import cacto_envs
    from cacto_algo import training
    from cacto_algo.provenance import provenance

    task = cacto_envs.make_task(cell.task)
    params = task.default_params()
    evalset = training.evaluation_set(task, params)
    work = (WORK if work_root is None else work_root) / cell.suite / cell.name
    if work.exists():
        resumes, why = _resumes(cell)
        if not resumes:
            if cell.kind == "baseline":
                print(f"[{cell.name}] restarting from scratch: {why}", flush=True)
            shutil.rmtree(work)
    work.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    if cell.kind == "reference":
        curve, config, save = _run_reference(cell, task, params, evalset)
    elif cell.kind == "cacto":
        curve, config, save = _run_cacto(cell, task, params, evalset, work)
    else:
        curve, config, save = _run_baseline(cell, task, params, evalset, work)
    kept = None if keep_policy is None else _keep_policy(cell, save, keep_policy)
    # The cell is done: its scratch directory goes, so that deleting the cell's JSON reruns it from scratch. (Kept,
    # a finished CACTO run would be "resumed" at its spent budget and its old result stored as new.)
    shutil.rmtree(work, ignore_errors=True)
    return {
        "cell": cell.name,
        "suite": cell.suite,
        "task": cell.task,
        "algorithm": cell.algorithm,
        "kind": cell.kind,
        "seed": cell.seed,
        "budget": dataclasses.asdict(cell.budget),
        "evaluation_set": evalset.kind,
        "sample_unit": {"cacto": "TO problems", "baseline": "env steps", "reference": "none"}[cell.kind],
        "config": config,
        "curve": curve,
        "final": curve[-1] if curve else None,
        "policy": kept,
        "seconds_total": time.perf_counter() - start,
        "provenance": {**provenance(), "load_average_end": os.getloadavg()},
    }


def reevaluate_cell(stored: dict, results: Path = RESULTS) -> dict | None:
    """The final curve row of a stored cell computed again from its kept policy (None: no policy kept).

    The same evaluation as the run's (TO from the policy's rollouts on the task's evaluation set, scored); the
    training counters (wall seconds, samples, updates) are the stored row's.
    """
    entry = stored.get("policy") or {}
    if not entry.get("path"):
        return None
    import cacto_envs
    from cacto_algo import training

    root = results / stored["suite"] / entry["path"]
    task = cacto_envs.make_task(stored["task"])
    params = task.default_params()
    evalset = training.evaluation_set(task, params)
    final = stored["final"]
    if stored["kind"] == "cacto":
        config, policy = load_cacto_policy(root)
        rows, _ = training.evaluate_actor(task, params, config, policy, evalset)
        pol = rows["policy"]
        row = {**final, **{k: pol[k] for k in ("mean_cost", "best_basin_rate", "gap_closed", "success_rate", "n")}}
        row["policy_alone_cost"] = pol["policy_alone_cost"]
        return {k: (np.nan if v is None else v) for k, v in row.items()}
    from baselines import registry

    policy = registry.get(stored["algorithm"]).load_policy(root, stored["task"])
    scores, result = evaluate_policy(task, params, evalset, policy)
    extra = {k: final[k] for k in ("updates", "final") if k in final}
    return _row(scores, result, final["wall_seconds"], final["samples"], **extra)


def reevaluate(suite_name: str, results: Path = RESULTS, algorithms: list[str] | None = None) -> list[dict]:
    """Evaluate every stored cell of a suite (or of its ``algorithms``) again from its kept policy; prints the
    stored and the new final scores side by side and returns ``[{"cell", "stored", "reevaluated"}]`` (the
    results are not changed)."""
    out = []
    for path in sorted((results / suites.get(suite_name).name).glob("*.json")):
        stored = json.loads(path.read_text())
        if algorithms and stored["algorithm"] not in algorithms:
            continue
        name = stored["cell"]
        row = reevaluate_cell(stored, results)
        if row is None:
            why = (stored.get("policy") or {}).get("why") or "no policy kept (a cell stored before policies were kept)"
            print(f"[{name}] not re-evaluated: {why}", flush=True)
            continue
        old = stored["final"]
        print(
            f"[{name}] TO cost {old['mean_cost']:.3f} -> {row['mean_cost']:.3f}, "
            f"R {old['best_basin_rate']:.2f} -> {row['best_basin_rate']:.2f}, "
            f"G {old['gap_closed']:.2f} -> {row['gap_closed']:.2f}",
            flush=True,
        )
        out.append({"cell": name, "stored": old, "reevaluated": row})
    return out


def result_path(cell: Cell, results: Path = RESULTS) -> Path:
    return results / cell.suite / f"{cell.name}.json"


def policy_path(cell: Cell, results: Path = RESULTS) -> Path:
    """Where a finished cell's final policy is kept (beside its JSON)."""
    return results / cell.suite / f"{cell.name}.policy"


def _run_local(cell: Cell, results: Path, in_process: bool, slots: queue.Queue | None = None) -> dict:
    path = result_path(cell, results)
    if path.is_file():
        return json.loads(path.read_text())
    if in_process:
        out = run_cell(cell, keep_policy=policy_path(cell, results))
        cells.write_json(path, out)
        return out
    cores = slots.get() if slots is not None and cell.budget.cores else None
    try:
        argv = ["--cell", cell.to_json(), "--results", str(results)]
        return cells.run_isolated(path, "benchmarks.run", argv, cores=cores[: cell.budget.cores] if cores else None)
    finally:
        if cores is not None:
            slots.put(cores)


def core_slots(todo: list[Cell], workers: int | None) -> tuple[int, queue.Queue | None]:
    """(workers, the disjoint core sets they pin their cells to) for a local run of ``todo``.

    Cells with a ``cores`` budget get their own cores: at most (available cores // the largest such budget) run at
    once, each on a fixed set of cores. Without one, ``workers`` defaults to one per 2 cores, unpinned.
    """
    available = cells.available_cores()
    need = max((c.budget.cores or 0 for c in todo), default=0)
    if not need:
        return workers or max(1, len(available) // 2), None
    if need > len(available):
        raise SystemExit(f"these cells need {need} cores each; this process may use {len(available)}")
    fit = len(available) // need
    workers = min(workers or fit, fit)
    slots: queue.Queue = queue.Queue()
    for i in range(workers):
        slots.put(tuple(available[i * need : (i + 1) * need]))
    return workers, slots


def _ray_cell(text: str) -> dict:
    """A Ray task: one cell on a worker (its scratch directory on the worker), the result returned to the driver
    with its kept policy's files (``_policy_files``: relative path -> bytes; :func:`_unpack_policy` writes them)."""
    import tempfile

    cell = Cell.from_json(text)
    with tempfile.TemporaryDirectory(prefix="cacto_ray_policy_") as tmp:
        out = run_cell(cell, keep_policy=Path(tmp) / "policy")
        root = Path(tmp) / "policy"
        files = sorted(f for f in root.rglob("*") if f.is_file()) if root.is_dir() else []
        out["_policy_files"] = {str(f.relative_to(root)): f.read_bytes() for f in files}
    return out


def _unpack_policy(out: dict, dest: Path) -> None:
    """Write a Ray cell's kept policy files (``out.pop("_policy_files")``) into ``dest`` (atomically)."""
    files = out.pop("_policy_files", {})
    if not files or not (out.get("policy") or {}).get("path"):
        return
    tmp = dest.with_name(f".{dest.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    for rel, data in files.items():
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp / rel).write_bytes(data)
    shutil.rmtree(dest, ignore_errors=True)
    os.replace(tmp, dest)
    out["policy"]["path"] = dest.name


def _run_ray(todo: list[Cell], results: Path, address: str, cpus_per_cell: float) -> None:
    try:
        import ray
    except ImportError:
        raise SystemExit('--ray-address needs Ray: pip install "cacto[ray]"') from None
    ray.init(
        address=None if address == "local" else address,
        runtime_env={"working_dir": str(cells.REPO), "excludes": [".venv", "out", "runs", ".git"]},
    )
    remote = ray.remote(_ray_cell)
    from cacto_algo.provenance import provenance

    commit = provenance()["git_commit"]  # the workers get the checkout without .git: the driver's commit
    pending = {remote.options(num_cpus=c.budget.cores or cpus_per_cell).remote(c.to_json()): c for c in todo}
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1)
        cell = pending.pop(done[0])
        out = ray.get(done[0])
        out["provenance"]["git_commit"] = out["provenance"]["git_commit"] or commit
        out["provenance"]["ray_address"] = address
        _unpack_policy(out, policy_path(cell, results))
        cells.write_json(result_path(cell, results), out)  # written here, on the driver
        print(f"done {cell.name} ({len(pending)} left)", flush=True)


def main(
    suite_name: str,
    seeds: int | None = None,
    workers: int | None = None,
    ray_address: str | None = None,
    results: Path = RESULTS,
    in_process: bool = False,
    cpus_per_cell: float = 2.0,
    algorithms: list[str] | None = None,
) -> list[dict]:
    """Run every missing cell of a suite (or of its ``algorithms`` only); returns every cell's result (stored ones
    included)."""
    suite = suites.get(suite_name)
    all_cells = cells_of(suite, seeds)
    if algorithms:
        unknown = sorted(set(algorithms) - set(suite.algorithms))
        if unknown:
            raise ValueError(f"{', '.join(unknown)} not in suite {suite.name} ({', '.join(suite.algorithms)})")
        all_cells = [c for c in all_cells if c.algorithm in algorithms]
    todo = [c for c in all_cells if not result_path(c, results).is_file()]
    print(f"{suite.name}: {len(all_cells)} cells, {len(all_cells) - len(todo)} done, {len(todo)} to run", flush=True)
    if ray_address:
        _run_ray(todo, results, ray_address, cpus_per_cell)
    else:
        workers, slots = (1, None) if in_process else core_slots(todo, workers)
        if slots is not None:
            print(
                f"{workers} at once, each pinned to its own {max(c.budget.cores or 0 for c in todo)} core(s)",
                flush=True,
            )
        with concurrent.futures.ThreadPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(_run_local, c, results, in_process, slots): c for c in todo}
            for i, future in enumerate(concurrent.futures.as_completed(futures)):
                future.result()
                print(f"done {futures[future].name} ({i + 1}/{len(todo)})", flush=True)
    return [json.loads(result_path(c, results).read_text()) for c in all_cells]


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--suite", default="pointmass-paper", choices=list(suites.SUITES))
    p.add_argument("--seeds", type=int, default=None, help="seeds per cell (default: the suite's)")
    p.add_argument(
        "--workers", type=int, default=None, help="cells at once (default: as many as the cells' core budgets allow)"
    )
    p.add_argument("--ray-address", default=None, help="run the cells as Ray tasks ('auto', an address, or 'local')")
    p.add_argument("--cpus-per-cell", type=float, default=2.0, help="Ray: CPUs reserved per cell without a core budget")
    p.add_argument("--results", type=Path, default=RESULTS)
    p.add_argument("--algorithms", nargs="+", help="run only these algorithms of the suite")
    p.add_argument("--list", action="store_true", help="list the cells and whether each is done")
    p.add_argument("--reevaluate", action="store_true", help="evaluate the stored cells again from their kept policies")
    p.add_argument("--cell", help=argparse.SUPPRESS)  # internal: run one cell (JSON) in this process and store it
    a = p.parse_args()
    if a.cell:
        cell = Cell.from_json(a.cell)
        cells.write_json(result_path(cell, a.results), run_cell(cell, keep_policy=policy_path(cell, a.results)))
        sys.exit(0)
    if a.list:
        for c in cells_of(suites.get(a.suite), a.seeds):
            print(("done  " if result_path(c, a.results).is_file() else "todo  ") + c.name)
        sys.exit(0)
    if a.reevaluate:
        reevaluate(a.suite, a.results, a.algorithms)
        sys.exit(0)
    main(a.suite, a.seeds, a.workers, a.ray_address, a.results, cpus_per_cell=a.cpus_per_cell, algorithms=a.algorithms)
