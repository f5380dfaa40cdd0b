"""``robofish bench``: speed and accuracy on this machine, in one run.

    robofish bench                  # the full set (about 5 minutes on 2 cores)
    robofish bench --quick          # shorter spans (about a minute)
    python -m robofish.sims.bench   # the same without the CLI (also: python sims/bench.py)

Prints, for the same command (f = 1 Hz, P3 = 15°) and dt = 1 ms RK4, first the default path (no
``--backend``: which backend the default chose, one fish and N = 10 000, medians of 5), then
(a) one fish 60 s through robofish (the default backend); (b) the same with the plain numpy baseline (sims/baseline.py),
and how far apart the trajectories are; accuracy against dt = 0.5 ms and of larger steps;
(c) batches N = 1, 100, 10 000 of different members (through run_batch, recording every channel at
100 Hz, N = 10 000 streamed to a memmap) and the baseline on the same batches; (d) the exported FMU
through fmpy.  Speeds are fish·simulated-seconds per wall second; walls are the best of a few repeats
where a run is short, because other processes share the cores.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from ..errors import RobofishError

from .bench_measure import TARGETS, _say, accuracy, baseline_fish, batch, grid_members, machine, one_fish


def default_backends(layout=None) -> dict:
    """What the default (no ``backend`` given) runs on, as robofish.backends resolves it:
    {"one": backend of one member, "batch": of a batch, "asked": the simulator's default's name,
    "batch_asked": run_batch's}."""
    import inspect

    from ..backends import resolve
    from ..simulator import Simulator
    from ..batch import run_batch

    asked = inspect.signature(Simulator).parameters["backend"].default
    batch_asked = inspect.signature(run_batch).parameters["backend"].default
    return {"one": resolve(asked, batch=1), "batch": resolve(batch_asked, batch=2), "asked": asked,
            "batch_asked": batch_asked}


def default_path(layout, quick: bool, n_large: int) -> dict:
    """The default path first (what a user gets without --backend): one fish and the large batch,
    medians of 5, and the backend the default chose."""
    chosen = default_backends(layout)
    span_one, span_big = (10.0, 0.5) if quick else (60.0, 2.0)
    one = one_fish(layout, span_one, repeats=5, backend=chosen["asked"])
    one.pop("result")
    big = batch(n_large, span_big, repeats=5, backend=None)
    _say(f"default path (no --backend: '{chosen['asked']}' chose {chosen['one']} for one member, "
         f"{chosen['batch']} for batches):")
    _say(f"    one fish {span_one:g} s: {one['median_fish_s_per_s']:.0f}x real time (median of 5; best "
         f"{one['fish_s_per_s']:.0f}x; building or loading the code took {one['prepare_s']:.2f} s)")
    _say(f"    batch N = {n_large} x {span_big:g} s, every channel at 100 Hz: {big['median_fish_s_per_s']:.0f} fish·s/s "
         f"(median of 5; best {big['fish_s_per_s']:.0f}; {big['cpu_s']:.2f} s CPU per run)")
    return {"backends": chosen, "one_fish": one, "large": big}


def parallel_efficiency(n: int, duration: float) -> dict:
    """numba's prange loop over members with one numba thread against all of them (same batch)."""
    from ..backends import has_numba
    if not has_numba():
        return {}
    import numba
    from ..batch import run_batch

    members = grid_members(n)
    threads = numba.get_num_threads()
    walls = {}
    for k in sorted({1, threads}):
        numba.set_num_threads(k)
        t0 = time.perf_counter()
        run_batch("robofish", members, duration, record_dt=0.01, channels=["X"], progress=False, backend="numba")
        walls[k] = time.perf_counter() - t0
    numba.set_num_threads(threads)
    return {"threads": threads, "speedup": walls[1] / walls[threads],
            "efficiency": walls[1] / walls[threads] / threads, "n": n, "duration_s": duration}


def baseline_batch(n: int, duration: float) -> dict:
    from . import baseline

    ms = grid_members(n)
    t0 = time.perf_counter()
    baseline.simulate(duration, f=[m["f"] for m in ms], P=[(m["P1"], m["P2"], m["P3"]) for m in ms],
                      O=[(0.0, 0.0, m["O3"]) for m in ms], record_dt=0.01)
    wall = time.perf_counter() - t0
    return {"n": n, "duration_s": duration, "wall_s": wall, "fish_s_per_s": n * duration / wall}


def fmu(duration: float, fmu_path: str | None, workdir: str) -> dict:
    """(d): both FMU kinds (native C and Python-backed) beside the native simulator, built here unless a
    Python-backed FMU is given; a dict with 'skipped' otherwise."""
    try:
        from ..fmu_export.bench import bench_kinds
        return bench_kinds(workdir, duration, 0.01, python_fmu=fmu_path)
    except Exception as e:  # a broken FMU toolchain: report, do not crash the bench
        return {"skipped": f"FMU bench failed: {type(e).__name__}: {e}"}


# ---------------------------------------------------------------------------------- report
def run_bench(quick: bool = False, fmu_path: str | None = None, skip_fmu: bool = False,
              n_large: int = 10000, skip_simd: bool = False) -> dict:
    from ..assembly import load_layout

    span_one = 10.0 if quick else 60.0
    span_base = 5.0 if quick else 60.0
    span = {1: span_one, 100: 5.0 if quick else 10.0, n_large: 0.5 if quick else 2.0}
    base_span = {1: 2.0 if quick else 10.0, 100: 1.0 if quick else 2.0, n_large: 0.05 if quick else 0.2}
    report = {"machine": machine(), "quick": quick}
    m = report["machine"]
    _say(f"machine: {m['cpu']}, {m['cores']} cores, load average {m['load_avg']} "
         f"(python {m['python']}, numpy {m['numpy']}, numba {m.get('numba')})")
    layout = load_layout("robofish")
    default = report["default"] = default_path(layout, quick, n_large)
    from .bench_startup import run_startup
    report["startup"] = run_startup(_say)
    from .bench_agreement import run_agreement
    report["agreement"] = run_agreement(_say)

    a = one_fish(layout, span_one, repeats=3)
    a["backend"] = default["backends"]["one"]
    _say(f"(a) robofish, one fish, {span_one:g} s at dt = 1 ms RK4, default backend ({a['backend']}): "
         f"{a['wall_s']:.3f} s wall = {a['fish_s_per_s']:.0f}x real time (best of 3; loading the compiled code "
         f"took {a['prepare_s']:.1f} s)")
    res = a.pop("result")
    report["_one_fish_result"] = res            # for (e)'s agreement; not in the JSON
    from ..backends import has_numba
    if has_numba() and a["backend"] != "numba":  # the numba path, which (e) compares the C backends with
        an = one_fish(layout, span_one, repeats=3, backend="numba")
        report["_one_fish_result"] = an.pop("result")
        report["one_fish_numba"] = an
        _say(f"(a) the same fish on numba: {an['wall_s']:.3f} s wall = {an['fish_s_per_s']:.0f}x real time "
             f"(best of 3; loading the compiled glue took {an['prepare_s']:.1f} s)")
    b = baseline_fish(span_base)
    k = len(b["t"])
    diff_pos = float(np.abs(res.data[:k, 0, 0:3] - b["data"][:, 0, 0:3]).max())
    diff_all = float(np.nanmax(np.abs(res.data[:k, 0, :] - b["data"][:, 0, :])))
    b.update(pos_diff_m=diff_pos, max_channel_diff=diff_all, ratio=a["fish_s_per_s"] / b["fish_s_per_s"])
    del b["t"], b["data"]
    _say(f"(b) plain numpy baseline, same fish, {span_base:g} s: {b['wall_s']:.2f} s wall = "
         f"{b['fish_s_per_s']:.2f}x real time; robofish/baseline = {b['ratio']:.0f}x; "
         f"same trajectory: max |position difference| {diff_pos:.1e} m (largest channel difference {diff_all:.1e})")
    report["one_fish"], report["baseline"] = a, b

    acc = accuracy(layout, 60.0)
    report["accuracy"] = acc
    _say("accuracy, position error against dt = 0.5 ms RK4 after 60 s (swim f=1 P3=15 | 3D maneuver):")
    for r in acc:
        _say(f"    dt = {r['dt_ms']:g} ms: final {r['final_err_m'][0]:.1e} m | {r['final_err_m'][1]:.1e} m, "
             f"max over the run {max(r['max_err_m']):.1e} m (travel {r['travel_m'][0]:.2f} m | {r['travel_m'][1]:.2f} m)")

    rows = []
    with tempfile.TemporaryDirectory(prefix="robofish-bench-") as tmp:
        for n in (1, 100, n_large):
            r = batch(n, span[n], repeats=3 if n == 1 else 1, stream_dir=tmp if n == n_large else None)
            bb = baseline_batch(n, base_span[n])
            r["baseline_fish_s_per_s"] = bb["fish_s_per_s"]
            r["baseline_duration_s"] = bb["duration_s"]
            r["ratio"] = r["fish_s_per_s"] / bb["fish_s_per_s"]
            rows.append(r)
            _say(f"(c) batch N = {n:>5}, {span[n]:g} s each, default backend ({r['backend']}): {r['fish_s_per_s']:8.0f} fish·s/s "
                 f"({r['wall_s']:.2f} s wall{', streamed to a memmap' if r['streamed'] else ''}, "
                 f"peak extra memory {r['anon_peak_mib']:.0f} MiB); baseline {bb['fish_s_per_s']:.1f} fish·s/s "
                 f"({bb['duration_s']:g} s) -> {r['ratio']:.0f}x")
        report["batches"] = rows
        big = rows[-1]
        pe = parallel_efficiency(n_large, span[n_large] / 2)
        report["parallel"] = pe
        if pe:
            _say(f"    parallel efficiency of numba's member loop, N = {n_large} x {pe['duration_s']:g} s: {pe['speedup']:.2f}x on "
                 f"{pe['threads']} threads ({100 * pe['efficiency']:.0f} %)")
        full_gib = 6001 * n_large * 19 * 8 / 2 ** 30
        report["memory"] = {"in_memory_60s_gib": full_gib, "streamed_peak_mib": big["anon_peak_mib"]}
        _say(f"    memory: N = {n_large} x 60 s x 100 Hz x 19 channels would be {full_gib:.1f} GiB in RAM; "
             f"run_batch(out=np.memmap) streams it: peak extra memory {big['anon_peak_mib']:.0f} MiB "
             f"(independent of the duration: pieces of {32} MiB per chunk)")
        if skip_simd:
            _say("(e) vector C batch: skipped (--no-simd)")
        elif shutil.which(os.environ.get("CC", "gcc")) is None:
            _say("(e) vector C batch: skipped (no C compiler: install gcc or set CC)")
        else:
            from .bench_simd import run_simd
            report["simd"] = run_simd(layout, report, quick, tmp, n_large)
        report.pop("_one_fish_result", None)
        from ..envs.bench import run_rl
        report["rl"] = run_rl(quick, _say)            # (f): the Gymnasium vector env (robofish/envs/bench.py)
        if skip_fmu:
            d = {"skipped": "--no-fmu"}
        else:
            d = fmu(2.0 if quick else 10.0, fmu_path, tmp)
    report["fmu"] = d
    if "skipped" in d:
        _say(f"(d) FMUs: skipped: {d['skipped']}")
    else:
        from ..fmu_export.bench import format_rows
        for line in format_rows(d):
            _say(line)

    from ..codegen.derivatives_bench import say_jvp_cost  # (f): what J·v costs beside f
    report["derivatives"] = say_jvp_cost(layout, _say)
    ok = {f"default path, one fish >= {TARGETS['default_realtime']:.0f}x real time (median of 5)":
          default["one_fish"]["median_fish_s_per_s"] >= TARGETS["default_realtime"],
          f"default path, N = {n_large} >= {TARGETS['default_n10000']:.0f} fish·s/s (median of 5)":
          default["large"]["median_fish_s_per_s"] >= TARGETS["default_n10000"],
          "one fish >= 100x real time": a["fish_s_per_s"] >= TARGETS["realtime"],
          "one fish >= 50x the baseline": b["ratio"] >= TARGETS["vs_baseline"],
          f"N = {n_large}: >= 1000 fish·s/s": big["fish_s_per_s"] >= TARGETS["n10000"],
          "N = 10 000 x 60 s recording < 4 GiB (streamed)": big["anon_peak_mib"] < TARGETS["memory_gib"] * 1024}
    ok.update(report["startup"]["targets"])
    ok.update(report["agreement"]["targets"])
    ok.update(report.get("simd", {}).get("targets", {}))
    ok.update(report.get("rl", {}).get("targets", {}))     # (f)'s two, as its own line prints them
    if "skipped" not in d:
        from ..fmu_export.bench import targets as fmu_targets
        ok.update(fmu_targets(d))
    report["targets"] = ok
    report["machine"]["load_avg_end"] = [round(x, 2) for x in os.getloadavg()]
    _say(("targets (--quick: shorter spans than the targets are set for, so fixed costs weigh more): " if quick
          else "targets: ") + "; ".join(f"{k}: {'met' if v else 'MISSED'}" for k, v in ok.items()))
    _say(f"load average at the end: {report['machine']['load_avg_end']}")
    return report


def plot(report: dict, path: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io import atomic_path

    labels, fast, slow = [], [], []
    for r in report["batches"]:
        labels.append(f"N = {r['n']}")
        fast.append(r["fish_s_per_s"])
        slow.append(r["baseline_fish_s_per_s"])
    x = np.arange(len(labels))
    fig, ax = plt.subplots(figsize=(7, 4))
    chosen = report.get("default", {}).get("backends", {})
    ax.bar(x - 0.2, fast, 0.4, label=f"robofish, default backend (auto: {chosen.get('one', '?')} for one member, "
                                     f"{chosen.get('batch', '?')} for batches)")
    ax.bar(x + 0.2, slow, 0.4, label="plain numpy baseline")
    ax.axhline(TARGETS["default_n10000"], ls="--", c="gray", lw=0.8,
               label=f"target for N = 10 000 (issue 21): {TARGETS['default_n10000']:g} fish·s/s")
    for xi, v in [(xi - 0.2, v) for xi, v in zip(x, fast)] + [(xi + 0.2, v) for xi, v in zip(x, slow)]:
        ax.annotate(f"{v:.0f}" if v >= 10 else f"{v:.2g}", (xi, v), ha="center", va="bottom", fontsize=7)  # each bar says its value
    ax.set_yscale("log")
    ax.set_ylim(top=max(fast + slow + [TARGETS["default_n10000"]]) * 30)  # room for the legend above the bars
    ax.set_xticks(x, labels)
    ax.set_xlabel("batch size (members run together)")
    ax.set_ylabel("fish · simulated s / wall s")
    m = report["machine"]
    ax.set_title(f"robofish bench: {m['cpu'][:40]}, {m['cores']} cores, load average {m.get('load_avg', '?')}"
                 f" -> {m.get('load_avg_end', '?')}", fontsize=8)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format=Path(path).suffix.lstrip(".") or "png")
    plt.close(fig)


# ---------------------------------------------------------------------------------- CLI
def add_arguments(p: argparse.ArgumentParser):
    from .. import validate as V

    p.add_argument("--quick", action="store_true", help="shorter spans (about a minute)")
    p.add_argument("--fmu", metavar="PATH", type=V.input_file,
                   help="time this Python-backed FMU (default: build one from the prototype)")
    p.add_argument("--no-fmu", action="store_true", help="skip (d), the FMU")
    p.add_argument("--n-large", type=V.integer(2, 10**7), default=10000, metavar="N", help="the large batch (default 10000)")
    p.add_argument("--json", metavar="PATH", type=V.output_file(), help="also write the figures as JSON")
    p.add_argument("--plot", metavar="PATH", type=V.figure_file, help="bar chart of the batch speeds (png/pdf/svg)")
    p.add_argument("--no-simd", action="store_true", help="skip (e), the vector C batch")
    p.add_argument("--scaling-plot", metavar="PATH", type=V.figure_file,
                   help="(e): fish·s/s over N = 1 ... 100 000 with the hardware ceiling (png/pdf/svg)")


def run(args) -> int:
    from ..io import all_or_nothing, atomic_path
    from ..validate import UsageError

    if args.fmu and args.no_fmu:
        raise UsageError("--fmu times an FMU and --no-fmu skips it: give one of them")
    outs = [p for p in (args.json, args.plot, args.scaling_plot) if p]
    if len({Path(p).resolve() for p in outs}) < len(outs):
        raise UsageError(f"--json, --plot and --scaling-plot must name different files, got {', '.join(outs)}")
    report = run_bench(quick=args.quick, fmu_path=args.fmu, skip_fmu=args.no_fmu, n_large=args.n_large,
                       skip_simd=args.no_simd)
    with all_or_nothing():  # the JSON and the plots replace the old ones together, or none does
        if args.json:
            with atomic_path(args.json) as tmp:
                Path(tmp).write_text(json.dumps(report, indent=2, default=float), encoding="utf-8")
        if args.plot:
            plot(report, args.plot)
        if args.scaling_plot and "simd" in report:
            from .bench_simd import plot_scaling
            plot_scaling(report, args.scaling_plot)
    for path in (args.json, args.plot, args.scaling_plot if "simd" in report else None):
        if path:
            _say(f"wrote {path}")
    return 0


def main(argv=None) -> int:
    from ..validate import Parser

    p = Parser(prog="robofish bench", description=__doc__.split("\n")[0])
    try:
        add_arguments(p)
        return run(p.parse_args(argv))
    except RobofishError as e:
        print(f"robofish bench: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
