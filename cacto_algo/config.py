"""Frozen configuration dataclasses of the algorithm library.

Every config is a frozen (hashable) dataclass, so it can be a static argument of ``jax.jit`` and be written
next to a result as plain JSON (``dataclasses.asdict``). Per-task defaults live in data tables
(``cacto_algo.trajopt_defaults``), never in importable config modules.
"""

from __future__ import annotations

import dataclasses
import math

WarmStart = str  # "naive" (zero controls) or "actor" (a rollout of the current policy)

#: The step sizes the iLQR line search tries at once: 8 log-spaced from 1 down to 10^-3.5. The Newton step of
#: the navigation costs often overshoots by 10-1000x (the soft (u/u_max)^8 wall, clipped negative curvature);
#: with halvings down to 1/128 only, 80% of the point-mass problems stalled far from a minimum.
DEFAULT_STEP_SIZES = tuple(10.0 ** (-0.5 * i) for i in range(8))


@dataclasses.dataclass(frozen=True)
class ILQRConfig:
    """Settings of the batched iLQR solver (``cacto_algo.trajopt.solve`` / ``solve_batch``).

    A problem stops on its own (``converged``) at the first iteration where one of these holds:
      * the gradient of the objective with respect to the controls is small:
        max_k |dJ/du_k|_inf <= grad_tol (projected on the box when ``control_limited``);
      * an accepted step changed the cost little: J_old - J_new <= cost_rtol * max(1, |J_old|);
      * no step size of the line search lowers the cost (a stall: at a minimum, the working precision).
    Otherwise it runs until ``max_iter``. Problems that stopped are masked: they no longer change while the
    rest of the batch iterates, and the whole batch stops once every problem has stopped.

    Attributes:
      max_iter: the iteration budget of one batched solve (the cap).
      cost_rtol: relative cost-change tolerance (see above).
      grad_tol: gradient tolerance (see above), in cost units per control unit.
      hessian_eps: eigenvalues of the state and control cost Hessians l_xx, l_uu are clipped from below at
        this value before the backward pass (no mu-retry loop; a batch-friendly regularization).
      step_sizes: the line-search step sizes alpha, all evaluated at once; the one with the lowest cost wins.
      control_limited: box-constrained (control-limited) iLQR (Tassa, Mansard, Todorov 2014): controls stay
        inside ``task.control_bounds`` (every line-search candidate is clipped), and the backward pass solves a
        box QP per step -- exactly, by enumerating the 3^m active sets, for m <= 3; by projected Newton above.
      box_qp_iters: projected-Newton iterations of that box QP when m > 3 (fixed: batch-friendly).
      cost_bound: ``success`` needs the final cost below this bound.
      require_convergence: ``success`` needs the problem to stop on its own criterion before the cap.
      exploit_sparsity: differentiate the costs only with respect to the coordinates they read and
        eigen-decompose only that block (found by probing, re-checked densely at the solution, with a dense
        re-solve if the probe missed an entry). Speed only; taken only where the costs read at most 85% of the
        coordinates (``ilqr.SPARSE_MAX_USED``).
      compact: move the still-running problems to a smaller batch as others stop (speed only: a problem's
        arithmetic is the same in any batch, up to the last-bit rounding of differently vectorized kernels).
      compact_every: iterations between two checks of the running count (each check syncs with the host).
      compact_factor: compact once the running problems fit a bucket this many times smaller. Buckets are
        16 * 2^k and 24 * 2^k problems (per device), so each size is compiled once and reused.
      min_bucket: the smallest batch compaction goes down to, and the smallest batch a solve of several problems
        runs (smaller ones are padded to it with copies of their last problem: one compiled program for every
        small batch; a single problem is solved alone).
      unroll: the ``unroll`` of the scans over time (a speed knob only).
    """

    max_iter: int = 200
    cost_rtol: float = 1e-5
    grad_tol: float = 1e-5
    hessian_eps: float = 1e-3
    step_sizes: tuple[float, ...] = DEFAULT_STEP_SIZES
    control_limited: bool = False
    box_qp_iters: int = 6
    cost_bound: float = math.inf
    require_convergence: bool = True
    exploit_sparsity: bool = True
    compact: bool = True
    compact_every: int = 4
    compact_factor: float = 1.3
    min_bucket: int = 16
    unroll: int = 1

    def __post_init__(self):
        if self.max_iter < 0:
            raise ValueError(f"max_iter must be >= 0, got {self.max_iter}")
        if not self.step_sizes or any(a <= 0 for a in self.step_sizes):
            raise ValueError(f"step_sizes must be a non-empty tuple of positive numbers, got {self.step_sizes}")
        if self.compact_every < 1 or self.compact_factor < 1.25 or self.min_bucket < 1:
            raise ValueError("compact_every >= 1, compact_factor >= 1.25 and min_bucket >= 1 are required")
        if self.hessian_eps <= 0:
            raise ValueError(f"hessian_eps must be > 0, got {self.hessian_eps}")
        object.__setattr__(self, "step_sizes", tuple(float(a) for a in self.step_sizes))

    @classmethod
    def for_task(cls, task_id: str, warm_start: WarmStart = "naive", **overrides) -> ILQRConfig:
        """The default config of a task: ``max_iter`` from the calibrated table (``trajopt_defaults``).

        Args:
          task_id: a registered task id; a task missing from the table gets the class default ``max_iter``.
          warm_start: "naive" takes the 99th percentile of the calibration run's iterations to converge,
            "actor" the 50th (CACTO-BIC section IV-A).
          **overrides: any other field.
        """
        from cacto_algo import trajopt_defaults  # data module; imported lazily to keep config import-light

        if warm_start not in ("naive", "actor"):
            raise ValueError(f"warm_start must be 'naive' or 'actor', got {warm_start!r}")
        budget = trajopt_defaults.ILQR_ITERATION_BUDGETS.get(task_id)
        fields = {}
        if budget is not None:
            fields["max_iter"] = budget.naive if warm_start == "naive" else budget.actor
        fields.update(overrides)
        return cls(**fields)


