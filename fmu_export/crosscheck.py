"""FMI cross-check bundle: the FMU, an input file, the native simulator's reference and the options,
laid out as the FMI cross-check repository expects (``<Model>_in.csv``, ``<Model>_ref.csv``,
``<Model>_ref.opt``), and :func:`verify` which re-simulates the FMU in fmpy and compares every
reference signal with fmpy's signal-band test (``fmpy.util.validate_signal``).
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from ..errors import RobofishError

#: the default excitation: piecewise-constant CPG commands (t, {input: value}); unknown names are skipped
DEFAULT_SCHEDULE = [
    (0.0, {"f": 1.0, "P1": 10.0, "P2": 10.0, "P3": 15.0}),
    (3.0, {"O3": 10.0}),
    (6.0, {"f": 1.5, "P1": 20.0, "P2": 20.0, "O3": 0.0}),
]


class CrossCheckError(RobofishError):
    """A cross-check bundle that is missing, malformed or fails."""


def _write_rows(path: Path, header: list[str], rows) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            w.writerow([repr(float(v)) for v in r])


def write_bundle(fmu: Path, directory: Path, layout, schedule=None, stop_time: float = 10.0,
                 step_size: float = 0.01, dt: float = 1e-3, rel_tol: float = 1e-4) -> dict:
    """Write ``<Model>_in.csv``, ``<Model>_ref.csv`` and ``<Model>_ref.opt`` next to ``fmu``."""
    from ..simulator import Simulator

    directory.mkdir(parents=True, exist_ok=True)
    model = fmu.stem
    inputs = list(layout.diagram.inputs)
    schedule = [(t, {k: v for k, v in cmd.items() if k in inputs}) for t, cmd in (schedule or DEFAULT_SCHEDULE)]
    # input file: held values, with a repeated time row at each change (a discontinuity in FMI CSV)
    held = {n: si.start for n, si in layout.diagram.inputs.items()}
    rows = []
    for t, cmd in schedule:
        if rows and t > 0:
            rows.append([t] + [held[n] for n in inputs])
        held.update(cmd)
        rows.append([t] + [held[n] for n in inputs])
    rows.append([stop_time] + [held[n] for n in inputs])
    _write_rows(directory / f"{model}_in.csv", ["time"] + inputs, rows)
    # reference: the native simulator, commands applied at the change instants (as fmpy applies
    # the right-hand value of a discontinuity at a communication point)
    sim = Simulator(layout, batch=1, dt=dt)
    res = sim.simulate(stop_time, record_dt=step_size, schedule=schedule)
    res.raise_for_failures()
    names = list(res.names)
    _write_rows(directory / f"{model}_ref.csv", ["time"] + names,
                np.column_stack([res.t] + [res[n][:, 0] for n in names]))
    (directory / f"{model}_ref.opt").write_text(
        f"StartTime,0.0\nStopTime,{stop_time!r}\nStepSize,{step_size!r}\nRelTol,{rel_tol!r}\n", encoding='utf-8')
    (directory / "README.md").write_text(
        f"# {model}: FMI cross-check bundle (robofish export-fmu --crosscheck)\n\n"
        f"- `{model}.fmu`: FMI 2.0 co-simulation FMU\n- `{model}_in.csv`: input signals\n"
        f"- `{model}_ref.csv`: reference result of the native robofish simulator (dt = {dt:g} s)\n"
        f"- `{model}_ref.opt`: start/stop time, communication step, tolerance\n\n"
        f"Verify (fmpy signal-band comparison of every reference signal):\n\n"
        f"    robofish export-fmu --verify {directory}\n", encoding='utf-8')
    return {"fmu": fmu, "inputs": inputs, "outputs": names}


def read_options(path: Path) -> dict:
    opts = {}
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        key, sep, val = line.partition(",")
        try:
            opts[key.strip()] = float(val)
        except ValueError:
            raise CrossCheckError(f"{path}:{i}: expected 'Name,number', got {line!r}") from None
    for key in ("StartTime", "StopTime", "StepSize"):
        if key not in opts:
            raise CrossCheckError(f"{path}: missing option {key}")
    return opts


def verify(directory, fmu_name: str | None = None) -> dict:
    """Simulate the bundle's FMU in fmpy with its input file and options; compare every signal of
    the reference with fmpy's band test.  Returns {signal: (outliers, max |error|)}; raises
    CrossCheckError naming the signals that leave the band."""
    import fmpy
    from fmpy.util import read_csv, validate_signal

    directory = Path(directory)
    fmus = [directory / f"{fmu_name}.fmu"] if fmu_name else sorted(directory.glob("*.fmu"))
    if not fmus or not fmus[0].is_file():
        raise CrossCheckError(f"{directory}: no FMU found (expected <Model>.fmu with _in.csv, _ref.csv, _ref.opt)")
    fmu = fmus[0]
    model = fmu.stem
    files = {k: directory / f"{model}_{k}" for k in ("in.csv", "ref.csv", "ref.opt")}
    for k, p in files.items():
        if not p.is_file():
            raise CrossCheckError(f"{p}: missing from the cross-check bundle")
    opts = read_options(files["ref.opt"])
    ref = read_csv(files["ref.csv"])
    signals = [n for n in ref.dtype.names if n != "time"]
    result = fmpy.simulate_fmu(str(fmu), start_time=opts["StartTime"], stop_time=opts["StopTime"],
                               output_interval=opts["StepSize"], input=read_csv(files["in.csv"]),
                               output=signals, relative_tolerance=opts.get("RelTol"))
    report, failed = {}, []
    for n in signals:
        _, _, _, out = validate_signal(result["time"], result[n], ref["time"], ref[n])
        err = float(np.max(np.abs(np.interp(ref["time"], result["time"], result[n]) - ref[n])))
        report[n] = (int(np.count_nonzero(out)), err)
        if out.any() or not math.isfinite(err):
            failed.append(n)
    if failed:
        raise CrossCheckError(f"{fmu}: {len(failed)} signal(s) leave the reference band: {', '.join(failed)}")
    return report
