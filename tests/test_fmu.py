"""The exported FMU in FMI tools: validation, results equal to the native simulator, complete state,
reset, two instances, refused inputs, the cross-check bundle, libcosimpy and ecos (a C++ host)."""
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pythonfmu")
fmpy = pytest.importorskip("fmpy")
from fmpy import read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402

from fmu_helpers import FmuInstance, libcosim_script, run_host, write_ssp  # noqa: E402
from robofish.assembly import load_layout  # noqa: E402
from robofish.cli import main as cli_main  # noqa: E402
from robofish.fmu_export.builder import build_fmu  # noqa: E402
from robofish.fmu_export.interface import input_starts  # noqa: E402
from robofish.pose import apply_pose  # noqa: E402
from robofish.simulator import Simulator  # noqa: E402

pytestmark = pytest.mark.fmu

H = 0.01  # communication step
CMD = {"f": 1.0, "P1": 10.0, "P2": 10.0, "P3": 15.0}
SCHEDULE = [(0.0, CMD), (1.0, {"f": 1.5, "O3": 10.0})]  # the input signal below, as a native schedule


@pytest.fixture(scope="session")
def fmu(builds):
    return builds.python_fmu("robofish")


def native(stop, overrides=(), pose=None, schedule=SCHEDULE, dt=1e-3):
    sim = Simulator(load_layout("robofish", list(overrides)), batch=1, dt=dt)
    if pose:
        apply_pose(sim, pose)
    res = sim.simulate(stop, record_dt=H, schedule=schedule)
    res.raise_for_failures()
    return res


class Slave(FmuInstance):
    """A low-level fmpy instance with name-based access, collecting logged messages."""

    default_inputs = CMD
    h = H


def assert_matches_native(rows, names, res, k0=1):
    """Rows of the FMU at t = k*H (k = k0, k0+1, ...) against the native Result, to 1e-9."""
    ref = np.column_stack([res[n][:, 0] for n in names])[k0:k0 + len(rows)]
    scale = np.maximum(1.0, np.abs(ref))
    err = np.max(np.abs(rows - ref) / scale)
    assert err < 1e-9, f"FMU differs from the native run by {err:g} (relative)"


# --------------------------------------------------------------------------------- validation
def test_fmpy_validate_finds_no_problems(fmu):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu)) == []


def test_fmutool_check(fmu):
    exe = shutil.which("fmutool") or str(Path(sys.executable).with_name("fmutool"))
    if not Path(exe).exists():
        pytest.skip("fmutool (fmu-manipulation-toolbox) is not installed")
    out = subprocess.run([exe, "-input", str(fmu), "-check"], capture_output=True, text=True, timeout=120)
    text = out.stdout + out.stderr
    assert out.returncode == 0, text
    assert "compliant with FMI-2.0" in text, text
    assert not [line for line in text.splitlines() if line.startswith(("ERROR", "WARNING"))], text


def test_interface_comes_from_the_declarations(fmu):
    md = read_model_description(str(fmu))
    v = {x.name: x for x in md.modelVariables}
    layout = load_layout("robofish")
    starts = input_starts(layout)  # the declared starts, but f = 1 Hz, P3 = 15 deg: the default experiment swims
    assert starts["f"] == 1.0 and starts["P3"] == 15.0 and starts["P1"] == layout.diagram.inputs["P1"].start
    for name, si in layout.diagram.inputs.items():
        assert v[name].causality == "input" and v[name].unit == si.unit and float(v[name].start) == starts[name]
    assert v["f"].min == "0" or float(v["f"].min) == 0.0
    for name in layout.channels:
        assert v[name].causality == "output"
    # every block parameter, vectors element-wise, with unit, bounds and the assembly's value
    assert float(v["hydro3.S"].start) == 0.00875 and v["hydro3.S"].unit == "m^2" and float(v["hydro3.S"].min) == 0.0
    assert [float(v[f"body.mass[{i}]"].start) for i in range(3)] == [2.517, 6.257, 6.257]
    assert v["body.mass[0]"].variability == "tunable" and "added mass" in v["body.mass[0]"].description
    n_par = sum(layout.blocks[b].param(p).size for b, p in layout.par_offset)
    assert sum(1 for x in md.modelVariables if x.causality == "parameter") == n_par + 12 + 2  # + pose, dt, seed
    assert v["initial.yaw"].unit == "deg" and v["dt"].variability == "fixed"
    assert v["fin1.r[0]"].causality == "local"  # every block output is readable
    units = {u.name for u in md.unitDefinitions}
    assert {"m", "deg", "m/s", "deg/s", "kg*m^2"} <= units


