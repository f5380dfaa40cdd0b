"""The expression graph as C statements (the C backend's writer, shared by the one-member model,
the batch libraries and the vector batch).

:func:`emit_statements` writes the nodes that compute a set of roots as ``const`` temporaries in an
order where each is defined before use, optionally with libm calls grouped into libmvec calls and
isomorphic nodes packed into vector lanes (:mod:`robofish.codegen.slp`), and with the values of the
parameters alone moved out to ``rf_invariants`` (:class:`robofish.codegen.slp.Invariants`)."""
from __future__ import annotations

import math

from . import CodegenError, slp
from ..cpu import LIBMVEC_CALLS
from .trace import LEAVES, Expr

_BINARY = {"add": "+", "sub": "-", "mul": "*", "div": "/", "gt": ">", "ge": ">=", "lt": "<", "le": "<=",
           "eq": "==", "ne": "!=", "and": "&", "or": "|"}
_CALL = {"sqrt": "sqrt", "exp": "exp", "log": "log", "log10": "log10", "expm1": "expm1", "log1p": "log1p",
         "sin": "sin", "cos": "cos", "tan": "tan", "asin": "asin", "acos": "acos", "atan": "atan",
         "atan2": "atan2", "sinh": "sinh", "cosh": "cosh", "tanh": "tanh", "hypot": "hypot", "floor": "floor",
         "ceil": "ceil", "rint": "nearbyint", "abs": "fabs", "pow": "pow", "min": "rf_min", "max": "rf_max",
         "fmin": "fmin", "fmax": "fmax", "copysign": "copysign", "sign": "rf_sign", "mod": "rf_mod",
         "isfinite": "isfinite", "isnan": "isnan"}

#: helpers with numpy's semantics (NaN-propagating minimum/maximum, floor-style remainder)
PRELUDE = r"""
static inline double rf_min(double a, double b) { return (a < b || a != a) ? a : b; }
static inline double rf_max(double a, double b) { return (a > b || a != a) ? a : b; }
static inline double rf_sign(double a) { return a > 0.0 ? 1.0 : (a < 0.0 ? -1.0 : a); }
static inline double rf_mod(double a, double b)
{   /* numpy's remainder: the result has the sign of b */
    double m = fmod(a, b);
    if (b == 0.0) return m;
    if (m != 0.0) { if ((b < 0.0) != (m < 0.0)) m += b; }
    else m = copysign(0.0, b);
    return m;
}
"""


def c_const(v) -> str:
    if isinstance(v, bool):
        return "1" if v else "0"
    v = float(v)
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    r = repr(v)
    if "e" not in r and "." not in r and "n" not in r:
        r += ".0"
    return f"({r})" if v < 0 else r


def ordered_nodes(roots):
    """Non-leaf nodes reachable from ``roots``, children before parents (iterative post-order)."""
    seen, out = set(), []
    for r in roots:
        if not isinstance(r, Expr) or r.id in seen:
            continue
        stack = [(r, False)]
        while stack:
            n, done = stack.pop()
            if done:
                out.append(n)
                continue
            if n.id in seen:
                continue
            seen.add(n.id)
            if n.op in LEAVES:
                continue
            stack.append((n, True))
            for a in reversed(n.args):
                if isinstance(a, Expr) and a.id not in seen:
                    stack.append((a, False))
    return [n for n in out if n.op not in LEAVES]


#: libm calls that libmvec has in 4-lane form (glibc >= 2.35): grouped by :func:`emit_statements`
_LIBMVEC = set(LIBMVEC_CALLS)  # (grouping sqrt, one instruction, measured slower)
VECTOR_CALLS = _LIBMVEC

def _expression(n, ref) -> str:
    args = [ref(a) for a in n.args]
    op = n.op
    if op in _BINARY:
        return f"{args[0]} {_BINARY[op]} {args[1]}"
    if op == "neg":
        return f"-{args[0]}"
    if op == "not":
        return f"!{args[0]}"
    if op == "square":
        return f"{args[0]} * {args[0]}"
    if op == "where":
        return f"{args[0]} ? {args[1]} : {args[2]}"
    if op in _CALL:
        return f"{_CALL[op]}({', '.join(args)})"
    raise CodegenError(f"no C for operation '{op}'")  # pragma: no cover - trace.py lists the same


