"""Speed of the exported FMUs, both kinds side by side with the native simulator, in one run.

Per communication step (doStep + reading every output): the Python-backed and the native FMU through
fmpy (what a Python master pays: ctypes calls included), the native FMU through a minimal C host
(what a C/C++ master pays; with the model it picks on this CPU and forced portable), and
``Simulator.advance_to`` + ``channels()``; and what the C simulator's compiled step itself spends on
the same span (one call for the whole run: no Python in it).  Times are medians over chunks of the
run; ratios are against the native simulator and the C simulator measured in the same run.
"""
from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import tempfile
import time
import zipfile
from pathlib import Path

from ..errors import RobofishError

DEFAULT_INPUTS = {"f": 1.0, "P3": 15.0}
CHUNKS = 5


def _fmpy_slave(fmu_path: Path):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu_path))
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise RobofishError(f"{fmu_path}: bench_fmu runs FMI 2.0 co-simulation FMUs (this is FMI {md.fmiVersion})")
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu_path)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    return md, slave


def _chunked(n: int, step) -> float:
    """Median wall time per call of ``step(k)`` for k = 1..n, over CHUNKS chunks [µs]."""
    bounds = [round(i * n / CHUNKS) for i in range(CHUNKS + 1)]
    per = []
    for a, b in zip(bounds, bounds[1:]):
        t0 = time.perf_counter()
        for k in range(a + 1, b + 1):
            step(k)
        per.append((time.perf_counter() - t0) / max(b - a, 1) * 1e6)
    return statistics.median(per)


def bench_fmu(fmu_path, duration: float = 10.0, comm_step: float = 0.01, inputs=None) -> dict:
    """Run ``fmu_path`` (FMI 2) for ``duration`` simulated seconds in fmpy (doStep + getReal of every
    output each communication step)."""
    fmu_path = Path(fmu_path)
    if not fmu_path.is_file():
        raise RobofishError(f"{fmu_path}: no such FMU")
    md, slave = _fmpy_slave(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    cmds = {k: v for k, v in (DEFAULT_INPUTS if inputs is None else inputs).items() if k in vr}
    t0 = time.perf_counter()
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    if cmds:
        slave.setReal([vr[k] for k in cmds], list(cmds.values()))
    slave.exitInitializationMode()
    t1 = time.perf_counter()
    # a Python-backed FMU's first step compiles (or loads numba's cache for) its private robofish
    slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=comm_step)
    slave.getReal(outputs)
    t2 = time.perf_counter()
    n = int(round(duration / comm_step))

    def step(k):
        slave.doStep(currentCommunicationPoint=k * comm_step, communicationStepSize=comm_step)
        slave.getReal(outputs)
    per = _chunked(n - 1, step)
    slave.terminate()
    slave.freeInstance()
    return {"fmu": str(fmu_path), "duration_s": duration, "comm_step_s": comm_step, "steps": n,
            "init_wall_s": t2 - t0, "instantiate_ms": (t1 - t0) * 1e3, "first_step_ms": (t2 - t1) * 1e3,
            "per_step_us": per, "wall_s": per * n * 1e-6, "fish_sim_s_per_s": comm_step / (per * 1e-6)}


def bench_native(assembly, duration: float = 10.0, comm_step: float = 0.01, dt: float = 1e-3,
                 inputs=None, overrides=()) -> dict:
    """The same run natively: Simulator.advance_to every ``comm_step`` and reading every channel."""
    from ..assembly import load_layout
    from ..simulator import Simulator

    sim = Simulator(load_layout(assembly, list(overrides)), batch=1, dt=dt)
    cmds = {k: v for k, v in (DEFAULT_INPUTS if inputs is None else inputs).items() if k in sim.layout.diagram.inputs}
    sim.set_inputs(**cmds)
    sim.advance_to(comm_step)  # compile / load the cache outside the timing
    sim.reset()
    sim.set_inputs(**cmds)
    n = int(round(duration / comm_step))

    def step(k):
        sim.advance_to(k * comm_step)
        sim.channels()
    per = _chunked(n, step)
    return {"duration_s": duration, "comm_step_s": comm_step, "steps": n, "per_step_us": per,
            "wall_s": per * n * 1e-6, "fish_sim_s_per_s": comm_step / (per * 1e-6)}