def test_private_package_and_status_shim_inside(fmu):
    names = zipfile.ZipFile(fmu).namelist()
    pkg = {n.split("/")[1] for n in names if n.startswith("resources/robofish_fmu_")}
    assert len(pkg) == 1
    pkg = pkg.pop()
    assert f"resources/{pkg}/blocks/cpg.py" in names and "resources/assembly/robofish.yaml" in names
    # copied as they are: robofish imports itself relatively, so the copy needs no rewriting
    repo = Path(__file__).resolve().parents[1]
    for rel, source in (("simulator.py", "robofish/simulator.py"), ("blocks/cpg.py", "blocks/cpg.py"),
                        ("fmu_export/slave.py", "fmu_export/slave.py")):
        assert zipfile.ZipFile(fmu).read(f"resources/{pkg}/{rel}") == (repo / source).read_bytes(), rel
    assert {"binaries/linux64/Robofish.so", "binaries/linux64/Robofish_pythonfmu.so"} <= set(names)


def test_fmi3_fmu_validates_and_matches_native(builds):
    pytest.importorskip("pythonfmu3")
    from fmpy.validation import validate_fmu

    fmu3 = builds.python_fmu("robofish", fmi=3)
    assert validate_fmu(str(fmu3)) == []
    assert read_model_description(str(fmu3)).fmiVersion == "3.0"
    # pythonfmu3's sources/ had no buildDescription.xml (fmpy compile: IndexError) and could not rebuild
    # this binary (the status shim): a Python-backed FMU declares no sources
    assert not [n for n in zipfile.ZipFile(fmu3).namelist() if n.startswith("sources/")]
    names = ["X", "Y", "yaw", "Vx", "zeta3"]
    res = fmpy.simulate_fmu(str(fmu3), stop_time=1.0, output_interval=H, output=names,
                            start_values={**CMD, "hydro3.c_L1": 0.9})
    ref = native(1.0, ["hydro3.c_L1=0.9"], schedule=[(0.0, CMD)])
    assert_matches_native(np.column_stack([res[n] for n in names]), names, ref, k0=0)


# ------------------------------------------------------------------------------ against native
def test_simulate_fmu_with_input_signal_and_overrides_matches_native(fmu):
    sig = np.array([(0.0, 1.0, 10.0, 10.0, 15.0, 0.0), (1.0, 1.0, 10.0, 10.0, 15.0, 0.0),
                    (1.0, 1.5, 10.0, 10.0, 15.0, 10.0), (3.0, 1.5, 10.0, 10.0, 15.0, 10.0)],
                   dtype=[("time", float), ("f", float), ("P1", float), ("P2", float), ("P3", float), ("O3", float)])
    names = ["X", "Y", "Z", "q0", "q1", "q2", "q3", "yaw", "Vx", "wz", "zeta1", "zeta3"]
    res = fmpy.simulate_fmu(str(fmu), stop_time=3.0, output_interval=H, input=sig, output=names,
                            start_values={"hydro3.c_L1": 0.9, "body.mass[0]": 2.7, "initial.yaw": 30.0,
                                          "initial.Z": 0.5})
    ref = native(3.0, ["hydro3.c_L1=0.9", "body.mass=[2.7,6.257,6.257]"], {"yaw": 30.0, "Z": 0.5})
    assert np.allclose(res["time"], ref.t)
    rows = np.column_stack([res[n] for n in names])
    assert_matches_native(rows, names, ref, k0=0)
    assert res["X"][-1] > 0.02 and abs(res["yaw"][0] - 30.0) < 1e-9  # it swam, from the pose given


