"""Benchmark suites as data: which (task, algorithm) cells, with which budget, how many seeds.

    python -m benchmarks.run --suite pointmass-paper --seeds 5

An algorithm is a CACTO configuration ("cacto-bic", "cacto-sl", "cacto"), a baseline of ``baselines.registry``
("brax-ppo", "sb3-sac", ...) or a reference row that needs no training ("naive" on any task, "constant push"
and "side push" on navigation tasks, "best constant" and "best constant per point" on the navigation tasks whose
reference optimum holds them, ``cacto_algo.evaluate.CONSTANT_ROWS``; one cell each, the seed is ignored). "best
constant per point" is an oracle (``ORACLE_ALGOS``): it picks per point with knowledge of the TO results, so it is
listed as an upper bound, never as a row to beat. "cacto-bic-torchrl" is CACTO-BIC built from the TorchRL
components of ``cacto_algo.torchrl`` (the same config and evaluation as "cacto-bic").

Budgets are wall time of TRAINING (the runner's evaluations excluded for the baselines; CACTO's TO phases count,
they are its data collection; CACTO's own per-iteration evaluation counts against its budget but not in the reported
training time) and, for the baselines, an optional cap on env steps. Both the wall time and the samples (env steps
for RL, TO problems for CACTO) are recorded at every checkpoint.
"""

from __future__ import annotations

import dataclasses

#: the CACTO family: the JAX path's three configurations, and CACTO-BIC composed from TorchRL components
#: (``cacto_algo.torchrl``)
TORCHRL_CACTO = "cacto-bic-torchrl"
CACTO_ALGOS = ("cacto-bic", "cacto-sl", "cacto", TORCHRL_CACTO)
#: the reference rows (``cacto_algo.evaluate.REFERENCE_ROWS``): warm starts that need no learning
REFERENCE_ALGOS = ("naive", "constant push", "side push", "best constant", "best constant per point")
#: the reference rows that are oracles, not providers (``cacto_algo.evaluate.ORACLE_ROWS``)
ORACLE_ALGOS = ("best constant per point",)


@dataclasses.dataclass(frozen=True)
class CellBudget:
    """What one cell may spend.

    Attributes:
      minutes: training wall time.
      env_steps: baselines only: a cap on env steps (None: the wall time alone).
      checkpoints: baselines only: evaluations along training (CACTO evaluates after every iteration).
      cores: the CPU cores the cell is pinned to (Linux CPU affinity; its BLAS/OpenMP threads set to match), so
        that cells running side by side do not share cores and a wall-time budget means the same compute in
        every cell; None: unpinned, the whole machine.
    """

    minutes: float
    env_steps: int | None = None
    checkpoints: int = 10
    cores: int | None = None

    def __post_init__(self):
        if not self.minutes > 0:
            raise ValueError(f"minutes must be > 0, got {self.minutes}")
        if self.env_steps is not None and self.env_steps < 1:
            raise ValueError(f"env_steps must be >= 1, got {self.env_steps}")
        if self.checkpoints < 1:
            raise ValueError(f"checkpoints must be >= 1, got {self.checkpoints}")
        if self.cores is not None and (
            isinstance(self.cores, bool) or not isinstance(self.cores, int) or self.cores < 1
        ):
            raise ValueError(f"cores must be a positive int or None, got {self.cores!r}")

    def label(self) -> str:
        steps = f", <= {self.env_steps} env steps" if self.env_steps else ""
        cores = f" on {self.cores} core{'s' if self.cores > 1 else ''}" if self.cores else ""
        return f"{self.minutes:g} min{cores}{steps}"

    def tag(self) -> str:
        """The budget's part of a cell name, e.g. ``5min-1core``."""
        return f"{self.minutes:g}min" + (f"-{self.cores}core" if self.cores else "")


@dataclasses.dataclass(frozen=True)
class Suite:
    """A set of cells: every algorithm on every task, ``seeds`` seeds each, at the algorithm's budget."""

    name: str
    tasks: tuple[str, ...]
    algorithms: tuple[str, ...]
    budgets: dict  # algorithm -> CellBudget; "*" is the default
    seeds: int = 5
    description: str = ""
    #: algorithm -> CactoConfig overrides (CACTO configurations only; the baselines take their data tables as is)
    overrides: dict = dataclasses.field(default_factory=dict)

    def budget(self, algorithm: str) -> CellBudget:
        return self.budgets.get(algorithm, self.budgets["*"])

    def __hash__(self):
        return hash(self.name)


