"""The C backend: a traced diagram written as C.

Two products from one trace (:func:`robofish.codegen.trace.trace_layout`):

* :func:`model_sources` — a one-member model (``rf_model.h`` / ``rf_model.c``): the state as a plain
  struct and ``rf_init``, ``rf_refresh``, ``rf_advance_to``, which step exactly as
  :meth:`robofish.simulator.Simulator.advance_to` does (sample hits, fixed RK4 steps of ``dt`` plus a
  remainder, unit-norm renormalisation, divergence detection).  Native FMUs wrap it.
* :func:`batch_library` — the same model compiled into a shared library with batch entry points of the
  numba glue's contract (``advance``, ``all_outputs``), which ``Simulator(backend="c")`` calls.

Both step with ``rf_rk4_step``, the whole RK4 step traced as one graph (:mod:`robofish.codegen.step`)
and written as straight-line code; values of the parameters alone are computed once per advance
(``rf_invariants``).  The batch library's build (AVX2) packs the isomorphic parts of one member into
4-lane vectors (:mod:`robofish.codegen.slp`).

The arithmetic is the kernels' own, in the kernels' order: no reassociation, no fast-math, no FMA
contraction, so results agree with the numpy path to rounding (and packed lanes have the scalar
bits; libmvec's calls differ from libm's in the last ulp).
"""
from __future__ import annotations

import ctypes
import hashlib
import math
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from robofish.codegen import CodegenError, slp
from robofish.codegen.trace import LEAVES, Expr, trace_layout
from robofish.io import cache_dir

CFLAGS = ["-O2", "-fno-math-errno", "-fPIC", "-std=c99"]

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
#: (grouping sqrt, one instruction, measured slower: the packing costs more than it saves)
_LIBMVEC = {"sin", "cos", "tan", "asin", "acos", "atan", "atan2", "exp", "log", "sinh", "cosh", "tanh"}
VECTOR_CALLS = _LIBMVEC

#: the 4-lane helpers the grouped calls use (libmvec through ``omp declare simd``; see vector_flags)
VECTOR_PRELUDE = "".join(
    f"#pragma omp declare simd notinbranch\ndouble {f}(double{', double' if f == 'atan2' else ''});\n"
    for f in sorted(_LIBMVEC)) + "".join(
    f"static inline void rf_v4_{f}(double *restrict o, const double *restrict a"
    f"{', const double *restrict b' if f == 'atan2' else ''})\n"
    f"{{\n#pragma omp simd simdlen(4)\n    for (int i = 0; i < 4; ++i) o[i] = {f}(a[i]{', b[i]' if f == 'atan2' else ''});\n}}\n"
    for f in sorted(VECTOR_CALLS))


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


def _grouped_order(nodes):
    """``nodes`` rescheduled so that independent calls of one libm function become ready together:
    everything cheap is computed as early as it can be, the calls only when nothing cheap is left.
    Returns a list of nodes and of lists (a group of up to 4 calls of one function)."""
    ids = {n.id for n in nodes}
    waiting = {n.id: sum(1 for a in n.args if isinstance(a, Expr) and a.id in ids) for n in nodes}
    users: dict = {}
    for n in nodes:
        for a in n.args:
            if isinstance(a, Expr) and a.id in ids:
                users.setdefault(a.id, []).append(n)
    cheap = [n for n in nodes if waiting[n.id] == 0 and n.op not in VECTOR_CALLS]
    calls = [n for n in nodes if waiting[n.id] == 0 and n.op in VECTOR_CALLS]
    out = []

    def done(n):
        for u in users.get(n.id, ()):
            waiting[u.id] -= 1
            if waiting[u.id] == 0:
                (calls if u.op in VECTOR_CALLS else cheap).append(u)

    while cheap or calls:
        while cheap:
            n = cheap.pop(0)
            out.append(n)
            done(n)
        by_op: dict = {}
        for n in calls:
            by_op.setdefault(n.op, []).append(n)
        calls = []
        for op, group in by_op.items():
            for i in range(0, len(group), 4):
                out.append(group[i:i + 4] if len(group[i:i + 4]) > 1 else group[i])
            for n in group:
                done(n)
    return out


