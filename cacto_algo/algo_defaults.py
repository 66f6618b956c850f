"""Per-task defaults of the CACTO family and the presets of its configurations (data, not code).

``TASK_DEFAULTS`` holds the numbers of the authors' JAX code: TO problems per iteration N, total updates, TD n,
batch, replay size, weight decays, with a few departures (why each row is what it is: docs/algorithm.md, "The
per-task table"). A task missing from the table (a third party's) gets :func:`derived_defaults`, a row derived from
its dimensions and horizon by the rules the table's measurements support; ``GENERIC`` only where those are unknown.
``ALGORITHM_PRESETS`` is what distinguishes CACTO, CACTO-SL and CACTO-BIC. ``CactoConfig.for_task`` merges
preset, task row and user overrides, in that order.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class TaskDefaults:
    """The per-task fields of a CactoConfig (each a CactoConfig field of the same name).

    The fields after ``gradient_weight`` default to CactoConfig's own defaults, so a row that does not name them
    leaves them as every configuration has them. ``start_sampling`` and ``std_critic`` are fields of the presets
    (what tells CACTO-BIC from CACTO-SL): None keeps the preset's; a value replaces it for every configuration on
    that task (a departure its row's comment and docs/algorithm.md must explain).
    """

    to_problems: int
    total_updates: int
    td_n: int
    batch_size: int
    buffer_size: int
    actor_weight_decay: float = 1e-3
    critic_weight_decay: float = 1e-1
    to_budget: str = "calibrated"
    to_warm_start_fallback: bool = False
    start_source: str = "distribution"
    gradient_weight: float = 1e3
    to_explore: int = 0
    to_compaction: bool = False
    to_keep_capped: bool = False
    start_rest_fraction: float = 0.0
    start_sampling: str | None = None
    std_critic: bool | None = None


_PLANNER = TaskDefaults(
    10_000,
    750_000,
    10,
    512,
    2**16,
    critic_weight_decay=1e-2,
    to_budget="naive",
    to_warm_start_fallback=True,
    start_source="actor",
    gradient_weight=10.0,
)

#: the car's options beyond the numbers of a row (the manipulator's row takes them too): 8 random-prefix
#: explorations per start state, compacted solves, capped solves kept, half the start states at rest, uniform start
#: states, no std-critic
_EXPLORED_AT_REST = dict(
    to_explore=8,
    to_compaction=True,
    to_keep_capped=True,
    start_rest_fraction=0.5,
    start_sampling="uniform",
    std_critic=False,
)

TASK_DEFAULTS: dict[str, TaskDefaults] = {
    # to_budget "naive": the p99 iLQR budget in every TO phase (why: docs/algorithm.md)
    "CactoSingleIntegrator-v0": TaskDefaults(200, 25_000, 25, 2048, 2**16, to_budget="naive"),
    # td_n 200 = T (the authors' code: 50): Monte-Carlo targets, no bootstrap; batch 512 (the authors': 2048): 4x the
    # steps of a CPU minute (why both: docs/algorithm.md)
    "CactoPointMass-v0": TaskDefaults(300, 30_000, 200, 512, 2**17),
    # not in the authors' code (they: TD(50), batch 2048, 2^16, biased start states and the std-critic): Monte-Carlo
    # targets TD(T), batch 512, every solution of the run in a 2^19 buffer, capped solves kept, half the start states
    # at rest, uniform start states and no std-critic (for every configuration on the car), 8 random-prefix
    # explorations per start state, compacted solves; 300 000 updates (the authors': 200 000, which this row spends in
    # 43-44 minutes of one core; 60 minutes reach 275 000-286 000) (why, measured over 3 seeds: docs/algorithm.md,
    # "The car's row")
    "CactoDubinsCar-v0": TaskDefaults(
        500,
        300_000,
        200,
        512,
        2**19,
        actor_weight_decay=1e-2,
        **_EXPLORED_AT_REST,
    ),
    # not in the authors' code (they: TD(50), batch 1024, 2^17, gradient weight 1e3, biased start states and the
    # std-critic): the car's row (Monte-Carlo targets TD(T), batch 512, a 2^19 buffer, capped solves kept, half the
    # start states at rest, uniform start states, no std-critic, 8 random-prefix explorations, compacted) with the
    # Sobolev gradient weight 10 (the AlienGO planners'), which the critic needs to fit values here (why, measured:
    # docs/algorithm.md, "The manipulator's row")
    "CactoManipulator-v0": TaskDefaults(
        550,
        330_000,
        100,
        512,
        2**19,
        gradient_weight=10.0,
        **_EXPLORED_AT_REST,
    ),
    "CactoReacher-v0": TaskDefaults(250, 150_000, 62, 2048, 2**17),
    # not in the authors' code: the naive budget and fallback, start states from the actor, gradient_weight 10
    # (why: docs/algorithm.md, "The AlienGO planners' row")
    "CactoAlienGoPlanner-v0": _PLANNER,
    # not in the authors' code: v1 (moving target and obstacle) takes v0's row
    "CactoAlienGoPlanner-v1": _PLANNER,
    # not in the authors' code: v2 (v1 with the detour distance) takes v0's row
    "CactoAlienGoPlanner-v2": _PLANNER,
    # not in the authors' code: our choice for the 1-D illustration (horizon 100 steps)
    "CactoToy1D-v0": TaskDefaults(100, 5_000, 25, 512, 2**15),
}

#: A task missing from the table whose dimensions are unknown (an id that is not registered): a mid-sized run.
GENERIC = TaskDefaults(200, 20_000, 25, 1024, 2**16)


def derived_defaults(state_dim: int, control_dim: int, horizon: int) -> TaskDefaults:
    """The row of a task missing from the table, from its dimensions n, m and horizon T (docs/algorithm.md,
    "Defaults for a task without a row"):

      to_problems N   50 (n + m), clipped to [100, 1000]: about the table's N per state-and-control dimension
                      (single integrator 200 for n + m = 5, point mass 300 for 7, car 500 for 8: 40-62 each);
      td_n            T: Monte-Carlo targets (the point mass's measurement: TD(n < T) bootstraps through a
                      target critic that trails for the first ~1000 updates and biases short runs toward 0);
      batch_size      512: a step's cost on a CPU is proportional to the batch, and on the point mass 512 did
                      better than the authors' 2048 in the same time (docs/algorithm.md, "The update batch");
      buffer_size     the power of two >= N (T + 1), in [2^15, 2^18]: the first phase's samples fit;
      total_updates   100 N (single integrator 25 000 for N = 200, point mass 30 000 for N = 300): with a
                      time budget (``max_minutes``) the time is the budget, this only its ceiling.
    """
    for name, v in (("state_dim", state_dim), ("control_dim", control_dim), ("horizon", horizon)):
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise ValueError(f"{name} must be a positive int, got {v!r}")
    n = int(min(1000, max(100, 50 * (state_dim + control_dim))))
    samples = n * (horizon + 1)
    buffer = int(min(2**18, max(2**15, 1 << (samples - 1).bit_length())))
    return TaskDefaults(n, 100 * n, horizon, 512, buffer)


def row_fields(row: TaskDefaults) -> dict:
    """The CactoConfig fields a row sets: every field, less the preset fields it leaves to the preset (None)."""
    return {k: v for k, v in dataclasses.asdict(row).items() if v is not None}


def task_defaults(task_id: str, task=None) -> TaskDefaults:
    """The row of ``task_id``: the table's, else :func:`derived_defaults` of ``task`` (or of the registered task of
    that id), else ``GENERIC`` (an id that is not registered)."""
    if task_id in TASK_DEFAULTS:
        return TASK_DEFAULTS[task_id]
    if task is None:
        import cacto_envs

        try:
            task = cacto_envs.make_task(task_id)
        except Exception:  # not registered: nothing to derive from
            return GENERIC
    return derived_defaults(int(task.state_dim), int(task.control_dim), int(task.horizon))


#: N every iteration, uniform start states, no std-critic: what CACTO and CACTO-SL share.
_FULL_BATCHES = {"reduced_fraction": 1.0, "start_sampling": "uniform", "std_critic": False}

ALGORITHM_PRESETS: dict[str, dict] = {
    "cacto": {"critic_loss": "value", "network": {"critic_activation": "relu"}, **_FULL_BATCHES},
    "cacto-sl": {"critic_loss": "sobolev", "network": {"critic_activation": "siren"}, **_FULL_BATCHES},
    # CACTO-SL's critic, plus the std-critic and the biased, reduced batches (N' = N / 4 of 10 N' candidates)
    "cacto-bic": {
        "critic_loss": "sobolev",
        "network": {"critic_activation": "siren"},
        "reduced_fraction": 0.25,
        "start_sampling": "biased",
        "oversampling": 10,
        "std_critic": True,
    },
}
