"""Test helpers shared by the FMU tests: an fmpy instance of either FMI version, an SSP for ecos, a
co-simulation master of an SSP archive on fmpy's FMU classes (FMI 2 and 3), and ecos itself."""
import zipfile
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description

from robofish.blocks.fmu_block import open_slave  # the one fmpy wrapper: the FMU block's


class FmuInstance:
    """An fmpy instance of either FMI version with name-based access, collecting logged messages."""

    default_inputs: dict = {}
    h = 0.01  # communication step

    def __init__(self, fmu, name="fish", start=None, inputs=None):
        self.md = read_model_description(str(fmu))
        self.fmi = int(self.md.fmiVersion[0])
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.messages = []
        try:
            self.s = open_slave(self.md, extract(str(fmu)), name, lambda status, text: self.messages.append((status, text)))
        except Exception as e:
            raise AssertionError(f"{e}: {self.messages}") from None
        self.start(start, inputs)

    def start(self, start=None, inputs=None):
        self.t = 0.0
        inputs = self.default_inputs if inputs is None else inputs
        if self.fmi == 2:
            self.s.setupExperiment(startTime=0.0)
        self.s.enterInitializationMode()
        self.set({**(start or {}), **inputs})
        self.s.exitInitializationMode()

    def _kind(self, name):
        t = self.types[name]
        return "Boolean" if t == "Boolean" else ("Integer" if self.fmi == 2 else t) if "Int" in t else \
            ("Real" if self.fmi == 2 else "Float64")

    def set(self, values):
        for k, v in (values or {}).items():
            kind = self._kind(k)
            if kind == "Boolean":
                v = str(v).lower() in ("true", "1", "1.0") if isinstance(v, str) else bool(v)
            else:
                v = int(float(v)) if "Int" in kind else float(v)
            getattr(self.s, "set" + kind)([self.vr[k]], [v])

    def get(self, names):
        return np.array([float(getattr(self.s, "get" + self._kind(n))([self.vr[n]])[0]) for n in names])

    def step(self, h=None):
        h = self.h if h is None else h
        self.s.doStep(self.t, h)
        self.t = round(self.t + h, 9)

    def run(self, until, schedule=()):
        rows = []
        while self.t < until - 1e-9:
            for ts, cmd in schedule:
                if abs(ts - self.t) < 1e-9:
                    self.set(cmd)
            self.step()
            rows.append(self.get(self.outputs))
        return np.array(rows)

    def state(self):
        return self.s.getFMUstate() if self.fmi == 2 else self.s.getFMUState()

    def restore(self, state):
        (self.s.setFMUstate if self.fmi == 2 else self.s.setFMUState)(state)

    def serialize(self, state):
        return self.s.serializeFMUstate(state) if self.fmi == 2 else self.s.serializeFMUState(state)

    def deserialize(self, blob):
        return self.s.deSerializeFMUstate(blob) if self.fmi == 2 else self.s.deserializeFMUState(blob)

    def free(self):
        self.s.terminate()
        self.s.freeInstance()


def write_ssp(fmu: Path, dest: Path, values: dict):
    """An SSP for ecos: the FMU as component "fish" with parameter set "run" bound inside the component
    (ecos ignores a system-level binding)."""
    params = "\n".join(f'<ssv:Parameter name="{k}"><ssv:Real value="{v!r}"/></ssv:Parameter>' for k, v in values.items())
    ssd = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="fishsys">
  <ssd:System name="fishsys">
    <ssd:Elements>
      <ssd:Component name="fish" source="resources/{fmu.name}">
        <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="run"><ssv:Parameters>{params}</ssv:Parameters></ssv:ParameterSet>
        </ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
  </ssd:System>
</ssd:SystemStructureDescription>
"""
    with zipfile.ZipFile(dest, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.write(fmu, f"resources/{fmu.name}")


# ------------------------------------------------------------------------------ other hosts
def libcosim_script(fmu, step: float, commands: dict, names: list, initial: dict | None = None) -> str:
    """A libcosimpy host (run in its own process): the FMU with ``commands`` (and ``initial`` values)
    from t = 0, f = 1.5 Hz and O3 = 10 deg from t = 1 s, 150 steps of ``step``; prints RESULT:[rows of
    ``names``]."""
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    start = {**commands, **(initial or {})}
    return f"""
