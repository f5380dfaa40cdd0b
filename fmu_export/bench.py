"""Speed of an exported FMU in fmpy, and its per-step overhead against the native simulator."""
from __future__ import annotations

import time
from pathlib import Path

from robofish.errors import RobofishError

DEFAULT_INPUTS = {"f": 1.0, "P3": 15.0}


def _fmpy_slave(fmu_path: Path):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu_path))
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise RobofishError(f"{fmu_path}: bench_fmu runs FMI 2.0 co-simulation FMUs (this is FMI {md.fmiVersion})")
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu_path)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    return md, slave


def bench_fmu(fmu_path, duration: float = 10.0, comm_step: float = 0.01, inputs=None) -> dict:
    """Run ``fmu_path`` for ``duration`` simulated seconds in fmpy (doStep + getReal of every output
    each communication step).  Returns wall times and fish·sim-s/s (one fish per FMU instance)."""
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
    # the first step compiles (or loads numba's cache for) this FMU's private robofish: not timed
    slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=comm_step)
    t_init = time.perf_counter() - t0
    n = int(round(duration / comm_step))
    t0 = time.perf_counter()
    for k in range(1, n + 1):
        slave.doStep(currentCommunicationPoint=k * comm_step, communicationStepSize=comm_step)
        slave.getReal(outputs)
    wall = time.perf_counter() - t0
    slave.terminate()
    slave.freeInstance()
    return {"fmu": str(fmu_path), "duration_s": duration, "comm_step_s": comm_step, "steps": n,
            "init_wall_s": t_init, "wall_s": wall, "per_step_us": wall / n * 1e6,
            "fish_sim_s_per_s": duration / wall}


def bench_native(assembly, duration: float = 10.0, comm_step: float = 0.01, dt: float = 1e-3,
                 inputs=None, overrides=()) -> dict:
    """The same run natively: Simulator.advance_to every ``comm_step`` and reading every channel."""
    from robofish.assembly import load_layout
    from robofish.simulator import Simulator

    sim = Simulator(load_layout(assembly, list(overrides)), batch=1, dt=dt)
    sim.set_inputs(**{k: v for k, v in (DEFAULT_INPUTS if inputs is None else inputs).items()
                      if k in sim.layout.diagram.inputs})
    sim.advance_to(comm_step)  # compile / load the cache outside the timing
    sim.reset()
    sim.set_inputs(**{k: v for k, v in (DEFAULT_INPUTS if inputs is None else inputs).items()
                      if k in sim.layout.diagram.inputs})
    n = int(round(duration / comm_step))
    t0 = time.perf_counter()
    for k in range(n):
        sim.advance_to((k + 1) * comm_step)
        sim.channels()
    wall = time.perf_counter() - t0
    return {"duration_s": duration, "comm_step_s": comm_step, "steps": n, "wall_s": wall,
            "per_step_us": wall / n * 1e6, "fish_sim_s_per_s": duration / wall}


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
