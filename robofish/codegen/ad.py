"""Exact derivatives of an expression graph, as more nodes of the same graph.

:func:`forward` builds the tangent of every root (a Jacobian-vector product: each leaf's tangent is
given, usually a ``dir`` leaf, one component of the direction); :func:`reverse` builds the adjoint
of every leaf (a vector-Jacobian product: each root's weight is given).  Both are built from one
table of local partial derivatives (:func:`_partials`) with the same hash-consing as the trace, so
a value the tangent or adjoint needs and the primal already computes (``cos(a)`` of a ``sin(a)``
node, ``q`` of ``exp``) is the primal's node, and the emitter writes the result as C like any
other graph.

Non-smooth operations take the derivative of the branch taken: a select (``where``) passes the
tangent of the branch it selects (the other branch's tangent is not evaluated into the result, so
a NaN there cannot leak); ``min``/``max`` (hence ``clip``) that of the argument they return;
``abs`` that of ``a`` or ``-a``; ``floor``, ``ceil``, ``rint``, ``sign`` and comparisons have none.
Nothing here knows about diagrams: the callers choose the roots and what the leaves mean.
"""
from __future__ import annotations

import math

from .c_emit import ordered_nodes
from .trace import BOOL_OPS, LEAVES, Expr, node

#: operations whose derivative is zero wherever it exists
_FLAT = {"floor", "ceil", "rint", "sign"} | BOOL_OPS


class _Select:
    """A partial that passes the incoming derivative where ``cond`` is ``taken`` and 0 elsewhere."""

    __slots__ = ("cond", "taken")

    def __init__(self, cond, taken: bool):
        self.cond, self.taken = cond, taken


def _is_var(a) -> bool:
    return isinstance(a, Expr) and not a.is_bool


def _partials(n: Expr) -> list:
    """[(argument index, local partial)]: the partial is a node or number (multiplies) or a
    :class:`_Select`; arguments that are constants or conditions have none."""
    op, a = n.op, n.args
    if op in _FLAT or op in LEAVES:
        return []
    if op == "where":
        return [(i, _Select(a[0], i == 1)) for i in (1, 2) if _is_var(a[i])]
    if op in ("min", "fmin", "max", "fmax"):
        first = node("lt" if op in ("min", "fmin") else "gt", a[0], a[1])  # rf_min: a if a < b else b
        return [(i, _Select(first, i == 0)) for i in (0, 1) if _is_var(a[i])]
    rule = _RULES.get(op)
    if rule is None:  # pragma: no cover - trace.py's operations are all listed above
        raise NotImplementedError(f"no derivative for operation '{op}'")
    return [(i, p) for i, p in enumerate(rule(n, a, a[0])) if _is_var(a[i]) and not _zero(p)]


#: op -> (node, its arguments, the first) -> the partial per argument
_RULES = {
    "add": lambda n, a, x: [1.0, 1.0],
    "sub": lambda n, a, x: [1.0, -1.0],
    "mul": lambda n, a, x: [a[1], a[0]],
    "div": lambda n, a, x: [node("div", 1.0, a[1]), node("neg", node("div", n, a[1]))],
    "neg": lambda n, a, x: [-1.0],
    "pos": lambda n, a, x: [1.0],
    "pow": lambda n, a, x: [_pow_base(a), node("mul", n, node("log", a[0])) if isinstance(a[1], Expr) else 0.0],
    "mod": lambda n, a, x: [1.0, node("neg", node("floor", node("div", a[0], a[1])))],
    "abs": lambda n, a, x: [node("where", node("lt", x, 0.0), -1.0, 1.0)],
    "sqrt": lambda n, a, x: [node("div", 0.5, n)],
    "square": lambda n, a, x: [node("mul", 2.0, x)],
    "exp": lambda n, a, x: [n],
    "expm1": lambda n, a, x: [node("exp", x)],
    "log": lambda n, a, x: [node("div", 1.0, x)],
    "log10": lambda n, a, x: [node("div", 1.0, node("mul", x, math.log(10.0)))],
    "log1p": lambda n, a, x: [node("div", 1.0, node("add", 1.0, x))],
    "sin": lambda n, a, x: [node("cos", x)],
    "cos": lambda n, a, x: [node("neg", node("sin", x))],
    "tan": lambda n, a, x: [node("add", 1.0, node("square", n))],
    "asin": lambda n, a, x: [node("div", 1.0, node("sqrt", node("sub", 1.0, node("square", x))))],
    "acos": lambda n, a, x: [node("div", -1.0, node("sqrt", node("sub", 1.0, node("square", x))))],
    "atan": lambda n, a, x: [node("div", 1.0, node("add", 1.0, node("square", x)))],
    "atan2": lambda n, a, x: _atan2(a),
    "sinh": lambda n, a, x: [node("cosh", x)],
    "cosh": lambda n, a, x: [node("sinh", x)],
    "tanh": lambda n, a, x: [node("sub", 1.0, node("square", n))],
    "hypot": lambda n, a, x: [node("div", a[0], n), node("div", a[1], n)],
    "copysign": lambda n, a, x: [node("mul", node("copysign", 1.0, a[0]), node("copysign", 1.0, a[1])), 0.0],
}


def _pow_base(a):
    b, e = a
    if not isinstance(e, Expr):
        if e == 1.0:
            return 1.0
        return node("mul", e, b if e == 2.0 else node("pow", b, e - 1.0))
    return node("mul", e, node("pow", b, node("sub", e, 1.0)))


def _atan2(a):
    y, x = a
    r2 = node("add", node("square", y), node("square", x))
    return [node("div", x, r2), node("neg", node("div", y, r2))]


