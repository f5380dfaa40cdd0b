"""Symbolic tracing of block kernels: the one kernel source, run on symbols instead of numbers.

A kernel called with :class:`Expr` scalars (and :class:`ExprVec` vectors for ports, states and
parameters) records every operation as a node of one expression graph.  Nodes are hash-consed, so a
value computed twice is one node (common subexpressions are shared); Python loops over structure
constants unroll; ``where`` becomes a select.  What the kernel rules forbid shows up here as an error
naming the block, the kernel and the line: a Python ``if`` on a value calls ``Expr.__bool__``, an
unsupported numpy function reaches ``__array_function__``.

:func:`trace_layout` traces a whole :class:`~robofish.layout.Layout` the way its glue evaluates it: block
outputs in evaluation order (an input reads the expression of the output it is wired to, so the
diagram becomes one graph over the leaves ``x``, ``par``, ``t`` and the system-input signals), then the
continuous-state derivatives, then each sampled block's update (whose inputs are the refreshed signals).
"""
from __future__ import annotations

import inspect
import linecache
import sys
import traceback
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from . import CodegenError
from ..framework import Block

_TABLE: dict | None = None  # the hash-cons table of the trace in progress


class TraceError(TypeError):
    """A construct outside the kernel rules (raised inside the kernel, reported with its line)."""


#: numpy ufunc name -> (node op, arity)
_UFUNCS = {
    "add": ("add", 2), "subtract": ("sub", 2), "multiply": ("mul", 2), "true_divide": ("div", 2),
    "divide": ("div", 2), "negative": ("neg", 1), "positive": ("pos", 1), "power": ("pow", 2),
    "remainder": ("mod", 2), "absolute": ("abs", 1), "fabs": ("abs", 1), "sqrt": ("sqrt", 1),
    "square": ("square", 1), "exp": ("exp", 1), "log": ("log", 1), "log10": ("log10", 1),
    "expm1": ("expm1", 1), "log1p": ("log1p", 1), "sin": ("sin", 1), "cos": ("cos", 1),
    "tan": ("tan", 1), "arcsin": ("asin", 1), "arccos": ("acos", 1), "arctan": ("atan", 1),
    "arctan2": ("atan2", 2), "sinh": ("sinh", 1), "cosh": ("cosh", 1), "tanh": ("tanh", 1),
    "hypot": ("hypot", 2), "floor": ("floor", 1), "ceil": ("ceil", 1), "rint": ("rint", 1),
    "minimum": ("min", 2), "maximum": ("max", 2), "fmin": ("fmin", 2), "fmax": ("fmax", 2),
    "copysign": ("copysign", 2), "sign": ("sign", 1),
    "greater": ("gt", 2), "greater_equal": ("ge", 2), "less": ("lt", 2), "less_equal": ("le", 2),
    "equal": ("eq", 2), "not_equal": ("ne", 2), "logical_and": ("and", 2), "logical_or": ("or", 2),
    "logical_not": ("not", 1), "isfinite": ("isfinite", 1), "isnan": ("isnan", 1),
}
BOOL_OPS = {"gt", "ge", "lt", "le", "eq", "ne", "and", "or", "not", "isfinite", "isnan"}
#: h: the integration step (in a traced RK4 step); dir: a component of the direction (tangent) or
#: weight (adjoint) vector of a derivative graph (robofish.codegen.ad)
LEAVES = {"x", "par", "y", "t", "normal", "h", "dir"}


def _numpy_eval(op: str, vals):
    """Fold an operation on constants with numpy's float64 semantics (what the numpy path computes)."""
    a = [np.float64(v) for v in vals]
    with np.errstate(all="ignore"):
        if op in ("add", "sub", "mul", "div", "pow", "mod"):
            fn = {"add": np.add, "sub": np.subtract, "mul": np.multiply, "div": np.true_divide,
                  "pow": np.power, "mod": np.remainder}[op]
            return float(fn(*a))
        if op == "where":
            return float(a[1] if a[0] else a[2])
        if op == "pos":
            return float(a[0])
        name = {v[0]: k for k, v in _UFUNCS.items()}[op]
        return float(getattr(np, name)(*a))