def test_state_save_at_5s_and_restore_is_bit_for_bit(fmu):
    a = Slave(fmu, "a")
    a.run(5.0, SCHEDULE)
    saved = a.s.getFMUstate()
    blob = a.s.serializeFMUstate(saved)
    after = a.run(8.0, [(6.0, {"P3": 25.0})])
    a.s.setFMUstate(saved)  # back to 5 s, in memory
    a.t = 5.0
    again = a.run(8.0, [(6.0, {"P3": 25.0})])
    assert np.array_equal(after, again)
    a.s.setFMUstate(a.s.deSerializeFMUstate(blob))  # and from bytes
    a.t = 5.0
    assert np.array_equal(after, a.run(8.0, [(6.0, {"P3": 25.0})]))
    a.s.freeFMUstate(saved)
    a.free()
    b = Slave(fmu, "uninterrupted")  # one run 0..8 s gives the same numbers as the restored one
    b.run(5.0, SCHEDULE)
    assert np.array_equal(after, b.run(8.0, [(6.0, {"P3": 25.0})]))
    b.free()


def test_state_covers_sampled_sensors_and_their_random_generators(tmp_path):
    """The sensor assembly (noisy sampled IMU, pressure, camera, Kalman filter), numpy backend."""
    try:
        load_layout("robofish-sensors")
    except Exception as e:  # the sensor blocks are another issue's work
        pytest.skip(f"no loadable robofish-sensors assembly here: {e}")
    s = Slave(build_fmu("robofish-sensors", tmp_path / "Sensors.fmu", backend="numpy"), "sensors")
    noisy = [s.outputs.index(n) for n in ("imu_roll", "pressure", "kf_X") if n in s.outputs]
    s.run(0.2, SCHEDULE)
    saved = s.s.getFMUstate()
    after = s.run(0.4)
    s.s.setFMUstate(saved)
    s.t = 0.2
    assert np.array_equal(after, s.run(0.4))  # the noise after the restore is the same noise
    assert noisy and np.ptp(after[:, noisy[0]]) > 0
    s.free()


def test_reset_and_reinstantiate_repeat_the_run(fmu):
    first = None
    s = Slave(fmu, "r")
    for _ in range(3):
        rows = s.run(0.5, SCHEDULE)
        if first is None:
            first = rows
        assert np.array_equal(rows, first)
        s.s.reset()
        s.start()
    s.free()
    for k in range(2):
        s = Slave(fmu, f"again{k}")
        assert np.array_equal(s.run(0.5, SCHEDULE), first)
        s.free()
    assert_matches_native(first, s.outputs, native(0.5))


def test_two_instances_with_different_parameters_do_not_interfere(fmu):
    a = Slave(fmu, "a", start={"hydro3.S": 0.012})
    b = Slave(fmu, "b")
    rows_a, rows_b = [], []
    for k in range(100):  # interleaved steps
        rows_a.append(a.run(round((k + 1) * H, 9))[0])
        rows_b.append(b.run(round((k + 1) * H, 9))[0])
    rows_a, rows_b = np.array(rows_a), np.array(rows_b)
    assert_matches_native(rows_a, a.outputs, native(1.0, ["hydro3.S=0.012"], schedule=[(0.0, CMD)]))
    assert_matches_native(rows_b, b.outputs, native(1.0, schedule=[(0.0, CMD)]))
    assert not np.allclose(rows_a, rows_b)
    a.free()
    b.free()


def test_coexists_with_host_robofish_and_a_second_robofish_fmu(fmu, tmp_path):
    import robofish.simulator

    host_file = robofish.simulator.__file__
    other = build_fmu("robofish", tmp_path / "Fish2.fmu", name="Fish2", overrides=["hydro3.S=0.012"])
    a, b = Slave(fmu, "first"), Slave(other, "second")
    ra, rb = a.run(0.3), b.run(0.3)
    assert not np.allclose(ra, rb)  # each has its own parameters
    assert_matches_native(rb, b.outputs, native(0.3, ["hydro3.S=0.012"], schedule=[(0.0, CMD)]))
    assert robofish.simulator.__file__ == host_file  # the host's robofish is untouched
    assert any(m.startswith("robofish_fmu_") for m in sys.modules)
    a.free()
    b.free()


# ------------------------------------------------------------------------------------- refusals
def _refused(slave, call, *args):
    with pytest.raises(FMICallException) as e:
        call(*args)
    assert e.value.status == 3  # fmi2Error, not fatal: the instance lives on
    return slave.messages[-1][1]