# ---- the CACTO family ------------------------------------------------------------------------------------

CRITIC_ACTIVATIONS = ("siren", "relu", "elu")
CRITIC_LOSSES = ("value", "sobolev")
ALGORITHMS = ("cacto", "cacto-sl", "cacto-bic")
#: The configuration of ``cacto train``, of the facade and of ``CactoConfig.for_task``.
DEFAULT_ALGO = "cacto-bic"
TO_BUDGETS = ("calibrated", "naive")
START_SAMPLINGS = ("uniform", "biased")
START_SOURCES = ("distribution", "actor")
ACTOR_TANH_GRADIENTS = ("exact", "inward")


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    """Architectures of the critic (value network) and the actor (policy network).

    Attributes:
      critic_widths: hidden widths of the critic, then one linear output (reference: 64, 64, 128, 128).
      critic_activation: "siren" (sine, CACTO-SL's choice), "relu" (the original CACTO) or "elu".
      siren_omega0: SIREN's frequency omega_0: hidden layers compute sin(omega_0 (W h + b)).
      siren_c: SIREN's init constant: kernels ~ U(+-sqrt(c / fan_in) / omega_0).
      fast_sine: SIREN uses ``networks.sine`` (fused polynomial, 18x XLA's CPU sin, |error| < 2e-7);
        False uses ``jnp.sin`` (for comparison, or a backend whose sin is fast).
      actor_widths: hidden widths of the actor (reference: 256, 256).
      actor_leaky_slope: the actor's leaky-ReLU slope (reference: 0.3). The output is tanh(.), the Gymnasium
        action in [-1, 1]^m, mapped linearly to the physical bounds (tanh * u_max for symmetric bounds).
    """

    critic_widths: tuple[int, ...] = (64, 64, 128, 128)
    critic_activation: str = "siren"
    siren_omega0: float = 1.0
    siren_c: float = 6.0
    fast_sine: bool = True
    actor_widths: tuple[int, ...] = (256, 256)
    actor_leaky_slope: float = 0.3

    def __post_init__(self):
        if self.critic_activation not in CRITIC_ACTIVATIONS:
            raise ValueError(f"critic_activation must be one of {CRITIC_ACTIVATIONS}, got {self.critic_activation!r}")
        for name in ("critic_widths", "actor_widths"):
            widths = tuple(int(w) for w in getattr(self, name))
            if not widths or min(widths) < 1:
                raise ValueError(f"{name} must be a non-empty tuple of positive ints, got {getattr(self, name)}")
            object.__setattr__(self, name, widths)
        if self.siren_omega0 <= 0 or self.siren_c <= 0:
            raise ValueError("siren_omega0 and siren_c must be > 0")