def emit_statements(roots: dict, load, indent: str = "    ", prefix: str = "v", vector_calls: bool = False,
                    seeds=(), invariants=None, sizes=None, cluster_calls: bool = False) -> str:
    """C statements that compute every root into the C lvalue named by its key.

    ``load(kind, index)`` returns the C expression of a leaf: kind is ``x``, ``par``, ``y``, ``t`` or
    ``normal`` (index: the draw number).  Every inner node becomes one ``const`` temporary; the stores
    come last, so a root may overwrite an array its expression reads.  ``vector_calls``: independent
    calls of one libm function are made together, four per 4-lane libmvec call (the code then needs
    :data:`VECTOR_PRELUDE` and :data:`VECTOR_FLAGS`); each result is the function's value at its own
    argument, so only the last-ulp accuracy of libmvec differs from scalar libm.  ``seeds`` (with
    ``vector_calls``): groups of nodes to compute side by side in vector lanes, extended down their
    isomorphic operands (:mod:`robofish.codegen.slp`; the code then needs its PRELUDE too).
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
        items = _grouped_order(nodes)
    elif cluster_calls:  # the same order, each call on its own (a lane loop vectorises each one)
        items = [n for item in _grouped_order(nodes) for n in (item if isinstance(item, list) else [item])]
    else:
        items = nodes
    lines = []
    for item in items:
        if isinstance(item, slp.Pack):
            lines.append(indent + slp.emit_pack(item, home, ref, c_const, prefix, hoist, sizes))
            continue
        if isinstance(item, list):
            op, k = item[0].op, item[0].id
            lanes = item + [item[0]] * (4 - len(item))  # a full vector: spare lanes repeat the first
            ins = [[ref(n.args[j]) for n in lanes] for j in range(len(item[0].args))]
            names = [f"{prefix}a{k}_{j}" for j in range(len(ins))]
            for name, vals in zip(names, ins):
                lines.append(f"{indent}const double {name}[4] = {{{', '.join(vals)}}};")
            lines.append(f"{indent}double {prefix}o{k}[4];")
            lines.append(f"{indent}rf_v4_{op}({prefix}o{k}, {', '.join(names)});")
            for i, n in enumerate(item):
                lines.append(f"{indent}const double {prefix}{n.id} = {prefix}o{k}[{i}];")
            continue
        n = item
        ctype = "int" if n.is_bool else "double"
        lines.append(f"{indent}const {ctype} {prefix}{n.id} = {_expression(n, ref)};")
    for lvalue, v in roots.items():
        lines.append(f"{indent}{lvalue} = {ref(v)};")
    return "\n".join(lines)


def _array(name, ctype, values) -> str:
    values = list(values) or [0]
    body = ", ".join(c_const(v) if ctype == "double" else str(int(v)) for v in values)
    return f"static const {ctype} {name}[{len(values)}] = {{{body}}};"


def _dim(n: int) -> int:
    return max(int(n), 1)


def _scalar_load(arrays):
    def load(kind, i):
        if kind == "t":
            return "t"
        if kind == "normal":
            return f"rf_normal(seed, key, sample, {int(i)}u)"
        return f"{arrays[kind]}[{i}]"
    return load


def _noise_source(trace) -> str:
    if not any(u.states for u in trace.updates):
        return ""
    try:
        from robofish import noise
    except ImportError:  # pragma: no cover
        raise CodegenError("the diagram draws noise but robofish.noise is missing") from None
    return noise.C_SOURCE


def _functions(layout, trace, vector: bool = False) -> str:
    """The diagram's static C functions: outputs, derivatives, one update per sampled block
    (``vector``: libm calls grouped into 4-lane libmvec calls, see :func:`emit_statements`)."""
    parts = [PRELUDE, VECTOR_PRELUDE + slp.PRELUDE + slp.call_prelude(VECTOR_CALLS) if vector else "",
             _noise_source(trace)]
    load = _scalar_load({"x": "x", "par": "par", "y": "y"})
    seeds = slp.seed_groups(layout, trace) if vector else ()
    sizes = {"x": layout.x_size, "y": layout.y_size, "par": layout.par_size}
    inv = slp.Invariants(vector)
    outs = {f"y[{i}]": v for i, v in sorted(trace.outputs.items())
            if not (isinstance(v, Expr) and v.op == "y" and v.args[0] == i)}
    outputs = ("static void rf_outputs(double t, const double *x, double *y, const double *par, const rf_inv *inv)\n"
               "{\n    (void)t; (void)x; (void)par; (void)inv;\n"
               + emit_statements(outs, load, vector_calls=vector, seeds=seeds, invariants=inv, sizes=sizes) + "\n}\n")
    step = _step_function(layout, trace, load, vector, seeds, inv, sizes)
    diagnosis = _diagnosis_function(layout, trace, load, inv)
    parts += [inv.source(), outputs, step, diagnosis]  # the invariants of all three, known once they are written
    for k, up in enumerate(trace.updates):
        news = {f"x[{i}]": v for i, v in sorted(up.states.items())
                if not (isinstance(v, Expr) and v.op == "x" and v.args[0] == i)}
        parts.append(f"/* {up.block}: every {up.period!r} s from {up.offset!r} s */\n"
                     f"static void rf_update_{k}(double t, double *x, const double *y, const double *par, "
                     "uint64_t seed, uint64_t sample)\n{\n"
                     f"    const uint64_t key = {_block_key(up.block)}u;\n"
                     "    (void)t; (void)y; (void)par; (void)seed; (void)sample; (void)key;\n"
                     + emit_statements(news, load) + "\n}\n")
    return "\n".join(parts)


def _step_function(layout, trace, load, vector, seeds, inv, sizes) -> str:
    """``rf_rk4_step``: one RK4 step of h from t as straight-line code (:mod:`robofish.codegen.step`);
    0 ok, 1 non-finite (x is then left as it was)."""
    from robofish.codegen.step import rk4_step

    g = rk4_step(layout, trace)
    if vector:  # the diagram's groups at every stage, and the stage updates of vector states
        seeds = [(tier, tuple(memo.get(n.id, n) for n in grp)) for memo in g.stages for tier, grp in seeds]
        seeds += [grp for states in g.stage_states for grp in slp.state_groups(layout, states)]
    roots = {f"xt[{i}]": v for i, v in enumerate(g.new_state)}
    body = emit_statements(roots, lambda kind, i: "h" if kind == "h" else load(kind, i), vector_calls=vector,
                           seeds=seeds, invariants=inv, sizes=sizes)
    return ("/* One fixed-step RK4 step of h from t (as robofish.integrators.advance); 0 ok, 1 non-finite */\n"
            "static int rf_rk4_step(double t, double h, double *x, const double *y, const double *par, "
            "const rf_inv *inv)\n{\n    (void)t; (void)h; (void)y; (void)par; (void)inv;\n    double xt[RF_NX];\n"
            + body + "\n    for (int i = 0; i < RF_NX; ++i) if (!isfinite(xt[i])) return 1;\n"
            "    for (int i = 0; i < RF_NX; ++i) x[i] = xt[i];\n    return 0;\n}\n")


def _diagnosis_function(layout, trace, load, inv) -> str:
    """``rf_diagnose``: which block's outputs or derivatives turn non-finite first in the RK4 step of
    h from t, checked as :meth:`robofish.simulator.Simulator._diagnose` does (each stage: every
    block's output ports in evaluation order, then every block's derivatives; then the new state),
    and the descriptions it returns an index into.  One stage is generated and run four times; it
    runs only after a failure, so it is compiled for size and speed of compilation."""
    import json
    from robofish.codegen.trace import extending, node

    checks = []  # (description, nodes that must all be finite), for one stage at state x and time t
    for bname in layout.order:
        b = layout.blocks[bname]
        for q in b.outputs:
            off = layout.out_offset[(bname, q.name)]
            checks.append((f"{bname}.{q.name} ({type(b).__name__})", [trace.outputs.get(off + i) for i in range(q.size)]))
    for bname in layout.order:
        b = layout.blocks[bname]
        if b.states:
            ks = [trace.derivs[layout.state_offset[(bname, st.name)] + i] for st in b.states for i in range(st.size)]
            checks.append((f"derivative of {bname} ({type(b).__name__})", ks))
    roots = {f"k[{i}]": v for i, v in sorted(trace.derivs.items())}
    with extending(trace):
        for i, (_, nodes) in enumerate(checks):
            bad = None
            for v in nodes:
                if isinstance(v, Expr):
                    nb = node("not", node("isfinite", v))
                    bad = nb if bad is None else node("or", bad, nb)
            if bad is not None:
                roots[f"bad[{i}]"] = bad
    states = [(f"the state of {bn}.{sn}", off, layout.state_decl(f"{bn}.{sn}")[1].size)
              for (bn, sn), off in layout.state_offset.items()]
    names = [f"{bn}.{sn}[{i}]" for (bn, sn), off in layout.state_offset.items()
             for i in range(layout.state_decl(f"{bn}.{sn}")[1].size)]
    body = emit_statements(roots, load, invariants=inv)
    n, ns = len(checks), len(states)
    descriptions = [d for d, _ in checks] + [d for d, _, _ in states]
    state_checks = "".join(f"    for (int i = {off}; i < {off + size}; ++i) if (!isfinite(xn[i])) return {n + j};\n"
                           for j, (_, off, size) in enumerate(states))
    return (f"static const char *const RF_CHECKS[{_dim(len(descriptions))}] = {{"
            + ", ".join(map(json.dumps, descriptions)) + "};\n"
            f"static const char *const RF_STATE_NAMES[{_dim(len(names))}] = {{" + ", ".join(map(json.dumps, names)) + "};\n"
            "__attribute__((cold, optimize(\"O1\")))\n"
            "static int rf_diagnose_stage(double t, const double *x, const double *y, const double *par, const rf_inv *inv,"
            " double *k)\n{\n    (void)t; (void)x; (void)y; (void)par; (void)inv;\n"
            f"    int bad[{_dim(n)}] = {{0}};\n" + body
            + f"\n    for (int i = 0; i < {n}; ++i) if (bad[i]) return i;\n    return -1;\n}}\n\n"
            "/* which of RF_CHECKS fails first in the RK4 step of h from t, stage by stage (as Simulator._diagnose); -1 if none */\n"
            "static int rf_diagnose(double t, double h, const double *x, const double *y, const double *par, const rf_inv *inv)\n"
            "{\n    double k[4][RF_NX + 1], xs[RF_NX + 1], xn[RF_NX + 1];\n"
            "    static const double c[4] = {0.0, 0.5, 0.5, 1.0};\n"
            "    for (int s = 0; s < 4; ++s) {\n"
            "        for (int i = 0; i < RF_NX; ++i) xs[i] = s ? x[i] + (c[s] * h) * k[s - 1][i] : x[i];\n"
            "        const int bad = rf_diagnose_stage(s ? t + c[s] * h : t, xs, y, par, inv, k[s]);\n"
            "        if (bad >= 0) return bad;\n    }\n"
            "    for (int i = 0; i < RF_NX; ++i) xn[i] = x[i] + (h / 6.0) * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);\n"
            + state_checks + "    return -1;\n}\n")


def _block_key(name: str) -> int:
    try:
        from robofish.noise import block_key
    except ImportError:  # pragma: no cover - before the noise module existed
        return 0
    return int(block_key(name)) & 0xFFFFFFFFFFFFFFFF


# ----------------------------------------------------------------------------- the model
_HEADER = """/* generated by robofish.codegen.c from diagram {name!r}: do not edit */
#ifndef RF_MODEL_H
#define RF_MODEL_H
#include <stdint.h>

