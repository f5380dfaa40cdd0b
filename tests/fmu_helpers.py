"""Test helpers shared by the FMU tests: an fmpy instance of either FMI version, and an SSP for ecos."""
import zipfile
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave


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
        kw = dict(guid=self.md.guid, unzipDirectory=extract(str(fmu)),
                  modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        try:
            if self.fmi == 2:
                self.s = FMU2Slave(**kw)
                self.s.instantiate(loggingOn=True, callbacks=self._callbacks2())
            else:
                self.s = FMU3Slave(**kw)
                self.s.instantiate(loggingOn=True, logMessage=self._log3)
        except Exception as e:
            raise AssertionError(f"{e}: {self.messages}") from None
        self.start(start, inputs)

    def _log3(self, env, status, category, message):
        self.messages.append((status, message.decode()))

    def _callbacks2(self):
        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

        def log(env, instance, status, category, message):
            self.messages.append((status, message.decode()))
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._cb = cb
        return cb

    def start(self, start=None, inputs=None):
        self.t = 0.0
        inputs = self.default_inputs if inputs is None else inputs
        if self.fmi == 2:
            self.s.setupExperiment(startTime=0.0)
        self.s.enterInitializationMode()
        self.set({**(start or {}), **inputs})
        self.s.exitInitializationMode()

    def set(self, values):
        for k, v in (values or {}).items():
            if self.types[k] in ("Integer", "Int32"):
                (self.s.setInteger if self.fmi == 2 else self.s.setInt32)([self.vr[k]], [int(v)])
            else:
                (self.s.setReal if self.fmi == 2 else self.s.setFloat64)([self.vr[k]], [float(v)])

    def get(self, names):
        return np.array((self.s.getReal if self.fmi == 2 else self.s.getFloat64)([self.vr[n] for n in names]))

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
