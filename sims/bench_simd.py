"""Part (e) of ``robofish bench``: the vector C batch (``backend="simd"``, robofish.codegen.c_simd)
beside the default path, the numba path and the plain baselines, in the same run.

It measures one fish 60 s; N = 10 000 x 2 s with every channel recorded at 100 Hz (streamed to a
memmap); a scaling sweep N = 1 ... 100 000; the agreement with the numpy path and with the numba
path; the hardware ceiling (robofish.codegen.simd_ceiling: every operation of the expression graph
at its isolated vector throughput) and the isolated kernel, so the gap between them is measured.
"""
from __future__ import annotations

import os
import time

import numpy as np

COMMAND = {"f": 1.0, "P3": 15.0}


def _say(*a):
    print(*a, flush=True)


def _rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    """Largest difference of any channel over its range in ``b`` (robofish.backends.agreement)."""
    from ..backends.agreement import channel_difference
    return channel_difference(a, b)


def agreement_numpy(layout, members, duration: float) -> dict:
    """The same members through the numpy path and the vector C (the numpy path is slow: short)."""
    from ..batch import run_batch

    slow = run_batch("robofish", members, duration, record_dt=0.01, backend="numpy", progress=False)
    fast = run_batch("robofish", members, duration, record_dt=0.01, backend="simd", progress=False)
    return {"n": len(members), "duration_s": duration, "rel_diff": _rel_diff(fast.data, slow.data)}


def isolated_kernel(layout, steps: int = 2000) -> dict:
    """CPU ns per fish-step of the C alone: one 8-lane chunk (and one 4-lane chunk, what a single
    fish runs) in cache, no recording, from a swimming state (the first steps from rest also pay the
    one-time symbol binding)."""
    from ..codegen.simd_batch import simd_batch
    from ..codegen.trace import fixed_values
    from ..simulator import Simulator

    sb = simd_batch(layout, fixed=fixed_values(layout))  # the code a batch of default members runs
    out = {}
    for lib in sb.libs:
        sim = Simulator(layout, batch=lib.W, backend="numpy")
        sim.set_inputs(**COMMAND)
        X, Y, P = sim.X.copy(), sim.Y.copy(), sim.PAR.copy()
        failed, ft = np.zeros(lib.W, bool), np.full(lib.W, np.nan)
        sb.advance(0.0, 1e-3, 500, X, Y, P, None, failed, ft, None, None, 0, 0, 0)
        walls = []
        for k in range(5):
            t0 = time.thread_time()
            sb.advance(0.5 + k * steps * 1e-3, 1e-3, steps, X, Y, P, None, failed, ft, None, None, 0, 0, 0)
            walls.append(time.thread_time() - t0)
        chunk_step = sorted(walls)[2] / steps * 1e9
        out[lib.W] = {"chunk_step_ns": chunk_step, "fish_step_ns": chunk_step / lib.W}
    return out


def hardware_ceiling(layout) -> dict:
    from ..codegen.simd_ceiling import ceiling, op_counts, throughputs
    from ..codegen.simd_batch import simd_batch
    from ..codegen.trace import fixed_values

    counts = op_counts(layout)
    out = {"ops": {k: dict(v) for k, v in counts.items()}}
    for lib in simd_batch(layout, fixed=fixed_values(layout)).libs:
        ns = throughputs(lib.W)
        c = ceiling(counts, ns, layout.x_size)
        out[lib.W] = {"throughput_ns": ns, **c, "one_fish_realtime": 1e9 / (1000 * lib.W * c["ns_per_fish_step"])}
    return out


def scaling(spans: dict, stream_dir: str, reuse: dict) -> list[dict]:
    """fish·s/s of the vector C over N (``reuse``: rows already measured, by N)."""
    from .bench_measure import batch

    rows = []
    for n, dur in spans.items():
        r = reuse.get(n) or batch(n, dur, repeats=3 if n <= 100 else 1,
                                  stream_dir=stream_dir if n >= 10000 else None, backend="simd")
        rows.append(r)
        _say(f"    N = {n:>6} x {r['duration_s']:g} s: {r['fish_s_per_s']:8.0f} fish·s/s ({r['wall_s']:.2f} s wall, "
             f"{r['cpu_s']:.2f} s CPU{', streamed' if r['streamed'] else ''})")
    return rows