#define RF_NX {nx}        /* states, continuous and discrete */
#define RF_NY {ny}        /* signals: system inputs (port units), then block outputs */
#define RF_NPAR {npar}    /* parameters */
#define RF_NU {nu}        /* system inputs (declared units) */
#define RF_NSAMPLERS {ns} /* sampled blocks */
#define RF_EVENTS_AT_END {ev} /* 1: rf_advance_to(t_end) also takes the sample hits due at t_end; 0: the next call does */

typedef struct rf_model {{
    double t, dt;                    /* time [s]; fixed RK4 step [s] */
    double x[{dx}], y[{dy}], par[{dpar}], u[{du}];
    int64_t next_hit[{dns}];          /* per sampled block: index of its next sample */
    uint64_t seed;                   /* noise seed */
    int failed;                      /* 1 once the state turned non-finite */
    double fail_time;                /* start of the step that failed */
}} rf_model;

void rf_init(rf_model *m);
void rf_refresh(rf_model *m);
int rf_advance_to(rf_model *m, double t_end);
/* after a failure: the first non-finite block of the failing step, as the simulator names it */
void rf_failure_cause(const rf_model *m, char *buf, int n);
#endif
"""

_RUNTIME = r"""
static void rf_inputs(const double *u, double *y)
{
    for (int i = 0; i < RF_NU; ++i) y[RF_UINDEX[i]] = u[i] * RF_USCALE[i];
}

