"""A heading controller FMU written independently of robofish (plain pythonfmu), for the FMU-block
and SSP tests: O3 = clip(kp e + ki ∫e dt, ±limit), e = yaw_ref - yaw, computed in doStep and held
(so its output depends on its state only, and its modelDescription says so)."""
import textwrap
from pathlib import Path

SOURCE = textwrap.dedent('''
    import os
    from xml.etree.ElementTree import SubElement

    from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
    from pythonfmu.enums import Fmi2Initial, Fmi2Status

    # pythonfmu 0.7 drops one reference too many to this module's dict per instantiation (findClass
    # decrefs a borrowed PyModule_GetDict); without one more the process crashes when it frees them
    globals().setdefault("_DICT_REFS", []).append(globals())


    class _Real(Real):
        def __init__(self, name, unit, **kw):
            super().__init__(name, **kw)
            self.unit = unit

        def to_xml(self):
            el = super().to_xml()
            if self.unit:
                el.find("Real").set("unit", self.unit)
            return el


    class YawPI(Fmi2Slave):
        author = "test"
        description = "heading PI controller"

        def __init__(self, **kw):
            super().__init__(**kw)
            if os.environ.get("YAWPI_REFUSE"):  # (for the tests of a failed instantiation)
                raise RuntimeError("YawPI: refused to start, YAWPI_REFUSE is set")
            self.yaw, self.O3, self.integral = 0.0, 0.0, 0.0
            self.kp, self.ki, self.yaw_ref, self.limit, self.fail_at = 3.0, 1.0, 0.1745, 0.6, 1e9
            tunable = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable)
            self.register_variable(_Real("yaw", "rad", causality=Fmi2Causality.input, description="measured yaw"))
            self.register_variable(_Real("O3", "rad", causality=Fmi2Causality.output, initial=Fmi2Initial.exact,
                                         description="caudal offset command"))
            self.register_variable(_Real("integral", "rad*s", causality=Fmi2Causality.local))
            self.register_variable(_Real("kp", "", description="proportional gain", **tunable))
            self.register_variable(_Real("ki", "1/s", description="integral gain", **tunable))
            self.register_variable(_Real("yaw_ref", "rad", description="heading set-point", **tunable))
            self.register_variable(_Real("limit", "rad", description="output limit", **tunable))
            self.register_variable(_Real("fail_at", "s", description="time of a deliberate error", **tunable))

        def do_step(self, t, dt):
            if t >= self.fail_at - 1e-12:
                self.log(f"YawPI: deliberate failure at t = {t:g} s", Fmi2Status.error)
                return False
            e = self.yaw_ref - self.yaw
            self.integral += e * dt
            self.O3 = max(-self.limit, min(self.limit, self.kp * e + self.ki * self.integral))
            return True

        def to_xml(self, model_options=dict()):
            root = super().to_xml(model_options)
            units = root.makeelement("UnitDefinitions", {})
            for u in ("rad", "rad*s", "1/s", "s"):
                SubElement(units, "Unit", {"name": u})
            root.insert(list(root).index(root.find("CoSimulation")) + 1, units)
            for unknown in root.findall("ModelStructure/Outputs/Unknown"):
                unknown.set("dependencies", "")  # O3 is computed in doStep: no direct feedthrough
            return root
''')


def build(dest: Path) -> Path:
    """Build YawPI.fmu in ``dest`` (pythonfmu instantiates the class at build time)."""
    from pythonfmu import FmuBuilder

    dest.mkdir(parents=True, exist_ok=True)
    src = dest / "src"
    src.mkdir(exist_ok=True)
    (src / "YawPI.py").write_text(SOURCE, encoding="utf-8")
    return Path(FmuBuilder.build_FMU(src / "YawPI.py", dest=dest, canGetAndSetFMUstate=True,
                                     canSerializeFMUstate=True))


ASSEMBLY = """\
name: tail-yaw-fmu
extends: {base}
description: tail-only fish whose caudal offset comes from an independent PI controller FMU
blocks:
  ctrl:
    type: FMU
    structure: {{path: YawPI.fmu, step: 0.05}}
    params: {{kp: 3.0, yaw_ref: 10 deg}}
connections:
  ctrl.yaw: "body.euler[2]"
  cpg.O: ctrl.O3
inputs:
  O3: null
  f: {{to: cpg.f, unit: Hz, start: 1, min: 0, max: 5}}
  P3: {{to: "cpg.P[0]", unit: deg, start: 15, min: -90, max: 90}}
outputs:
  O3: {{from: "ctrl.O3[0]", unit: deg}}
"""


def build_tail(dest: Path) -> Path:
    """A folder ``dest`` with YawPI.fmu and tail.yaml, the tail-only fish whose caudal offset it sets
    (kp 2.5 in the assembly: it differs from the FMU's own start value)."""
    from robofish.assembly import ASSEMBLY_DIR

    build(dest)
    (dest / "tail.yaml").write_text(ASSEMBLY.format(base=ASSEMBLY_DIR / "robofish-tail-only.yaml")
                                    .replace("kp: 3.0", "kp: 2.5"), encoding="utf-8")
    return dest


def shared_tail(builds) -> Path:
    """build_tail's folder, built once per test session (tests/conftest.py's ``builds``): read only."""
    return builds.file("tail", build_tail, SOURCE, ASSEMBLY)
