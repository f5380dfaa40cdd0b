"""The C backend: a traced diagram written as C.

Two products from one trace (:func:`robofish.codegen.trace.trace_layout`):

* :func:`model_sources` — a one-member model (``rf_model.h`` / ``rf_model.c``): the state as a plain
  struct and ``rf_init``, ``rf_refresh``, ``rf_advance_to``, which step exactly as
  :meth:`robofish.simulator.Simulator.advance_to` does (sample hits, fixed RK4 steps of ``dt`` plus a
  remainder, unit-norm renormalisation, divergence detection).  Native FMUs wrap it.
* the same model with batch entry points of the numba glue's contract (``advance``, ``all_outputs``),
  which ``Simulator(backend="c")`` calls (built and loaded by :mod:`robofish.codegen.c_library`,
  compiled by :mod:`robofish.codegen.toolchain`; the statements are written by
  :mod:`robofish.codegen.c_emit`).

Both step with ``rf_rk4_step``, the whole RK4 step traced as one graph (:mod:`robofish.codegen.step`)
and written as straight-line code (a diagram too large for that: four calls of ``rf_stage``, the
derivatives); values of the parameters alone are computed once per advance (``rf_invariants``).
The batch library is built from two units compiled side by side (``model_sources(split=True)``:
the step and the failure diagnosis in ``rf_step.c``).  The batch library's build (AVX2) packs the
isomorphic parts of one member into 4-lane vectors (:mod:`robofish.codegen.slp`).

The arithmetic is the kernels' own, in the kernels' order: no reassociation, no fast-math, no FMA
contraction, so results agree with the numpy path to rounding (and packed lanes have the scalar
bits; libmvec's calls differ from libm's in the last ulp).
"""
from __future__ import annotations

from . import CodegenError, slp
# the statement writer, re-exported here for the code that reads them from robofish.codegen.c
from .c_emit import (PRELUDE, VECTOR_CALLS, c_const, emit_statements,  # noqa: F401
                                     ordered_nodes)
from .toolchain import CFLAGS, compile_shared, vector_flags  # noqa: F401  (re-exported)
from .trace import Expr, channel_outputs, trace_layout


def _dim(n: int) -> int:  # C arrays of the model struct have at least one element
    return max(int(n), 1)


def model_fields(layout) -> list:
    """The one-member model's struct ``rf_model``, field by field: (name, C type, elements (0: a
    scalar), comment).  rf_model.h declares it and the ctypes side (c_library.ModelLibrary) mirrors
    it, both from this list."""
    L = layout
    return [("t", "double", 0, "time [s]"), ("dt", "double", 0, "fixed RK4 step [s]"),
            ("x", "double", _dim(L.x_size), "states"), ("y", "double", _dim(L.y_size), "signals"),
            ("par", "double", _dim(L.par_size), "parameters"),
            ("u", "double", _dim(len(L.input_names)), "system inputs, by column (declared units)"),
            ("next_hit", "int64_t", _dim(len(L.discrete_blocks)), "per sampled block: index of its next sample"),
            ("seed", "uint64_t", 0, "noise seed"), ("failed", "int", 0, "1 once the state turned non-finite"),
            ("fail_time", "double", 0, "start of the step that failed")]


def _struct(layout) -> str:
    return "".join(f"    {ctype} {name}{f'[{n}]' if n else ''};  /* {what} */\n"
                   for name, ctype, n, what in model_fields(layout))


def _array(name, ctype, values) -> str:
    values = list(values) or [0]
    body = ", ".join(c_const(v) if ctype == "double" else str(int(v)) for v in values)
    return f"static const {ctype} {name}[{len(values)}] = {{{body}}};"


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
        from .. import noise
    except ImportError:  # pragma: no cover
        raise CodegenError("the diagram draws noise but robofish.noise is missing") from None
    return noise.C_SOURCE