def emit_statements(roots: dict, load, indent: str = "    ", prefix: str = "v", vector_calls: bool = False,
                    seeds=(), invariants=None, sizes=None, cluster_calls: bool = False) -> str:
    """C statements that compute every root into the C lvalue named by its key.

    ``load(kind, index)`` returns the C expression of a leaf: kind is ``x``, ``par``, ``y``, ``t`` or
    ``normal`` (index: the draw number).  Every inner node becomes one ``const`` temporary; the stores
    come last, so a root may overwrite an array its expression reads.  ``vector_calls``: independent
    calls of one libm function are made together, four per 4-lane libmvec call (the code then needs
    :data:`robofish.codegen.slp.PRELUDE` and an AVX2 build); each result is the function's value at
    its own argument, so only the last-ulp accuracy of libmvec differs from scalar libm.  ``seeds``
    (with ``vector_calls``): groups of nodes to compute side by side in vector lanes, extended down
    their isomorphic operands (:mod:`robofish.codegen.slp`).  ``cluster_calls``: the same order as
    ``vector_calls``, each call on its own (a lane loop vectorises each one).
    ``invariants`` (a :class:`robofish.codegen.slp.Invariants`): what depends on the parameters
    alone goes there, computed once per advance instead of at every evaluation."""
    home: dict = {}
    hoisted: set = set()

    def ref(a):
        if not isinstance(a, Expr):
            return c_const(a)
        if a.op in LEAVES:
            return load(a.op, a.args[0] if a.args else 0)
        if a.id in hoisted:
            return invariants.ref(a.id)
        h = home.get(a.id)
        if h is not None:  # a lane of a pack
            return f"({prefix}p{h[0].id}[{h[1]}] != 0)" if h[0].is_bool else f"{prefix}p{h[0].id}[{h[1]}]"
        return f"{prefix}{a.id}"

    nodes = ordered_nodes(list(roots.values()))
    hoist = fixed = None
    if invariants is not None:
        def fixed(a):
            return not isinstance(a, Expr) or a.op == "par" or a.id in hoisted
        for n in nodes:  # children first, so an invariant's operands are hoisted before it
            if not n.is_bool and all(fixed(a) for a in n.args):
                invariants.scalar(n.id, _expression(n, ref))
                hoisted.add(n.id)
        nodes = [n for n in nodes if n.id not in hoisted]

        def hoist(lanes, text):
            return invariants.gather(text, text) if all(fixed(a) for a in lanes) else None
    if vector_calls and seeds:
        home, items = slp.plan(nodes, seeds, VECTOR_CALLS, fixed)
    elif vector_calls:
        items = slp.schedule(nodes, home, VECTOR_CALLS)
    elif cluster_calls:
        items = [n for item in slp.schedule(nodes, home, VECTOR_CALLS) for n in (item if isinstance(item, list) else [item])]
    else:
        items = nodes
    lines = []
    for item in items:
        if isinstance(item, slp.Pack):
            lines.append(indent + slp.emit_pack(item, home, ref, c_const, prefix, hoist, sizes))
            continue
        if isinstance(item, list):  # independent scalar calls of one function: one libmvec call
            k = item[0].id
            lanes = item + [item[0]] * (slp.LANES - len(item))  # spare lanes repeat the first
            args = [f"(rf_v4d){{{', '.join(ref(n.args[j]) for n in lanes)}}}" for j in range(len(item[0].args))]
            lines.append(f"{indent}const rf_v4d {prefix}g{k} = {slp.vector_call(item[0].op, args)};")
            lines += [f"{indent}const double {prefix}{n.id} = {prefix}g{k}[{i}];" for i, n in enumerate(item)]
            continue
        n = item
        ctype = "int" if n.is_bool else "double"
        if vector_calls and n.op in VECTOR_CALLS:  # a call left alone: libmvec's too (lane 0), as every
            # other call of this code and numba's (robofish.backends.numba_math), not libm's other bits
            args = [f"(rf_v4d){{{', '.join([ref(a)] * slp.LANES)}}}" for a in n.args]
            lines.append(f"{indent}const double {prefix}{n.id} = {slp.vector_call(n.op, args)}[0];")
            continue
        lines.append(f"{indent}const {ctype} {prefix}{n.id} = {_expression(n, ref)};")
    for lvalue, v in roots.items():
        lines.append(f"{indent}{lvalue} = {ref(v)};")
    return "\n".join(lines)