import json
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimSlave import CosimLocalSlave
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimManipulator import CosimManipulator
ex = CosimExecution.from_step_size(step_size=int({step} * 1e9))
fish = ex.add_local_slave(CosimLocalSlave(fmu_path={str(fmu)!r}, instance_name="fish"))
obs = CosimObserver.create_last_value(); ex.add_observer(obs)
man = CosimManipulator.create_override(); ex.add_manipulator(man)
vr = {vr!r}
for k, v in {start!r}.items():
    ex.real_initial_value(fish, vr[k], v)
rows = []
for k in range(150):
    if k == 100:  # at t = 1.0 s
        man.slave_real_values(fish, [vr["f"], vr["O3"]], [1.5, 10.0])
    assert ex.step(), "step failed"
    rows.append(obs.last_real_values(fish, [vr[n] for n in {names!r}]))
print("RESULT:" + json.dumps(rows))
"""


def run_host(script: str, folder: Path, argv_prefix=(), env=None, timeout=240):
    """Run a host script in its own process (``argv_prefix``: e.g. env -i ...); its RESULT: line."""
    import json
    import subprocess
    import sys

    path = folder / "host.py"
    path.write_text(script, encoding="utf-8")
    proc = subprocess.run([*argv_prefix, sys.executable, str(path)], capture_output=True, text=True,
                          timeout=timeout, cwd=folder, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT:")]
    assert lines, proc.stdout[-2000:] + proc.stderr[-2000:]
    return json.loads(lines[-1][len("RESULT:"):])


# ------------------------------------------------------------------------------------- SSP hosts
def run_ssp_fmpy(ssp, stop_time: float, step: float, parameter_set: str = "assembly") -> dict:
    """A co-simulation master of an SSP archive on fmpy's FMU2Slave / FMU3Slave (fmpy's own
    ``simulate_ssp`` instantiates every FMU as FMI 2): each component with the parameter set bound
    inside it, outputs passed on after each step (Jacobi, as fmpy's runner and ecos do).  Returns
    {"time": t_k, "comp.var": values at t_k} for every output connector, k = 0 .. stop_time/step."""
    import shutil
    import tempfile

    from fmpy.ssp.ssd import read_ssd

    folder = Path(tempfile.mkdtemp(prefix="ssp_"))
    try:
        with zipfile.ZipFile(ssp) as z:
            z.extractall(folder)
        ssd = read_ssd(str(ssp))
        comps, outs = {}, {}
        for c in ssd.system.elements:
            values = {p.name: p.value for b in c.parameterBindings for s in b.parameterValues
                      if s.name == parameter_set for p in s.parameters}
            comps[c.name] = FmuInstance(folder / c.source, name=c.name, start=values, inputs={})
            outs[c.name] = [k.name for k in c.connectors if k.kind == "output"]
        links = [(x.startElement, x.startConnector, x.endElement, x.endConnector) for x in ssd.system.connections]
        n = int(round(stop_time / step))
        rows = {f"{c}.{v}": [] for c, names in outs.items() for v in names}
        latest = {}

        def record():
            for c, names in outs.items():
                for v, value in zip(names, comps[c].get(names)):
                    rows[f"{c}.{v}"].append(value)
                    latest[(c, v)] = value
        record()
        for k in range(n):
            for src, s, dst, t in links:
                comps[dst].set({t: latest[(src, s)]})
            for inst in comps.values():
                inst.s.doStep(k * step, step)
            record()
        for inst in comps.values():
            inst.free()
        return {"time": np.arange(n + 1) * step, **{k: np.array(v) for k, v in rows.items()}}
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def run_ecos(ssp, folder: Path, stop_time: float, step: float, env=None, parameter_set: str = "assembly"):
    """ecospy's bundled ``ecos`` program (a C++ host) on an SSP archive: (process, {column: values})."""
    import csv
    import shutil
    import subprocess

    import pytest

    ecospy = pytest.importorskip("ecospy")
    bindir = folder / "ecos"
    if not bindir.exists():
        shutil.copytree(Path(ecospy.__file__).parent / "binaries", bindir)
        (bindir / "ecos").chmod(0o755)  # the wheel ships it without the executable bit
    proc = subprocess.run([str(bindir / "ecos"), "simulate", "--path", str(ssp), "--parameterSet", parameter_set,
                           "--stopTime", str(stop_time), "--stepSize", str(step), "--noParallel"],
                          capture_output=True, text=True, timeout=300, cwd=folder, env=env)
    out = folder / f"{Path(ssp).stem}.csv"
    if not out.exists():
        return proc, {}
    with open(out, encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    head = [h.strip() for h in rows[0]]
    return proc, {h: np.array([float(r[i]) for r in rows[1:]]) for i, h in enumerate(head)}
