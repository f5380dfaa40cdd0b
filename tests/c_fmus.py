"""Small C FMUs of the tests' own (tests/fmus/probe2.c, probe3.c), compiled by the test with the
system C compiler against the FMI headers fmpy ships, so the FMU-block tests need no third-party FMU.

Probe (FMI 2 and 3): inputs ``flag`` (Boolean), ``level`` (Integer/Int32, start 7) and ``x`` (Real,
no unit, start 2.5); outputs ``counter`` (doSteps done), ``y = x + level + 100 flag`` and ``now``
(the FMU's own time, depends on no input); a fixed parameter ``stop_at`` [s]: the step that would
pass it asks the host to stop (FMI 2: Discard + fmi2Terminated at t; FMI 3: terminateSimulation
at t + h); a tunable parameter ``fail_at`` [s]: doStep from there returns Error.  FMI 3 adds a
structural parameter ``n`` = 3 and arrays ``A`` (input, start 1 2 3) and ``B`` (output, B[i] =
A[0] + ... + A[i]).  With PROBE_LOG set, every doStep appends ``t h`` to it."""
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

HERE = Path(__file__).parent / "fmus"

_VARS2 = """
    <ScalarVariable name="counter" valueReference="0" causality="output" variability="discrete" initial="exact"><Integer start="0"/></ScalarVariable>
    <ScalarVariable name="flag" valueReference="1" causality="input" variability="discrete"><Boolean start="false"/></ScalarVariable>
    <ScalarVariable name="level" valueReference="2" causality="input" variability="discrete"><Integer start="7"/></ScalarVariable>
    <ScalarVariable name="x" valueReference="3" causality="input" variability="continuous"><Real start="2.5"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="4" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="stop_at" valueReference="5" causality="parameter" variability="fixed"><Real start="1e9" unit="s"/></ScalarVariable>
    <ScalarVariable name="now" valueReference="6" causality="output" variability="continuous" initial="calculated"><Real unit="s"/></ScalarVariable>
    <ScalarVariable name="fail_at" valueReference="10" causality="parameter" variability="tunable"><Real start="1e9" unit="s"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies=""/>
      <Unknown index="5" dependencies="2 3 4"/>
      <Unknown index="7" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="5"/>
      <Unknown index="7"/>
    </InitialUnknowns>
  </ModelStructure>"""

MD2 = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Probe" guid="{{robofish-test-probe-2}}" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Probe" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions><Unit name="s"><BaseUnit s="1"/></Unit></UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>
  <ModelVariables>{_VARS2}
</fmiModelDescription>
"""

MD3 = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Probe" instantiationToken="{robofish-test-probe-3}" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="Probe" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions><Unit name="s"><BaseUnit s="1"/></Unit></UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>
  <ModelVariables>
    <Float64 name="time" valueReference="100" causality="independent" variability="continuous"/>
    <Int32 name="counter" valueReference="0" causality="output" variability="discrete" initial="exact" start="0"/>
    <Boolean name="flag" valueReference="1" causality="input" variability="discrete" start="false"/>
    <Int32 name="level" valueReference="2" causality="input" variability="discrete" start="7"/>
    <Float64 name="x" valueReference="3" causality="input" start="2.5"/>
    <Float64 name="y" valueReference="4" causality="output"/>
    <Float64 name="stop_at" valueReference="5" causality="parameter" variability="fixed" start="1e9" unit="s"/>
    <Float64 name="now" valueReference="6" causality="output" unit="s"/>
    <Float64 name="fail_at" valueReference="10" causality="parameter" variability="tunable" start="1e9" unit="s"/>
    <UInt64 name="n" valueReference="7" causality="structuralParameter" variability="fixed" start="3"/>
    <Float64 name="A" valueReference="8" causality="input" start="1 2 3"><Dimension valueReference="7"/></Float64>
    <Float64 name="B" valueReference="9" causality="output"><Dimension valueReference="7"/></Float64>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="0" dependencies=""/>
    <Output valueReference="4" dependencies="1 2 3"/>
    <Output valueReference="6" dependencies=""/>
    <Output valueReference="9" dependencies="8"/>
  </ModelStructure>
</fmiModelDescription>
"""


def _stubs(fmi: int, source: str) -> str:
    """Every FMI function the header declares and the source does not define: returns Error."""
    import fmpy

    header = (Path(fmpy.__file__).parent / "c-code" / f"fmi{fmi}Functions.h").read_text(encoding="utf-8")
    declared = re.findall(rf"^#define (fmi{fmi}\w+)\s+fmi{fmi}FullName", header, re.M)
    defined = set(re.findall(rf"\b(fmi{fmi}\w+)\s*\(", source))
    # no header here: these have no prototype to clash with; a status 3 is Error in both versions
    return "".join(f"__attribute__((visibility(\"default\"))) int {name}() {{ return 3; }}\n"
                   for name in declared if name not in defined)


def scalar_md3() -> str:
    """Probe's FMI 3 modelDescription without the arrays (for hosts that have none: ecos)."""
    drop = ('name="n"', 'name="A"', 'name="B"', 'valueReference="9" dependencies')
    return "\n".join(line for line in MD3.splitlines() if not any(d in line for d in drop)) + "\n"


def build_probe(dest: Path, fmi: int = 2, model_description: str | None = None) -> Path:
    """Compile Probe (FMI ``fmi``) into the FMU ``dest``; ``model_description`` replaces its XML."""
    import fmpy

    cc = shutil.which("cc") or shutil.which("gcc")
    if not cc:
        import pytest
        pytest.skip("no C compiler to build the test FMUs")
    dest = Path(dest)
    work = dest.parent / f".{dest.stem}-build"
    work.mkdir(parents=True, exist_ok=True)
    source = (HERE / f"probe{fmi}.c").read_text(encoding="utf-8")
    (work / "stubs.c").write_text(_stubs(fmi, source), encoding="utf-8")
    lib = work / "Probe.so"
    subprocess.run([cc, "-shared", "-fPIC", "-O1", "-I", str(Path(fmpy.__file__).parent / "c-code"),
                    str(HERE / f"probe{fmi}.c"), str(work / "stubs.c"), "-o", str(lib), "-lm"],
                   check=True, capture_output=True, text=True)
    platform = "linux64" if fmi == 2 else "x86_64-linux"
    with zipfile.ZipFile(dest, "w") as z:
        z.writestr("modelDescription.xml", model_description or (MD2 if fmi == 2 else MD3))
        z.write(lib, f"binaries/{platform}/Probe.so")
    return dest