/* n steps of h from t0 on one member; outputs refreshed at the end (failed members are left alone) */
static void rf_integrate(double t0, double h, int64_t n, double *x, double *y, const double *par,
                         int *failed, double *fail_time)
{
    if (*failed) return;
    rf_inv inv;
    rf_invariants(par, &inv);
    for (int64_t s = 0; s < n; ++s) {
        const double t = t0 + s * h;
        if (rf_rk4_step(t, h, x, y, par, &inv)) { *failed = 1; *fail_time = t; break; }
    }
    rf_outputs(t0 + n * h, x, y, par, &inv);
}

void rf_init(rf_model *m)
{
    memset(m, 0, sizeof *m);
    m->dt = 1e-3;
    memcpy(m->x, RF_X0, sizeof m->x);
    memcpy(m->par, RF_PAR0, sizeof m->par);
    memcpy(m->u, RF_U0, sizeof m->u);
    rf_refresh(m);
}

void rf_refresh(rf_model *m)
{
    rf_inv inv;
    rf_invariants(m->par, &inv);
    rf_inputs(m->u, m->y);
    rf_outputs(m->t, m->x, m->y, m->par, &inv);
}

static double rf_next_event(const rf_model *m)
{
    double next = INFINITY;
    for (int k = 0; k < RF_NSAMPLERS; ++k) {
        const double tk = RF_OFFSET[k] + (double)m->next_hit[k] * RF_PERIOD[k];
        if (tk < next) next = tk;
    }
    return next;
}