def run_simd(layout, report: dict, quick: bool, tmp: str, n_large: int) -> dict:
    """Part (e); reads (a), (b) and (c) from ``report`` for the ratios.  Returns its own report."""
    from .bench_measure import TARGETS, batch, grid_members, one_fish

    out = {}
    a = one_fish(layout, 10.0 if quick else 60.0, repeats=3, backend="simd")
    res = a.pop("result")
    ref = report.get("one_fish_numba", report["one_fish"])  # the numba path where it is installed
    ref_name = "the numba path (a)" if "one_fish_numba" in report else f"(a) ({report['one_fish'].get('backend')})"
    a["vs_numba"] = a["fish_s_per_s"] / ref["fish_s_per_s"]
    a["vs_baseline"] = a["fish_s_per_s"] / report["baseline"]["fish_s_per_s"]
    numba_run = report.pop("_one_fish_result")
    a["rel_diff_numba"] = _rel_diff(res.data, numba_run.data)
    out["one_fish"] = a
    _say(f"(e) vector C (backend simd), one fish {a['duration_s']:g} s: {a['wall_s']:.3f} s wall = "
         f"{a['fish_s_per_s']:.0f}x real time (best of 3; building or loading the C took {a['prepare_s']:.1f} s); "
         f"{a['vs_numba']:.1f}x {ref_name}, {a['vs_baseline']:.0f}x the baseline (b); largest channel "
         f"difference from it over {a['duration_s']:g} s: {a['rel_diff_numba']:.1e} of the channel's range")

    c1 = one_fish(layout, a["duration_s"], repeats=5, backend="c")
    c1["rel_diff_numba"] = _rel_diff(c1.pop("result").data, numba_run.data)
    c1["vs_numba"] = c1["fish_s_per_s"] / ref["fish_s_per_s"]
    out["one_fish_c"] = c1
    _say(f"(e) one-member C (backend c: the RK4 step as one function, the block instances in AVX2 lanes), "
         f"one fish {c1['duration_s']:g} s: {c1['median_fish_s_per_s']:.0f}x real time (median of 5; best "
         f"{c1['fish_s_per_s']:.0f}x); "
         f"{c1['vs_numba']:.1f}x {ref_name}; largest channel difference from it: "
         f"{c1['rel_diff_numba']:.1e} of the channel's range")

    ag = agreement_numpy(layout, grid_members(8), 0.5 if quick else 2.0)
    out["agreement"] = ag
    _say(f"    agreement with the numpy path, {ag['n']} members x {ag['duration_s']:g} s, every channel: largest "
         f"difference {ag['rel_diff']:.1e} of the channel's range (bound 1e-9)")

    big_c = next(r for r in report["batches"] if r["n"] == n_large)
    big = batch(n_large, big_c["duration_s"], repeats=1, stream_dir=tmp, backend="simd")
    big["vs_numba"] = big["fish_s_per_s"] / big_c["fish_s_per_s"]
    big["vs_baseline"] = big["fish_s_per_s"] / big_c["baseline_fish_s_per_s"]
    out["large"] = big
    big["fish_s_per_cpu_s"] = n_large * big["duration_s"] / big["cpu_s"]
    _say(f"(e) vector C, N = {n_large} x {big['duration_s']:g} s, every channel at 100 Hz streamed to a memmap: "
         f"{big['fish_s_per_s']:.0f} fish·s/s ({big['wall_s']:.2f} s wall; {big['cpu_s']:.2f} s CPU = "
         f"{big['fish_s_per_cpu_s']:.0f} fish·s per CPU-second; peak extra "
         f"memory {big['anon_peak_mib']:.0f} MiB); {big['vs_baseline']:.0f}x the batched numpy baseline")

    _say("    scaling (vector C, every channel at 100 Hz):")
    spans = {1: 10.0, 10: 10.0, 100: 5.0, 1000: 2.0, 10000: 2.0, 100000: 0.2}
    if quick:
        spans = {n: d / 4 for n, d in spans.items()}
    reuse = {n_large: big} if n_large in spans and spans[n_large] == big["duration_s"] else {}
    out["scaling"] = scaling(spans, tmp, reuse)

    kern = isolated_kernel(layout)
    ceil = hardware_ceiling(layout)
    out["kernel"], out["ceiling"] = kern, ceil
    cores = os.cpu_count() or 1
    for W in kern:
        c = ceil[W]
        _say(f"    {W}-lane chunks: isolated kernel {kern[W]['fish_step_ns']:.0f} ns per fish-step (CPU, one core); "
             f"ceiling {c['ns_per_fish_step']:.0f} ns (every op at its isolated throughput: "
             + ", ".join(f"{k} {100 * v:.0f} %" for k, v in c["share"].items() if v >= 0.005)
             + f") -> kernel/ceiling {kern[W]['fish_step_ns'] / c['ns_per_fish_step']:.2f}")
    for W in kern:
        ns = ceil[W]["throughput_ns"]
        _say(f"    {W} lanes, ns per value alone in a lane loop: " + ", ".join(
            f"{k} {ns[k]:.3f}" for k in ("simple", "sin", "cos", "atan2", "sqrt", "div"))
             + f"; scalar libm sin {ns['scalar_sin']:.1f} ({ns['scalar_sin'] / ns['sin']:.0f}x the vector form)")
    wide = max(kern)
    out["ceiling_fish_s_per_s"] = ceil[wide]["fish_s_per_s"]
    out["kernel_fish_s_per_s"] = cores * 1e9 / (1000 * kern[wide]["fish_step_ns"])
    narrow = min(kern)
    out["one_fish_kernel_realtime"] = 1e9 / (1000 * kern[narrow]["chunk_step_ns"])
    _say(f"    hardware ceiling on {cores} cores: {out['ceiling_fish_s_per_s']:.0f} fish·s/s; the isolated kernel "
         f"would give {out['kernel_fish_s_per_s']:.0f}; measured N = {n_large}: {big['fish_s_per_s']:.0f} "
         f"(the rest: recording, packing, Python, threads and the load of the machine)")
    _say(f"    one fish runs a whole {narrow}-lane chunk: {kern[narrow]['chunk_step_ns']:.0f} ns per step "
         f"= {out['one_fish_kernel_realtime']:.0f}x real time for the kernel alone, ceiling "
         f"{ceil[narrow]['one_fish_realtime']:.0f}x")
    out["targets"] = {
        f"simd N = {n_large} >= {TARGETS['simd_n10000']:.0f} fish·s/s": big["fish_s_per_s"] >= TARGETS["simd_n10000"],
        f"simd N = {n_large} >= {TARGETS['simd_vs_baseline_batch']:.0f}x the batched baseline":
            big["vs_baseline"] >= TARGETS["simd_vs_baseline_batch"],
        f"one fish (simd or c, median) >= {TARGETS['simd_realtime']:.0f}x real time":
            max(a["median_fish_s_per_s"], c1["median_fish_s_per_s"]) >= TARGETS["simd_realtime"],
        "simd agrees with the numpy path to 1e-9": ag["rel_diff"] <= TARGETS["simd_rel_diff"],
        f"simd and c agree with (a) to {TARGETS['backends_rel_diff']:g} of each channel's range":
            max(a["rel_diff_numba"], c1["rel_diff_numba"]) <= TARGETS["backends_rel_diff"],
    }
    return out