class Expr:
    """A scalar of a trace: an operation on other expressions or constants."""

    __slots__ = ("op", "args", "id", "__weakref__")
    __array_priority__ = 1000

    def __init__(self, op, args, id_):
        self.op, self.args, self.id = op, args, id_

    @property
    def is_bool(self) -> bool:
        return self.op in BOOL_OPS or (self.op == "where" and all(
            isinstance(a, Expr) and a.is_bool or isinstance(a, bool) for a in self.args[1:]))

    # ---- Python operators
    def __add__(self, o): return node("add", self, o)
    def __radd__(self, o): return node("add", o, self)
    def __sub__(self, o): return node("sub", self, o)
    def __rsub__(self, o): return node("sub", o, self)
    def __mul__(self, o): return node("mul", self, o)
    def __rmul__(self, o): return node("mul", o, self)
    def __truediv__(self, o): return node("div", self, o)
    def __rtruediv__(self, o): return node("div", o, self)
    def __pow__(self, o): return node("pow", self, o)
    def __rpow__(self, o): return node("pow", o, self)
    def __mod__(self, o): return node("mod", self, o)
    def __rmod__(self, o): return node("mod", o, self)
    def __neg__(self): return node("neg", self)
    def __pos__(self): return self
    def __abs__(self): return node("abs", self)
    def __lt__(self, o): return node("lt", self, o)
    def __le__(self, o): return node("le", self, o)
    def __gt__(self, o): return node("gt", self, o)
    def __ge__(self, o): return node("ge", self, o)
    def __eq__(self, o): return node("eq", self, o)
    def __ne__(self, o): return node("ne", self, o)
    __hash__ = object.__hash__

    def _logic(self, op, o):
        for v in (self, o):
            if not (isinstance(v, bool) or isinstance(v, Expr) and v.is_bool):
                raise TraceError(f"'{'&' if op == 'and' else '|'}' needs comparisons on both sides (use where())")
        return node(op, self, o)

    def __and__(self, o): return self._logic("and", o)
    def __rand__(self, o): return self._logic("and", o)
    def __or__(self, o): return self._logic("or", o)
    def __ror__(self, o): return self._logic("or", o)

    def __invert__(self):
        if not self.is_bool:
            raise TraceError("'~' needs a comparison (use where())")
        return node("not", self)

    def __bool__(self):
        raise TraceError("a Python if/and/or/not, min() or max() on a value: kernels must use where(), "
                         "clip(), np.minimum/np.maximum")

    def __float__(self):
        raise TraceError("float() of a value (kernels keep values symbolic)")

    def __int__(self):
        raise TraceError("int() of a value: an index must be a structure constant")

    __index__ = __int__

    def round(self, decimals=0):
        if decimals:
            raise TraceError("round() with decimals (only to integers)")
        return node("rint", self)

    __round__ = round

    def astype(self, *_a, **_k):
        raise TraceError("astype(): values stay floats (compare with where())")

    # ---- numpy protocol
    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if method != "__call__" or kwargs.get("out") is not None:
            raise TraceError(f"np.{ufunc.__name__}.{method} is not supported in kernels")
        spec = _UFUNCS.get(ufunc.__name__)
        if spec is None:
            raise TraceError(f"np.{ufunc.__name__} is not supported in kernels")
        op, arity = spec
        if op == "pos":
            return inputs[0]
        if op in ("and", "or"):
            return inputs[0]._logic(op, inputs[1]) if isinstance(inputs[0], Expr) else inputs[1]._logic(op, inputs[0])
        return node(op, *inputs)

    def __array_function__(self, func, types, args, kwargs):
        name = func.__name__
        if name == "where" and len(args) == 3:
            return node("where", *args)
        if name == "clip":
            x, lo, hi = (list(args) + [kwargs.get("a_min"), kwargs.get("a_max")])[:3]
            return node("min", node("max", x, lo), hi)
        if name in ("round", "around") and not (args[1:] or kwargs.get("decimals")):
            return node("rint", args[0])
        raise TraceError(f"np.{name} is not supported in kernels (scalar component arithmetic only)")

    def __repr__(self):
        return f"Expr({self.op}#{self.id})"


def _const(v):
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, float, np.integer, np.floating)):
        return float(v)
    if isinstance(v, np.ndarray) and v.ndim == 0:
        return _const(v[()])
    if isinstance(v, ExprVec):
        raise TraceError("arithmetic on a whole vector: write it per component (v[0], v[1], ...)")
    raise TraceError(f"a value of type {type(v).__name__} in kernel arithmetic")


def node(op: str, *args):
    """The (hash-consed, folded) node ``op(args)``."""
    if op in LEAVES:
        args = tuple(int(a) for a in args)
    else:
        args = tuple(a if isinstance(a, Expr) else _const(a) for a in args)
    consts = [not isinstance(a, Expr) for a in args]
    if all(consts) and op not in LEAVES:
        return _numpy_eval(op, args)
    folded = _fold(op, args)
    if folded is not None:
        return folded
    key = (op, tuple(a.id if isinstance(a, Expr) else ("c", a) for a in args))
    table = _TABLE
    if table is None:
        raise TraceError("symbolic values used outside a trace")
    e = table.get(key)
    if e is None:
        e = table[key] = Expr(op, args, len(table))
    return e