def test_bad_inputs_return_error_status_with_a_message_naming_variable_and_time(fmu):
    s = Slave(fmu, "bad")
    s.run(0.5)
    msg = _refused(s, s.set, {"f": float("nan")})
    assert "input f" in msg and "t = 0.5 s" in msg
    msg = _refused(s, s.s.doStep, s.t, H)  # the refused value is not used: the step is refused too
    assert "f" in msg and "t = 0.5 s" in msg
    s.set({"f": 1.0})  # a good value clears it
    s.run(0.6)
    assert "input f = -1" in _refused(s, s.set, {"f": -1.0})
    s.set({"f": 1.0})
    msg = _refused(s, s.set, {"hydro3.S": -0.1})
    assert "hydro3.S" in msg and "lower bound" in msg and "t = 0.6 s" in msg
    msg = _refused(s, s.set, {"dt": 1e-4})  # fixed parameters only before initialisation
    assert "dt" in msg and "before initialisation" in msg
    s.run(0.7)  # still healthy
    s.free()


def test_step_after_a_divergence_is_refused(fmu):
    s = Slave(fmu, "diverge", start={"hull.C_D": 1e6}, inputs={"f": 3.0, "P3": 80.0})
    msg = _refused(s, s.run, 1.0)
    assert "diverged" in msg
    msg = _refused(s, s.s.doStep, s.t, H)
    assert "already failed" in msg and "diverged" in msg
    s.s.reset()  # a reset recovers the instance
    s.start(inputs=CMD)
    s.run(0.1)
    s.free()


def test_out_of_bounds_start_value_is_refused_before_initialisation(fmu):
    """The one behaviour: a start value out of its bounds, set in initialization mode, is refused with
    fmi2Error and a message naming it, the bound and the time, is not applied, and the run goes on."""
    md = read_model_description(str(fmu))
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    s = Slave(fmu, "start")
    s.s.reset()
    s.s.setupExperiment(startTime=0.0)
    s.s.enterInitializationMode()
    before = s.get(["body.mass[1]"])[0]
    with pytest.raises(FMICallException) as e:
        s.set({"body.mass[1]": -3.0})
    assert e.value.status == 3  # fmi2Error: refused, not fatal
    msg = s.messages[-1][1]
    assert "parameter body.mass[1] = -3.0 at t = 0 s" in msg and "below its lower bound" in msg, msg
    assert s.get(["body.mass[1]"])[0] == before > 0  # not applied
    s.set(CMD)
    s.s.exitInitializationMode()
    assert_matches_native(s.run(0.1), s.outputs, native(0.1, schedule=[(0.0, CMD)]))  # the old mass
    s.free()


# ------------------------------------------------------------------------------- cross-check
def test_crosscheck_bundle_verifies_with_fmpy_band(tmp_path, capsys):
    d = tmp_path / "xc"
    assert cli_main(["export-fmu", "robofish", "--crosscheck", str(d), "--stop-time", "2"]) == 0
    for f in ("Robofish.fmu", "Robofish_in.csv", "Robofish_ref.csv", "Robofish_ref.opt"):
        assert (d / f).is_file()
    assert cli_main(["export-fmu", "--verify", str(d)]) == 0
    assert "inside fmpy's reference band" in capsys.readouterr().out
    # a wrong reference must fail the band test
    ref = (d / "Robofish_ref.csv").read_text(encoding="utf-8").splitlines()
    head = ref[0].split(",")
    j = head.index("X")
    bad = [ref[0]] + [",".join(c if i != j else str(float(c) + 0.05) for i, c in enumerate(r.split(",")))
                      for r in ref[1:]]
    (d / "Robofish_ref.csv").write_text("\n".join(bad) + "\n", encoding="utf-8")
    assert cli_main(["export-fmu", "--verify", str(d)]) == 2
    assert "X" in capsys.readouterr().err


def test_cli_errors_are_one_line(tmp_path, capsys):
    assert cli_main(["export-fmu", "robofish", "-o", str(tmp_path / "x.fmu"), "--name", "9 bad"]) == 2
    assert "C identifier" in capsys.readouterr().err
    assert cli_main(["export-fmu", "no-such-fish", "-o", str(tmp_path / "x.fmu")]) == 2
    assert "no such assembly" in capsys.readouterr().err
    assert cli_main(["export-fmu", "robofish", "-o", str(tmp_path / "x.zip")]) == 2
    assert cli_main(["export-fmu", "robofish", "-o", str(tmp_path / "x.fmu"), "--set", "hydro3.S=-1"]) == 2
    assert "lower bound" in capsys.readouterr().err


