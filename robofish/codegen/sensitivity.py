"""Forward sensitivities: the outputs of a fixed-step RK4 run and their exact derivatives dY/dθ.

For parameters θ (each one or more tied elements of the parameter vector) the state sensitivity
S = ∂x/∂θ (states x columns) obeys the tangent of the step that advances x.  The RK4 step is

    k1 = f(t, x),  k2 = f(t + h/2, x + h/2 k1),  k3 = f(t + h/2, x + h/2 k2),  k4 = f(t + h, x + h k3)
    x' = x + h/6 (k1 + 2 k2 + 2 k3 + k4),   then unit-norm blocks (the quaternion) x' / |x'|

so its tangent is the same recurrence on dk = ∂f/∂x · S + ∂f/∂θ at each stage's (x, S), and the
renormalisation's tangent (S' - x̂ (x̂ · S')) / |x'|.  ``∂f/∂x · S + ∂f/∂θ`` is built by forward mode
(:func:`robofish.codegen.ad.forward`) on the traced right-hand side, in one hash-consed graph with
the primal, and written as C beside the RK4 loop: one function computes k and dk, each tangent
node a 4-lane vector whose lane c is column c (the columns side by side in vector registers, four
at a time); the outputs' tangents likewise.  States no fitted parameter can reach (structurally:
the oscillators for a hull coefficient) carry no tangent.  The primal's arithmetic is the
simulator's (same operations, no FMA contraction; with AVX2 + FMA its libm calls are grouped into
libmvec's 4-lane calls as the simulator's vector builds do, which differ in the last ulp only:
measured 9 % faster for six columns).

Sampled (discrete) blocks are not integrated here: :class:`Sensitivities` refuses a diagram that
has them (:class:`SensitivityError` names the block).  Nothing here knows about fish.
"""
from __future__ import annotations

import ctypes
import weakref

import numpy as np

from . import CodegenError, ad, slp
from .c_emit import PRELUDE, VECTOR_CALLS
from .trace import LEAVES, Expr, extending, leaf, trace_layout


class SensitivityError(CodegenError):
    """A diagram or parameter the forward-sensitivity integration cannot serve."""


def _reach(roots: dict, kind: str) -> dict:
    return {k: set(v) for k, v in ad.reached_leaves(roots, kind).items()}


def reached_states(trace, n_states: int, columns: list) -> list:
    """Per column (a set of parameter indices), the states whose sensitivity can be non-zero: the
    closure of 'its derivative reads the parameter, or a state already reached'."""
    roots = {i: trace.derivs.get(i, 0.0) for i in range(n_states)}
    by_x, by_par = _reach(roots, "x"), _reach(roots, "par")
    out = []
    for cols in columns:
        hit = {i for i in range(n_states) if by_par[i] & set(cols)}
        grow = True
        while grow:
            new = {i for i in range(n_states) if i not in hit and by_x[i] & hit}
            grow = bool(new)
            hit |= new
        out.append(sorted(hit))
    return out