def _fold(op, args):
    """Identities that leave the numpy results unchanged for finite values (0·x, x + 0, 1·x, ...)."""
    def is_c(a, v):
        return not isinstance(a, Expr) and a == v and not isinstance(a, bool)
    if op == "mul":
        a, b = args
        if is_c(a, 0.0) or is_c(b, 0.0):
            return 0.0
        if is_c(a, 1.0):
            return b
        if is_c(b, 1.0):
            return a
    elif op == "add":
        a, b = args
        if is_c(a, 0.0):
            return b
        if is_c(b, 0.0):
            return a
    elif op == "sub" and is_c(args[1], 0.0):
        return args[0]
    elif op == "div" and is_c(args[1], 1.0):
        return args[0]
    elif op == "where" and not isinstance(args[0], Expr):
        return args[1] if args[0] else args[2]
    elif op == "pow" and is_c(args[1], 2.0):
        return node("square", args[0])
    return None


def leaf(kind: str, index: int = 0) -> Expr:
    return node(kind, int(index))


class ExprVec:
    """A port, state or parameter vector of a trace: indexable, assignable, with a shape."""

    __slots__ = ("items", "name")

    def __init__(self, items, name=""):
        self.items = list(items)
        self.name = name

    @property
    def shape(self):
        return (len(self.items),)

    def __len__(self):
        return len(self.items)

    def _index(self, i):
        if isinstance(i, Expr):
            raise TraceError(f"{self.name}[value]: an index must be a structure constant (loop with where())")
        if isinstance(i, tuple):
            raise TraceError(f"{self.name}[...]: multi-dimensional indexing")
        return i

    def __getitem__(self, i):
        i = self._index(i)
        if isinstance(i, slice):
            return ExprVec(self.items[i], self.name)
        return self.items[int(i)]

    def __setitem__(self, i, v):
        i = self._index(i)
        if isinstance(i, slice):
            raise TraceError(f"{self.name}[a:b] = ...: assign per component")
        if isinstance(v, ExprVec):
            raise TraceError(f"{self.name}[{i}] = a vector: assign per component")
        self.items[int(i)] = v if isinstance(v, Expr) else _const(v)

    def __iter__(self):
        return iter(self.items)

    def _whole(self, *_a, **_k):
        raise TraceError(f"arithmetic on the whole vector {self.name}: write it per component")

    __add__ = __radd__ = __sub__ = __rsub__ = __mul__ = __rmul__ = __truediv__ = __rtruediv__ = _whole
    __neg__ = __array_ufunc__ = _whole

    def __array_function__(self, func, types, args, kwargs):
        raise TraceError(f"np.{func.__name__} on the vector {self.name}: kernels use scalar components")

    def reshape(self, *_a, **_k):
        raise TraceError(f"{self.name}.reshape(): kernels use scalar components")

    def __repr__(self):
        return f"ExprVec({self.name}, {len(self.items)})"


class NoiseSource:
    """``rng.normal(k)`` of a traced update: a leaf the C backend turns into the counter-based draw."""

    def normal(self, k):
        if isinstance(k, Expr):
            raise TraceError("rng.normal(k): k must be a structure constant")
        return leaf("normal", int(k))

    def __getattr__(self, name):
        raise TraceError(f"rng.{name}: sampled kernels draw noise only with rng.normal(k)")


# ------------------------------------------------------------------------------- diagram trace
@dataclass
class UpdateTrace:
    """One sampled block's update: new values of its discrete states (x index -> node)."""

    block: str
    period: float
    offset: float
    states: dict = field(default_factory=dict)


@dataclass
class DiagramTrace:
    """A layout's kernels as one expression graph over the leaves x[i], par[i], y[i] (system inputs;
    any signal in updates), t and normal(k)."""

    outputs: dict = field(default_factory=dict)  # y index -> node: every block output
    derivs: dict = field(default_factory=dict)   # x index -> node: every continuous state (0 if none)
    updates: list = field(default_factory=list)  # UpdateTrace per sampled block, in layout order
    n_nodes: int = 0
    table: dict = field(default_factory=dict, repr=False)  # the hash-cons table (see extending)


def _frame_in(tb, files):
    """The innermost traceback frame inside one of ``files`` (the kernel's source)."""
    hit = None
    for fs in traceback.extract_tb(tb):
        if fs.filename in files:
            hit = fs
    return hit


