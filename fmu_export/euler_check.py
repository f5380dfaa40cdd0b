"""fmpy's fixed-step Euler on a Model Exchange FMU against the same FMU's co-simulation (docs/fmu.md's
Euler table): ``python -m robofish.fmu_export.euler_check FMU --step H [--stop 10] [--set NAME=VALUE ...]``.

fmpy's Euler takes one step per output interval, so the run asks for an output every ``H`` but keeps
only every 0.01 s (a 10 s run at H = 2.5e-7 s would otherwise hold 4·10⁷ rows).  Prints the largest
position difference and the camera readings (``cam_X``, ``cam_Y``, if the FMU has them) that differ.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

KEEP = 0.01  # s between the rows compared
POSITION = ["X", "Y", "Z"]
CAMERA = ["cam_X", "cam_Y"]


def check_step(step: float) -> None:
    """A ValueError unless ``step`` is a positive divisor of KEEP (fmpy's Euler steps once per output)."""
    if not 0 < step <= KEEP or abs(KEEP / step - round(KEEP / step)) > 1e-6:
        raise ValueError(f"the Euler step {step} s must divide {KEEP} s")


def compare(fmu: str, step: float, stop: float = 10.0, start_values: dict | None = None) -> dict:
    check_step(step)
    import fmpy
    import fmpy.simulation as sim

    names = {v.name for v in fmpy.read_model_description(fmu).modelVariables}
    cameras = [c for c in CAMERA if c in names]
    output = POSITION + cameras

    class EveryKeep(sim.Recorder):
        def sample(self, t, force=False):
            if abs(t / KEEP - round(t / KEEP)) < 1e-6:
                super().sample(t, force)

    common = dict(stop_time=stop, output=output, start_values=dict(start_values or {}), record_events=False)
    cs = fmpy.simulate_fmu(fmu, fmi_type="CoSimulation", output_interval=KEEP, **common)
    recorder, sim.Recorder = sim.Recorder, EveryKeep  # fmpy looks the class up when it records
    try:
        t0 = time.perf_counter()
        me = fmpy.simulate_fmu(fmu, fmi_type="ModelExchange", solver="Euler", step_size=step, output_interval=step,
                               **common)
        wall = time.perf_counter() - t0
    finally:
        sim.Recorder = recorder
    if len(me) != len(cs) or not np.allclose(me["time"], cs["time"], atol=1e-9):  # e.g. one run stopped early
        raise RuntimeError(f"{fmu}: the Model Exchange run kept {len(me)} rows to t = {me['time'][-1]:g} s, the "
                           f"co-simulation {len(cs)} to t = {cs['time'][-1]:g} s: no common rows to compare")
    error = np.max([np.abs(me[n] - cs[n]) for n in POSITION], axis=0)
    differ = np.zeros(len(cs), bool)
    for c in cameras:
        differ |= me[c] != cs[c]
    return {"step": step, "stop": stop, "max_position_error": float(error.max()), "wall_s": wall,
            "camera_differs": int(differ.sum()), "first_difference_t": float(cs["time"][differ][0]) if differ.any() else None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m robofish.fmu_export.euler_check", description=__doc__.split("\n\n")[0])
    ap.add_argument("fmu")
    ap.add_argument("--step", type=float, required=True, help="Euler step h, s (divides 0.01 s)")
    ap.add_argument("--stop", type=float, default=10.0, help="end time, s")
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE", help="start values (e.g. camera.quantum=0)")
    a = ap.parse_args(argv)
    from pathlib import Path
    if not Path(a.fmu).is_file():
        ap.error(f"no such FMU: {a.fmu}")
    try:
        check_step(a.step)
    except ValueError as e:
        ap.error(f"--step: {e}")
    if not a.stop > 0:
        ap.error(f"--stop {a.stop}: wants a positive end time, s")
    try:
        start = {k: float(v) for k, v in (kv.split("=", 1) for kv in a.set)}
    except ValueError:
        ap.error(f"--set wants NAME=VALUE with a number, got {a.set}")
    try:
        r = compare(a.fmu, a.step, a.stop, start)
    except RuntimeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    first = f", from t = {r['first_difference_t']:.2f} s" if r["camera_differs"] else ""
    print(f"fmpy Euler h = {a.step:g} s over {a.stop:g} s: max |ME - CS| position = {r['max_position_error']:.2e} m "
          f"({r['wall_s']:.0f} s wall, {round(a.stop / a.step)} steps); camera readings that differ: "
          f"{r['camera_differs']}{first}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