def plot_scaling(report: dict, path: str):
    """fish·s/s over N for the vector C, the default path's batches (c) and the baseline, with the ceiling line."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from pathlib import Path

    from ..io import atomic_path

    e = report["simd"]
    fig, ax = plt.subplots(figsize=(6.4, 4))
    sc = e["scaling"]
    ax.plot([r["n"] for r in sc], [r["fish_s_per_s"] for r in sc], "o-", label="vector C (backend simd)")
    cores = report["machine"]["cores"] or 1

    def threads(n):                    # threads share a call's chunks: one thread below two 8-lane chunks
        return min(cores, n // 8) if n >= 16 else 1
    ax.plot([r["n"] for r in sc], [threads(r["n"]) * r["n"] * r["duration_s"] / r["cpu_s"] for r in sc], "o--",
            c="tab:blue", alpha=0.45, label="vector C, fish·s per CPU-second x threads (the cores to itself)")
    cb = report["batches"]
    ax.plot([r["n"] for r in cb], [r["fish_s_per_s"] for r in cb], "s-",
            label="(c) N = " + ", ".join(str(r["n"]) for r in cb) + ": the default backend ("
                  + ", ".join(f"{r.get('backend', '?')}" for r in cb) + ")")
    ax.plot([r["n"] for r in cb], [r["baseline_fish_s_per_s"] for r in cb], "^-", label="plain batched numpy baseline")
    ax.axhline(e["ceiling_fish_s_per_s"], c="k", lw=1.2, label="hardware ceiling (every op at its vector throughput)")
    ax.axhline(e["kernel_fish_s_per_s"], c="gray", ls=":", lw=1, label="isolated kernel on all cores")
    ax.axhline(5000, c="tab:red", ls="--", lw=0.8, label="target 5000 fish·s/s at N = 10 000 (issue 13)")
    ax.axhline(8000, c="tab:purple", ls="--", lw=0.8, label="target 8000 fish·s/s at N = 10 000 (issue 21)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("members N (every channel recorded at 100 Hz)")
    ax.set_ylabel("fish · simulated s / wall s")
    m = report["machine"]
    ax.set_title(f"{m['cpu'][:40]}, {m['cores']} cores, load {m['load_avg'][0]:.1f}", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format=Path(path).suffix.lstrip(".") or "png")
    plt.close(fig)