def bench_c_simulator(assembly, duration: float = 10.0, comm_step: float = 0.01, dt: float = 1e-3,
                      inputs=None) -> dict:
    """What the C simulator (``backend="c"``) spends per ``comm_step``: its compiled batch step driven
    for a whole chunk of the run in one call, so no Python time is in it (median of CHUNKS chunks)."""
    import numpy as np

    from ..assembly import load_layout
    from ..codegen.c_library import batch_library
    from ..codegen.trace import fixed_values
    from ..simulator import Simulator

    layout = load_layout(assembly)
    sim = Simulator(layout, batch=1, dt=dt, backend="c")
    cmds = {k: v for k, v in (DEFAULT_INPUTS if inputs is None else inputs).items() if k in layout.diagram.inputs}
    sim.set_inputs(**cmds)
    X, Y, PAR = sim.X.copy(), sim.Y.copy(), sim.PAR.copy()
    lib = batch_library(layout, fixed_values(layout, PAR))  # the code the simulator runs for this member
    failed, fail_time = np.zeros(1, dtype=bool), np.zeros(1)
    rec, probe = np.zeros((1, 1, 1)), np.zeros(0, dtype=np.int64)
    n = int(round(duration / dt))
    bounds = [round(i * n / CHUNKS) for i in range(CHUNKS + 1)]
    per = []
    for a, b in zip(bounds, bounds[1:]):
        t0 = time.perf_counter()
        lib.advance(a * dt, dt, b - a, X, Y, PAR, None, failed, fail_time, rec, probe, a, 0, 0)
        per.append((time.perf_counter() - t0) / ((b - a) * dt / comm_step) * 1e6)
    if failed[0]:
        raise RobofishError(f"the C simulator's run of {assembly} diverged at t = {fail_time[0]:g} s")
    per_step = statistics.median(per)
    return {"duration_s": duration, "comm_step_s": comm_step, "steps": int(round(duration / comm_step)),
            "per_step_us": per_step, "fish_sim_s_per_s": comm_step / (per_step * 1e-6)}


