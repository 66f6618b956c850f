"""Per-task defaults of the CACTO family and the presets of its configurations (data, not code).

``TASK_DEFAULTS`` holds the numbers of the authors' JAX code (reference/algorithm.md, "Per-task numbers"):
TO problems per iteration N, total updates, TD n, batch, replay size, weight decays. ``GENERIC`` is what a task
missing from the table (a third party's) gets. ``ALGORITHM_PRESETS`` is what distinguishes CACTO, CACTO-SL
and CACTO-BIC. ``CactoConfig.for_task`` merges preset, task row and user overrides, in that order.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class TaskDefaults:
    """The per-task fields of a CactoConfig."""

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

TASK_DEFAULTS: dict[str, TaskDefaults] = {
    # to_budget "naive": with the calibrated actor budget (p50 = 16 iterations) 70-100% of the actor-warm-started
    # solves hit the cap and were dropped (measured: TO success 0.30, 0.00, 0.17, 0.01 in iterations 2-5 of an
    # 8-minute run, whose learning then stalled at R 0.23 / G 0.66); the p99 budget (61) keeps them.
    "CactoSingleIntegrator-v0": TaskDefaults(200, 25_000, 25, 2048, 2**16, to_budget="naive"),
    # td_n 200 (= T; the authors' code: 50): Monte-Carlo targets, each state's own cost-to-go along its TO solution,
    # no bootstrap. With TD(50) the bootstrap reads the target critic, which at rate 0.001 trails the critic by
    # ~1000 updates and starts near 0: in a 5-minute run (~10k updates) the values stay biased toward 0 (V -55..-65
    # at Hard Region points whose best cost is -80..-106) and the first iteration's policy is no better than the
    # naive warm start (R 0.11 after 1000 updates, against 0.71 / 0.64 for seeds 0 / 1 with td_n 200).
    # Leaderboard suite pointmass-paper, 3 seeds, 5 min on 1 core, medians, TD(50) (the rows at commit 056ffca)
    # -> td_n 200: time to brax-ppo's final R 0.46: cacto-bic 184 s -> 53 s, cacto-sl 149 s -> 44 s, cacto 123 s
    # -> 40 s, cacto-bic-torchrl 77 s -> 67 s; final R / G: cacto-bic 0.81 / 0.95 -> 0.80 / 0.96, cacto-sl
    # 0.78 / 0.95 -> 0.84 / 0.97, cacto-bic-torchrl 0.79 / 0.94 -> 0.79 / 0.94, but cacto (ReLU critic, value
    # loss) 0.76 / 0.92 -> 0.63 / 0.83. The paper's targets: `--td-n 50`, or the ablation "cacto-bic-td50" of
    # benchmarks/time_to_result.py.
    "CactoPointMass-v0": TaskDefaults(300, 30_000, 200, 2048, 2**17),
    "CactoDubinsCar-v0": TaskDefaults(500, 200_000, 50, 2048, 2**16, actor_weight_decay=1e-2),
    "CactoManipulator-v0": TaskDefaults(550, 330_000, 50, 1024, 2**17),
    "CactoReacher-v0": TaskDefaults(250, 150_000, 62, 2048, 2**17),
    # The LIPM is unstable: an early actor's rollouts diverge, so the actor-warm-started phases fall back to the
    # naive warm start (standing still) problem by problem, and keep the naive p99 budget (the naive p50, 23, is
    # the actor budget of the table: half the fallen-back solves would hit it). Not in the authors' code:
    # * start_source "actor": TO from the states the actor visits. With TO from uniform starts only, the actor fell
    #   in every room (benchmarks/aliengo_actor_diagnosis.py, and the 155k-update run): its critic had never seen
    #   the states its mistakes lead to. From the actor's states, falls in 2% of the walks (CactoConfig docs);
    # * gradient_weight 10 (benchmarks/results/aliengo_actor_diagnosis_cpu.json: 1000 rooms' TO solutions, 10 000
    #   updates): held-out value RMSE 30.9 at 1e3, 5.7 at 10 (the cost-to-go's std: 59.9); the logsym gradient
    #   error 6.8 and 14.6.
    "CactoAlienGoPlanner-v0": _PLANNER,
    # not in the authors' code: v1 (moving target and obstacle) takes v0's row
    "CactoAlienGoPlanner-v1": _PLANNER,
    # not in the authors' code: our choice for the 1-D illustration (horizon 100 steps)
    "CactoToy1D-v0": TaskDefaults(100, 5_000, 25, 512, 2**15),
}

#: A task missing from the table (a third party's): a mid-sized run.
GENERIC = TaskDefaults(200, 20_000, 25, 1024, 2**16)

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