_RUNTIME = r"""
static void rf_axpy(int n, double *out, const double *a, double s, const double *b)
{
    for (int i = 0; i < n; ++i) out[i] = a[i] + s * b[i];
}

static void rf_record(double t, const double *x, const double *S, const double *y, const double *par,
                      const rf_inv *inv, double *rec, double *drec)
{
    rf_sens_outputs(t, x, y, par, inv, S, rec, drec);
}

/* n RK4 steps of h from t0 with the sensitivities S (RF_NX x RF_NL, row-major); after every step
   whose global number (step0 + s + 1) is a multiple of rec_every, the probed outputs and their
   sensitivities go to row (step0 + s + 1) / rec_every of rec (RF_NPROBE) and drec (RF_NPROBE x
   RF_NL).  Returns -1, or the step (0-based) whose new state or sensitivity was not finite. */
RF_EXPORT int64_t rf_sens_advance(double t0, double h, int64_t n, double *x, double *S, const double *y,
                                  const double *par, int64_t step0, int64_t rec_every, double *rec, double *drec)
{
    rf_inv inv;
    rf_invariants(par, &inv);
    double k1[RF_NX], k2[RF_NX], k3[RF_NX], k4[RF_NX], xs[RF_NX], xn[RF_NX];
    double d1[RF_NS], d2[RF_NS], d3[RF_NS], d4[RF_NS], Ss[RF_NS], Sn[RF_NS];
    const double half = 0.5 * h, sixth = h / 6.0;
    for (int64_t s = 0; s < n; ++s) {
        const double t = t0 + s * h;
        rf_sens_rhs(t, x, y, par, &inv, S, k1, d1);
        rf_axpy(RF_NX, xs, x, half, k1); rf_axpy(RF_NS, Ss, S, half, d1);
        rf_sens_rhs(t + half, xs, y, par, &inv, Ss, k2, d2);
        rf_axpy(RF_NX, xs, x, half, k2); rf_axpy(RF_NS, Ss, S, half, d2);
        rf_sens_rhs(t + half, xs, y, par, &inv, Ss, k3, d3);
        rf_axpy(RF_NX, xs, x, h, k3); rf_axpy(RF_NS, Ss, S, h, d3);
        rf_sens_rhs(t + h, xs, y, par, &inv, Ss, k4, d4);
        for (int i = 0; i < RF_NX; ++i) xn[i] = x[i] + sixth * (((k1[i] + 2.0 * k2[i]) + 2.0 * k3[i]) + k4[i]);
        for (int i = 0; i < RF_NS; ++i) Sn[i] = S[i] + sixth * (((d1[i] + 2.0 * d2[i]) + 2.0 * d3[i]) + d4[i]);
        for (int b = 0; b < RF_NUNIT; ++b) {  /* x / |x| and its tangent (S - x^ (x^ . S)) / |x| */
            const int off = RF_UNIT[b][0], size = RF_UNIT[b][1];
            double nrm = xn[off] * xn[off];
            for (int i = off + 1; i < off + size; ++i) nrm = nrm + xn[i] * xn[i];
            nrm = sqrt(nrm);
            for (int i = off; i < off + size; ++i) xn[i] = xn[i] / nrm;
            for (int c = 0; c < RF_NL; ++c) {
                double dot = 0.0;
                for (int i = off; i < off + size; ++i) dot += xn[i] * Sn[i * RF_NL + c];
                for (int i = off; i < off + size; ++i) Sn[i * RF_NL + c] = (Sn[i * RF_NL + c] - xn[i] * dot) / nrm;
            }
        }
        for (int i = 0; i < RF_NX; ++i) if (!isfinite(xn[i])) return s;
        for (int i = 0; i < RF_NS; ++i) if (!isfinite(Sn[i])) return s;
        memcpy(x, xn, sizeof xn);
        memcpy(S, Sn, sizeof Sn);
        const int64_t k = step0 + s + 1;
        if (rec_every > 0 && k % rec_every == 0)
            rf_record(t + h, x, S, y, par, &inv, rec + (k / rec_every) * RF_NPROBE,
                      drec + (k / rec_every) * RF_NPROBE * RF_NL);
    }
    return -1;
}

/* the probed outputs and their sensitivities at (t, x, S), into rec and drec (one row) */
RF_EXPORT void rf_sens_record(double t, const double *x, const double *S, const double *y, const double *par,
                              double *rec, double *drec)
{
    rf_inv inv;
    rf_invariants(par, &inv);
    rf_record(t, x, S, y, par, &inv, rec, drec);
}
"""