@dataclasses.dataclass(frozen=True)
class CactoConfig:
    """One CACTO-family training run (``cacto_algo.train``). Build it with :meth:`for_task`.

    The configurations of the papers differ only in these fields:
      * ``cacto``     (CACTO, RA-L 2023): ReLU critic, plain value loss, N uniform start states per iteration.
      * ``cacto-sl``  (CACTO-SL, L4DC 2024): SIREN critic, Sobolev loss (value + value-gradient matching).
      * ``cacto-bic`` (CACTO-BIC, the default): CACTO-SL plus a std-critic, and from the second iteration on
        N' = 25% of N start states, the highest-variance of 10 N' feasible candidates (biased initial conditions).
      The paper's ablation "reduced batches, uniform start states" is ``cacto-bic`` with
      ``start_sampling="uniform", std_critic=False``.

    Attributes:
      algo: the name of the configuration ("cacto", "cacto-sl" or "cacto-bic"), written next to every result.
      network: critic and actor architectures.
      critic_loss: "value" (mean (y - V)^2) or "sobolev" (adds the logsym value-gradient term).
      gradient_weight: k_s, the ONE Sobolev weight; it scales the GRADIENT term:
        loss = mean[(y - V)^2 + k_s |logsym(Vbar_x) - logsym(S_x dV/dx)|^2]. The papers' value is 1e3 (the
        authors' code writes the same balance as 1 on the gradient term and 1e-3 on the value term; AdamW is
        invariant to a global loss scale, so the two are the same optimization up to Adam's epsilon).
      to_problems: N, the TO problems solved per iteration.
      total_updates: the budget of gradient steps (each: critic step, actor step, target update).
      updates_schedule: K per iteration, the "increasing number of updates" of CACTO-SL; the last entry
        repeats; the last iteration is cut to the remaining budget.
      to_budget: the iLQR iteration budget of the TO phase, from the calibrated table (``ILQRConfig.for_task``):
        "calibrated" -- the naive budget (p99) in the first iteration, the actor budget (p50) after
        (CACTO-BIC IV-A); "naive" -- the p99 budget throughout (fewer solves hit the cap and are dropped; the
        dropped ones are the warm starts farthest from a minimum, often those of the hard starts).
      to_compaction: let iLQR compact the batch as problems stop (``ILQRConfig.compact``) in the TO phase and the
        evaluation. Same answers; compaction runs each solve ~2.5x faster but compiles one program per batch
        size it visits: measured on the point mass (300 problems, this CPU under load), 59 s for the first solve
        and 1.9 s after with it, 17 s and 4.9 s without. Off pays for runs of fewer than ~15 iterations.
      to_warm_start_fallback: in the TO phases warm-started by the actor, let the naive warm start
        (``task.naive_controls``) replace the actor's rollout of every problem where that rollout costs more or is
        not finite (the metrics row logs the share of actor warm starts kept). Off by default (the papers' loop).
        On for unstable systems, whose early actors' rollouts diverge: on the AlienGO planner's LIPM without it,
        measured, 6% of the solves of the second TO phase and 0% of the next six succeeded, and one kept
        solution of cost 1.6e10 wrecked the critic.
      to_explore: exploratory warm starts per start state in the TO phases (``cacto_algo.multistart``): each
        start state is also solved from ``to_explore`` random-prefix warm starts (a random control of the box held
        for a random first 1..T/2 steps, then the phase's warm start), with the naive iLQR budget, and the
        lowest-cost successful solution is kept. 0 (the papers' loop) solves the phase's warm start alone. The
        metrics row logs the share of start states an exploration improved; the TO-problem counts include the
        exploratory solves.
        Measured on the point mass (5-minute CACTO-BIC runs, seeds 0 and 1, one core): exploration improved the
        kept solution of 48-69% of the start states, yet the final best-basin rates were 0.82 / 0.85 (4
        explorations, later phases only) and 0.81 / 0.82 (2, every phase), against the leaderboard's 0.80 [0.80,
        0.83] without: the TO time it costs (+20 s a phase) is not won back within 5 minutes. Off by default.
      to_explore_first: explore in the first (naive) TO phase too, not only in the actor-warm-started ones.
      reduced_fraction: N' = max(1, round(reduced_fraction * N)), the TO problems of every iteration after the
        first (CACTO-BIC: 0.25; 1.0 keeps N throughout).
      start_sampling: how the start states of the iterations after the first are drawn: "uniform" (from
        ``task.sample_initial_state``) or "biased" (the N' of ``oversampling * N'`` feasible uniform candidates
        with the highest variance exp(s(x)) predicted by the std-critic; needs ``std_critic``).
      oversampling: candidates per kept start state of the biased sampling (CACTO-BIC: 10).
      start_source: where the candidate start states of the iterations after the first come from:
        "distribution" (``task.sample_initial_state``, the papers' loop) or "actor" (the states the actor's
        closed-loop rollouts from such start states visit, restarted at time 0 by ``task.restart_state``;
        ``sampling.actor_visited_states``).
        ``start_sampling`` then picks among them as it would among drawn ones. "actor" puts TO, and so the
        critic's targets, where the actor goes: the critic learns the cost-to-go of the states its actor's
        mistakes lead to, which TO from the start distribution never visits. Not in the papers; on for the
        AlienGO planner, whose LIPM turns small mistakes into falls. Measured on its 100 evaluation rooms, 60-phase
        walks of the policy alone (``benchmarks/results/aliengo_planner_cpu.json``): falls in 100% of them after
        155k updates from "distribution", 2% after 392k from "actor" (reaching the target without a collision:
        3% and 29%).
      std_critic: train the std-critic s(x) (the critic's architecture; a log-variance of the critic's TD
        error, Gaussian NLL mean[s + e^2 exp(-s)]) after the actor-critic updates of each iteration, as many
        steps on fresh batches.
      std_critic_lr, std_critic_weight_decay: its AdamW settings.
      td_n: n of the TD(n) targets; n >= T (the horizon) gives Monte-Carlo targets, each state's whole cost-to-go
        along its TO solution, with no bootstrap through the target critic (the point mass's default).
      batch_size: samples per gradient step.
      buffer_size: replay-buffer capacity in samples (a ring; each TO solution gives T + 1 samples).
      actor_lr, critic_lr: AdamW learning rates.
      actor_weight_decay, critic_weight_decay: AdamW (decoupled) weight decays.
      actor_saturation_weight: w of the actor's saturation penalty, w mean sum_i max(|z_i| - 2, 0)^2 on the
        pre-tanh outputs z (``losses.actor_loss``); 0 (the papers' loss) leaves it out. Without it, measured on the
        point mass after 5 minutes, 87% of the action components of start-distribution states had |z| > 3 (|z|
        up to 60, tanh' ~ 0): the actor was frozen at the bounds where the critic's gradient had changed sign.
        With w = 1 that share fell to 2-6%, but the final best-basin rates of seeds 0 / 1 were 0.77 / 0.75 (0.79 /
        0.70 with 2 explorations): the bang-bang warm starts of the saturated actor serve TO well there.
        Logged as ``actor_saturated`` (the share with |z| > 2) either way.
      actor_tanh_gradient: how the actor loss differentiates the actor's output tanh: "inward" (the default,
        ``losses.tanh_inward``: where a descent step would move a pre-activation toward 0, the critic's gradient
        passes undamped by tanh', so a saturated actor can leave a bound the critic no longer wants; elsewhere the
        exact gradient) or "exact" (the papers' loss). The loss's value, and the actor itself, are the same either
        way. Not in the papers. Measured on the point mass (the leaderboard's 5-minute CACTO-BIC cells, one core
        each, seeds 0 / 1 / 2): final best-basin rates 0.94 / 0.95 / 0.89 with "inward" (R >= 0.9 after 243 and
        205 s in seeds 0 and 1), against 0.80 [0.80, 0.83] (median [quartiles]) with "exact" in the previous
        leaderboard, and 0.82 for seed 0 with "exact" rerun beside the new cells.
      target_rate: tau of the soft target-critic update, target <- target + tau (critic - target).
      chunk: gradient steps per compiled ``lax.scan`` call; the Python loop between two calls only updates
        the progress bar and checks the time budget, so K need not be a multiple of it (speed-neutral).
      eval_every: evaluate (policy-warm-started TO on the evaluation set) every this many iterations; the
        last iteration is always evaluated.
      max_minutes: optional wall-time budget; training stops after the first update chunk past it (then it
        evaluates and checkpoints). None: the update budget alone.
      keep_checkpoints: how many checkpoints the run directory keeps (the newest).
    """

    algo: str = DEFAULT_ALGO
    network: NetworkConfig = NetworkConfig()
    critic_loss: str = "sobolev"
    gradient_weight: float = 1e3
    to_problems: int = 300
    total_updates: int = 30_000
    updates_schedule: tuple[int, ...] = (1000, 4000, 7000, 10000, 13000, 15000)
    to_budget: str = "calibrated"
    to_compaction: bool = False
    to_warm_start_fallback: bool = False
    to_explore: int = 0
    to_explore_first: bool = True
    reduced_fraction: float = 0.25
    start_sampling: str = "biased"
    oversampling: int = 10
    start_source: str = "distribution"
    std_critic: bool = True
    std_critic_lr: float = 1e-3
    std_critic_weight_decay: float = 1e-1
    td_n: int = 50
    batch_size: int = 2048
    buffer_size: int = 2**17
    actor_lr: float = 1e-3
    critic_lr: float = 5e-4
    actor_weight_decay: float = 1e-3
    actor_saturation_weight: float = 0.0
    actor_tanh_gradient: str = "inward"
    critic_weight_decay: float = 1e-1
    target_rate: float = 1e-3
    chunk: int = 500
    eval_every: int = 1
    max_minutes: float | None = None
    keep_checkpoints: int = 2

    def __post_init__(self):
        if self.critic_loss not in CRITIC_LOSSES:
            raise ValueError(f"critic_loss must be one of {CRITIC_LOSSES}, got {self.critic_loss!r}")
        if self.to_budget not in TO_BUDGETS:
            raise ValueError(f"to_budget must be one of {TO_BUDGETS}, got {self.to_budget!r}")
        if self.start_sampling not in START_SAMPLINGS:
            raise ValueError(f"start_sampling must be one of {START_SAMPLINGS}, got {self.start_sampling!r}")
        if self.actor_tanh_gradient not in ACTOR_TANH_GRADIENTS:
            raise ValueError(
                f"actor_tanh_gradient must be one of {ACTOR_TANH_GRADIENTS}, got {self.actor_tanh_gradient!r}"
            )
        if self.start_source not in START_SOURCES:
            raise ValueError(f"start_source must be one of {START_SOURCES}, got {self.start_source!r}")
        if self.start_sampling == "biased" and not self.std_critic:
            raise ValueError("start_sampling='biased' scores candidates with the std-critic: it needs std_critic=True")
        if not (isinstance(self.reduced_fraction, (int, float)) and 0 < self.reduced_fraction <= 1):
            raise ValueError(f"reduced_fraction must be in (0, 1], got {self.reduced_fraction!r}")
        positive = (
            "to_problems",
            "oversampling",
            "total_updates",
            "td_n",
            "batch_size",
            "buffer_size",
            "chunk",
            "eval_every",
            "keep_checkpoints",
        )
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if not isinstance(self.to_explore, int) or isinstance(self.to_explore, bool) or self.to_explore < 0:
            raise ValueError(f"to_explore must be a non-negative int, got {self.to_explore!r}")
        schedule = tuple(int(k) for k in self.updates_schedule)
        if not schedule or min(schedule) < 1:
            raise ValueError(f"updates_schedule must be a non-empty tuple of positive ints, got {schedule}")
        object.__setattr__(self, "updates_schedule", schedule)
        for name in ("actor_lr", "critic_lr", "std_critic_lr"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in (
            "actor_weight_decay",
            "critic_weight_decay",
            "std_critic_weight_decay",
            "gradient_weight",
            "actor_saturation_weight",
        ):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.target_rate <= 1:
            raise ValueError(f"target_rate must be in (0, 1], got {self.target_rate}")
        for name in ("to_compaction", "to_warm_start_fallback", "to_explore_first", "std_critic"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if self.max_minutes is not None and not self.max_minutes > 0:
            raise ValueError(f"max_minutes must be > 0 (or None), got {self.max_minutes}")

    def problems_at(self, iteration: int) -> int:
        """The TO problems of iteration ``iteration`` (0-based): N, then N'."""
        if iteration == 0:
            return self.to_problems
        return max(1, round(self.reduced_fraction * self.to_problems))

    def updates_at(self, iteration: int) -> int:
        """K of iteration ``iteration`` (0-based) before the cut to the remaining budget."""
        return self.updates_schedule[min(iteration, len(self.updates_schedule) - 1)]

    @classmethod
    def for_task(cls, task_id: str, algo: str = DEFAULT_ALGO, **overrides) -> CactoConfig:
        """The configuration ``algo`` with the per-task defaults (``cacto_algo.algo_defaults``) for ``task_id``.

        Args:
          task_id: a task id; one missing from the table gets ``algo_defaults.GENERIC``.
          algo: "cacto", "cacto-sl" or "cacto-bic" (the default).
          **overrides: any field; ``network`` may also be given as a dict of NetworkConfig fields.
        """
        from cacto_algo import algo_defaults

        if algo not in ALGORITHMS:
            raise ValueError(f"unknown algo {algo!r}; choose one of {', '.join(ALGORITHMS)}")
        fields = dict(algo_defaults.ALGORITHM_PRESETS[algo])
        fields.update(dataclasses.asdict(algo_defaults.TASK_DEFAULTS.get(task_id, algo_defaults.GENERIC)))
        network = dict(fields.pop("network", {}))
        if isinstance(overrides.get("network"), dict):
            network.update(overrides.pop("network"))
        fields.update(overrides)
        if not isinstance(fields.get("network"), NetworkConfig):
            fields["network"] = NetworkConfig(**network)
        return cls(algo=algo, **fields)

    def to_dict(self) -> dict:
        """JSON-ready (tuples become lists)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> CactoConfig:
        """The inverse of :meth:`to_dict`."""
        d = dict(d)
        net = dict(d.pop("network"))
        net = {k: tuple(v) if isinstance(v, list) else v for k, v in net.items()}
        d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(network=NetworkConfig(**net), **d)