#: the smoke suite's CACTO runs: seconds long
_TINY_CACTO = {
    "to_problems": 16,
    "total_updates": 20,
    "updates_schedule": (10,),
    "batch_size": 64,
    "buffer_size": 4096,
    "chunk": 10,
}

_ALL_RL = ("brax-ppo", "brax-sac", "sb3-ppo", "sb3-sac", "torchrl-ppo", "torchrl-sac")


def _paper_suite(
    name: str, task_id: str, algorithms: tuple[str, ...], minutes: float, figure: str, seeds: int = 5
) -> Suite:
    """A suite of the papers' protocol on one task: every algorithm trained ``minutes`` on one CPU core of its own,
    8 checkpoints, ``seeds`` seeds; ``figure``: what it reproduces (the start of its description)."""
    return Suite(
        name=name,
        tasks=(task_id,),
        algorithms=algorithms,
        budgets={"*": CellBudget(minutes=minutes, checkpoints=8, cores=1)},
        seeds=seeds,
        description=f"{figure}, {minutes:g} minutes of training each on one CPU core of its own",
    )


#: the harder systems' comparison (issue 30): the CACTO configurations of the papers' figures and the PPO / SAC
#: peers that Fig. 6 names, 3 seeds; every cell is resumable (``benchmarks.run``: a stopped cell continues)
_HARD_ALGOS = ("cacto-bic", "cacto-sl", "brax-ppo", "sb3-ppo", "sb3-sac")


SUITES: dict[str, Suite] = {
    s.name: s
    for s in (
        _paper_suite(
            "pointmass-paper",
            "CactoPointMass-v0",
            ("cacto-bic", "cacto-sl", "cacto", *_ALL_RL, "sb3-sac-her", TORCHRL_CACTO, *REFERENCE_ALGOS),
            5.0,
            "CACTO-BIC Fig. 6 / CACTO-SL Fig. 10: every method as the warm-start provider of TO on the point mass's "
            "Hard Region grid",
        ),
        _paper_suite(
            "car-paper",
            "CactoDubinsCar-v0",
            (*_HARD_ALGOS, *REFERENCE_ALGOS),
            60.0,
            "CACTO-BIC Fig. 4 on the Dubins car: every method as the warm-start provider of TO on the car's Hard "
            "Region grid",
            seeds=3,
        ),
        _paper_suite(
            "manipulator-paper",
            "CactoManipulator-v0",
            (*_HARD_ALGOS, *REFERENCE_ALGOS),
            120.0,
            "CACTO-BIC Figs. 4 and 6 on the manipulator: every method as the warm-start provider of TO on the "
            "end-effector Hard Region grid",
            seeds=3,
        ),
        _paper_suite(
            "reacher-standalone",
            "CactoReacher-v0",
            ("cacto-bic", "brax-ppo", "sb3-ppo", "torchrl-ppo"),
            4.0,
            "CACTO-BIC Fig. 7: the policy alone (no TO) on the Reacher's evaluation set",
        ),
        Suite(
            name="smoke",
            tasks=("CactoToy1D-v0",),
            algorithms=("naive", "cacto-bic", "sb3-ppo", TORCHRL_CACTO),
            budgets={"*": CellBudget(minutes=0.5, env_steps=400, checkpoints=2)},
            seeds=1,
            description="a seconds-long end-to-end run of the runner (tests)",
            overrides={
                "cacto-bic": _TINY_CACTO,
                TORCHRL_CACTO: _TINY_CACTO,
            },
        ),
    )
}


def get(name: str) -> Suite:
    if name not in SUITES:
        raise KeyError(f"unknown suite {name!r}; choose one of {', '.join(SUITES)}")
    return SUITES[name]


__all__ = ["CellBudget", "Suite", "SUITES", "CACTO_ALGOS", "TORCHRL_CACTO", "REFERENCE_ALGOS", "ORACLE_ALGOS", "get"]