def _functions(layout, trace, vector: bool = False, channels: bool = False, split: bool = False,
               diagnosis: bool = True):
    """The diagram's C functions as (what every unit needs, ``rf_rk4_step``, the others): outputs,
    derivatives, one update per sampled block (``vector``: libm calls grouped into 4-lane libmvec
    calls, see :func:`emit_statements`; ``channels``: also ``rf_channels``, the output channels alone,
    for the batch's record; ``split``: the step for a unit of its own, which then also holds the
    failure diagnosis, ``rf_diagnose``, both ``RF_INTERNAL`` instead of static;
    ``diagnosis=False``: none, and no ``rf_failure_cause``)."""
    parts = [PRELUDE, slp.PRELUDE + slp.call_prelude(VECTOR_CALLS) if vector else "",
             _noise_source(trace)]
    load = _scalar_load({"x": "x", "par": "par", "y": "y"})
    seeds = slp.seed_groups(layout, trace) if vector else ()
    sizes = {"x": layout.x_size, "y": layout.y_size, "par": layout.par_size}
    inv = slp.Invariants(vector)
    computed = {i: v for i, v in sorted(trace.outputs.items())
                if not (isinstance(v, Expr) and v.op == "y" and v.args[0] == i)}

    def writer(name, roots):  # static void name(t, x, y, par, inv): y[i] = roots[i]
        return (f"static void {name}(double t, const double *x, double *y, const double *par, const rf_inv *inv)\n"
                "{\n    (void)t; (void)x; (void)par; (void)inv;\n"
                + emit_statements({f"y[{i}]": v for i, v in roots.items()}, load, vector_calls=vector, seeds=seeds,
                                  invariants=inv, sizes=sizes) + "\n}\n")
    outputs = writer("rf_outputs", computed)
    if channels:  # what a record reads: the channels' cone is a few dozen operations of the outputs' hundreds
        outputs += writer("rf_channels", channel_outputs(layout, computed))
    linkage = "RF_INTERNAL" if split else "static"
    step = _step_function(layout, trace, load, vector, seeds, inv, sizes, linkage)
    checks, diagnose = _diagnosis_function(layout, trace, load, inv, linkage) if diagnosis else ("", "")
    parts.append(inv.source())  # the invariants of all of them, known once they are written
    if not diagnosis:
        others = [outputs, "#define RF_NO_DIAGNOSIS"]
    elif not split:
        others = [outputs, checks + diagnose]
    else:  # the step's unit takes the diagnosis too: the two units then take gcc about as long
        step += "\n" + diagnose
        others = [outputs, checks + f"{linkage} {_DIAGNOSE_SIGNATURE};\n"]
    for k, up in enumerate(trace.updates):
        news = {f"x[{i}]": v for i, v in sorted(up.states.items())
                if not (isinstance(v, Expr) and v.op == "x" and v.args[0] == i)}
        others.append(f"/* {up.block}: every {up.period!r} s from {up.offset!r} s */\n"
                     f"static void rf_update_{k}(double t, double *x, const double *y, const double *par, "
                     "uint64_t seed, uint64_t sample)\n{\n"
                     f"    const uint64_t key = {_block_key(up.block)}u;\n"
                     "    (void)t; (void)y; (void)par; (void)seed; (void)sample; (void)key;\n"
                     + emit_statements(news, load) + "\n}\n")
    return "\n".join(parts), step, others


_DIAGNOSE_SIGNATURE = "int rf_diagnose(double t, double h, const double *x, const double *y, const double *par, const rf_inv *inv)"
_STEP_SIGNATURE = "int rf_rk4_step(double t, double h, double *x, const double *y, const double *par, const rf_inv *inv)"
#: how rf_rk4_step is declared when it is a unit of its own: visible to the library's units only
_INTERNAL = '#if defined(__GNUC__)\n#define RF_INTERNAL __attribute__((visibility("hidden")))\n#else\n#define RF_INTERNAL\n#endif'