def _call(bname, block, kind, fn, *args):
    try:
        return fn(*args)
    except CodegenError:
        raise
    except Exception as e:  # noqa: BLE001 - every failure of a kernel under tracing is reported alike
        target = getattr(type(block), kind)
        files = {inspect.getsourcefile(target)} | {inspect.getsourcefile(c) for c in type(block).__mro__
                                                   if c.__module__ not in ("builtins",) and hasattr(c, "__module__")
                                                   and c.__module__ in sys.modules
                                                   and getattr(sys.modules[c.__module__], "__file__", None)}
        files.discard(None)
        fs = _frame_in(sys.exc_info()[2], files)
        at = f"{fs.filename}:{fs.lineno}: `{(fs.line or linecache.getline(fs.filename, fs.lineno)).strip()}`: " if fs else ""
        why = str(e) if isinstance(e, TraceError) else f"{type(e).__name__}: {e}"
        raise CodegenError(f"block {bname} ({type(block).__name__}), kernel {kind}: cannot be translated to C: "
                           f"{at}{why}") from None


def switch_values(layout, par=None) -> dict:
    """Parameter index -> value of every switch in the parameter row ``par`` (default: the layout's)."""
    par = layout.default_params() if par is None else par
    return {i: float(par[i]) for i in layout.switch_index.tolist()}


def fixed_values(layout, PAR=None) -> dict:
    """Parameter index -> value that the C backends' simulation code is specialised for, given the
    members' parameter rows ``PAR`` (N, P; default the layout's own): every switch that all members
    share, and every parameter that is +0 in every member, a gain, coupling or offset switched off,
    whose products and sums then drop out of the step (0·x and x + 0 are folded when traced, as
    for a literal 0).  The code refuses members with other values (robofish.backends)."""
    PAR = np.atleast_2d(layout.default_params() if PAR is None else PAR)
    fixed = {}
    if len(PAR):
        switches = PAR[:, layout.switch_index]
        if (switches == switches[0]).all():
            fixed = switch_values(layout, PAR[0])
        for i in np.flatnonzero(((PAR == 0.0) & ~np.signbit(PAR)).all(axis=0)).tolist():
            fixed[i] = 0.0
    return dict(sorted(fixed.items()))


def channel_outputs(layout, outputs: dict) -> dict:
    """The entries of ``outputs`` (signal index -> node) that are output channels: what a record reads."""
    rows = {i for i, _ in layout.channels.values()}
    return {i: v for i, v in outputs.items() if i in rows}


def _views(layout, bname, yget, fixed=None):
    """The kernel arguments (x, u, p) of one block as symbolic vectors (the layout's one builder);
    ``fixed`` (parameter index -> value): those parameters are constants, folded where they occur."""
    fixed = fixed or {}
    get = {"x": lambda i: leaf("x", i), "y": yget,
           "par": lambda i: fixed[i] if i in fixed else leaf("par", i)}

    def view(arr, off, size, scalar, name):
        return get[arr](off) if scalar else ExprVec([get[arr](off + i) for i in range(size)], name)
    return layout.kernel_args(bname, view, ("x", "u", "p"))


def trace_layout(layout, updates: bool = True, fixed: dict | None = None) -> DiagramTrace:
    """Trace every kernel of ``layout`` (see the module docstring); ``updates=False`` leaves the
    sampled blocks' updates out (a batch path whose sample hits run elsewhere needs only the rest);
    ``fixed`` (from :func:`fixed_values` or :func:`switch_values`) traces those parameters as
    constants: a select on a switch takes its branch and the other is never computed, a product with
    a zero parameter is gone (code specialised for those values)."""
    global _TABLE
    table: dict = {}
    outer, _TABLE = _TABLE, table
    try:
        return _trace(layout, table, updates, fixed)
    finally:
        _TABLE = outer


