"""Derivatives of a diagram: the right-hand side and outputs of its trace, differentiated exactly.

The function is ``f(t, x, u, p) = [ẋ; y]``: ``ẋ`` the derivatives of the continuous states, ``y``
the output channels (in their units); the knowns are ``v = [x; u; p]``: the continuous states, the
system inputs (in their declared units) and every parameter element but switches (``choices``:
integers in the FMU).  Sampled (discrete) states are
held at the values given: they are constants here, as they are between sample hits.

:func:`derivative_graph` builds ``f``, its tangent ``J·v̇`` (forward mode) and its adjoint ``wᵀ·J``
(reverse mode) as nodes of the trace's own graph (:mod:`robofish.codegen.ad`), and the structural
sparsity of ``J`` read off the tangent graph.  :func:`c_sources` writes them as C (``rf_f``,
``rf_jvp``, ``rf_vjp``, ``rf_jacobian`` and the sparsity tables) for a native FMU or a solver;
:class:`Derivatives` calls them in process, compiled (``backend="c"``) or through the numpy
reference interpreter of the graph (``backend="numpy"``, :func:`robofish.codegen.trace.evaluate`).
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass, field

import numpy as np

from . import ad
from .c_emit import PRELUDE, c_const, emit_statements
from .trace import DiagramTrace, Expr, evaluate, extending, leaf, node, switch_values, trace_layout


@dataclass
class Variable:
    """One component of the knowns or of ``f``: its name (as the FMU names it), unit and where it
    lives (``kind``: x, y or par, and the index; ``scale``: value in ``unit`` = leaf · scale)."""

    name: str
    unit: str
    kind: str
    index: int
    scale: float = 1.0


def element_names(key: str, size: int, scalar: bool) -> list[str]:
    """``body.V`` of size 3 -> ``body.V[0..2]`` (the FMU's structured names, 0-based)."""
    return [key] if scalar else [f"{key}[{i}]" for i in range(size)]


def variables(layout) -> dict:
    """The named parts of ``v`` and ``f``: states, inputs, params; derivatives, outputs."""
    d = layout.diagram
    states = [Variable(n, s.unit, "x", layout.state_offset[(bname, s.name)] + i)
              for bname, b in layout.blocks.items() for s in b.states
              for i, n in enumerate(element_names(f"{bname}.{s.name}", s.size, s.size == 1))]
    inputs = [Variable(n, si.unit, "y", layout.input_index[n], layout.input_scale[n]) for n, si in d.inputs.items()]
    params = [Variable(n, decl.unit, "par", off + i)  # switches (choices) are integers, not knowns
              for (bname, pname), off in layout.par_offset.items()
              for decl in [layout.blocks[bname].param(pname)] if not decl.choices
              for i, n in enumerate(element_names(f"{bname}.{pname}", decl.size, decl.scalar))]
    derivs = [Variable(f"der({s.name})", f"{s.unit}/s" if s.unit != "1" else "1/s", "x", s.index) for s in states]
    outputs = [Variable(n, so.unit, "y", layout.channels[n][0], layout.channels[n][1]) for n, so in d.outputs.items()]
    return {"states": states, "inputs": inputs, "params": params, "derivatives": derivs, "outputs": outputs}


@dataclass
class DerivativeGraph:
    """``f``, its tangent and its adjoint as roots of one graph (see the module docstring)."""

    trace: DiagramTrace
    knowns: list            # Variable per component of v: states, inputs, params
    unknowns: list          # Variable per component of f: derivatives, outputs
    n_states: int
    n_inputs: int
    f: list = field(default_factory=list)        # node per component of f
    tangent: list = field(default_factory=list)  # node per component of f: J · dir[0..nv)
    adjoint: list = field(default_factory=list)  # node per component of v: dir[0..nf) · J
    sparsity: list = field(default_factory=list)  # per row of J: the columns it structurally depends on

    @property
    def shape(self) -> tuple:
        return len(self.unknowns), len(self.knowns)


def derivative_graph(layout, trace: DiagramTrace | None = None) -> DerivativeGraph:
    """``f``, ``J·dir`` and ``dirᵀ·J`` of ``layout`` built into ``trace``'s graph (default: a new trace
    without the sampled updates), and J's structural sparsity."""
    trace = trace_layout(layout, updates=False) if trace is None else trace
    names = variables(layout)
    knowns = names["states"] + names["inputs"] + names["params"]
    unknowns = names["derivatives"] + names["outputs"]
    g = DerivativeGraph(trace, knowns, unknowns, len(names["states"]), len(names["inputs"]))
    column = {(v.kind, v.index): (k, v.scale) for k, v in enumerate(knowns)}
    with extending(trace):
        for v in names["derivatives"]:
            g.f.append(trace.derivs[v.index])
        for v in names["outputs"]:
            y = trace.outputs.get(v.index, leaf("y", v.index))
            g.f.append(node("mul", y, v.scale))

        def tangent_of(a):  # leaf -> its tangent: dir[k] (times the input's unit scale)
            hit = column.get((a.op, a.args[0] if a.args else 0))
            if hit is None:
                return 0.0
            k, scale = hit
            return node("mul", leaf("dir", k), scale)

        roots = {i: r for i, r in enumerate(g.f)}
        tan = ad.forward(roots, tangent_of)
        g.tangent = [tan[i] for i in range(len(g.f))]
        adj = ad.reverse(roots, {i: leaf("dir", i) for i in range(len(g.f))})
        by_leaf = {(a.op, a.args[0] if a.args else 0): v for a, v in adj.values()}
        g.adjoint = [node("mul", by_leaf.get((v.kind, v.index), 0.0), v.scale) for v in knowns]
        # the sparsity with the switches at the layout's values (a branch they turn off is no dependency)
        switches = switch_values(layout)
        fixed = ad.substitute(roots, lambda a: switches.get(a.args[0]) if a.op == "par" else None)
        reach = ad.reached_leaves(ad.forward(fixed, tangent_of), "dir")
    g.sparsity = [reach[i] for i in range(len(g.f))]
    return g


# ----------------------------------------------------------------------------------- C
_HEADER = """/* generated by robofish.codegen.derivatives from diagram {name!r}: do not edit.
   f = [der(continuous states); output channels] of v = [continuous states; inputs; parameters];
   x, y, par: the model's arrays (y holds the system inputs in port units), discrete states held. */
#ifndef RF_DERIV_H
#define RF_DERIV_H
#define RF_DERIV_NF {nf}   /* rows of J: {nd} derivatives, then {no} outputs */
#define RF_DERIV_NV {nv}   /* columns of J: {ns} states, {ni} inputs, then {np} parameters */
#define RF_DERIV_NNZ {nnz} /* structural non-zeros of J */
extern const int RF_JAC_ROWPTR[{nf1}], RF_JAC_COLS[{nnzd}]; /* J's sparsity, compressed rows */
extern const int RF_KNOWN_INDEX[{nvd}]; /* per column: its index in x (states), y (inputs) or par */
extern const double RF_KNOWN_SCALE[{nvd}]; /* per column: y = u * scale (inputs; 1 otherwise) */
void rf_f(double t, const double *x, const double *y, const double *par, double *f);
/* jv = J v (v: RF_DERIV_NV, jv: RF_DERIV_NF) */
void rf_jvp(double t, const double *x, const double *y, const double *par, const double *v, double *jv);
/* vj = w^T J (w: RF_DERIV_NF, vj: RF_DERIV_NV) */
void rf_vjp(double t, const double *x, const double *y, const double *par, const double *w, double *vj);
/* J (RF_DERIV_NF x RF_DERIV_NV, row-major; zero outside the sparsity), one tangent per column */
void rf_jacobian(double t, const double *x, const double *y, const double *par, double *J);
#endif
"""

_JACOBIAN = r"""
/* columns that share no row are seeded together, one tangent per group; group c's entries
   RF_GROUP_PTR[c] .. RF_GROUP_PTR[c + 1] - 1 are (row RF_GROUP_ROW[k], column RF_GROUP_COL[k]) */
void rf_jacobian(double t, const double *x, const double *y, const double *par, double *J)
{
    double v[RF_DERIV_NV + 1], jv[RF_DERIV_NF + 1];
    for (int i = 0; i < RF_DERIV_NF * RF_DERIV_NV; ++i) J[i] = 0.0;
    for (int c = 0; c < RF_NGROUPS; ++c) {
        for (int j = 0; j < RF_DERIV_NV; ++j) v[j] = RF_GROUP_OF[j] == c ? 1.0 : 0.0;
        rf_jvp(t, x, y, par, v, jv);
        for (int k = RF_GROUP_PTR[c]; k < RF_GROUP_PTR[c + 1]; ++k)
            J[RF_GROUP_ROW[k] * RF_DERIV_NV + RF_GROUP_COL[k]] = jv[RF_GROUP_ROW[k]];
    }
}
"""


def column_groups(sparsity: list, n_columns: int) -> list:
    """Column -> group: greedy, columns in order of decreasing fill, each in the first group none of
    whose columns shares a row with it (so one tangent per group gives every column's entries)."""
    rows_of = [set() for _ in range(n_columns)]
    for i, cols in enumerate(sparsity):
        for j in cols:
            rows_of[j].add(i)
    group = [0] * n_columns
    used: list = []  # per group: the rows its columns touch
    for j in sorted(range(n_columns), key=lambda j: -len(rows_of[j])):
        c = next((c for c, rows in enumerate(used) if not rows & rows_of[j]), len(used))
        if c == len(used):
            used.append(set())
        used[c] |= rows_of[j]
        group[j] = c
    return group


def _load(kind, i):  # the C functions' arguments: t, x, y, par and d (the direction or weights)
    return "t" if kind == "t" else f"{'d' if kind == 'dir' else kind}[{i}]"


def _table(ctype, name, values, static: bool = False) -> str:
    values = list(values) or [0]
    body = ", ".join(c_const(v) if ctype == "double" else str(int(v)) for v in values)
    return f"{'static ' if static else ''}const {ctype} {name}[{len(values)}] = {{{body}}};"


def c_sources(layout, graph: DerivativeGraph | None = None) -> dict:
    """``{"rf_deriv.h": ..., "rf_deriv.c": ...}``: ``f``, its tangent and adjoint, the Jacobian and
    its sparsity as C (see the header's comments for the calling convention)."""
    g = derivative_graph(layout) if graph is None else graph
    nf, nv = g.shape
    rowptr = np.cumsum([0] + [len(r) for r in g.sparsity])
    head = _HEADER.format(name=layout.diagram.name, nf=nf, nd=g.n_states, no=nf - g.n_states, nv=nv, ns=g.n_states,
                          ni=g.n_inputs, np=nv - g.n_states - g.n_inputs, nnz=int(rowptr[-1]), nf1=nf + 1,
                          nnzd=max(int(rowptr[-1]), 1), nvd=max(nv, 1))

    def function(name, vec, out, roots):
        body = emit_statements({f"{out}[{i}]": r for i, r in enumerate(roots)}, _load)
        arg = f", const double *d" if vec else ""
        return (f"void {name}(double t, const double *x, const double *y, const double *par{arg}, double *{out})\n"
                f"{{\n    (void)t; (void)x; (void)y; (void)par;{' (void)d;' if vec else ''}\n{body}\n}}\n")

    groups = column_groups(g.sparsity, nv)
    n_groups = max(groups, default=-1) + 1
    entries = sorted((groups[j], i, j) for i, cols in enumerate(g.sparsity) for j in cols)
    group_ptr = np.searchsorted([c for c, _, _ in entries], np.arange(n_groups + 1))
    body = ["#include <math.h>", '#include "rf_deriv.h"', PRELUDE, f"#define RF_NGROUPS {n_groups}",
            _table("int", "RF_GROUP_OF", groups, True), _table("int", "RF_GROUP_PTR", group_ptr, True),
            _table("int", "RF_GROUP_ROW", [i for _, i, _ in entries], True),
            _table("int", "RF_GROUP_COL", [j for _, _, j in entries], True),
            _table("int", "RF_JAC_ROWPTR", rowptr), _table("int", "RF_JAC_COLS", [c for r in g.sparsity for c in r]),
            _table("int", "RF_KNOWN_INDEX", [v.index for v in g.knowns]),
            _table("double", "RF_KNOWN_SCALE", [v.scale for v in g.knowns]),
            function("rf_f", False, "f", g.f), function("rf_jvp", True, "jv", g.tangent),
            function("rf_vjp", True, "vj", g.adjoint), _JACOBIAN]
    return {"rf_deriv.h": head, "rf_deriv.c": "\n".join(body)}


# ---------------------------------------------------------------------------- in process
class Derivatives:
    """``f``, ``J v``, ``wᵀ J`` and ``J`` of a layout at (t, x, u, p), compiled or in numpy.

    ``x``: the whole state vector (``layout.x_size``; its discrete states are held), ``u``: the
    system inputs in their declared units (``len(layout.diagram.inputs)``), ``p``: the parameter
    vector (``layout.par_size``); ``v`` and ``w`` are ordered as :attr:`knowns` and :attr:`unknowns`."""

    def __init__(self, layout, backend: str = "c"):
        if backend not in ("c", "numpy"):
            raise ValueError(f"backend must be 'c' or 'numpy', got {backend!r}")
        self.layout, self.backend = layout, backend
        self.graph = g = derivative_graph(layout)
        self.knowns, self.unknowns = g.knowns, g.unknowns
        self.shape = g.shape
        self._lib = None
        if backend == "c":
            from .toolchain import shared_library

            self._lib = lib = shared_library(c_sources(layout, g), tag="deriv")
            for fn in ("rf_f", "rf_jvp", "rf_vjp", "rf_jacobian"):
                getattr(lib, fn).restype = None

    @property
    def sparsity(self) -> np.ndarray:
        """The structural sparsity of J: a boolean (rows, columns) array."""
        S = np.zeros(self.shape, dtype=bool)
        for i, cols in enumerate(self.graph.sparsity):
            S[i, cols] = True
        return S

    def signals(self, u) -> np.ndarray:
        """The signal vector y with the system inputs ``u`` in place (port units)."""
        L = self.layout
        u = np.asarray(u, dtype=float)
        y = np.zeros((L.y_size,) + u.shape[1:])
        for k, v in enumerate(self.knowns[self.graph.n_states:self.graph.n_states + self.graph.n_inputs]):
            y[v.index] = u[k] * v.scale
        return y

    def displacement(self, v):
        """The changes (dx, du, dp) of the whole state, input and parameter vectors that a change
        ``v`` of the knowns means (``v`` may carry trailing batch axes)."""
        v = np.asarray(v, dtype=float)
        L, g = self.layout, self.graph
        out = [np.zeros((n,) + v.shape[1:]) for n in (L.x_size, g.n_inputs, L.par_size)]
        for k, var in enumerate(self.knowns):
            part = 0 if k < g.n_states else 1 if k < g.n_states + g.n_inputs else 2
            out[part][var.index if part != 1 else k - g.n_states] = v[k]
        return tuple(out)

    def values(self, x, u, p) -> np.ndarray:
        """The knowns v at (x, u, p)."""
        g = self.graph
        x, u, p = (np.asarray(a, dtype=float) for a in (x, u, p))
        return np.array([x[var.index] if k < g.n_states else u[k - g.n_states] if k < g.n_states + g.n_inputs
                         else p[var.index] for k, var in enumerate(self.knowns)])

    # numpy path: leaves may carry a trailing batch axis (many points at once)
    def _numpy(self, roots, t, x, u, p, d=None):
        y = self.signals(u)
        arrays = {"x": np.asarray(x, dtype=float), "y": y, "par": np.asarray(p, dtype=float)}
        if d is not None:
            arrays["dir"] = np.asarray(d, dtype=float)

        def leaves(kind, i):
            return t if kind == "t" else arrays[kind][i]
        vals = evaluate(dict(enumerate(roots)), leaves)
        shape = np.broadcast_shapes(*[np.shape(a)[1:] for a in arrays.values()], np.shape(t))
        return np.array([np.broadcast_to(vals[i], shape) for i in range(len(roots))], dtype=float)

    def _c(self, fn, t, x, u, p, d, n_out):
        P = ctypes.POINTER(ctypes.c_double)

        def arr(a, n):
            a = np.ascontiguousarray(a, dtype=float)
            if a.shape != (n,):
                raise ValueError(f"expected {n} values, got shape {a.shape}")
            return a
        L = self.layout
        x, y, p = arr(x, L.x_size), arr(self.signals(u), L.y_size), arr(p, L.par_size)
        out = np.zeros(n_out)
        args = [ctypes.c_double(float(t)), x.ctypes.data_as(P), y.ctypes.data_as(P), p.ctypes.data_as(P)]
        keep = [x, y, p]
        if d is not None:
            d = np.ascontiguousarray(d, dtype=float)
            keep.append(d)
            args.append(d.ctypes.data_as(P))
        getattr(self._lib, fn)(*args, out.ctypes.data_as(P))
        return out

    def f(self, t, x, u, p) -> np.ndarray:
        """[der(continuous states); outputs]."""
        if self._lib is None:
            return self._numpy(self.graph.f, t, x, u, p)
        return self._c("rf_f", t, x, u, p, None, self.shape[0])

    def jvp(self, t, x, u, p, v) -> np.ndarray:
        """J v (forward mode)."""
        if self._lib is None:
            return self._numpy(self.graph.tangent, t, x, u, p, v)
        return self._c("rf_jvp", t, x, u, p, self._check(v, self.shape[1]), self.shape[0])

    def vjp(self, t, x, u, p, w) -> np.ndarray:
        """wᵀ J (reverse mode)."""
        if self._lib is None:
            return self._numpy(self.graph.adjoint, t, x, u, p, w)
        return self._c("rf_vjp", t, x, u, p, self._check(w, self.shape[0]), self.shape[1])

    def jacobian(self, t, x, u, p, columns=None) -> np.ndarray:
        """J = ∂f/∂v, (rows, columns); ``columns``: only those knowns (indices), one tangent each
        (e.g. ``range(n_states + n_inputs)`` for A, B, C, D without the parameters)."""
        nf, nv = self.shape
        if columns is not None:
            cols = np.asarray(list(columns), dtype=int)
            if self._lib is None:
                return self._numpy(self.graph.tangent, t, x, u, p, np.eye(max(nv, 1))[:nv][:, cols]).reshape(nf, len(cols))
            eye = np.eye(nv)
            return np.array([self._c("rf_jvp", t, x, u, p, eye[j], nf) for j in cols]).reshape(len(cols), nf).T
        if self._lib is None:
            return self._numpy(self.graph.tangent, t, x, u, p, np.eye(max(nv, 1))[:nv]).reshape(nf, nv)
        return self._c("rf_jacobian", t, x, u, p, None, nf * nv).reshape(nf, nv)

    @staticmethod
    def _check(v, n):
        v = np.asarray(v, dtype=float)
        if v.shape != (n,):
            raise ValueError(f"expected {n} values, got shape {v.shape}")
        return v