def bench_c_host(fmu_path, duration: float = 10.0, comm_step: float = 0.01, inputs=None,
                 portable: bool = False) -> dict:
    """The native FMU (FMI 2) driven by a minimal C host (bench_host.c, compiled here; three processes,
    the median one); ``portable``: its portable model forced (ROBOFISH_FMU_PORTABLE=1) instead of the
    one it picks on this CPU."""
    from fmpy import read_model_description

    from .native.builder import HERE, fmi_headers

    cc = shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise RobofishError("the C host bench needs a C compiler")
    md = read_model_description(str(fmu_path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outputs = [str(v.valueReference) for v in md.modelVariables if v.causality == "output"]
    cmds = [f"{vr[k]}={v!r}" for k, v in (DEFAULT_INPUTS if inputs is None else inputs).items() if k in vr]
    with tempfile.TemporaryDirectory(prefix="robofish_bench_") as tmp:
        tmp = Path(tmp)
        for name, text in fmi_headers(2).items():
            (tmp / name).write_text(text, encoding="utf-8")
        host = tmp / "bench_host"
        proc = subprocess.run([cc, "-O2", "-std=c99", f"-I{tmp}", str(HERE / "bench_host.c"), "-o", str(host), "-ldl"],
                              capture_output=True, text=True)
        if proc.returncode:
            raise RobofishError(f"bench_host.c did not compile: {proc.stderr.strip()[:300]}")
        lib = tmp / "fmu.so"
        with zipfile.ZipFile(fmu_path) as z:
            lib.write_bytes(z.read(f"binaries/linux64/{md.coSimulation.modelIdentifier}.so"))
        n = int(round(duration / comm_step))
        env = {**os.environ, "ROBOFISH_FMU_PORTABLE": "1" if portable else "0"}
        # three processes, the median of their medians: on this VM one host process in five or so ran
        # its every chunk ~35 % slower (7.7-9.3 µs per doStep against 5.6-5.9 in the others)
        runs = []
        for _ in range(3):
            proc = subprocess.run([str(host), str(lib), md.guid, str(n // CHUNKS), repr(comm_step), str(CHUNKS),
                                   *cmds, "--", *outputs], capture_output=True, text=True, timeout=600, env=env)
            if proc.returncode:
                raise RobofishError(f"bench_host failed ({proc.returncode}): {proc.stderr.strip()[:300]}")
            runs.append(json.loads(proc.stdout))
    r = sorted(runs, key=lambda run: statistics.median(run["per_step_us"]))[1]
    per = statistics.median(r["per_step_us"])
    return {"duration_s": duration, "comm_step_s": comm_step, "steps": n, "per_step_us": per,
            "instantiate_ms": r["instantiate_us"] / 1e3, "first_step_ms": r["first_step_us"] / 1e3,
            "fish_sim_s_per_s": comm_step / (per * 1e-6)}


def bench_kinds(workdir, duration: float = 10.0, comm_step: float = 0.01, assembly: str = "robofish",
                python_fmu=None) -> dict:
    """Both FMU kinds (FMI 2) and the native simulator in one run; builds what it needs in ``workdir``.
    Returns {"rows": {name: result}, "build_s": {...}}; a row that cannot run holds {"skipped": why}."""
    from .builder import build_fmu
    from .native.builder import build_native_fmu

    work = Path(workdir)
    rows, build = {}, {}
    t0 = time.perf_counter()
    native_fmu = build_native_fmu(assembly, work / "Native.fmu")
    build["native"] = time.perf_counter() - t0
    rows["native simulator"] = bench_native(assembly, duration, comm_step)
    try:
        rows["C simulator's step"] = bench_c_simulator(assembly, duration, comm_step)
    except Exception as e:  # no C compiler, or a broken one: report, do not lose the other rows
        rows["C simulator's step"] = {"skipped": f"{type(e).__name__}: {e}"}
    for name, portable in (("native FMU, C host", False), ("  forced portable", True)):
        try:
            rows[name] = bench_c_host(native_fmu, duration, comm_step, portable=portable)
        except RobofishError as e:
            rows[name] = {"skipped": str(e)}
    rows["native FMU, fmpy"] = bench_fmu(native_fmu, duration, comm_step)
    try:
        if python_fmu is None:
            t0 = time.perf_counter()
            python_fmu = build_fmu(assembly, work / "Python.fmu")
            build["python"] = time.perf_counter() - t0
        rows["Python FMU, fmpy"] = bench_fmu(python_fmu, duration, comm_step)
    except Exception as e:  # pythonfmu missing or broken: report, do not lose the other rows
        rows["Python FMU, fmpy"] = {"skipped": f"{type(e).__name__}: {e}"}
    base = rows["native simulator"]["per_step_us"]
    c_base = rows["C simulator's step"].get("per_step_us")
    for r in rows.values():
        if "per_step_us" in r:
            r["vs_native_simulator"] = r["per_step_us"] / base
            if c_base:
                r["vs_c_simulator"] = r["per_step_us"] / c_base
    return {"rows": rows, "build_s": build, "duration_s": duration, "comm_step_s": comm_step}


def format_rows(report: dict) -> list[str]:
    """The bench's lines for both FMU kinds (robofish bench prints them)."""
    lines = [f"(d) FMUs, one fish {report['duration_s']:g} s, communication step {report['comm_step_s'] * 1e3:g} ms "
             f"({int(round(report['comm_step_s'] / 1e-3))} RK4 steps), doStep + every output read; medians of {CHUNKS} chunks "
             "(the C host: the median of 3 processes):"]
    for name, r in report["rows"].items():
        if "skipped" in r:
            lines.append(f"    {name:<20} skipped: {r['skipped']}")
            continue
        first = f"; first doStep {r['first_step_ms']:.3f} ms after instantiation" if "first_step_ms" in r else ""
        vs_c = f", {r['vs_c_simulator']:.2f}x the C simulator's step" if "vs_c_simulator" in r else ""
        lines.append(f"    {name:<20} {r['per_step_us']:8.1f} µs per step = {r['fish_sim_s_per_s']:6.0f} fish·s/s "
                     f"({r['vs_native_simulator']:.2f}x the native simulator{vs_c}){first}")
    return lines


def targets(report: dict) -> dict:
    """Issue 21's FMU targets, from :func:`bench_kinds`' report: a 10 ms doStep in a C host costs at
    most 1.2x what the C simulator spends on the same 10 ms, and the first doStep takes < 1 ms."""
    r = report.get("rows", {}).get("native FMU, C host", {})
    if "vs_c_simulator" not in r:
        return {}
    return {"native FMU doStep <= 1.2x the C simulator (C host)": r["vs_c_simulator"] <= 1.2,
            "native FMU first doStep < 1 ms": r["first_step_ms"] < 1.0}


def overhead(fmu_path, assembly, duration: float = 10.0, comm_steps=(0.001, 0.01, 0.1)) -> list[dict]:
    """FMU vs native per communication step, for several communication steps (for docs/fmu.md)."""
    rows = []
    for h in comm_steps:
        f = bench_fmu(fmu_path, duration, h)
        nat = bench_native(assembly, duration, h)
        rows.append({"comm_step_s": h, "fmu_us_per_step": f["per_step_us"], "native_us_per_step": nat["per_step_us"],
                     "overhead_us_per_step": f["per_step_us"] - nat["per_step_us"],
                     "fmu_fish_sim_s_per_s": f["fish_sim_s_per_s"], "native_fish_sim_s_per_s": nat["fish_sim_s_per_s"],
                     "fmu_init_s": f["init_wall_s"]})
    return rows
