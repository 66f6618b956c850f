"""Rules of the JAX -> CasADi interpreter (cacto_envs.adapters.casadi): one per jax primitive.

Each rule is ``rule(eqn, invals) -> value`` (a list for multiple-result primitives), called only when at least
one input is symbolic. Notation (as in casadi.py):
  numeric value  -- numpy array of any dtype;
  symbolic value -- numpy object array of ``casadi.SX`` scalars (booleans are SX 0/1).
Data-movement primitives with constant indices (gather, scatter, dynamic_slice, ...) are evaluated by JAX
itself on arrays of element ids, so their (intricate) index semantics are JAX's own, never re-implemented.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import casadi
import jax
import jax.numpy as jnp
import numpy as np


# ---- value helpers -----------------------------------------------------------------------------------------
def is_symbolic(value) -> bool:
    """Whether an interpreter value holds CasADi symbols (an object array)."""
    return isinstance(value, np.ndarray) and value.dtype == object


def to_sx_scalar(element) -> casadi.SX:
    """An SX scalar from an SX or a numeric scalar."""
    return element if isinstance(element, casadi.SX) else casadi.SX(float(element))


def symbolic(value) -> np.ndarray:
    """The value as an object array of SX scalars (numeric values are wrapped as SX constants)."""
    value = np.asarray(value)
    if value.dtype == object:
        return value
    out = np.empty(value.shape, dtype=object)
    for idx in np.ndindex(value.shape):
        out[idx] = casadi.SX(float(value[idx]))
    return out


def object_array(elements, shape) -> np.ndarray:
    """An object array of the given shape holding ``elements`` (an iterable, C order)."""
    out = np.empty(int(math.prod(shape)), dtype=object)
    for k, e in enumerate(elements):
        out[k] = e
    return out.reshape(shape)


def is_zero(element) -> bool:
    """Whether an SX scalar is the constant 0 (lets products skip structural zeros)."""
    return isinstance(element, casadi.SX) and element.is_zero()


def total(terms) -> casadi.SX:
    """The sum of a list of SX scalars (0 for none)."""
    return functools.reduce(lambda a, b: a + b, terms) if terms else casadi.SX(0.0)


def elementwise(fn: Callable, *values) -> np.ndarray:
    """``fn`` applied to the broadcast elements of the values; the result is a symbolic value."""
    values = [symbolic(v) for v in values]
    shape = np.broadcast_shapes(*(v.shape for v in values))
    values = [np.broadcast_to(v, shape) for v in values]
    out = np.empty(shape, dtype=object)
    for idx in np.ndindex(shape):
        out[idx] = fn(*(v[idx] for v in values))
    return out


def _in_dtype(eqn, k: int = 0) -> np.dtype:
    return np.dtype(eqn.invars[k].aval.dtype)


def _float_only(fn: Callable, what: str) -> Callable:
    def rule(eqn, invals):
        if not np.issubdtype(_in_dtype(eqn), np.inexact):
            raise NotImplementedError(f"{what} of integers that depend on the inputs")
        return elementwise(fn, *invals)

    return rule


def _bool_only(fn: Callable) -> Callable:
    def rule(eqn, invals):
        if _in_dtype(eqn) != np.bool_:
            raise NotImplementedError("bitwise operations on integers that depend on the inputs")
        return elementwise(fn, *invals)

    return rule


def _plain(fn: Callable) -> Callable:
    return lambda eqn, invals: elementwise(fn, *invals)


# ---- elementwise maths -------------------------------------------------------------------------------------
_UNARY = {
    "neg": lambda a: -a,
    "sqrt": casadi.sqrt,
    "rsqrt": lambda a: 1.0 / casadi.sqrt(a),
    "exp": casadi.exp,
    "exp2": lambda a: casadi.exp(a * math.log(2.0)),
    "log": casadi.log,
    "log1p": casadi.log1p,
    "expm1": casadi.expm1,
    "sin": casadi.sin,
    "cos": casadi.cos,
    "tan": casadi.tan,
    "asin": casadi.asin,
    "acos": casadi.acos,
    "atan": casadi.atan,
    "sinh": casadi.sinh,
    "cosh": casadi.cosh,
    "tanh": casadi.tanh,
    "asinh": casadi.asinh,
    "acosh": casadi.acosh,
    "atanh": casadi.atanh,
    "erf": casadi.erf,
    "logistic": lambda a: 1.0 / (1.0 + casadi.exp(-a)),
    "abs": casadi.fabs,
    "sign": casadi.sign,
    "floor": casadi.floor,
    "ceil": casadi.ceil,
    "square": lambda a: a * a,
    "is_finite": lambda a: casadi.fabs(a) < np.inf,  # NaN < inf is false; SX folds x == x to 1, so no NaN test
}
_BINARY = {
    "add": lambda a, b: a + b,
    "add_any": lambda a, b: a + b,
    "sub": lambda a, b: a - b,
    "mul": lambda a, b: a * b,
    "atan2": casadi.atan2,
    "max": casadi.fmax,
    "min": casadi.fmin,
    "lt": lambda a, b: a < b,
    "le": lambda a, b: a <= b,
    "gt": lambda a, b: a > b,
    "ge": lambda a, b: a >= b,
    "eq": lambda a, b: a == b,
    "ne": lambda a, b: a != b,
}
_IDENTITY = ("stop_gradient", "copy", "copy_p", "reduce_precision")

RULES: dict[str, Callable] = {name: _plain(fn) for name, fn in {**_UNARY, **_BINARY}.items()}
RULES.update({name: (lambda eqn, invals: symbolic(invals[0])) for name in _IDENTITY})
RULES["optimization_barrier"] = lambda eqn, invals: [np.asarray(v) for v in invals]
RULES["div"] = _float_only(lambda a, b: a / b, "division")
RULES["rem"] = _float_only(casadi.fmod, "remainder")
RULES["pow"] = _float_only(lambda a, b: a**b, "power")
RULES["and"] = _bool_only(casadi.logic_and)
RULES["or"] = _bool_only(casadi.logic_or)
RULES["xor"] = _bool_only(lambda a, b: a != b)
RULES["not"] = _bool_only(casadi.logic_not)
RULES["integer_pow"] = lambda eqn, invals: elementwise(lambda a: a ** eqn.params["y"], invals[0])
RULES["clamp"] = lambda eqn, invals: elementwise(lambda lo, a, hi: casadi.fmin(casadi.fmax(a, lo), hi), *invals)


def _round(eqn, invals):
    if int(eqn.params.get("rounding_method", 0)) != 0:
        raise NotImplementedError("round to nearest even (use rounding away from zero)")
    return elementwise(lambda a: casadi.sign(a) * casadi.floor(casadi.fabs(a) + 0.5), invals[0])


def _select_n(eqn, invals):
    pred, *cases = invals
    if not is_symbolic(pred):  # a constant choice: no if_else needed
        return np.choose(np.asarray(pred, dtype=int), [symbolic(c) for c in cases])

    def pick(p, *options):
        result = options[-1]
        for k in range(len(options) - 2, -1, -1):
            result = casadi.if_else(p == k, options[k], result)
        return result

    return elementwise(pick, pred, *cases)


def _convert_element_type(eqn, invals):
    new, old = np.dtype(eqn.params["new_dtype"]), _in_dtype(eqn)
    value = symbolic(invals[0])
    if np.issubdtype(new, np.complexfloating):
        raise NotImplementedError("complex numbers")
    if new == np.bool_ and old != np.bool_:
        return elementwise(lambda a: a != 0, value)
    if np.issubdtype(new, np.integer) and np.issubdtype(old, np.inexact):  # C-style truncation toward zero
        return elementwise(lambda a: casadi.if_else(a >= 0, casadi.floor(a), casadi.ceil(a)), value)
    return value


RULES["round"] = _round
RULES["select_n"] = _select_n
RULES["convert_element_type"] = _convert_element_type


# ---- shapes ------------------------------------------------------------------------------------------------
def _reshape(eqn, invals):
    value = symbolic(invals[0])
    if eqn.params.get("dimensions") is not None:
        value = np.transpose(value, eqn.params["dimensions"])
    return np.reshape(value, tuple(eqn.params["new_sizes"]))


def _broadcast_in_dim(eqn, invals):
    value, shape = symbolic(invals[0]), tuple(eqn.params["shape"])
    if len(invals) > 1:
        raise NotImplementedError("dynamic shapes")
    aligned = [1] * len(shape)
    for axis, out_axis in enumerate(eqn.params["broadcast_dimensions"]):
        aligned[out_axis] = value.shape[axis]
    return np.array(np.broadcast_to(value.reshape(aligned), shape))


def _slice(eqn, invals):
    p = eqn.params
    strides = p["strides"] or (1,) * len(p["start_indices"])
    index = tuple(slice(s, e, st) for s, e, st in zip(p["start_indices"], p["limit_indices"], strides))
    return symbolic(invals[0])[index]


def _split(eqn, invals):
    cuts = np.cumsum(eqn.params["sizes"])[:-1]
    return list(np.split(symbolic(invals[0]), cuts, axis=eqn.params["axis"]))


RULES["reshape"] = _reshape
RULES["broadcast_in_dim"] = _broadcast_in_dim
RULES["slice"] = _slice
RULES["split"] = _split
RULES["squeeze"] = lambda eqn, invals: np.squeeze(symbolic(invals[0]), axis=tuple(eqn.params["dimensions"]))
RULES["expand_dims"] = lambda eqn, invals: np.expand_dims(symbolic(invals[0]), tuple(eqn.params["dimensions"]))
RULES["transpose"] = lambda eqn, invals: np.transpose(symbolic(invals[0]), eqn.params["permutation"])
RULES["rev"] = lambda eqn, invals: np.flip(symbolic(invals[0]), axis=tuple(eqn.params["dimensions"]))
RULES["concatenate"] = lambda eqn, invals: np.concatenate([symbolic(v) for v in invals], axis=eqn.params["dimension"])


# ---- data movement with constant indices, evaluated by JAX on element ids -----------------------------------
def _by_ids(data_positions: tuple[int, ...]) -> Callable:
    """A rule that runs the primitive on int64 ids of the data operands and picks the SX elements by id."""

    def rule(eqn, invals):
        fill = eqn.params.get("fill_value")
        pool = [casadi.SX(np.nan if fill is None else float(fill))]  # id 0: gather's fill value
        args = list(invals)
        for k, value in enumerate(args):
            if k in data_positions:
                value = symbolic(value)
                args[k] = np.arange(len(pool), len(pool) + value.size, dtype=np.int64).reshape(value.shape)
                pool.extend(value.flat)
            elif is_symbolic(value):
                raise NotImplementedError("indices that depend on the inputs")
        params = dict(eqn.params, fill_value=0) if "fill_value" in eqn.params else eqn.params
        ids = np.asarray(eqn.primitive.bind(*args, **params))
        return object_array(pool, (len(pool),))[ids]

    return rule


def _scatter_add(eqn, invals):
    """operand + S @ updates, with the 0/1 placement matrix S found by JAX from unit updates."""
    operand, indices, updates = symbolic(invals[0]), invals[1], symbolic(invals[2])
    if is_symbolic(indices):
        raise NotImplementedError("indices that depend on the inputs")
    zeros = jnp.zeros(operand.shape, jnp.float64)

    def place(unit):
        return eqn.primitive.bind(zeros, indices, unit.reshape(updates.shape), **eqn.params)

    placement = np.asarray(jax.vmap(place)(jnp.eye(updates.size))).reshape(updates.size, operand.size)
    out, flat_updates = operand.reshape(-1).copy(), updates.reshape(-1)
    for j, i in zip(*np.nonzero(placement)):
        out[i] = out[i] + float(placement[j, i]) * flat_updates[j]
    return out.reshape(operand.shape)


RULES["gather"] = _by_ids((0,))
RULES["dynamic_slice"] = _by_ids((0,))
RULES["dynamic_update_slice"] = _by_ids((0, 1))
RULES["pad"] = _by_ids((0, 1))
RULES["scatter"] = _by_ids((0, 2))
RULES["scatter-add"] = _scatter_add
RULES["scatter_add"] = _scatter_add


# ---- reductions, cumulative ops, contractions -------------------------------------------------------------
def _reduction(fn: Callable, empty: float) -> Callable:
    def rule(eqn, invals):
        value, axes = symbolic(invals[0]), tuple(eqn.params["axes"])
        kept = [d for d in range(value.ndim) if d not in axes]
        size = int(math.prod(value.shape[d] for d in axes))
        rows = np.transpose(value, kept + list(axes)).reshape([value.shape[d] for d in kept] + [size])
        out = np.empty(rows.shape[:-1], dtype=object)
        for idx in np.ndindex(out.shape):
            out[idx] = functools.reduce(fn, rows[idx]) if size else casadi.SX(empty)
        return out

    return rule


def _cumulative(fn: Callable) -> Callable:
    def rule(eqn, invals):
        axis, reverse = eqn.params["axis"], eqn.params["reverse"]
        value = np.moveaxis(symbolic(invals[0]), axis, -1)
        if reverse:
            value = value[..., ::-1]
        out = np.empty(value.shape, dtype=object)
        for idx in np.ndindex(value.shape[:-1]):
            acc = None
            for k, e in enumerate(value[idx]):
                acc = e if acc is None else fn(acc, e)
                out[idx + (k,)] = acc
        if reverse:
            out = out[..., ::-1]
        return np.moveaxis(out, -1, axis)

    return rule


def _dot_general(eqn, invals):
    lhs, rhs = symbolic(invals[0]), symbolic(invals[1])
    (lc, rc), (lb, rb) = eqn.params["dimension_numbers"]
    lf = [d for d in range(lhs.ndim) if d not in lc and d not in lb]
    rf = [d for d in range(rhs.ndim) if d not in rc and d not in rb]
    batch = [lhs.shape[d] for d in lb]
    lfree, rfree, inner = [lhs.shape[d] for d in lf], [rhs.shape[d] for d in rf], [lhs.shape[d] for d in lc]
    nb, ni, nj, nk = (int(math.prod(s)) for s in (batch, lfree, rfree, inner))
    a = np.transpose(lhs, list(lb) + lf + list(lc)).reshape(nb, ni, nk)
    b = np.transpose(rhs, list(rb) + list(rc) + rf).reshape(nb, nk, nj)
    out = np.empty((nb, ni, nj), dtype=object)
    for p, i, j in np.ndindex(nb, ni, nj):
        out[p, i, j] = total([x * y for x, y in zip(a[p, i], b[p, :, j]) if not (is_zero(x) or is_zero(y))])
    return out.reshape(batch + lfree + rfree)


RULES["reduce_sum"] = _reduction(lambda a, b: a + b, 0.0)
RULES["reduce_prod"] = _reduction(lambda a, b: a * b, 1.0)
RULES["reduce_max"] = _reduction(casadi.fmax, -np.inf)
RULES["reduce_min"] = _reduction(casadi.fmin, np.inf)
RULES["reduce_and"] = _reduction(casadi.logic_and, 1.0)
RULES["reduce_or"] = _reduction(casadi.logic_or, 0.0)
RULES["cumsum"] = _cumulative(lambda a, b: a + b)
RULES["cumprod"] = _cumulative(lambda a, b: a * b)
RULES["cummax"] = _cumulative(casadi.fmax)
RULES["cummin"] = _cumulative(casadi.fmin)
RULES["dot_general"] = _dot_general
RULES["tile"] = lambda eqn, invals: np.tile(symbolic(invals[0]), tuple(eqn.params["reps"]))