def lanes(p: int) -> int:
    """Tangent lanes: the columns, padded to whole 4-lane vectors."""
    return max(4, -(-p // 4) * 4)


#: operations a tangent lane node can be (forward mode makes only these from dir leaves)
_LANE_OPS = {"add": "+", "sub": "-", "mul": "*", "div": "/"}


def _emit(roots: dict, lane_roots: dict, load, inv, groups: int, vector_calls: bool = False) -> str:
    """C statements: scalar nodes as :func:`robofish.codegen.c_emit.emit_statements` writes them
    (those of the parameters alone go to ``inv``), and every node that depends on a ``dir`` leaf as
    ``groups`` 4-lane vectors (GCC vector extension, one register each): lane c is column c's
    tangent, so the columns are computed side by side in vector registers.  ``vector_calls``:
    independent libm calls of one function made four at a time by libmvec, in the order of
    :func:`robofish.codegen.slp.schedule` (as the simulator's vector builds do)."""
    from .c_emit import VECTOR_CALLS, _expression, c_const, ordered_nodes

    lane, hoisted = set(), set()

    def is_lane(a):
        return isinstance(a, Expr) and (a.op == "dir" or a.id in lane)

    def ref(a, g=None):
        if not isinstance(a, Expr):
            return c_const(a)
        if a.op in LEAVES:
            return load(a.op, a.args[0] if a.args else 0, g)
        if a.id in hoisted:
            return inv.ref(a.id)
        return f"v{a.id}" if g is None or a.id not in lane else f"v{a.id}_{g}"

    def vec(a, g):  # a lane operand (a scalar broadcast)
        return ref(a, g) if is_lane(a) else f"(RF_ZERO + {ref(a)})"

    def lane_expression(n, g):
        a = n.args
        if n.op in _LANE_OPS:
            return f"{ref(a[0], g)} {_LANE_OPS[n.op]} {ref(a[1], g)}"
        if n.op == "neg":
            return f"-{ref(a[0], g)}"
        if n.op == "where" and not is_lane(a[0]):
            return f"{ref(a[0])} ? {vec(a[1], g)} : {vec(a[2], g)}"
        if (n.op == "where" and isinstance(a[0], Expr) and a[0].op == "eq" and a[1] == 0.0
                and a[0].args[1] == 0.0 and is_lane(a[2])):  # ad.forward's guard: 0 where the tangent is 0
            return f"(rf_lanes)((rf_mask)({vec(a[2], g)}) & ({vec(a[0].args[0], g)} != 0.0))"
        raise SensitivityError(f"no vector form for the tangent operation '{n.op}'")

    rest = []
    for n in ordered_nodes(list(roots.values()) + list(lane_roots.values())):  # children first
        if any(is_lane(a) for a in n.args):
            lane.add(n.id)
            if n.op != "eq":  # an eq of a tangent is only a guard's condition, folded into the guard
                rest.append(n)
        elif not n.is_bool and all(not isinstance(a, Expr) or a.op == "par" or a.id in hoisted for a in n.args):
            inv.scalar(n.id, _expression(n, ref))
            hoisted.add(n.id)
        else:
            rest.append(n)
    lines = []
    for item in slp.schedule(rest, {}, VECTOR_CALLS) if vector_calls else rest:
        if isinstance(item, list):  # independent calls of one function: one libmvec call
            k, spare = item[0].id, item + [item[0]] * (slp.LANES - len(item))
            args = [f"(rf_v4d){{{', '.join(ref(n.args[j]) for n in spare)}}}" for j in range(len(item[0].args))]
            lines.append(f"    const rf_v4d vg{k} = {slp.vector_call(item[0].op, args)};")
            lines += [f"    const double v{n.id} = vg{k}[{i}];" for i, n in enumerate(item)]
        elif item.id in lane:
            # every group's vector where the order puts the node: independent instructions side
            # by side (measured 11 % faster than one group after the other)
            lines += [f"    const rf_lanes v{item.id}_{g} = {lane_expression(item, g)};" for g in range(groups)]
        else:
            lines.append(f"    const {'int' if item.is_bool else 'double'} v{item.id} = {_expression(item, ref)};")
    for lvalue, v in roots.items():
        lines.append(f"    {lvalue} = {ref(v)};")
    lines += [f"    rf_store({lvalue} + {4 * g}, {vec(v, g)});"
              for lvalue, v in lane_roots.items() for g in range(groups)]
    return "\n".join(lines)


def c_source(layout, columns: list, probes: list, trace=None, vector_calls: bool | None = None) -> str:
    """The C of the right-hand side with its tangents (``rf_sens_rhs``), the probed outputs with
    theirs (``rf_sens_outputs``) and the RK4 loop with sensitivities (``rf_sens_advance``).
    ``columns``: per sensitivity column the parameter indices it perturbs together (tied slots);
    ``probes``: signal indices (y) of the recorded outputs.  S is (states, RF_NL lanes), row-major:
    column c of θ is lane c; the spare lanes stay zero.  ``vector_calls``: libm calls grouped into
    libmvec's (default: where :func:`compile_flags` builds them)."""
    trace = trace_layout(layout, updates=False) if trace is None else trace
    if vector_calls is None:
        vector_calls = compile_flags()[1] != ["-lm"]
    nx, p = layout.x_size, len(columns)
    nl = lanes(p)
    live = sorted(set().union(*reached_states(trace, nx, columns)))
    seeded = sorted(set().union(*map(set, columns)))
    derivs = {i: trace.derivs.get(i, 0.0) for i in range(nx)}
    with extending(trace):
        outs = {j: trace.outputs.get(q, leaf("y", q)) for j, q in enumerate(probes)}
        live_set, seed_at = set(live), {k: nx + n for n, k in enumerate(seeded)}

        def tangent_of(a):  # x[i] -> S[i][lane], par[k] -> its seed lanes (1 in its columns' lanes)
            i = a.args[0] if a.args else 0
            if a.op == "x" and i in live_set:
                return leaf("dir", i)
            if a.op == "par" and i in seed_at:
                return leaf("dir", seed_at[i])
            return 0.0
        dk = ad.forward(derivs, tangent_of, guard=True)
        dy = ad.forward(outs, tangent_of, guard=True)

    def load(kind, i, g=None):
        if kind == "dir":
            return f"rf_load(S + {i * nl + 4 * g})" if i < nx else f"RF_SEED_{i - nx}_{g}"
        return "t" if kind == "t" else f"{kind}[{i}]"

    inv = slp.Invariants(False)
    rhs = _emit({f"k[{i}]": v for i, v in derivs.items()}, {f"dk + {i * nl}": dk[i] for i in range(nx)},
                load, inv, nl // 4, vector_calls)
    out = _emit({f"out[{j}]": v for j, v in outs.items()}, {f"dout + {j * nl}": dy[j] for j in range(len(probes))},
                load, inv, nl // 4, vector_calls)
    seeds = "".join(f"#define RF_SEED_{n}_{g} ((rf_lanes){{"
                    + ", ".join("1.0" if c < p and k in columns[c] else "0.0" for c in range(4 * g, 4 * g + 4)) + "})\n"
                    for n, k in enumerate(seeded) for g in range(nl // 4))
    unit = ", ".join(f"{{{o}, {s}}}" for o, s in layout.unit_norm) or "{0, 0}"
    head = [f"/* generated by robofish.codegen.sensitivity from diagram {layout.diagram.name!r}: do not edit */",
            "#include <math.h>", "#include <stdint.h>", "#include <string.h>",
            "#define RF_EXPORT __attribute__((visibility(\"default\")))",
            f"#define RF_NX {max(nx, 1)}", f"#define RF_NL {nl}", f"#define RF_NS {max(nx, 1) * nl}",
            f"#define RF_NPROBE {max(len(probes), 1)}", f"#define RF_NUNIT {len(layout.unit_norm)}",
            f"static const int RF_UNIT[{max(len(layout.unit_norm), 1)}][2] = {{{unit}}};",
            "typedef double rf_lanes __attribute__((vector_size(32)));",
            "typedef long long rf_mask __attribute__((vector_size(32)));",
            "typedef double rf_lanes_u __attribute__((vector_size(32), aligned(8)));",
            "#define RF_ZERO ((rf_lanes){0})",
            "static inline rf_lanes rf_load(const double *p) { return *(const rf_lanes_u *)p; }",
            "static inline void rf_store(double *p, rf_lanes v) { *(rf_lanes_u *)p = v; }",
            seeds, PRELUDE, slp.PRELUDE + slp.call_prelude(VECTOR_CALLS) if vector_calls else "", inv.source()]
    sig = "(double t, const double *x, const double *y, const double *par, const rf_inv *inv, const double *S,"
    funcs = [f"static void rf_sens_rhs{sig} double *k, double *dk)\n{{\n"
             "    (void)t; (void)x; (void)y; (void)par; (void)inv; (void)S;\n" + rhs + "\n}\n",
             f"static void rf_sens_outputs{sig} double *out, double *dout)\n{{\n"
             "    (void)t; (void)x; (void)y; (void)par; (void)inv; (void)S;\n" + out + "\n}\n"]
    return "\n".join(head + funcs + [_RUNTIME])


def compile_flags() -> tuple:
    """(flags, libraries): the toolchain's flags, with AVX2 where the CPU has it (the lane loops
    become vector instructions) and libmvec where it has AVX2 + FMA (grouped libm calls); no FMA
    contraction, so the primal keeps the simulator's arithmetic."""
    from .toolchain import CFLAGS, cpu_flags, vector_flags

    vector = vector_flags()
    if vector is not None:
        return vector[0] + ["-O3"], list(vector[1])
    return CFLAGS + ["-O3", "-ffp-contract=off"] + (["-mavx2"] if "avx2" in cpu_flags() else []), ["-lm"]


#: columns per 4-lane vector; with more than one core the columns are split into parts (a library
#: each, computing the primal and its share of the columns), which run on separate cores
PART = 4


class _Part:
    """One compiled library: the primal and some columns."""

    def __init__(self, layout, columns, probes):
        self.columns, self.lanes = columns, lanes(len(columns))
        self.source = c_source(layout, columns, probes)  # (tracing is not thread-safe: here, in turn)
        self.lib = None

    def compile(self):
        from .toolchain import shared_library

        flags, libs = compile_flags()
        self.lib = lib = shared_library({"rf_sens.c": self.source}, flags=flags, libs=libs, tag="sens")
        lib.rf_sens_advance.restype = ctypes.c_int64
        lib.rf_sens_record.restype = None
        return self

    def run(self, layout, n_probes, par, x0, segments, dt, rec_every, S0, resume=None):
        """(rec, drec, fail, end); ``resume``: a previous run's ``end`` with the same parameters
        and inputs over a shorter horizon, continued from its last step instead of from t = 0."""
        P = ctypes.POINTER(ctypes.c_double)
        p = len(self.columns)
        n_rec = sum(int(n) for n, _ in segments) // rec_every + 1
        rec = np.full((n_rec, n_probes), np.nan)
        drec = np.full((n_rec, n_probes, self.lanes), np.nan)
        ptr = lambda a: a.ctypes.data_as(P)  # noqa: E731
        if resume is None:
            x = np.ascontiguousarray(x0, dtype=float).copy()
            S = np.zeros((layout.x_size, self.lanes))
            if S0 is not None:
                S[:, :p] = S0
            y0 = np.ascontiguousarray(segments[0][1], dtype=float)
            self.lib.rf_sens_record(ctypes.c_double(0.0), ptr(x), ptr(S), ptr(y0), ptr(par), ptr(rec), ptr(drec))
            start = 0
        else:  # the records up to its end are this run's, bit for bit
            start, x, S, rec_done, drec_done = resume
            x, S = x.copy(), S.copy()
            rec[:len(rec_done)], drec[:len(rec_done)] = rec_done, drec_done
        step, fail = 0, None
        for n, y in segments:  # ctypes lets go of the GIL: the parts run side by side
            n = int(n)
            skip = min(n, max(start - step, 0))  # the steps the resumed run has done already
            if skip == n:
                step += n
                continue
            y = np.ascontiguousarray(y, dtype=float)
            at, todo = step + skip, n - skip
            bad = self.lib.rf_sens_advance(ctypes.c_double(at * dt), ctypes.c_double(dt), ctypes.c_int64(todo),
                                           ptr(x), ptr(S), ptr(y), ptr(par), ctypes.c_int64(at),
                                           ctypes.c_int64(rec_every), ptr(rec), ptr(drec))
            if bad >= 0:
                fail = (at + bad) * dt
                break
            step += n
        end = None if fail is not None else (step, x, S, rec, drec)
        return rec, drec[:, :, :p], fail, end


class Sensitivities:
    """Probed outputs Y (records, probes) and dY/dθ (records, probes, columns) of RK4 runs of
    ``layout``, compiled once per (columns, probes).

    ``columns``: per θ_c the parameter-vector indices it sets (tied slots move together);
    ``probes``: the signal (y) indices recorded, in the signals' units.  With ``threads`` > 1 the
    columns are split into that many parts (each at least :data:`PART` columns, each computing
    the primal again), run in parallel threads: faster on idle cores, more work in all (measured
    slower on a loaded 2-core machine, so one part by default)."""

    def __init__(self, layout, columns, probes, threads: int | None = None):
        from concurrent.futures import ThreadPoolExecutor

        for name in layout.discrete_blocks:
            b = layout.blocks[name]
            raise SensitivityError(f"sampled block {name} ({type(b).__name__}): forward sensitivities through "
                                   "discrete updates are not generated; use the finite-difference method")
        self.layout = layout
        self.columns = [sorted(int(i) for i in c) for c in columns]
        self.probes = [int(q) for q in probes]
        if not self.columns:
            raise SensitivityError("no sensitivity columns (parameters) given")
        p = len(self.columns)
        n_parts = max(1, min(-(-p // PART), threads or 1))
        size = -(-p // n_parts)
        chunks = [self.columns[a:a + size] for a in range(0, p, size)]
        self.threads = len(chunks)
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        parts = [_Part(layout, cols, self.probes) for cols in chunks]
        self.parts = list(self._pool.map(_Part.compile, parts)) if self._pool else [p.compile() for p in parts]

    def run(self, par, x0, segments, dt: float, rec_every: int, S0=None, resume=None):
        """Integrate from t = 0: ``segments`` = [(n_steps, y)] (the signals y with the system inputs
        of that piece; every piece a whole number of steps).  Returns (t, Y, dY, fail_time or None):
        records every ``rec_every`` steps from t = 0 (the rows after a failure are NaN).
        ``S0``: the initial state sensitivity (states x columns), zero by default.
        ``resume``: :attr:`end` of an earlier run with the same ``par``, ``x0``, ``S0`` and
        segments up to its shorter horizon (a multiple of ``rec_every`` steps): this run continues
        from there (same numbers, fewer steps).  After a run, :attr:`end` is its own (None after
        a failure)."""
        par = np.ascontiguousarray(par, dtype=float)
        S0 = None if S0 is None else np.asarray(S0, dtype=float)
        jobs, a = [], 0
        for k, part in enumerate(self.parts):
            b = a + len(part.columns)
            jobs.append((part, None if S0 is None else S0[:, a:b], None if resume is None else resume[k]))
            a = b

        def go(job):
            return job[0].run(self.layout, len(self.probes), par, x0, segments, dt, rec_every, job[1], job[2])
        out = list(self._pool.map(go, jobs)) if self._pool else [go(j) for j in jobs]
        ends = [o[3] for o in out]
        self.end = None if any(e is None for e in ends) else ends
        rec = out[0][0]
        drec = np.concatenate([o[1] for o in out], axis=2)
        fails = [o[2] for o in out if o[2] is not None]
        t = np.arange(len(rec)) * rec_every * dt
        fail = min(fails) if fails else None
        if fail is not None:
            rec[t > fail] = np.nan
            drec[t > fail] = np.nan
        return t, rec, drec, fail


_BUILT: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def sensitivities(layout, columns, probes, threads: int | None = None) -> Sensitivities:
    """:class:`Sensitivities` of ``layout`` built once per process for each (columns, probes,
    threads): tracing and writing the C costs a few sensitivity runs, and a fit asks again for the
    same ones (every ``identify`` call, every start)."""
    key = (tuple(tuple(sorted(int(i) for i in c)) for c in columns), tuple(int(q) for q in probes), threads)
    built = _BUILT.setdefault(layout, {})
    if key not in built:
        built[key] = Sensitivities(layout, columns, probes, threads)
    return built[key]
