"""The hardware ceiling of the vector batch, measured: what one fish-step would cost if every
operation of the diagram's expression graph ran at its isolated vector throughput on this machine.

``op_counts(layout)`` counts the graph's operations per derivative evaluation (four per RK4 step) and
per output evaluation (one per record); ``throughputs(width)`` times each kind of operation alone in a
lane loop compiled with the batch's own flags (ns per element); ``ceiling`` combines them.  Memory,
register spills, dependency chains and the driver are left out on purpose: the ceiling is what the
arithmetic alone needs, so measured / ceiling is the gap the generated code leaves.
"""
from __future__ import annotations

import ctypes
import os
from collections import Counter

#: an op of the graph -> the timed kinds it costs, as c_simd writes it (asin is atan2 of a sqrt there)
_COST = {"sin": {"sin": 1}, "cos": {"cos": 1}, "asin": {"atan2": 1, "sqrt": 1, "simple": 3},
         "acos": {"atan2": 1, "sqrt": 1, "simple": 3}, "atan2": {"atan2": 1}, "atan": {"atan2": 1},
         "sqrt": {"sqrt": 1}, "hypot": {"sqrt": 1, "simple": 3}, "div": {"div": 1},
         "min": {"simple": 3}, "max": {"simple": 3}}

_SOURCE = r"""
#include <math.h>
#include <stdint.h>
#define M 1024
#pragma omp declare simd notinbranch
double sin(double);
#pragma omp declare simd notinbranch
double cos(double);
#pragma omp declare simd notinbranch
double atan2(double, double);
static double a[M], b[M], o[M];
#define KERNEL(name, EXPR) \
    static void name(void) { _Pragma("omp simd") for (int i = 0; i < M; i++) { const double x = a[i], y = b[i]; o[i] = EXPR; } }
KERNEL(k_sin, sin(x)) KERNEL(k_cos, cos(x + 0.0)) KERNEL(k_atan2, atan2(y, x))
KERNEL(k_sqrt, sqrt(x * x + 1.0)) KERNEL(k_div, y / x)
/* scalar libm, one call per value: what a build without vector forms pays */
__attribute__((optimize("no-tree-vectorize"))) static void k_scalar_sin(void)
{
    for (int i = 0; i < M; i++) o[i] = sin(a[i]);
}
/* 64 simple operations per element (4 independent chains of 8 multiply-adds), independent across
   elements: the peak throughput of plain arithmetic */
static void k_simple(void)
{
    _Pragma("omp simd") for (int i = 0; i < M; i++) {
        double v0 = a[i], v1 = b[i], v2 = a[i] + 1.0, v3 = b[i] + 1.0;
        for (int r = 0; r < 8; r++) {
            v0 = v0 * 0.999999 + 1e-7; v1 = v1 * 0.999999 + 1e-7;
            v2 = v2 * 0.999999 + 1e-7; v3 = v3 * 0.999999 + 1e-7;
        }
        o[i] = v0 + v1 + v2 + v3;
    }
}
double rf_ceiling_run(int which, int64_t repeats)
{
    static void (*const fn[])(void) = {k_simple, k_sin, k_cos, k_atan2, k_sqrt, k_div, k_scalar_sin};
    for (int i = 0; i < M; i++) { a[i] = 0.5 + 9.0 * i / M; b[i] = -0.99 + 1.98 * i / M; }
    double sink = 0.0;
    for (int64_t r = 0; r < repeats; r++) { fn[which](); sink += o[r % M]; __asm__ volatile("" ::: "memory"); }
    return sink;
}
"""
_KINDS = ("simple", "sin", "cos", "atan2", "sqrt", "div")
_TIMED = _KINDS + ("scalar_sin",)     # the last one for comparison only
_OPS_PER_ELEMENT = {"simple": 64}


def op_counts(layout) -> dict:
    """{"derivs": Counter(class -> count), "outputs": Counter(...)} of the code the batch runs: the
    diagram's expression graph specialised for its default members (trace.fixed_values), and for
    ``outputs`` what a record evaluates (the channels' cone)."""
    from .c_emit import ordered_nodes
    from .trace import channel_outputs, fixed_values, trace_layout

    tr = trace_layout(layout, fixed=fixed_values(layout))
    out = {}
    for name, roots in (("derivs", tr.derivs), ("outputs", channel_outputs(layout, tr.outputs))):
        c = Counter()
        for n in ordered_nodes(list(roots.values())):
            c.update(_COST.get(n.op, {"simple": 1}))
        out[name] = c
    return out


def throughputs(width: int | None = None, seconds: float = 0.05) -> dict:
    """ns per element of each kind of operation, alone in a lane loop (median of 5, in this thread's CPU time: other
    processes on the cores stretch wall time, not this)."""
    import time

    from .simd_batch import _BASE_FLAGS, build, vector_isa

    W, isa = vector_isa(width)
    lib = ctypes.CDLL(str(build(_SOURCE, _BASE_FLAGS + isa, tag="ceiling")))
    lib.rf_ceiling_run.restype = ctypes.c_double
    lib.rf_ceiling_run.argtypes = [ctypes.c_int, ctypes.c_int64]
    out = {"width": W}
    for k, kind in enumerate(_TIMED):
        lib.rf_ceiling_run(k, 50)                                    # warm: symbol binding, clock
        reps = 50
        while True:                                                  # calls enough for seconds / 5
            t0 = time.thread_time()
            lib.rf_ceiling_run(k, reps)
            if time.thread_time() - t0 > seconds / 5:
                break
            reps *= 2
        walls = []
        for _ in range(5):
            t0 = time.thread_time()
            lib.rf_ceiling_run(k, reps)
            walls.append(time.thread_time() - t0)
        out[kind] = sorted(walls)[2] / (reps * 1024 * _OPS_PER_ELEMENT.get(kind, 1)) * 1e9
    return out


def ceiling(counts: dict, ns: dict, nx: int, record_every: int = 10, cores: int | None = None) -> dict:
    """ns per fish-step on one core if only the arithmetic cost (4 derivative evaluations, the RK4
    combination, one output evaluation per ``record_every`` steps), and the fish·s/s it allows."""
    def cost(c):
        return sum(n * ns[k] for k, n in c.items())
    per_step = 4 * cost(counts["derivs"]) + cost(counts["outputs"]) / record_every + 12 * nx * ns["simple"]
    cores = cores or os.cpu_count() or 1
    parts = {k: 4 * counts["derivs"].get(k, 0) * ns[k] + counts["outputs"].get(k, 0) * ns[k] / record_every
             for k in _KINDS}
    return {"ns_per_fish_step": per_step, "cores": cores, "fish_s_per_s": cores * 1e9 / (1000 * per_step),
            "share": {k: v / per_step for k, v in parts.items()}}
