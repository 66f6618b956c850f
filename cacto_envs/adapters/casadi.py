"""CasADi view of a task: SX functions generated from the task's single JAX definition (no second copy).

How it works: :func:`to_casadi` traces a JAX function with ``jax.make_jaxpr`` (in float64, so every constant is
exact) and then interprets the jaxpr equation by equation with CasADi SX scalars. There is no hand-written
CasADi formula anywhere: whatever a task's hooks compute, the CasADi functions compute the same thing.

Value representation inside the interpreter (notation used below):
  numeric value   -- a numpy array of any dtype: literals, params baked in as constants, index arithmetic.
                     An equation whose inputs are all numeric is evaluated by JAX itself (constant folding),
                     so integer/index computations keep JAX's exact semantics.
  symbolic value  -- a numpy array of dtype object whose elements are ``casadi.SX`` scalars; numpy's reshape,
                     transpose, concatenate and slicing work on it unchanged. Booleans are SX 0/1.

Supported: the elementwise maths (add ... atan2, comparisons, logic, select_n, clamp, integer_pow, is_finite),
the shape primitives, reductions, cumulative sums, dot_general, gather / scatter / dynamic_slice /
dynamic_update_slice / pad with constant indices, the call-like primitives (jit, closed_call, checkpoint,
custom_jvp_call, custom_vjp_call: their inner jaxpr is interpreted), and the linear algebra of
``jnp.linalg.solve`` / ``inv`` / ``cholesky`` (see ``casadi_linalg``). Loops (scan, while) and cond raise a
``NotImplementedError`` naming the primitive and the function; so does any other primitive, and so do
indices that depend on the inputs.

Two known differences from JAX, both only in derivatives: ``stop_gradient`` is the identity (SX has no
stop-gradient), and ``custom_jvp`` rules are ignored (CasADi differentiates the primal expression; the two
agree wherever the primal is differentiable). And CasADi simplifies as it builds: ``x * 0`` is 0 and
``x == x`` is 1 even where x is NaN, so a NaN does not always propagate as it does in JAX.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Sequence
from typing import Any

import casadi
import jax
import jax.extend.core as jcore
import numpy as np

from cacto_envs.adapters import casadi_linalg
from cacto_envs.adapters.casadi_ops import RULES, is_symbolic, to_sx_scalar
from cacto_envs.task import Params, Task

_CALL_PRIMITIVES = (
    "jit",
    "pjit",
    "closed_call",
    "core_call",
    "checkpoint",
    "remat",
    "custom_jvp_call",
    "custom_vjp_call",
    "custom_vjp_call_jaxpr",
    "custom_lin",
)
_LOOP_PRIMITIVES = ("scan", "while", "cond")


@dataclasses.dataclass(frozen=True)
class CasadiTask:
    """The CasADi functions of one task with its params baked in as numeric constants.

    Attributes:
      dynamics: ``casadi.Function`` (x [n], u [m]) -> x_next [n], i.e. ``task.dynamics(x, u, params)``.
      running_cost: ``casadi.Function`` (x [n], u [m]) -> l [1], i.e. ``task.running_cost(x, u, params)``.
      terminal_cost: ``casadi.Function`` (x [n]) -> l_T [1], i.e. ``task.terminal_cost(x, params)``.
      task: the task the functions were generated from.
      params: the (float64) params that were baked in.
    """

    dynamics: casadi.Function
    running_cost: casadi.Function
    terminal_cost: casadi.Function
    task: Task
    params: Params


def casadi_functions(task: Task, params: Params | None = None) -> CasadiTask:
    """CasADi SX functions of a task's dynamics, running cost and terminal cost.

    The functions are generated from the task's JAX hooks (traced in float64 at the task's shapes); their
    values equal JAX's float64 values up to rounding, and their CasADi derivatives equal ``jax.jacobian``
    wherever the hooks are differentiable.

    Args:
      task: any registered (or unregistered) Task.
      params: the task's params; ``None`` means ``task.default_params()`` (built in float64). Floating leaves
        are converted to float64 and baked into the functions as constants.

    Returns:
      A :class:`CasadiTask`; the casadi Function names are ``<id>_dynamics`` etc. (id with non-word
      characters replaced by ``_``, as CasADi requires).

    Raises:
      NotImplementedError: a hook uses a primitive the adapter does not support (e.g. ``lax.scan``); the message
        names the primitive and the hook.
    """
    with jax.enable_x64(True):
        params = task.default_params() if params is None else params
        params = jax.tree_util.tree_map(_as_float64, params)
        x = np.zeros(task.state_dim)
        u = np.zeros(task.control_dim)
        ident = re.sub(r"_+", "_", re.sub(r"\W", "_", task.id)).strip("_") or "task"
        ident = ident if ident[0].isalpha() else f"task_{ident}"

        def build(hook: str, fn: Callable, args: Sequence[np.ndarray], inputs: list[str], output: str):
            return _to_casadi(
                fn, args, name=f"{ident}_{hook}", label=f"{task.id} {hook}", input_names=inputs, output_names=[output]
            )

        dynamics = build("dynamics", lambda x, u: task.dynamics(x, u, params), (x, u), ["x", "u"], "x_next")
        running = build("running_cost", lambda x, u: task.running_cost(x, u, params), (x, u), ["x", "u"], "l")
        terminal = build("terminal_cost", lambda x: task.terminal_cost(x, params), (x,), ["x"], "l_T")
    for fn, size in ((dynamics, task.state_dim), (running, 1), (terminal, 1)):
        if fn.size1_out(0) != size or fn.size2_out(0) != 1:
            raise ValueError(f"{task.id}: {fn.name()} returns shape {fn.size_out(0)}, expected ({size}, 1)")
    return CasadiTask(dynamics=dynamics, running_cost=running, terminal_cost=terminal, task=task, params=params)


def to_casadi(
    fn: Callable[..., Any],
    *example_args: Any,
    name: str = "f",
    input_names: Sequence[str] | None = None,
    output_names: Sequence[str] | None = None,
) -> casadi.Function:
    """A CasADi SX Function computing the JAX function ``fn``.

    Args:
      fn: a pure JAX function of arrays, returning an array or a tuple/list (any pytree) of arrays.
      *example_args: one example per argument (only shapes matter; values are cast to float64).
      name: the casadi Function name (letters, digits and underscores, starting with a letter).
      input_names / output_names: optional casadi names of the inputs / outputs.

    Returns:
      ``casadi.Function`` with one input per argument, a column vector of ``arg.size`` entries holding the
      argument flattened in C (row-major) order, and one output per leaf of ``fn``'s result, likewise flattened.

    Raises:
      NotImplementedError: ``fn`` uses an unsupported primitive (the message names it and ``name``).
    """
    with jax.enable_x64(True):
        args = [np.asarray(a, dtype=np.float64) for a in example_args]
        return _to_casadi(fn, args, name=name, label=name, input_names=input_names, output_names=output_names)


def _to_casadi(fn, args, *, name, label, input_names, output_names) -> casadi.Function:
    closed = jax.make_jaxpr(fn)(*args)
    input_names = list(input_names) if input_names is not None else [f"i{k}" for k in range(len(args))]
    symbols = [casadi.SX.sym(n, int(a.size)) for n, a in zip(input_names, args)]
    values = [_elements(s, a.shape) for s, a in zip(symbols, args)]
    outs = eval_jaxpr(closed.jaxpr, closed.consts, values, label)
    columns = [
        casadi.vertcat(*[to_sx_scalar(e) for e in np.asarray(o).flat]) if np.size(o) else casadi.SX(0, 1) for o in outs
    ]
    output_names = list(output_names) if output_names is not None else [f"o{k}" for k in range(len(outs))]
    return casadi.Function(name, symbols, columns, input_names, output_names)


def eval_jaxpr(jaxpr: jcore.Jaxpr, consts: Sequence[Any], args: Sequence[np.ndarray], label: str) -> list:
    """Interpret ``jaxpr`` on numeric / symbolic values (see the module docstring); returns its outputs."""
    env: dict[Any, np.ndarray] = {}

    def read(atom):
        if isinstance(atom, jcore.Literal):
            return np.asarray(atom.val, dtype=atom.aval.dtype)
        return env[atom]

    for var, value in zip(jaxpr.constvars, consts):
        env[var] = np.asarray(value)
    if len(args) != len(jaxpr.invars):
        raise ValueError(f"{label}: the jaxpr takes {len(jaxpr.invars)} inputs, got {len(args)}")
    for var, value in zip(jaxpr.invars, args):
        env[var] = value
    for eqn in jaxpr.eqns:
        invals = [read(v) for v in eqn.invars]
        outvals = _eval_eqn(eqn, invals, label)
        for var, value in zip(eqn.outvars, outvals):
            if not isinstance(var, jcore.Literal):  # DropVar and Var alike
                env[var] = value
    return [read(v) for v in jaxpr.outvars]


def _eval_eqn(eqn, invals: list, label: str) -> list:
    name = eqn.primitive.name
    if name in _CALL_PRIMITIVES:  # interpreted even when numeric: their inner equations fold one by one
        return _eval_call(eqn, invals, label)
    if not any(is_symbolic(v) for v in invals):  # constant folding with JAX's own implementation
        out = eqn.primitive.bind(*invals, **eqn.params)
        outs = out if eqn.primitive.multiple_results else [out]
        return [np.asarray(o) for o in outs]
    if name in _LOOP_PRIMITIVES:
        raise NotImplementedError(
            f"CasADi adapter: primitive {name!r} (in {label}) is not supported: loops and branches that depend on "
            f"the inputs cannot be turned into a CasADi SX expression; write the hook without lax.{name} "
            f"(unroll fixed loops with a Python for, use jnp.where instead of lax.cond)"
        )
    if name == "custom_linear_solve":
        return casadi_linalg.custom_linear_solve(eqn, invals, lambda j, c, a: eval_jaxpr(j, c, a, label))
    rule = RULES.get(name) or casadi_linalg.RULES.get(name)
    if rule is None:
        raise NotImplementedError(
            f"CasADi adapter: primitive {name!r} (in {label}) is not supported; add a rule to "
            f"cacto_envs/adapters/casadi_ops.py"
        )
    try:
        outs = rule(eqn, invals)
    except NotImplementedError as err:
        raise NotImplementedError(f"CasADi adapter: primitive {name!r} (in {label}): {err}") from None
    return outs if eqn.primitive.multiple_results else [outs]


def _eval_call(eqn, invals: list, label: str) -> list:
    inner = next((eqn.params[k] for k in ("jaxpr", "call_jaxpr", "fun_jaxpr") if k in eqn.params), None)
    if inner is None:
        raise NotImplementedError(f"CasADi adapter: primitive {eqn.primitive.name!r} (in {label}) has no inner jaxpr")
    jaxpr, consts = (inner.jaxpr, inner.consts) if isinstance(inner, jcore.ClosedJaxpr) else (inner, ())
    args = invals[len(invals) - len(jaxpr.invars) :]  # leading operands, if any, are consts of a rule we ignore
    return eval_jaxpr(jaxpr, consts, args, label)


def _elements(symbol: casadi.SX, shape: tuple[int, ...]) -> np.ndarray:
    out = np.empty(int(np.prod(shape, dtype=int)), dtype=object)
    for k in range(out.size):
        out[k] = symbol[k]
    return out.reshape(shape)


def _as_float64(leaf):
    leaf = np.asarray(leaf)
    return leaf.astype(np.float64) if np.issubdtype(leaf.dtype, np.floating) else leaf