def _staged_step(layout, trace, load, vector, seeds, inv, sizes, linkage: str) -> str:
    """``rf_rk4_step`` as :func:`robofish.integrators.advance` writes it: the derivatives
    (``rf_stage``, straight-line) at the four stage states, the combination and the renormalisation
    in its operations and order, so the same bits as the fused graph and numba."""
    from .step import staged_step_c

    roots = {f"k[{i}]": trace.derivs[i] for i in range(layout.x_size)}
    body = emit_statements(roots, load, vector_calls=vector, seeds=seeds, invariants=inv, sizes=sizes)
    return ("/* The derivatives k = f(t, x) of every state */\n"
            "static void rf_stage(double t, const double *x, const double *y, const double *par, const rf_inv *inv, "
            "double *k)\n{\n    (void)t; (void)x; (void)y; (void)par; (void)inv;\n" + body + "\n}\n\n"
            "/* One fixed-step RK4 step of h from t (as robofish.integrators.advance); 0 ok, 1 non-finite */\n"
            f"{linkage} {_STEP_SIGNATURE}\n{{\n"
            "    double k1[RF_NX + 1], k2[RF_NX + 1], k3[RF_NX + 1], k4[RF_NX + 1], xs[RF_NX + 1], xt[RF_NX + 1];\n"
            + staged_step_c("rf_stage({t}, {x}, y, par, inv, {k})", "RF_NX", "xt[{i}]", layout.unit_norm) +
            "    for (int i = 0; i < RF_NX; ++i) if (!isfinite(xt[i])) return 1;\n"
            "    for (int i = 0; i < RF_NX; ++i) x[i] = xt[i];\n    return 0;\n}\n")


def _step_function(layout, trace, load, vector, seeds, inv, sizes, linkage: str = "static") -> str:
    """``rf_rk4_step``: one RK4 step of h from t as straight-line code (:mod:`robofish.codegen.step`);
    0 ok, 1 non-finite (x is then left as it was)."""
    from .step import fused_step, rk4_step

    if not fused_step(trace):
        return _staged_step(layout, trace, load, vector, seeds, inv, sizes, linkage)

    g = rk4_step(layout, trace)
    if vector:  # the diagram's groups at every stage, and the stage updates of vector states
        seeds = [(tier, tuple(memo.get(n.id, n) for n in grp)) for memo in g.stages for tier, grp in seeds]
        seeds += [grp for states in g.stage_states for grp in slp.state_groups(layout, states)]
    roots = {f"xt[{i}]": v for i, v in enumerate(g.new_state)}
    body = emit_statements(roots, lambda kind, i: "h" if kind == "h" else load(kind, i), vector_calls=vector,
                           seeds=seeds, invariants=inv, sizes=sizes)
    return ("/* One fixed-step RK4 step of h from t (as robofish.integrators.advance); 0 ok, 1 non-finite */\n"
            f"{linkage} {_STEP_SIGNATURE}\n{{\n    (void)t; (void)h; (void)y; (void)par; (void)inv;\n    double xt[RF_NX];\n"
            + body + "\n    for (int i = 0; i < RF_NX; ++i) if (!isfinite(xt[i])) return 1;\n"
            "    for (int i = 0; i < RF_NX; ++i) x[i] = xt[i];\n    return 0;\n}\n")


