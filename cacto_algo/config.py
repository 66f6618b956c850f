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
        re-solve if the probe missed an entry). Speed only.
      compact: move the still-running problems to a smaller batch as others stop (speed only: a problem's
        arithmetic is the same in any batch, up to the last-bit rounding of differently vectorized kernels).
      compact_every: iterations between two checks of the running count (each check syncs with the host).
      compact_factor: compact once the running problems fit a bucket this many times smaller. Buckets are
        16 * 2^k and 24 * 2^k problems (per device), so each size is compiled once and reused.
      min_bucket: the smallest batch compaction goes down to.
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
    def for_task(cls, task_id: str, warm_start: WarmStart = "naive", **overrides) -> "ILQRConfig":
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