def _trace(layout, table, updates=True, fixed=None) -> DiagramTrace:
    tr = DiagramTrace()
    t = leaf("t")
    for bname, b in layout.blocks.items():
        if getattr(b, "native", True) is False and updates:  # (the batch path runs updates in Python)
            raise CodegenError(f"block {bname} ({type(b).__name__}) runs Python code that cannot be compiled "
                               "to C (it has no kernels)")
    ys = tr.outputs

    def yget(i):
        return ys.get(i, leaf("y", i))

    for bname in layout.order:
        b = layout.blocks[bname]
        output = layout.kernel(bname, "output") if b.outputs else None
        if output is None:
            continue
        x, u, p = _views(layout, bname, yget, fixed)
        Y = b.tuple_types()[3]
        ports = [ExprVec([None] * q.size, q.name) for q in b.outputs]
        _call(bname, b, "output", output, t, x, u, p, Y(*ports))
        for q, vec in zip(b.outputs, ports):
            off = layout.out_offset[(bname, q.name)]
            for i, v in enumerate(vec.items):
                ys[off + i] = leaf("y", off + i) if v is None else v
    for bname, b in layout.blocks.items():
        offsets = [(layout.state_offset[(bname, s.name)], s.size) for s in b.states]
        vals = None
        derivative = layout.kernel(bname, "derivative") if b.states else None
        if derivative is not None:
            x, u, p = _views(layout, bname, yget, fixed)
            DX = b.tuple_types()[4]
            ports = [ExprVec([0.0] * s.size, s.name) for s in b.states]
            _call(bname, b, "derivative", derivative, t, x, u, p, DX(*ports))
            vals = [v for vec in ports for v in vec.items]
        flat = [o + i for o, n in offsets for i in range(n)]
        for j, xi in enumerate(flat):
            tr.derivs[xi] = vals[j] if vals is not None else 0.0
        for s in b.discrete_states:
            off = layout.state_offset[(bname, s.name)]
            for i in range(s.size):
                tr.derivs[off + i] = 0.0
    for bname in layout.discrete_blocks if updates else ():
        b = layout.blocks[bname]
        period, offset = b.sample
        up = UpdateTrace(bname, float(period), float(offset))
        if type(b).update is not Block.update:
            x, u, p = _views(layout, bname, lambda i: leaf("y", i), fixed)
            names = [s.name for s in b.discrete_states]
            xn_fields = {s.name: ExprVec([leaf("x", layout.state_offset[(bname, s.name)] + i) for i in range(s.size)],
                                         s.name) for s in b.discrete_states}
            XN = b.discrete_type()
            xn = XN(*[xn_fields[n] for n in names]) if names else XN(0.0)
            result = _call(bname, b, "update", b.update, t, x, u, p, xn, NoiseSource())
            if isinstance(result, dict):  # tolerated: an update that returns {state: values}
                for n, v in result.items():
                    for i, e in enumerate(v.items if isinstance(v, ExprVec) else v):
                        xn_fields[n][i] = e
            for s in b.discrete_states:
                off = layout.state_offset[(bname, s.name)]
                for i, v in enumerate(xn_fields[s.name].items):
                    up.states[off + i] = v
        tr.updates.append(up)
    tr.n_nodes = len(table)
    tr.table = table
    return tr


@contextmanager
def extending(trace: DiagramTrace):
    """Build more nodes into ``trace``'s graph (hash-consed with its own: a value that is already
    there, such as one that depends on the parameters alone, is the same node)."""
    global _TABLE
    outer, _TABLE = _TABLE, trace.table
    try:
        yield
    finally:
        _TABLE = outer


# ------------------------------------------------------------------------------- evaluation
def evaluate(roots: dict, leaves) -> dict:
    """Evaluate nodes with numpy (a reference interpreter of the graph, used by the tests):
    ``leaves(kind, index)`` gives each leaf's value."""
    memo: dict = {}

    def ev(e):
        if not isinstance(e, Expr):
            return e
        if e.id in memo:
            return memo[e.id]
        stack = [(e, False)]
        while stack:
            n, ready = stack.pop()
            if n.id in memo:
                continue
            if n.op in LEAVES:
                memo[n.id] = leaves(n.op, n.args[0] if n.args else 0)
                continue
            kids = [a for a in n.args if isinstance(a, Expr) and a.id not in memo]
            if kids and not ready:
                stack.append((n, True))
                stack.extend((k, False) for k in kids)
                continue
            vals = [memo[a.id] if isinstance(a, Expr) else a for a in n.args]
            memo[n.id] = _apply(n.op, vals)
        return memo[e.id]

    return {k: ev(v) for k, v in roots.items()}


def _apply(op, vals):
    with np.errstate(all="ignore"):
        if op == "where":
            return np.where(vals[0], vals[1], vals[2])
        if op in ("and", "or"):
            return np.logical_and(*vals) if op == "and" else np.logical_or(*vals)
        if op == "not":
            return np.logical_not(vals[0])
        if op in ("min", "max"):
            return (np.minimum if op == "min" else np.maximum)(*vals)
        if op == "square":
            return np.square(vals[0])
        name = {v[0]: k for k, v in _UFUNCS.items()}.get(op)
        if name is None:
            name = {"add": "add", "sub": "subtract", "mul": "multiply", "div": "true_divide", "neg": "negative",
                    "pow": "power", "mod": "remainder", "abs": "absolute"}[op]
        return getattr(np, name)(*vals)