/* the updates due now, in declaration order, each followed by a refresh (as Simulator._sample) */
static int rf_sample(rf_model *m)
{
    int updated = 0;
    for (int k = 0; k < RF_NSAMPLERS; ++k) {
        if (RF_OFFSET[k] + (double)m->next_hit[k] * RF_PERIOD[k] <= m->t + 1e-9 * m->dt) {
            updated = 1;
            if (!m->failed) rf_update(k, m->t, m->x, m->y, m->par, m->seed, (uint64_t)m->next_hit[k]);
            m->next_hit[k] += 1;
            rf_refresh(m);
        }
    }
    return updated;
}

void rf_failure_cause(const rf_model *m, char *buf, int n)
{
    if (n <= 0) return;
    buf[0] = 0;
    if (!m->failed) return;
    rf_inv inv;
    rf_invariants(m->par, &inv);
    const int i = rf_diagnose(m->fail_time, m->dt, m->x, m->y, m->par, &inv);
    int j = 0;
    for (int k = 1; k < RF_NX; ++k) if (fabs(m->x[k]) > fabs(m->x[j])) j = k;
    const char *what = i >= 0 ? RF_CHECKS[i] : "the integrator (state overflow)";
    if (RF_NX && fabs(m->x[j]) > 1e6)  /* a blow-up shows as a huge but finite value before the step */
        snprintf(buf, (size_t)n, "%s; before it %s = %.3g", what, RF_STATE_NAMES[j], m->x[j]);
    else
        snprintf(buf, (size_t)n, "%s", what);
}