def _diagnosis_function(layout, trace, load, inv, linkage: str = "static") -> tuple:
    """``rf_diagnose``: which block's outputs or derivatives turn non-finite first in the RK4 step of
    h from t, checked as :meth:`robofish.simulator.Simulator._diagnose` does (each stage: every
    block's output ports in evaluation order, then every block's derivatives; then the new state),
    and the descriptions it returns an index into.  One stage is generated and run four times; it
    runs only after a failure, so it is compiled for size and speed of compilation."""
    import json
    from .trace import extending, node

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
    n = len(checks)
    descriptions = [d for d, _ in checks] + [d for d, _, _ in states]
    state_checks = "".join(f"    for (int i = {off}; i < {off + size}; ++i) if (!isfinite(xn[i])) return {n + j};\n"
                           for j, (_, off, size) in enumerate(states))
    tables = (f"static const char *const RF_CHECKS[{_dim(len(descriptions))}] = {{"
              + ", ".join(map(json.dumps, descriptions)) + "};\n"
              f"static const char *const RF_STATE_NAMES[{_dim(len(names))}] = {{" + ", ".join(map(json.dumps, names)) + "};\n")
    return tables, ("__attribute__((cold, optimize(\"O1\")))\n"
            "static int rf_diagnose_stage(double t, const double *x, const double *y, const double *par, const rf_inv *inv,"
            " double *k)\n{\n    (void)t; (void)x; (void)y; (void)par; (void)inv;\n"
            f"    int bad[{_dim(n)}] = {{0}};\n" + body
            + f"\n    for (int i = 0; i < {n}; ++i) if (bad[i]) return i;\n    return -1;\n}}\n\n"
            "/* which of RF_CHECKS fails first in the RK4 step of h from t, stage by stage (as Simulator._diagnose); -1 if none */\n"
            f"{linkage} {_DIAGNOSE_SIGNATURE}\n"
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
        from ..noise import block_key
    except ImportError:  # pragma: no cover - before the noise module existed
        return 0
    return int(block_key(name)) & 0xFFFFFFFFFFFFFFFF


# ----------------------------------------------------------------------------- the model
_HEADER = """/* generated by robofish.codegen.c {origin}: do not edit */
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
{fields}}} rf_model;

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

#ifndef RF_NO_DIAGNOSIS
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
#endif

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
/* 1 if a member's parameter is not a value this code was specialised for (nothing is done then); a
   zero's sign counts: the code folded +0 */
static int rf_other_values(int64_t N, const double *PAR)
{
    for (int64_t b = 0; b < N; ++b)
        for (int k = 0; k < RF_NFIXED; ++k) {
            const double v = PAR[b * RF_NPAR + RF_FIXED_INDEX[k]];
            if (v != RF_FIXED_VALUE[k] || !signbit(v) != !signbit(RF_FIXED_VALUE[k])) return 1;
        }
    return 0;
}

RF_EXPORT int rf_batch_advance(double t0, double dt, int64_t n_steps, int64_t N, double *X, double *Y,
                               const double *PAR, uint8_t *failed, double *fail_time, double *rec,
                               const int64_t *probe, int64_t n_probe, int64_t step0, int64_t rec_every,
                               int64_t rec_base)
{
    if (rf_other_values(N, PAR)) return 1;
    for (int64_t b = 0; b < N; ++b) {
        if (failed[b]) continue;
        double *x = X + b * RF_NX, *y = Y + b * RF_NY;
        const double *par = PAR + b * RF_NPAR;
        rf_inv inv;
        rf_invariants(par, &inv);
        /* steps to the next record, counted down: no integer division per step */
        int64_t to_rec = rec_every > 0 ? rec_every - step0 % rec_every : -1;
        for (int64_t s = 0; s < n_steps; ++s) {
            const double t = t0 + s * dt;
            if (rf_rk4_step(t, dt, x, y, par, &inv)) { failed[b] = 1; fail_time[b] = t; break; }
            if (--to_rec == 0) {
                to_rec = rec_every;
                rf_channels(t + dt, x, y, par, &inv);  /* the probe reads channels only; y is whole at the end */
                double *r = rec + (((step0 + s + 1) / rec_every - rec_base) * N + b) * n_probe;
                for (int64_t i = 0; i < n_probe; ++i) r[i] = y[probe[i]];
            }
        }
        rf_outputs(t0 + n_steps * dt, x, y, par, &inv);
    }
    return 0;
}

RF_EXPORT int rf_batch_outputs(double t, int64_t N, const double *X, double *Y, const double *PAR)
{
    if (rf_other_values(N, PAR)) return 1;
    for (int64_t b = 0; b < N; ++b) {
        rf_inv inv;
        rf_invariants(PAR + b * RF_NPAR, &inv);
        rf_outputs(t, X + b * RF_NX, Y + b * RF_NY, PAR + b * RF_NPAR, &inv);
    }
    return 0;
}
"""


def _tables(layout, trace) -> str:
    lines = [  # u[j] is the layout's input column j (Layout.input_names)
        _array("RF_X0", "double", layout.initial_state()),
        _array("RF_PAR0", "double", layout.default_params()),
        _array("RF_U0", "double", layout.default_inputs()),
        _array("RF_USCALE", "double", layout.input_gain),
        _array("RF_UINDEX", "int", layout.input_offset),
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


def header(layout, events_at_end: bool = True, batch: bool = False) -> str:
    L = layout
    nu, ns = len(L.diagram.inputs), len(L.discrete_blocks)
    # a batch library is one for every diagram of its structure, whatever its name
    origin = "for a batch library" if batch else f"from diagram {L.diagram.name!r}"
    return _HEADER.format(origin=origin, nx=L.x_size, ny=L.y_size, npar=L.par_size, nu=nu, ns=ns,
                          fields=_struct(L), ev=int(bool(events_at_end)))


def model_sources(layout, trace=None, batch: bool = False, vector: bool = False, events_at_end: bool = True,
                  fixed: dict | None = None, split: bool = False, diagnosis: bool = True) -> dict:
    """``{"rf_model.h": ..., "rf_model.c": ...}`` for ``layout`` (``batch``: add the batch entry points;
    ``vector``: group libm calls into libmvec calls, for a build with :func:`vector_flags`;
    ``events_at_end=False``: sample hits due exactly at ``t_end`` wait for the next ``rf_advance_to``,
    as ``Simulator.advance_to(t, events_at_end=False)``; ``fixed``: the parameter values ``trace`` was
    specialised for (:func:`robofish.codegen.trace.fixed_values`), which the batch entry points
    check: given other values they return 1 and do nothing; ``split``: ``rf_rk4_step`` and
    ``rf_diagnose`` in a unit of their own, ``rf_step.c``, about half the compile, which
    :func:`compile_shared` compiles beside the rest; ``diagnosis=False``: no ``rf_failure_cause``,
    for a library whose caller names a failing block itself, as the Simulator does)."""
    trace = trace_layout(layout, fixed=fixed) if trace is None else trace
    what = ("the evaluation order, kernels and RK4 step of a diagram's batch library (its members' states, "
            "parameters and inputs come at run time)" if batch else
            f"the evaluation order, kernels, RK4 loop and sample hits of diagram {layout.diagram.name!r}")
    head = [f"/* generated by robofish.codegen.c: {what}; do not edit */",
            "#include <math.h>", "#include <stdio.h>", "#include <string.h>", "#include <stdint.h>", '#include "rf_model.h"',
            "#ifndef RF_EXPORT\n#define RF_EXPORT\n#endif"]
    common, step, others = _functions(layout, trace, vector, channels=batch, split=split, diagnosis=diagnosis)
    if split:
        files = {"rf_step.c": "\n".join(head + [_INTERNAL, common, step])}
        functions = [_INTERNAL, common, f"RF_INTERNAL {_STEP_SIGNATURE};", *others]
    else:
        files = {}
        functions = [common, others[0], step, *others[1:]]
    if batch:  # only the batch entry points: the one-member runtime and its start values are the FMU's
        fx = sorted((fixed or {}).items())
        body = head + ["\n".join(functions)]
        body.append(f"#define RF_NFIXED {len(fx)}\n"
                    f"static const int64_t RF_FIXED_INDEX[{max(1, len(fx))}] = {{{', '.join(str(i) for i, _ in fx) or '0'}}};\n"
                    f"static const double RF_FIXED_VALUE[{max(1, len(fx))}] = {{{', '.join(c_const(v) for _, v in fx) or '0.0'}}};")
        body.append(_BATCH)
    else:
        body = head + [_tables(layout, trace), "\n".join(functions), _dispatch(trace), _RUNTIME]
    return {"rf_model.h": header(layout, events_at_end, batch), "rf_model.c": "\n".join(body), **files}
