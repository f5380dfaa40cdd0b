"""FMUs in a C host (tests/fmi_misuse_host.c), FMI 2.0 and 3.0.  The native FMU misused: NULL
instances, calls in the wrong state (a second exitInitializationMode, setupExperiment /
enterInitializationMode in step mode, calls after terminate), NaN and inconsistent communication
points, the step limits, corrupt serialised states, and resident memory over 10 000
instantiate/free cycles.  The Python-backed FMU run from an empty environment (env -i: no
LD_PRELOAD, PYTHONHOME or PYTHONPATH).  Each case runs in a forked child of the host under an
alarm, so a crash or a hang of the FMU is a failed case."""
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import read_model_description  # noqa: E402


pytestmark = pytest.mark.fmu
CC = shutil.which("cc") or shutil.which("gcc")
if not CC:
    pytest.skip("the native export and the C host need a C compiler", allow_module_level=True)

HOST_SOURCE = Path(__file__).resolve().parent / "fmi_misuse_host.c"
CASES = ["null_instance", "nan_time", "modes", "step_limits", "corrupt_state", "cycles"]


@pytest.fixture(scope="module")
def host(builds):
    headers = Path(fmpy.__file__).parent / "c-code"  # the FMI 2 and 3 headers ship with fmpy

    def compile_host(exe):
        subprocess.run([CC, "-O1", "-std=c11", "-Wall", "-Werror", f"-I{headers}", str(HOST_SOURCE), "-o", str(exe),
                        "-ldl", "-lm"], check=True, capture_output=True, text=True)
    return builds.file("fmi_misuse_host", compile_host, HOST_SOURCE.read_text(encoding="utf-8"))


def run_host(host, fmu: Path, cases, tmp_path, env=None) -> tuple[int, str]:
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    with zipfile.ZipFile(fmu) as z:
        z.extractall(tmp_path / "fmu")
    token = md.guid if md.fmiVersion.startswith("2") else md.instantiationToken
    so = f"binaries/{'linux64' if md.fmiVersion.startswith('2') else 'x86_64-linux'}/{md.coSimulation.modelIdentifier}.so"
    r = subprocess.run([str(host), md.fmiVersion[0], str(tmp_path / "fmu" / so), token, str(vr["X"]), str(vr["f"]),
                        str(vr["dt"]), *cases], capture_output=True, text=True, timeout=400, env=env)
    return r.returncode, r.stdout + r.stderr


@pytest.mark.parametrize("fmi", [2, 3])
def test_every_misuse_gets_a_status_and_a_message_never_a_crash(host, builds, fmi, tmp_path):
    fmu = builds.native_fmu("robofish", fmi=fmi)
    code, out = run_host(host, fmu, CASES, tmp_path)
    print(out)
    for case in CASES:
        assert f"{case}: ok" in out, out
    assert code == 0, out


@pytest.mark.parametrize("fmi", [2])  # the checks are the core's (rf_fmu.c), shared by both faces
def test_corrupt_sample_counters_of_a_sampled_assembly_are_refused(host, builds, fmi, tmp_path):
    """The depth hold has sampled blocks: their sample counters (an index array) are checked too."""
    fmu = builds.native_fmu("robofish-depth-hold", fmi=fmi)
    code, out = run_host(host, fmu, ["corrupt_state", "modes"], tmp_path)
    print(out)
    assert code == 0 and "corrupt_state: ok" in out and "modes: ok" in out, out


def test_the_host_finds_a_crash(host, tmp_path):
    """The harness itself: a binary whose doStep dereferences its instance is reported as a crash."""
    src = tmp_path / "bad.c"
    src.write_text("typedef struct { double t; } I;\n"
                   "int fmi2DoStep(I *c, double t, double h, int n) { (void)h; (void)n; c->t = t; return 0; }\n",
                   encoding="utf-8")
    so = tmp_path / "bad.so"
    subprocess.run([CC, "-shared", "-fPIC", str(src), "-o", str(so)], check=True)
    r = subprocess.run([str(host), "2", str(so), "{x}", "0", "1", "2", "null_instance"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode != 0
    assert "null_instance: CRASH signal 11" in r.stdout, r.stdout + r.stderr


@pytest.mark.slow
@pytest.mark.parametrize("fmi", [2, 3])
def test_the_python_backed_fmu_runs_in_a_c_host_from_an_empty_environment(host, builds, fmi, tmp_path):
    """What fmusim or any C tool does: no Python in the process, PATH=/usr/bin:/bin (the system
    Python first), no PYTHONHOME or PYTHONPATH, the C locale.  The status shim loads the Python the
    FMU was built with; the assembly (non-ASCII bytes) is read as UTF-8."""
    pytest.importorskip("pythonfmu3" if fmi == 3 else "pythonfmu")
    from robofish.fmu_export.builder import python_runtime

    if not python_runtime()["RF_PYTHON_LIB"]:
        pytest.skip("this Python has no shared libpython: a C host cannot embed it")
    fmu = builds.python_fmu("robofish", fmi=fmi, backend="numpy")
    code, out = run_host(host, fmu, ["swim"], tmp_path, env={"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)})
    print(out)
    assert code == 0 and "swim: ok" in out, out
