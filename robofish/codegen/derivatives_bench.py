"""What an exact derivative costs: the generated ``rf_jvp``, ``rf_vjp`` and ``rf_jacobian``
(:mod:`robofish.codegen.derivatives`) timed against one evaluation of ``rf_f`` (the right-hand side
and outputs), in C loops compiled beside them (no Python call in the timed part), at a swimming
state; medians of several repeats, each ratio from the same run.  ``robofish bench`` prints it."""
from __future__ import annotations

import ctypes
import statistics

import numpy as np

_HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdint.h>
#include <time.h>
#include "rf_deriv.h"
static double rf_now(void) { struct timespec s; clock_gettime(CLOCK_MONOTONIC, &s); return s.tv_sec + 1e-9 * s.tv_nsec; }
/* seconds per call of f (0), jvp (1), vjp (2) or jacobian (3), over n calls; sink defeats dead-code removal */
double rf_deriv_time(int which, int64_t n, double t, const double *x, const double *y, const double *par,
                     const double *d, double *out, double *sink)
{
    const double t0 = rf_now();
    for (int64_t k = 0; k < n; ++k) {
        switch (which) {
        case 0: rf_f(t, x, y, par, out); break;
        case 1: rf_jvp(t, x, y, par, d, out); break;
        case 2: rf_vjp(t, x, y, par, d, out); break;
        default: rf_jacobian(t, x, y, par, out); break;
        }
        *sink += out[0];
    }
    return (rf_now() - t0) / (double)n;
}
"""

KINDS = ("f", "jvp", "vjp", "jacobian")


def jvp_cost(layout, x=None, u=None, t: float = 0.0, repeats: int = 7, budget_s: float = 0.05) -> dict:
    """Seconds per call of f, J v, wᵀ J and J (medians of ``repeats``, each ~``budget_s``) and their
    ratios to f, at (t, x, u) (default: the initial state and the inputs' starts)."""
    from .toolchain import compile_shared
    from .derivatives import c_sources, derivative_graph

    g = derivative_graph(layout)
    files = dict(c_sources(layout, g), **{"rf_deriv_bench.c": _HARNESS})
    lib = ctypes.CDLL(str(compile_shared(files, tag="deriv_bench")))
    lib.rf_deriv_time.restype = ctypes.c_double
    nf, nv = g.shape
    x = layout.initial_state() if x is None else np.asarray(x, dtype=float)
    u = layout.default_inputs() if u is None else np.asarray(u, dtype=float)
    y = np.zeros(max(layout.y_size, 1))
    for k, v in enumerate(g.knowns[g.n_states:g.n_states + g.n_inputs]):
        y[v.index] = u[k] * v.scale
    par = layout.default_params()
    rng = np.random.default_rng(0)
    d = rng.standard_normal(max(nf, nv) + 1)
    out = np.zeros(nf * nv + nf + nv + 1)
    sink = np.zeros(1)
    P = ctypes.POINTER(ctypes.c_double)
    args = [ctypes.c_double(t)] + [a.ctypes.data_as(P) for a in (x, y, par, d, out, sink)]

    def per_call(which, n):
        return lib.rf_deriv_time(ctypes.c_int(which), ctypes.c_int64(n), *args)

    report = {"rows": nf, "columns": nv, "nnz": sum(len(r) for r in g.sparsity)}
    for which, kind in enumerate(KINDS):
        n = max(1, int(budget_s / max(per_call(which, 10), 1e-9)))  # calibrate, then time
        report[f"{kind}_s"] = statistics.median(per_call(which, n) for _ in range(repeats))
    for kind in KINDS[1:]:
        report[f"{kind}_over_f"] = report[f"{kind}_s"] / report["f_s"]
    return report


def say_jvp_cost(layout, say=print, **kw) -> dict:
    """:func:`jvp_cost` at a forward swim (1 s of f = 1 Hz, P3 = 15°, from rest), printed in one line."""
    from . import CodegenError
    from ..simulator import Simulator

    sim = Simulator(layout)
    names = list(layout.diagram.inputs)
    sim.set_inputs(**{k: v for k, v in {"f": 1.0, "P3": 15.0}.items() if k in names})
    sim.advance_to(1.0)
    u = np.array([sim.inputs()[n][0] for n in names])
    try:
        r = jvp_cost(layout, sim.X[0].copy(), u, sim.t, **kw)
    except CodegenError as e:  # no C compiler: the rest of the bench stands
        say(f"(f) exact derivatives: skipped ({e})")
        return {"skipped": str(e)}
    say(f"(f) exact derivatives (C from the traced graph, {r['rows']} x {r['columns']} Jacobian, {r['nnz']} "
        f"structural non-zeros): one right-hand side {1e6 * r['f_s']:.2f} µs; J·v {r['jvp_over_f']:.2f}x it, "
        f"wᵀ·J {r['vjp_over_f']:.2f}x, the whole J {r['jacobian_over_f']:.0f}x (medians of 7, same run)")
    return r