int rf_advance_to(rf_model *m, double t_end)
{
    const double eps = 1e-9 * m->dt;
    if (RF_NSAMPLERS) rf_sample(m);
    while (m->t < t_end - eps) {
        if (m->failed) break;
        double t_stop = rf_next_event(m);
        if (t_end < t_stop) t_stop = t_end;
        const double span = t_stop - m->t;
        const int64_t n = (int64_t)floor(span / m->dt + 1e-6);
        double rem = span - n * m->dt;
        if (rem < 1e-6 * m->dt) rem = 0.0;
        if (n) { rf_integrate(m->t, m->dt, n, m->x, m->y, m->par, &m->failed, &m->fail_time); m->t = m->t + n * m->dt; }
        if (rem > 0) { rf_integrate(m->t, rem, 1, m->x, m->y, m->par, &m->failed, &m->fail_time); m->t = m->t + rem; }
        m->t = t_stop;
        if (!RF_EVENTS_AT_END && t_stop >= t_end - eps) break;
        if (RF_NSAMPLERS) rf_sample(m);
    }
    return m->failed;
}
"""

_BATCH = r"""
/* Batch entry points with the contract of robofish.integrators.advance / all_outputs:
   X (N, NX), Y (N, NY), PAR (N, NPAR) row-major; rec (n_rec, N, n_probe) */
RF_EXPORT void rf_batch_advance(double t0, double dt, int64_t n_steps, int64_t N, double *X, double *Y,
                                const double *PAR, uint8_t *failed, double *fail_time, double *rec,
                                const int64_t *probe, int64_t n_probe, int64_t step0, int64_t rec_every,
                                int64_t rec_base)
{
    for (int64_t b = 0; b < N; ++b) {
        if (failed[b]) continue;
        double *x = X + b * RF_NX, *y = Y + b * RF_NY;
        const double *par = PAR + b * RF_NPAR;
        rf_inv inv;
        rf_invariants(par, &inv);
        for (int64_t s = 0; s < n_steps; ++s) {
            const double t = t0 + s * dt;
            if (rf_rk4_step(t, dt, x, y, par, &inv)) { failed[b] = 1; fail_time[b] = t; break; }
            if (rec_every > 0 && (step0 + s + 1) % rec_every == 0) {
                rf_outputs(t + dt, x, y, par, &inv);
                double *r = rec + (((step0 + s + 1) / rec_every - rec_base) * N + b) * n_probe;
                for (int64_t i = 0; i < n_probe; ++i) r[i] = y[probe[i]];
            }
        }
        rf_outputs(t0 + n_steps * dt, x, y, par, &inv);
    }
}