# ------------------------------------------------------------------------------ other hosts
def _site_packages() -> str:
    return sysconfig.get_paths()["purelib"]


def _run_host(script: str, tmp_path, env=None, timeout=240):
    return run_host(textwrap.dedent(script), tmp_path, env={**os.environ, **(env or {})}, timeout=timeout)


def test_libcosimpy_runs_the_fmu_with_the_same_results(fmu, tmp_path):
    pytest.importorskip("libcosimpy")
    names = ["X", "Y", "Z", "yaw", "Vx", "zeta3"]
    rows = np.array(_run_host(libcosim_script(fmu, H, CMD, names, {"hydro3.c_L1": 0.9}), tmp_path))
    assert_matches_native(rows, names, native(1.5, ["hydro3.c_L1=0.9"]))


def libpython() -> str:
    lib = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    return str(lib)


def test_ecos_cpp_host_runs_the_fmu_from_an_empty_environment_with_the_same_results(fmu, tmp_path):
    """No recipe: no LD_PRELOAD, PYTHONHOME or PYTHONPATH, PATH without the build's Python (the status
    shim starts the Python the FMU was built with)."""
    ecospy = pytest.importorskip("ecospy")
    lib = libpython()
    if not Path(lib).exists():
        pytest.skip(f"a C++ host needs a shared libpython; {lib} does not exist (static Python build)")
    bindir = tmp_path / "ecos"
    shutil.copytree(Path(ecospy.__file__).parent / "binaries", bindir)
    exe = bindir / "ecos"
    exe.chmod(0o755)  # the wheel ships it without the executable bit
    write_ssp(fmu, tmp_path / "fishsys.ssp", {**CMD, "hydro3.c_L1": 0.9})
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    proc = subprocess.run([str(exe), "simulate", "--path", str(tmp_path / "fishsys.ssp"), "--parameterSet", "run",
                           "--stopTime", "1.0", "--stepSize", str(H), "--noParallel"],
                          capture_output=True, text=True, timeout=240, cwd=tmp_path, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    csv_path = tmp_path / "fishsys.csv"
    assert csv_path.is_file(), proc.stdout[-2000:]
    import csv

    with open(csv_path, encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    head = [h.strip() for h in rows[0]]
    names = ["X", "Y", "Z", "yaw", "Vx", "zeta3"]
    cols = [head.index(f"fish::{n}[REAL]") for n in names]
    t = np.array([float(r[head.index("time")]) for r in rows[1:]])
    data = np.array([[float(r[c]) for c in cols] for r in rows[1:]])
    ref = native(1.0, ["hydro3.c_L1=0.9"], schedule=[(0.0, CMD)])
    k = np.rint(t / H).astype(int)
    assert len(k) >= 100 and abs(data[-1, 0]) > 5e-4  # it swam: the parameter set reached the FMU
    ref_rows = np.column_stack([ref[n][:, 0] for n in names])[k]
    # ecos's CSV writer prints 6 decimals: agreement to that rounding
    assert np.max(np.abs(data - ref_rows)) < 1.5e-6


# ------------------------------------------------------------------------ what a host needs
def test_ships_its_requirements_and_documentation(fmu):
    z = zipfile.ZipFile(fmu)
    req = z.read("resources/requirements.txt").decode()
    assert all(f"{name}>=" in req for name in ("numpy", "scipy", "networkx", "pyyaml", "numba"))
    doc = z.read("documentation/index.html").decode()
    assert "requirements.txt" in doc and "LD_PRELOAD" in doc and "<td>X</td>" in doc


def test_missing_modules_and_old_python_are_named_in_one_message(fmu, tmp_path):
    """The entry script that ships, run with one more (absent) requirement."""
    z = zipfile.ZipFile(fmu)
    entry = next(n for n in z.namelist() if n.startswith("resources/Robofish_") and n.endswith(".py"))
    text = z.read(entry).decode().replace("\n_check_host()\n", "\n_REQUIRES['no_such_mod'] = 'no-such-mod>=1'\n_check_host()\n")
    assert "no_such_mod" in text
    script = tmp_path / "entry.py"
    script.write_text(text, encoding="utf-8")
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("ImportError: robofish FMU: the host's Python must be >= 3.10")
    assert "missing: no-such-mod>=1." in last and "numpy>=" in last and "requirements.txt" in last


def test_a_host_that_cannot_start_the_builds_python_is_told_what_to_set(tmp_path, monkeypatch):
    """The FMU on a machine without the Python it was built with: instantiate fails with one line
    naming LD_PRELOAD, PYTHONHOME, PYTHONPATH and --native."""
    ecospy = pytest.importorskip("ecospy")
    from robofish.fmu_export import builder

    real = builder.python_runtime()
    monkeypatch.setattr(builder, "python_runtime", lambda: {**real, "RF_PYTHON_LIB": str(tmp_path / "libpython3.99.so")})
    fmu = build_fmu("robofish-tail-only", tmp_path / "Moved.fmu", backend="numpy")
    bindir = tmp_path / "ecos"
    shutil.copytree(Path(ecospy.__file__).parent / "binaries", bindir)
    (bindir / "ecos").chmod(0o755)
    write_ssp(fmu, tmp_path / "fishsys.ssp", {})
    proc = subprocess.run(["env", "-i", "PATH=/usr/bin:/bin", f"HOME={tmp_path}", str(bindir / "ecos"), "simulate",
                           "--path", str(tmp_path / "fishsys.ssp"), "--stopTime", "0.05", "--stepSize", str(H)],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    lines = [ln for ln in (proc.stdout + proc.stderr).splitlines() if "needs libpython in the host process" in ln]
    assert lines, proc.stdout[-2000:] + proc.stderr[-2000:]
    line = lines[0]
    assert "the Python it was built with is not here" in line and "libpython3.99.so" in line
    assert all(k in line for k in ("LD_PRELOAD=", "PYTHONHOME=", "PYTHONPATH=", "--native"))


def _text_io_without_encoding(path: Path) -> list[int]:
    """Lines of ``path`` that open a text file (open, read_text, write_text) without naming its encoding."""
    import ast

    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if not isinstance(node, ast.Call) or any(k.arg in ("encoding", None) for k in node.keywords):
            continue
        fn = node.func
        if isinstance(fn, ast.Attribute) and fn.attr in ("read_text", "write_text"):
            found.append(node.lineno)
        elif isinstance(fn, ast.Name) and fn.id == "open":
            mode = node.args[1] if len(node.args) > 1 else next((k.value for k in node.keywords if k.arg == "mode"), None)
            if not (isinstance(mode, ast.Constant) and "b" in str(mode.value)):
                found.append(node.lineno)
    return found


def test_every_text_file_read_or_written_names_its_encoding():
    """An embedded interpreter runs under the C locale (ASCII): a file read without an encoding fails
    on the first non-ASCII byte (robofish.yaml has a few)."""
    repo = Path(__file__).resolve().parents[1]
    files = [f for f in repo.rglob("*.py") if not any(p.startswith(".") or p in ("build", "node_modules")
                                                       for p in f.relative_to(repo).parts)]
    assert len(files) > 50
    bad = {str(f.relative_to(repo)): lines for f in files if (lines := _text_io_without_encoding(f))}
    assert bad == {}, f"text I/O without encoding='utf-8': {bad}"


def test_assemblies_load_and_export_under_an_ascii_locale(tmp_path):
    """The C locale of an embedded interpreter, imitated: no UTF-8 mode, no locale coercion."""
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "LC_ALL": "C", "PYTHONCOERCECLOCALE": "0",
           "PYTHONUTF8": "0"}
    code = ("import locale; assert locale.getpreferredencoding(False) != 'UTF-8'\n"
            "from robofish.assembly import load_layout\n"
            "from robofish.fmu_export.builder import write_assembly, write_package\n"
            "from pathlib import Path\n"
            "import sys\n"
            "load_layout('robofish')\n"
            "pkg = write_package(Path(sys.argv[1]))\n"
            "write_assembly(Path(load_layout('robofish').diagram.source), Path(sys.argv[1]) / 'assembly', pkg)\n"
            "print('ok')\n")
    proc = subprocess.run([sys.executable, "-X", "utf8=0", "-c", code, str(tmp_path)], capture_output=True, text=True,
                          env=env, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-2000:]
    copied = (tmp_path / "assembly" / "robofish.yaml").read_text(encoding="utf-8")
    assert any(ord(c) > 127 for c in copied)  # the case that failed: non-ASCII bytes, read and written


@pytest.mark.slow
def test_an_unwritable_home_falls_back_for_the_caches(fmu, tmp_path):
    home = tmp_path / "home"
    home.write_text("a file: nothing can be created under it, even by root", encoding="utf-8")
    script = f"""
        import json, fmpy
        res = fmpy.simulate_fmu({str(fmu)!r}, stop_time=0.05, output_interval={H}, output=["X"])
        print("RESULT:" + json.dumps([float(x) for x in res["X"]]))
        """
    env = {k: v for k, v in os.environ.items() if k != "ROBOFISH_CACHE"}
    env["HOME"] = str(home)
    path = tmp_path / "host.py"
    path.write_text(textwrap.dedent(script), encoding="utf-8")
    proc = subprocess.run([sys.executable, str(path)], capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0 and "RESULT:" in proc.stdout, proc.stderr[-2000:]


def test_a_host_without_numba_is_warned_of_the_numpy_backend(monkeypatch):
    import importlib.util

    from robofish.fmu_export.slave import FmiFace

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "numba" else real(name, *a))
    warned = []
    face = FmiFace.__new__(FmiFace)
    face._warn = warned.append
    face._config = {"backend": "numpy"}
    face._check_backend()
    assert warned == []  # asked for numpy: nothing to say
    face._config = {"backend": "compiled"}
    face._check_backend()
    assert len(warned) == 1 and "numba is not installed" in warned[0] and "300x slower" in warned[0]
    warned.clear()
    face._config = {"backend": "auto"}
    monkeypatch.setenv("PATH", "/nonexistent")
    monkeypatch.delenv("CC", raising=False)
    face._check_backend()
    assert len(warned) == 1 and "no C compiler found" in warned[0] and "numpy backend" in warned[0], warned


def test_the_python_backed_fmu_runs_its_model_as_c_by_default(builds):
    """auto inside the FMU, as everywhere: where the host has a C compiler the simulator inside is the
    one-member C model, and numba is never imported."""
    fmu = builds.python_fmu("robofish")
    code = ("import sys, fmpy; r = fmpy.simulate_fmu(sys.argv[1], stop_time=0.2, output=['X'], "
            "start_values={'f': 1.5, 'P3': 20.0}); "
            "print(r['X'][-1], 'numba' in sys.modules, any(m.endswith('.codegen.c_library') for m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code, str(fmu)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    x, numba, c = proc.stdout.split()[-3:]
    assert float(x) != 0.0 and numba == "False" and c == "True", proc.stdout


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="needs valgrind")
def test_the_python_backed_fmu_leaves_no_use_after_free_at_host_exit(builds, tmp_path):
    """pythonfmu's binaries destroy their static interpreter handle at exit() and then assign to it from
    their unload hook; the status shim's exit handler empties the handle first (status_shim.h).  Before
    it, fmpy's clean runs ended now and then in 'corrupted double-linked list' (SIGABRT): valgrind sees
    the invalid access every time, the abort was chance.  FMI 2 only: both shims load their binary
    through the same code (status_shim.h), and a run under valgrind costs ~20 s of CPU."""
    fmu = builds.python_fmu("robofish")
    log = tmp_path / "valgrind.log"
    code = "import sys, fmpy; r = fmpy.simulate_fmu(sys.argv[1], stop_time=0.02, output=['X']); print(r['X'][-1])"
    proc = subprocess.run(["valgrind", "--undef-value-errors=no", "--leak-check=no", f"--log-file={log}", sys.executable, "-c", code, str(fmu)],
                          capture_output=True, text=True, timeout=600, env={**os.environ, "PYTHONMALLOC": "malloc"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = re.sub(r"(?m)^==\d+== ?", "", log.read_text(encoding="utf-8", errors="replace"))  # one report per paragraph
    in_fmu = [r for r in text.split("\n\n") if r.startswith("Invalid") and "/binaries/" in r]
    assert in_fmu == [], in_fmu[0]
