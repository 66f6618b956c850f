"""Frozen configuration dataclasses of the algorithm library.

Every config is a frozen (hashable) dataclass, so it can be a static argument of ``jax.jit`` and be written
next to a result as plain JSON. Per-task defaults live in data tables (``cacto_algo.trajopt_defaults``,
``cacto_algo.algo_defaults``), never in importable config modules. A CACTO run's :class:`CactoConfig` is split by
who reads it: :class:`PhaseConfig` (the TO phases, the targets, the iteration schedule), :class:`UpdateConfig` (the
update step, and the only static argument of its compiled functions) and :class:`RunConfig` (the budgets, the only
section a resumed run may change). Why each default is what it is: docs/algorithm.md, "Defaults and the
measurements behind them".
"""

from __future__ import annotations

import dataclasses
import math

WarmStart = str  # "naive" (zero controls) or "actor" (a rollout of the current policy)

#: The step sizes the iLQR line search tries at once: 8 log-spaced from 1 down to 10^-3.5 (why this default:
#: docs/algorithm.md).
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
#: the kinds of exploratory warm starts of the TO phases (``cacto_algo.multistart``)
EXPLORE_KINDS = ("random-prefix", "families")
ACTOR_TANH_GRADIENTS = ("exact", "inward")


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    """Architectures of the critic (value network) and the actor (policy network).

    Attributes:
      critic_widths: hidden widths of the critic, then one linear output (reference: 64, 64, 128, 128).
      critic_activation: "siren" (sine, CACTO-SL's choice), "relu" (the original CACTO) or "elu".
      siren_omega0: SIREN's frequency omega_0: hidden layers compute sin(omega_0 (W h + b)).
      siren_c: SIREN's init constant: kernels ~ U(+-sqrt(c / fan_in) / omega_0).
      fast_sine: SIREN uses ``networks.sine`` (a fused polynomial, |error| < 2e-7); False uses ``jnp.sin`` (why
        this default: docs/algorithm.md).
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


def _check_choice(value, name: str, options: tuple) -> None:
    if value not in options:
        raise ValueError(f"{name} must be one of {options}, got {value!r}")


def _check_positive_ints(section, names: tuple) -> None:
    for name in names:
        value = getattr(section, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}")


def _check_bools(section, names: tuple) -> None:
    for name in names:
        if not isinstance(getattr(section, name), bool):
            raise ValueError(f"{name} must be a bool, got {getattr(section, name)!r}")


@dataclasses.dataclass(frozen=True)
class PhaseConfig:
    """What the TO phases, the targets and the iteration schedule read (``cacto_algo.phase``, ``training``).

    Attributes:
      to_problems: N, the TO problems solved in the first iteration.
      reduced_fraction: N' = max(1, round(reduced_fraction * N)), the TO problems of every later iteration.
      updates_schedule: K per iteration (CACTO-SL's increasing number of updates); the last entry repeats.
      to_budget: the iLQR budget of the TO phases (``ILQRConfig.for_task``): "calibrated" (the naive p99 in the
        first iteration, the actor p50 after) or "naive" (the p99 throughout).
      to_max_iter: the iLQR budgets (naive, actor) of the TO phases, used as ``to_budget`` says; None: the task's
        calibrated row (``trajopt_defaults``). A task missing from that table is calibrated when training starts
        (``training.calibrated_config``: ``trajopt.calibration.calibrate`` on 256 start states, cap 1000) and the
        budgets it finds are written here, so the run's config.json records them.
      to_compaction: let iLQR compact the batch as problems stop, in the TO phases and the evaluation (speed only;
        why this default: docs/algorithm.md).
      to_warm_start_fallback: in the actor-warm-started phases, the naive warm start replaces the actor's
        rollout wherever that rollout costs more or is not finite (why this default: docs/algorithm.md).
      to_explore: exploratory warm starts per start state, of ``to_explore_kind`` (``cacto_algo.multistart``); 0
        solves the phase's warm start alone (why this default: docs/algorithm.md).
      to_explore_first: explore in the first (naive) TO phase too.
      to_explore_kind: the exploratory warm starts (``EXPLORE_KINDS``): "random-prefix" (a random
        held control for a random prefix, then the phase's warm start) or "families" (the task's held constants
        and two-phase pushes, ``warm_start_families.shared_actions``, drawn without replacement; why: the
        ``multistart`` module docstring).
      to_keep_capped: keep the solves that hit the iLQR cap (finite, below the cost bound) as targets instead of
        dropping them: iLQR only accepts descent steps, so a capped solve is a feasible trajectory no costlier
        than its warm start, and its backward pass is at the returned controls (why this default:
        docs/algorithm.md).
      start_sampling: the start states after the first iteration: "uniform" or "biased" (the N' highest-variance
        of ``oversampling * N'`` feasible candidates by the std-critic; needs ``UpdateConfig.std_critic``).
      oversampling: candidates per kept start state of the biased sampling.
      start_source: where the candidates after the first iteration come from: "distribution"
        (``task.sample_initial_state``) or "actor" (the states the actor's rollouts visit,
        ``sampling.actor_visited_states``; why this default: docs/algorithm.md).
      start_rest_fraction: the share of start states (and of a biased draw's candidates) replaced by the state at
        rest at the same point (``sampling.rest_mixture``; navigation tasks only): the evaluation protocol starts
        at rest (why this default: docs/algorithm.md).
      td_n: n of the TD(n) targets; n >= T (the horizon) gives Monte-Carlo targets.
      buffer_size: replay-buffer capacity in samples (a ring; each TO solution gives T + 1 samples).
      chunk: gradient steps per compiled ``lax.scan`` call (speed only: the loop checks the time between calls).
    """

    to_problems: int = 300
    reduced_fraction: float = 0.25
    updates_schedule: tuple[int, ...] = (1000, 4000, 7000, 10000, 13000, 15000)
    to_budget: str = "calibrated"
    to_max_iter: tuple[int, int] | None = None
    to_compaction: bool = False
    to_warm_start_fallback: bool = False
    to_explore: int = 0
    to_explore_first: bool = True
    to_explore_kind: str = "random-prefix"
    to_keep_capped: bool = False
    start_sampling: str = "biased"
    oversampling: int = 10
    start_source: str = "distribution"
    start_rest_fraction: float = 0.0
    td_n: int = 50
    buffer_size: int = 2**17
    chunk: int = 500

    def __post_init__(self):
        _check_choice(self.to_budget, "to_budget", TO_BUDGETS)
        _check_choice(self.start_sampling, "start_sampling", START_SAMPLINGS)
        _check_choice(self.start_source, "start_source", START_SOURCES)
        _check_choice(self.to_explore_kind, "to_explore_kind", EXPLORE_KINDS)
        if not (isinstance(self.reduced_fraction, (int, float)) and 0 < self.reduced_fraction <= 1):
            raise ValueError(f"reduced_fraction must be in (0, 1], got {self.reduced_fraction!r}")
        _check_positive_ints(self, ("to_problems", "oversampling", "td_n", "buffer_size", "chunk"))
        rest = self.start_rest_fraction
        if isinstance(rest, bool) or not isinstance(rest, (int, float)) or not 0 <= rest <= 1:
            raise ValueError(f"start_rest_fraction must be in [0, 1], got {rest!r}")
        if not isinstance(self.to_explore, int) or isinstance(self.to_explore, bool) or self.to_explore < 0:
            raise ValueError(f"to_explore must be a non-negative int, got {self.to_explore!r}")
        if self.to_max_iter is not None:
            budgets = tuple(self.to_max_iter)
            if len(budgets) != 2 or any(isinstance(b, bool) or not isinstance(b, int) or b < 1 for b in budgets):
                raise ValueError(
                    f"to_max_iter must be None or two positive ints (naive, actor), got {self.to_max_iter!r}"
                )
            object.__setattr__(self, "to_max_iter", budgets)
        schedule = tuple(int(k) for k in self.updates_schedule)
        if not schedule or min(schedule) < 1:
            raise ValueError(f"updates_schedule must be a non-empty tuple of positive ints, got {schedule}")
        object.__setattr__(self, "updates_schedule", schedule)
        _check_bools(self, ("to_compaction", "to_warm_start_fallback", "to_explore_first", "to_keep_capped"))

    def problems_at(self, iteration: int) -> int:
        """The TO problems of iteration ``iteration`` (0-based): N, then N'."""
        if iteration == 0:
            return self.to_problems
        return max(1, round(self.reduced_fraction * self.to_problems))

    def updates_at(self, iteration: int) -> int:
        """K of iteration ``iteration`` (0-based) before the cut to the remaining budget."""
        return self.updates_schedule[min(iteration, len(self.updates_schedule) - 1)]


@dataclasses.dataclass(frozen=True)
class UpdateConfig:
    """What the update step reads (``cacto_algo.update``): the only static argument of its compiled functions, so
    a change anywhere else (a budget, the TO phase) reuses the compiled update.

    Attributes:
      network: critic and actor architectures.
      critic_loss: "value" (mean (y - V)^2) or "sobolev" (adds the logsym value-gradient term).
      gradient_weight: k_s, the one Sobolev weight, on the gradient term: mean[(y - V)^2 + k_s |logsym(Vbar_x) -
        logsym(S_x dV/dx)|^2] (why this default: docs/algorithm.md).
      batch_size: samples per gradient step.
      actor_lr, critic_lr: AdamW learning rates.
      actor_weight_decay, critic_weight_decay: AdamW (decoupled) weight decays.
      actor_saturation_weight: w of the actor's saturation penalty w mean sum_i max(|z_i| - 2, 0)^2 on the pre-tanh
        outputs z (``losses.actor_loss``); 0 leaves it out (why this default: docs/algorithm.md).
      actor_tanh_gradient: how the actor loss differentiates the actor's tanh: "inward" (``losses.tanh_inward``)
        or "exact" (why this default: docs/algorithm.md).
      actor_imitation_weight: w of the actor's imitation term w mean |mu(x) - a_TO|^2 on the TO solutions' own
        actions (``losses.actor_loss``; the buffer then stores them); 0 leaves it out (the papers' actor; why
        this default: docs/algorithm.md).
      target_rate: tau of the soft target-critic update, target <- target + tau (critic - target).
      std_critic: train the std-critic s(x) (a log-variance of the critic's TD error, Gaussian NLL) after each
        update phase, as many steps on fresh batches.
      std_critic_lr, std_critic_weight_decay: its AdamW settings.
    """

    network: NetworkConfig = NetworkConfig()
    critic_loss: str = "sobolev"
    gradient_weight: float = 1e3
    batch_size: int = 2048
    actor_lr: float = 1e-3
    critic_lr: float = 5e-4
    actor_weight_decay: float = 1e-3
    critic_weight_decay: float = 1e-1
    actor_saturation_weight: float = 0.0
    actor_tanh_gradient: str = "inward"
    actor_imitation_weight: float = 0.0
    target_rate: float = 1e-3
    std_critic: bool = True
    std_critic_lr: float = 1e-3
    std_critic_weight_decay: float = 1e-1

    def __post_init__(self):
        if isinstance(self.network, dict):
            object.__setattr__(self, "network", NetworkConfig(**self.network))
        if not isinstance(self.network, NetworkConfig):
            raise ValueError(f"network must be a NetworkConfig (or a dict of its fields), got {self.network!r}")
        _check_choice(self.critic_loss, "critic_loss", CRITIC_LOSSES)
        _check_choice(self.actor_tanh_gradient, "actor_tanh_gradient", ACTOR_TANH_GRADIENTS)
        _check_positive_ints(self, ("batch_size",))
        for name in ("actor_lr", "critic_lr", "std_critic_lr"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in (
            "actor_weight_decay",
            "critic_weight_decay",
            "std_critic_weight_decay",
            "gradient_weight",
            "actor_saturation_weight",
            "actor_imitation_weight",
        ):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.target_rate <= 1:
            raise ValueError(f"target_rate must be in (0, 1], got {self.target_rate}")
        _check_bools(self, ("std_critic",))


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """A run's budgets and bookkeeping: nothing here changes what an iteration computes, so a resumed run may
    change any of it (``cacto_algo.run.check_resume``).

    Attributes:
      total_updates: the budget of gradient steps (each: critic step, actor step, target update); the last
        iteration is cut to it.
      max_minutes: optional wall-time budget, earlier sessions included; training stops after the first update
        chunk past it (then evaluates and checkpoints). None: the update budget alone.
      eval_every: evaluate every this many iterations; the last iteration is always evaluated.
      keep_checkpoints: how many checkpoints the run directory keeps (the newest).
      keep_best: at every evaluation also score the actor on the validation set (``cacto_algo.selection``) and
        keep the best so far (``run_dir/best/``, ``TrainResult.best``): what ``cacto eval`` scores by default.
    """

    total_updates: int = 30_000
    max_minutes: float | None = None
    eval_every: int = 1
    keep_checkpoints: int = 2
    keep_best: bool = True

    def __post_init__(self):
        _check_positive_ints(self, ("total_updates", "eval_every", "keep_checkpoints"))
        _check_bools(self, ("keep_best",))
        if self.max_minutes is not None and not self.max_minutes > 0:
            raise ValueError(f"max_minutes must be > 0 (or None), got {self.max_minutes}")


#: The sections of a CactoConfig, by attribute name.
SECTIONS = {"phase": PhaseConfig, "update": UpdateConfig, "run": RunConfig}
#: Every flat field name -> the section that holds it.
FIELD_SECTIONS = {f.name: name for name, cls in SECTIONS.items() for f in dataclasses.fields(cls)}


@dataclasses.dataclass(frozen=True)
class CactoConfig:
    """One CACTO-family training run (``cacto_algo.train``). Build it with :meth:`for_task`.

    The configurations of the papers (``algo``) differ only in these fields:
      * ``cacto``     (CACTO, RA-L 2023): ReLU critic, plain value loss, N uniform start states per iteration.
      * ``cacto-sl``  (CACTO-SL, L4DC 2024): SIREN critic, Sobolev loss (value + value-gradient matching).
      * ``cacto-bic`` (CACTO-BIC, the default): CACTO-SL plus a std-critic, and from the second iteration on
        N' = 25% of N start states, the highest-variance of 10 N' feasible candidates (biased initial conditions).
      The paper's ablation "reduced batches, uniform start states" is ``cacto-bic`` with
      ``start_sampling="uniform", std_critic=False``.

    The sections are the truth; the flat view is for reading and building: ``config.batch_size`` reads
    ``config.update.batch_size`` (every field of every section by its own name, :data:`FIELD_SECTIONS`),
    :meth:`for_task` and :meth:`replace` take flat field names and route each to its section.

    Attributes:
      algo: the name of the configuration ("cacto", "cacto-sl" or "cacto-bic"), written next to every result.
      phase: what the TO phases, the targets and the iteration schedule read.
      update: what the update step reads (the compiled update's static argument).
      run: the budgets and bookkeeping (what a resume may change).

    Raises:
      ValueError: a section of the wrong type, or sections that do not fit together (biased sampling needs the
        std-critic).
    """

    algo: str = DEFAULT_ALGO
    phase: PhaseConfig = PhaseConfig()
    update: UpdateConfig = UpdateConfig()
    run: RunConfig = RunConfig()

    def __post_init__(self):
        for name, cls in SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name} must be a {cls.__name__}, got {getattr(self, name)!r}")
        if self.phase.start_sampling == "biased" and not self.update.std_critic:
            raise ValueError("start_sampling='biased' scores candidates with the std-critic: it needs std_critic=True")

    def __getattr__(self, name: str):
        """The flat view: a field of a section by its own name (called only for names that are not attributes)."""
        section = FIELD_SECTIONS.get(name)
        if section is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        return getattr(object.__getattribute__(self, section), name)

    def problems_at(self, iteration: int) -> int:
        """``phase.problems_at``: the TO problems of iteration ``iteration``."""
        return self.phase.problems_at(iteration)

    def updates_at(self, iteration: int) -> int:
        """``phase.updates_at``: K of iteration ``iteration`` before the cut to the remaining budget."""
        return self.phase.updates_at(iteration)

    def replace(self, **fields) -> CactoConfig:
        """A copy with ``fields`` changed, by flat field name (or ``algo``, or a whole section by its name).

        ``network`` may be a NetworkConfig or a dict of NetworkConfig fields merged into the current one.

        Raises:
          ValueError: an unknown name (the message lists the valid ones), or an invalid value.
        """
        top = {k: fields.pop(k) for k in ("algo", *SECTIONS) if k in fields}
        unknown = sorted(set(fields) - set(FIELD_SECTIONS))
        if unknown:
            valid = ", ".join(["algo", *SECTIONS, *FIELD_SECTIONS])
            raise ValueError(f"unknown CactoConfig field(s) {', '.join(unknown)}; valid names: {valid}")
        if isinstance(fields.get("network"), dict):
            base = top.get("update", self.update).network
            fields["network"] = dataclasses.replace(base, **fields["network"])
        sections = {name: top.get(name, getattr(self, name)) for name in SECTIONS}
        for name in SECTIONS:
            changes = {k: v for k, v in fields.items() if FIELD_SECTIONS[k] == name}
            if changes:
                sections[name] = dataclasses.replace(sections[name], **changes)
        return CactoConfig(algo=top.get("algo", self.algo), **sections)

    def flat_dict(self) -> dict:
        """The flat view as one dict: ``algo`` and every section field by its own name (``network`` a
        NetworkConfig)."""
        out = {"algo": self.algo}
        for name in SECTIONS:
            section = getattr(self, name)
            out.update({f.name: getattr(section, f.name) for f in dataclasses.fields(section)})
        return out

    @classmethod
    def for_task(cls, task_id: str, algo: str = DEFAULT_ALGO, *, task=None, **overrides) -> CactoConfig:
        """The configuration ``algo`` with the per-task defaults (``cacto_algo.algo_defaults``) for ``task_id``.

        Args:
          task_id: a task id; one missing from the table gets ``algo_defaults.derived_defaults`` of its task
            (``task``, or the registered task of that id), or ``algo_defaults.GENERIC`` if it is not registered.
          algo: "cacto", "cacto-sl" or "cacto-bic" (the default).
          **overrides: any flat field (:meth:`replace`); ``network`` may also be a dict of NetworkConfig fields,
            merged with the preset's.

        Raises:
          ValueError: an unknown algo or field name, or an invalid value.
        """
        from cacto_algo import algo_defaults

        if algo not in ALGORITHMS:
            raise ValueError(f"unknown algo {algo!r}; choose one of {', '.join(ALGORITHMS)}")
        fields = dict(algo_defaults.ALGORITHM_PRESETS[algo])
        fields.update(algo_defaults.row_fields(algo_defaults.task_defaults(task_id, task)))
        network = dict(fields.pop("network", {}))
        if isinstance(overrides.get("network"), dict):
            network.update(overrides.pop("network"))
        fields.update(overrides)
        if not isinstance(fields.get("network"), NetworkConfig):
            fields["network"] = NetworkConfig(**network)
        return cls(algo=algo).replace(**fields)

    def to_dict(self) -> dict:
        """The nested form, JSON-ready: {"algo", "phase": {...}, "update": {..., "network": {...}}, "run": {...}}."""
        return {"algo": self.algo, **{name: dataclasses.asdict(getattr(self, name)) for name in SECTIONS}}

    @classmethod
    def from_dict(cls, d: dict) -> CactoConfig:
        """The inverse of :meth:`to_dict`; also reads the flat form written before the sections (one level, every
        field by its own name). Fields missing from ``d`` take their defaults.

        Raises:
          ValueError: an unknown field, or a field under another section than its own.
        """
        d = dict(d)
        algo = d.pop("algo", DEFAULT_ALGO)
        if any(name in d for name in SECTIONS):
            flat = {}
            for name in SECTIONS:
                part = dict(d.pop(name, {}))
                misplaced = sorted(k for k in part if FIELD_SECTIONS.get(k, name) != name)
                if misplaced:
                    raise ValueError(f"config section {name!r} does not hold {', '.join(misplaced)}")
                flat.update(part)
            if d:
                raise ValueError(f"unknown config keys {', '.join(sorted(d))}")
        else:
            flat = d
        flat = {k: tuple(v) if isinstance(v, list) else v for k, v in flat.items()}
        if isinstance(flat.get("network"), dict):
            net = {k: tuple(v) if isinstance(v, list) else v for k, v in flat["network"].items()}
            flat["network"] = NetworkConfig(**net)
        return cls(algo=algo).replace(**flat)