RF_EXPORT void rf_batch_outputs(double t, int64_t N, const double *X, double *Y, const double *PAR)
{
    for (int64_t b = 0; b < N; ++b) {
        rf_inv inv;
        rf_invariants(PAR + b * RF_NPAR, &inv);
        rf_outputs(t, X + b * RF_NX, Y + b * RF_NY, PAR + b * RF_NPAR, &inv);
    }
}
"""


def _tables(layout, trace) -> str:
    d = layout.diagram
    names = list(d.inputs)
    lines = [
        _array("RF_X0", "double", layout.initial_state()),
        _array("RF_PAR0", "double", layout.default_params()),
        _array("RF_U0", "double", [d.inputs[n].start for n in names]),
        _array("RF_USCALE", "double", [layout.input_scale[n] for n in names]),
        _array("RF_UINDEX", "int", [layout.input_index[n] for n in names]),
        _array("RF_PERIOD", "double", [u.period for u in trace.updates]),
        _array("RF_OFFSET", "double", [u.offset for u in trace.updates]),
    ]
    return "\n".join(lines)


def _dispatch(trace) -> str:
    cases = "".join(f"    case {k}: rf_update_{k}(t, x, y, par, seed, sample); break;\n"
                    for k in range(len(trace.updates)))
    return ("static void rf_update(int k, double t, double *x, const double *y, const double *par, uint64_t seed,"
            " uint64_t sample)\n{\n    (void)t; (void)x; (void)y; (void)par; (void)seed; (void)sample;\n"
            f"    switch (k) {{\n{cases}    default: break;\n    }}\n}}\n")


def header(layout, events_at_end: bool = True) -> str:
    L = layout
    nu, ns = len(L.diagram.inputs), len(L.discrete_blocks)
    return _HEADER.format(name=L.diagram.name, nx=L.x_size, ny=L.y_size, npar=L.par_size, nu=nu, ns=ns,
                          dx=_dim(L.x_size), dy=_dim(L.y_size), dpar=_dim(L.par_size), du=_dim(nu), dns=_dim(ns),
                          ev=int(bool(events_at_end)))


def model_sources(layout, trace=None, batch: bool = False, vector: bool = False, events_at_end: bool = True) -> dict:
    """``{"rf_model.h": ..., "rf_model.c": ...}`` for ``layout`` (``batch``: add the batch entry points;
    ``vector``: group libm calls into libmvec calls, for a build with :func:`vector_flags`;
    ``events_at_end=False``: sample hits due exactly at ``t_end`` wait for the next ``rf_advance_to``,
    as ``Simulator.advance_to(t, events_at_end=False)``)."""
    trace = trace_layout(layout) if trace is None else trace
    body = ["/* generated by robofish.codegen.c: the evaluation order, kernels, RK4 loop and sample hits of "
            f"diagram {layout.diagram.name!r}; do not edit */",
            "#include <math.h>", "#include <stdio.h>", "#include <string.h>", "#include <stdint.h>", '#include "rf_model.h"',
            "#ifndef RF_EXPORT\n#define RF_EXPORT\n#endif",
            _tables(layout, trace), _functions(layout, trace, vector), _dispatch(trace), _RUNTIME]
    if batch:
        body.append(_BATCH)
    return {"rf_model.h": header(layout, events_at_end), "rf_model.c": "\n".join(body)}


# ------------------------------------------------------------------------- compiled library
def compile_shared(files: dict, flags=None, libs=("-lm",), tag: str = "model") -> Path:
    """Compile ``files`` (name -> text; the .c ones are compiled) into a cached shared library."""
    flags = list(CFLAGS if flags is None else flags)
    h = hashlib.sha256(" ".join(flags + list(libs)).encode())
    for name, text in sorted(files.items()):
        h.update(name.encode() + b"\0" + text.encode() + b"\0")
    out = cache_dir("c") / f"{tag}_{h.hexdigest()[:20]}.so"
    if out.exists():
        return out
    with tempfile.TemporaryDirectory() as tmp:
        for name, text in files.items():
            Path(tmp, name).write_text(text)
        cc = os.environ.get("CC", "cc")
        srcs = [str(Path(tmp, n)) for n in files if n.endswith(".c")]
        lib = Path(tmp, "lib.so")
        try:
            res = subprocess.run([cc, *flags, "-shared", "-o", str(lib), *srcs, *libs],
                                 capture_output=True, text=True)
        except FileNotFoundError:
            raise CodegenError(f"no C compiler ('{cc}') found: the C backend needs gcc or cc") from None
        if res.returncode:
            first = next((l for l in res.stderr.splitlines() if "error" in l), res.stderr.strip()[:300])
            raise CodegenError(f"the generated C does not compile: {first}")
        tmp_out = out.with_suffix(f".{os.getpid()}.tmp")
        tmp_out.write_bytes(lib.read_bytes())  # the temporary folder may be on another file system
        os.replace(tmp_out, out)
    return out


_P = ctypes.POINTER
_D, _I64 = ctypes.c_double, ctypes.c_int64


class BatchLibrary:
    """A diagram compiled to C with the glue's batch contract (see robofish.integrators)."""

    def __init__(self, path: Path, layout):
        self.path = path
        self.lib = ctypes.CDLL(str(path))
        self.lib.rf_batch_advance.restype = None
        self.lib.rf_batch_outputs.restype = None
        self.nx, self.ny, self.npar = layout.x_size, layout.y_size, layout.par_size

    @staticmethod
    def _ptr(a, ctype=_D):
        return a.ctypes.data_as(_P(ctype))

    def _check(self, X, Y, PAR):
        for a, n in ((X, self.nx), (Y, self.ny), (PAR, self.npar)):
            if a.dtype != np.float64 or not a.flags.c_contiguous or (a.ndim != 2 or a.shape[1] != n and n):
                raise ValueError("batch arrays must be C-contiguous float64 (N, size)")

    def advance(self, t0, dt, n_steps, X, Y, PAR, unit_norm, failed, fail_time, rec, probe, step0, rec_every, rec_base):
        self._check(X, Y, PAR)
        probe = np.ascontiguousarray(probe, dtype=np.int64)
        if rec_every > 0:
            if rec.dtype != np.float64 or not rec.flags.c_contiguous:
                raise ValueError("the record array must be C-contiguous float64")
        self.lib.rf_batch_advance(_D(t0), _D(dt), _I64(int(n_steps)), _I64(X.shape[0]), self._ptr(X), self._ptr(Y),
                                  self._ptr(PAR), self._ptr(failed.view(np.uint8), ctypes.c_uint8),
                                  self._ptr(fail_time), self._ptr(rec), self._ptr(probe, _I64), _I64(len(probe)),
                                  _I64(int(step0)), _I64(int(rec_every)), _I64(int(rec_base)))

    def all_outputs(self, t, X, Y, PAR):
        self._check(X, Y, PAR)
        self.lib.rf_batch_outputs(_D(t), _I64(X.shape[0]), self._ptr(X), self._ptr(Y), self._ptr(PAR))