def _zero(v) -> bool:
    return not isinstance(v, Expr) and v == 0.0


def _scale(d, p):
    """``d`` times the partial ``p`` (a number or node)."""
    if not isinstance(p, Expr):
        if p == 1.0:
            return d
        if p == -1.0:
            return node("neg", d)
    return node("mul", d, p)


def _sum(terms):
    out = 0.0
    for v in terms:
        out = v if _zero(out) else node("add", out, v)
    return out


#: operations whose partial is infinite where the value is finite (√ at 0, asin at ±1, ...)
_SINGULAR = {"sqrt", "asin", "acos", "pow", "hypot", "atan2"}


def forward(roots: dict, tangent_of, guard: bool = False) -> dict:
    """The tangent of every root: ``tangent_of(leaf)`` gives each leaf's tangent (a node or 0.0).
    Build inside :func:`robofish.codegen.trace.extending` of the roots' trace.

    ``guard``: through an operation whose partial can be infinite (:data:`_SINGULAR`), a zero
    incoming tangent stays zero instead of 0 · inf = NaN (√(v·v) of a fish at rest, whose
    sensitivity is still zero)."""
    tan: dict = {}

    def d(a):
        if not isinstance(a, Expr) or a.is_bool:
            return 0.0
        if a.op in LEAVES:
            return tangent_of(a)
        return tan.get(a.id, 0.0)

    for n in ordered_nodes(list(roots.values())):
        if n.is_bool or all(_zero(d(a)) for a in n.args):
            continue
        terms, selects = [], {}
        for i, p in _partials(n):
            da = d(n.args[i])
            if _zero(da):
                continue
            if isinstance(p, _Select):
                pair = selects.setdefault(p.cond.id, [p.cond, 0.0, 0.0])
                pair[1 if p.taken else 2] = node("add", pair[1 if p.taken else 2], da)
            elif guard and n.op in _SINGULAR:
                terms.append(node("where", node("eq", da, 0.0), 0.0, _scale(da, p)))
            else:
                terms.append(_scale(da, p))
        for cond, when_true, when_false in selects.values():
            terms.append(node("where", cond, when_true, when_false))
        t = _sum(terms)
        if not _zero(t):
            tan[n.id] = t
    return {k: d(v) for k, v in roots.items()}


def reverse(roots: dict, weight_of: dict) -> dict:
    """The adjoint of every leaf the roots reach, ``{leaf node id: (leaf, adjoint)}``, for the root
    weights ``weight_of`` (root key -> node or number): sum over roots of weight · d root / d leaf.
    Build inside :func:`robofish.codegen.trace.extending` of the roots' trace.

    What flows back through a select's branch is kept apart with the conditions it passed (a set
    of (condition, taken)) and multiplied by the partials below it under those conditions, so a
    branch not taken contributes 0, not 0 · NaN (the √ of a negative behind ``where(a > 0, ...)``)."""
    parts: dict = {}  # node id -> {conditions passed: adjoint contributions, in the order they arrive}
    conds: dict = {}  # condition node id -> node

    def add(a, path, v):
        if isinstance(a, Expr) and not a.is_bool and not _zero(v):
            parts.setdefault(a.id, {}).setdefault(path, []).append(v)

    for k, r in roots.items():
        add(r, frozenset(), weight_of.get(k, 0.0))
    leaves = {r.id: r for r in roots.values() if isinstance(r, Expr) and r.op in LEAVES}
    for n in reversed(ordered_nodes(list(roots.values()))):
        for path, terms in parts.pop(n.id, {}).items():
            adj = _sum(terms)
            for i, p in _partials(n):
                arg = n.args[i]
                if isinstance(p, _Select):
                    if (p.cond.id, not p.taken) in path:  # both branches of one select: never
                        continue
                    conds[p.cond.id] = p.cond
                    add(arg, path | {(p.cond.id, p.taken)}, adj)
                else:
                    add(arg, path, _scale(adj, p))
                if arg.op in LEAVES:
                    leaves[arg.id] = arg

    def under(path, v):
        for cid, taken in sorted(path, reverse=True):
            v = node("where", conds[cid], v, 0.0) if taken else node("where", conds[cid], 0.0, v)
        return v
    return {i: (leaves[i], _sum(under(path, _sum(terms)) for path, terms in by_path.items()))
            for i, by_path in parts.items() if i in leaves}


def substitute(roots: dict, value_of) -> dict:
    """``roots`` rebuilt with the leaves for which ``value_of(leaf)`` is not None replaced by that
    value, folding as the trace does (a select on constants takes its branch, 0 · a is 0)."""
    memo: dict = {}

    def sub(a):
        if not isinstance(a, Expr):
            return a
        if a.op in LEAVES:
            v = value_of(a)
            return a if v is None else v
        return memo[a.id]

    for n in ordered_nodes(list(roots.values())):
        memo[n.id] = node(n.op, *[sub(a) for a in n.args])
    return {k: sub(v) for k, v in roots.items()}


def reached_leaves(roots: dict, kind: str) -> dict:
    """Root key -> the sorted indices of the ``kind`` leaves its graph reaches (a bit set per node):
    for a tangent graph whose leaf ``dir`` k is direction component k, the structural sparsity."""
    bits: dict = {}

    def of(a):
        if not isinstance(a, Expr):
            return 0
        return (1 << a.args[0]) if a.op == kind else bits.get(a.id, 0)

    for n in ordered_nodes(list(roots.values())):
        b = 0
        for a in n.args:
            b |= of(a)
        bits[n.id] = b
    out = {}
    for k, r in roots.items():
        b = of(r)
        out[k] = [i for i in range(b.bit_length()) if b >> i & 1]
    return out