_LIBS: dict = {}


def vector_flags():
    """(compiler flags, libraries) for grouped libmvec calls on this CPU, or None without AVX2 + FMA.
    FMA contraction stays off: the arithmetic is the kernels' own, only libmvec's last ulp differs."""
    from robofish.codegen.simd_batch import cpu_flags
    if not {"avx2", "fma"} <= cpu_flags():
        return None
    return CFLAGS + ["-fopenmp-simd", "-mavx2", "-mfma", "-ffp-contract=off"], ["-lmvec", "-lm"]


def batch_library(layout) -> BatchLibrary:
    """The layout compiled as a batch library (cached on disk by source hash, and per layout): one
    member at a time; where the CPU has AVX2 + FMA its isomorphic parts run in 4-lane vectors
    (robofish.codegen.slp) and its remaining independent libm calls four at a time."""
    lib = _LIBS.get(id(layout))
    if lib is None or lib[0] is not layout:
        vec = vector_flags()
        files = model_sources(layout, batch=True, vector=vec is not None)
        path = compile_shared(files, flags=vec[0], libs=vec[1], tag="batch") if vec else compile_shared(files, tag="batch")
        lib = _LIBS[id(layout)] = (layout, BatchLibrary(path, layout))
    return lib[1]


class ModelLibrary:
    """The one-member model (:func:`model_sources`) compiled and driven through ctypes: what a native
    FMU runs, for tests and tools.  ``m = ModelLibrary(layout); s = m.new(); m.advance_to(s, 1.0)``."""

    def __init__(self, layout):
        self.layout = L = layout
        nu, ns = len(L.diagram.inputs), len(L.discrete_blocks)

        class State(ctypes.Structure):
            _fields_ = [("t", _D), ("dt", _D), ("x", _D * _dim(L.x_size)), ("y", _D * _dim(L.y_size)),
                        ("par", _D * _dim(L.par_size)), ("u", _D * _dim(nu)), ("next_hit", _I64 * _dim(ns)),
                        ("seed", ctypes.c_uint64), ("failed", ctypes.c_int), ("fail_time", _D)]

        self.State = State
        self.path = compile_shared(model_sources(layout), tag="model")
        self.lib = ctypes.CDLL(str(self.path))
        for fn in ("rf_init", "rf_refresh", "rf_failure_cause"):
            getattr(self.lib, fn).restype = None
        self.lib.rf_advance_to.restype = ctypes.c_int

    def new(self, dt: float | None = None, seed: int = 0):
        s = self.State()
        self.lib.rf_init(ctypes.byref(s))
        if dt is not None:
            s.dt = dt
        s.seed = seed
        return s

    def refresh(self, s):
        self.lib.rf_refresh(ctypes.byref(s))

    def advance_to(self, s, t_end: float) -> int:
        return self.lib.rf_advance_to(ctypes.byref(s), _D(t_end))

    def failure_cause(self, s) -> str:
        """After a failure: the first non-finite block of the failing step ('' if none failed)."""
        buf = ctypes.create_string_buffer(512)
        self.lib.rf_failure_cause(ctypes.byref(s), buf, ctypes.c_int(len(buf)))
        return buf.value.decode()

    def set_input(self, s, name: str, value: float):
        s.u[list(self.layout.diagram.inputs).index(name)] = value
        self.refresh(s)

    def channel(self, s, name: str) -> float:
        col, scale = self.layout.channels[name]
        return s.y[col] * scale
