"""The native (C) FMU, FMI 2.0 and 3.0: validators, the binary's dependencies, results equal to the
native simulator and to the Python-backed FMU, a rebuild from the FMU's own sources, other hosts
from a clean environment, complete state, reset, two instances, refused calls; and the model
description truths (calculated outputs, dependencies, switches, bounds, default experiment) for
both FMU kinds."""
import csv
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402

from fmu_helpers import FmuInstance, libcosim_script, run_host, write_ssp  # noqa: E402
from robofish.assembly import load_layout  # noqa: E402
from robofish.cli import main as cli_main  # noqa: E402
from robofish.fmu_export.interface import input_starts  # noqa: E402
from robofish.pose import apply_pose  # noqa: E402
from robofish.simulator import Simulator  # noqa: E402

pytestmark = pytest.mark.fmu
if not (shutil.which("cc") or shutil.which("gcc")):
    pytest.skip("the native export needs a C compiler", allow_module_level=True)

H = 0.01
CMD = {"f": 1.0, "P1": 10.0, "P2": 10.0, "P3": 15.0}
SWITCHES = ["hull.strike_model", "fin1.side", "fin2.side", "fin1.z_sign", "fin2.z_sign"]


@pytest.fixture(scope="module")
def fmus(builds):
    return {fmi: builds.native_fmu("robofish", fmi=fmi) for fmi in (2, 3)}


def native(stop, overrides=(), pose=None, schedule=((0.0, CMD),), assembly="robofish", seed=0):
    """The native simulator from the FMU's start values (the swim commands) with ``schedule`` on top."""
    layout = load_layout(assembly, list(overrides))
    sim = Simulator(layout, batch=1, dt=1e-3, seed=seed)
    if pose:
        apply_pose(sim, pose)
    (t0, first), *rest = schedule
    assert t0 == 0.0
    # set before the run, as an FMU's start values are: simulate() would apply a t = 0 schedule entry
    # after the sample hits at t = 0
    sim.set_inputs(**{**input_starts(layout), **first})
    res = sim.simulate(stop, record_dt=H, schedule=rest)
    res.raise_for_failures()
    return res


def relative_error(rows, names, res, k0=0):
    ref = np.column_stack([res[n][:, 0] for n in names])[k0:k0 + len(rows)]
    return float(np.max(np.abs(rows - ref) / np.maximum(1.0, np.abs(ref))))


def signal(schedule, stop, names):
    """A piecewise-constant fmpy input signal from a native schedule [(t, {cmd: value})]."""
    held, rows = {n: 0.0 for n in names}, []
    for t, cmd in schedule:
        if rows:
            rows.append((t, *held.values()))
        held.update(cmd)
        rows.append((t, *held.values()))
    rows.append((stop, *held.values()))
    return np.array(rows, dtype=[("time", float)] + [(n, float) for n in names])


# --------------------------------------------------------------------------- validation
@pytest.mark.parametrize("fmi", [2, 3])
def test_fmpy_validate_and_fmutool_check_are_clean(fmus, fmi):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmus[fmi])) == []
    exe = shutil.which("fmutool") or str(Path(sys.executable).with_name("fmutool"))
    if not Path(exe).exists():
        pytest.skip("fmutool (fmu-manipulation-toolbox) is not installed")
    out = subprocess.run([exe, "-input", str(fmus[fmi]), "-check"], capture_output=True, text=True, timeout=120)
    text = out.stdout + out.stderr
    assert out.returncode == 0 and f"compliant with FMI-{fmi}.0" in text, text
    assert not [ln for ln in text.splitlines() if ln.startswith(("ERROR", "WARNING"))], text


@pytest.mark.parametrize("fmi", [2, 3])
def test_binary_needs_only_libc_and_libm_exports_only_fmi_and_carries_its_sources(fmus, fmi, tmp_path):
    z = zipfile.ZipFile(fmus[fmi])
    names = z.namelist()
    so = [n for n in names if n.startswith("binaries/") and n.endswith(".so")]
    assert so == [f"binaries/{'linux64' if fmi == 2 else 'x86_64-linux'}/Robofish.so"]
    lib = tmp_path / "Robofish.so"
    lib.write_bytes(z.read(so[0]))
    needed = subprocess.run(["readelf", "-d", str(lib)], capture_output=True, text=True).stdout
    libs = {ln.split("[")[1].rstrip("]") for ln in needed.splitlines() if "(NEEDED)" in ln}
    assert libs <= {"libc.so.6", "libm.so.6"} and "python" not in needed
    # docs/fmu.md: the prototype fish references only GLIBC_2.2.5 symbol versions (any x86-64 glibc)
    assert glibc_versions(lib) == {"2.2.5"}
    exported = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True, text=True).stdout.split()
    symbols = [s for s in exported[2::3]]
    assert symbols and all(s.startswith(f"fmi{fmi}") for s in symbols), symbols[:10]
    assert fmus[fmi].stat().st_size < 300 * 1024
    assert {"sources/rf_model.c", "sources/rf_fmu.c", f"sources/fmi{fmi}.c", "documentation/index.html"} <= set(names)
    if fmi == 3:
        assert "sources/buildDescription.xml" in names
    else:
        files = read_model_description(str(fmus[2])).buildConfigurations[0].sourceFileSets[0].sourceFiles
        assert {"rf_model.c", "rf_model_lanes.c", "rf_models.c", "rf_fmu_vars.c", "rf_fmu.c", "rf_me.c", "rf_deriv.c",
                "fmi2.c"} == set(files)


def glibc_versions(lib: Path) -> set[str]:
    import re

    if not shutil.which("objdump"):
        pytest.skip("objdump (binutils) is not installed")
    table = subprocess.run(["objdump", "-T", str(lib)], capture_output=True, text=True, check=True).stdout
    return set(re.findall(r"\bGLIBC_([0-9.]+)", table))


def test_a_sampled_assemblys_binary_needs_glibc_2_29_at_most(builds, tmp_path):
    """docs/fmu.md: kernels that call log (the noisy sensors) add GLIBC_2.29, nothing newer."""
    fmu = builds.native_fmu("robofish-depth-hold")
    lib = tmp_path / "Depth.so"
    with zipfile.ZipFile(fmu) as z:
        lib.write_bytes(z.read(next(n for n in z.namelist() if n.endswith(".so"))))
    versions = glibc_versions(lib)
    assert "2.2.5" in versions and max(tuple(map(int, v.split("."))) for v in versions) <= (2, 29), versions


# ------------------------------------------------------------------- the model description
@pytest.fixture(scope="module")
def python_fmus(builds):
    pytest.importorskip("pythonfmu")
    pytest.importorskip("pythonfmu3")
    return {fmi: builds.python_fmu("robofish", fmi=fmi) for fmi in (2, 3)}


@pytest.mark.parametrize("fmi", [2, 3])
def test_same_interface_as_the_python_backed_fmu(fmus, python_fmus, fmi):
    py = {v.name: v for v in read_model_description(str(python_fmus[fmi])).modelVariables}
    nat = {v.name: v for v in read_model_description(str(fmus[fmi])).modelVariables}
    assert set(py) == set(nat) and len(nat) > 200
    for name, a in py.items():
        b = nat[name]
        # one numbering for both kinds: a host's configuration (value references) works with either
        assert a.valueReference == b.valueReference, (name, a.valueReference, b.valueReference)
        for key in ("type", "causality", "variability", "initial", "unit", "description"):
            assert getattr(a, key) == getattr(b, key), (name, key)
        for key in ("min", "max", "start"):
            x, y = getattr(a, key), getattr(b, key)
            assert (x is None) == (y is None) and (x is None or float(x) == float(y)), (name, key, x, y)


@pytest.mark.parametrize("kind", ["native", "python"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_model_description_tells_the_master_the_truth(fmus, python_fmus, kind, fmi):
    md = read_model_description(str((fmus if kind == "native" else python_fmus)[fmi]))
    v = {x.name: x for x in md.modelVariables}
    outputs = [x for x in md.modelVariables if x.causality == "output"]
    assert {"X", "yaw", "zeta3"} <= {x.name for x in outputs}
    # outputs are calculated at initialisation (X equals initial.X), not exact with start 0
    assert all(x.initial == "calculated" and x.start is None for x in outputs)
    unknowns = {u.variable.name: [d.name for d in u.dependencies] for u in md.initialUnknowns}
    assert set(unknowns) == {x.name for x in outputs}
    assert "initial.X" in unknowns["X"] and "initial.yaw" in unknowns["yaw"] and "f" not in unknowns["X"]
    # no output feeds through from an input within a co-simulation step
    assert [u.variable.name for u in md.outputs] == [x.name for x in outputs]
    assert all(u.dependencies == [] for u in md.outputs)
    # switches are integers, fixed; bounds are declared in FMI 3 as in FMI 2
    for name in SWITCHES:
        assert v[name].type == ("Integer" if fmi == 2 else "Int32") and v[name].variability == "fixed", name
    assert int(v["hull.strike_model"].start) == 1 and float(v["hull.strike_model"].max) == 2
    bounded = [x for x in md.modelVariables if x.min is not None or x.max is not None]
    assert len(bounded) > 60 and float(v["f"].max) == 5.0 and float(v["hydro3.S"].min) == 0.0
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    # the default experiment swims: its inputs start at f = 1 Hz, P3 = 15 deg
    assert float(v["f"].start) == 1.0 and float(v["P3"].start) == 15.0 and float(v["P1"].start) == 0.0
    assert float(md.defaultExperiment.stopTime) == 10.0 and float(md.defaultExperiment.stepSize) == H


def test_fmpy_simulate_with_no_options_shows_the_forward_swim(fmus):
    res = fmpy.simulate_fmu(str(fmus[2]), output=["X", "Vx"])
    assert res["time"][-1] == 10.0 and res["X"][-1] > 0.1 and np.mean(res["Vx"][-200:]) > 0.01


# ---------------------------------------------------------------------- against native
SCENARIOS = {  # name: (schedule, parameter overrides, FMU start values of the pose)
    "forward": ([(0.0, {"f": 1.0, "P3": 15.0})], {"hydro3.c_L1": 0.9}, {}),
    "turn": ([(0.0, {"f": 1.0, "P3": 15.0}), (0.5, {"O3": 30.0})], {"body.mass[0]": 2.7}, {"yaw": 30.0}),
    "ascent": ([(0.0, {"f": 1.5, "P1": 15.0, "P2": 15.0, "O1": -45.0, "O2": -45.0})], {"hull.C_D": 0.8}, {"Z": 0.5}),
}
NAMES = ["X", "Y", "Z", "roll", "pitch", "yaw", "Vx", "Vz", "wy", "wz", "zeta1", "zeta3", "q0", "q3"]


def _overrides(values: dict) -> list[str]:
    """FMU parameter start values as native --set items (vector elements into the assembly's vector)."""
    layout = load_layout("robofish")
    out = []
    for key, value in values.items():
        if "[" in key:
            base, i = key[:-1].split("[")
            vec = layout.default_params()[layout.param_decl(base)[0]:][:layout.param_decl(base)[1].size].copy()
            vec[int(i)] = value
            out.append(f"{base}=[{','.join(repr(float(x)) for x in vec)}]")
        else:
            out.append(f"{key}={value!r}")
    return out


@pytest.mark.parametrize("scenario", list(SCENARIOS))
@pytest.mark.parametrize("fmi", [2, 3])
def test_simulate_fmu_equals_the_native_simulator(fmus, fmi, scenario):
    schedule, params, pose = SCENARIOS[scenario]
    inputs = sorted({k for _, cmd in schedule for k in cmd})
    res = fmpy.simulate_fmu(str(fmus[fmi]), stop_time=2.0, output_interval=H, output=NAMES,
                            input=signal(schedule, 2.0, inputs),
                            start_values={**params, **{f"initial.{k}": v for k, v in pose.items()}})
    ref = native(2.0, _overrides(params), pose, schedule)
    assert np.allclose(res["time"], ref.t)
    rows = np.column_stack([res[n] for n in NAMES])
    assert relative_error(rows, NAMES, ref) < 1e-9
    moved = {"forward": res["X"][-1] > 0.01, "turn": abs(res["yaw"][-1] - 30.0) > 1.0,
             "ascent": res["Z"][-1] < 0.5 - 1e-3}
    assert moved[scenario], scenario


@pytest.mark.parametrize("fmi", [2, 3])
def test_native_fmu_equals_the_python_backed_fmu(fmus, python_fmus, fmi):
    kw = dict(stop_time=1.0, output_interval=H, output=NAMES, start_values={"hydro3.c_L1": 0.9, "P1": 10.0})
    a = fmpy.simulate_fmu(str(fmus[fmi]), **kw)
    b = fmpy.simulate_fmu(str(python_fmus[fmi]), **kw)
    A, B = (np.column_stack([r[n] for n in NAMES]) for r in (a, b))
    assert np.max(np.abs(A - B) / np.maximum(1.0, np.abs(B))) < 1e-9 and A[-1, 0] > 1e-3


def test_noisy_closed_loop_depth_hold_equals_the_native_simulator_and_the_python_fmu(builds):
    fmu = builds.native_fmu("robofish-depth-hold", seed=3)
    names = ["Z", "pressure", "depth_meas", "O_pect", "kf_X"]
    res = fmpy.simulate_fmu(str(fmu), stop_time=2.0, output_interval=H, output=names,
                            start_values={"depth_ref": 0.35, "seed": 3})
    ref = native(2.0, schedule=[(0.0, {"depth_ref": 0.35})], assembly="robofish-depth-hold", seed=3)
    rows = np.column_stack([res[n] for n in names])
    assert relative_error(rows, names, ref) < 1e-9 and np.ptp(res["pressure"]) > 0
    pytest.importorskip("pythonfmu")
    # the Python-backed FMU on the numpy backend (no numba compile of its private copy for 0.5 s)
    py = builds.python_fmu("robofish-depth-hold", backend="numpy", seed=3)
    res_py = fmpy.simulate_fmu(str(py), stop_time=0.5, output_interval=H, output=names,
                               start_values={"depth_ref": 0.35, "seed": 3})
    rows_py = np.column_stack([res_py[n] for n in names])
    assert np.max(np.abs(rows[:len(rows_py)] - rows_py) / np.maximum(1.0, np.abs(rows_py))) < 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("fmi", [2, 3])
def test_fmpy_compile_rebuilds_the_binary_from_the_fmus_sources(fmus, fmi, tmp_path, monkeypatch):
    if not shutil.which("cmake"):
        pytest.skip("fmpy compile needs cmake")
    rebuilt = tmp_path / f"Rebuilt{fmi}.fmu"
    with zipfile.ZipFile(fmus[fmi]) as src, zipfile.ZipFile(rebuilt, "w") as dst:
        for item in src.infolist():
            if not item.filename.startswith("binaries/"):
                dst.writestr(item, src.read(item))
    proc = subprocess.run([sys.executable, "-m", "fmpy", "compile", str(rebuilt)], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert any(n.endswith("Robofish.so") for n in zipfile.ZipFile(rebuilt).namelist())
    kw = dict(stop_time=1.0, output_interval=H, output=NAMES, start_values={"O3": 20.0})
    monkeypatch.setenv("ROBOFISH_FMU_PORTABLE", "1")  # a build from the sources carries the portable model only
    a, b = fmpy.simulate_fmu(str(fmus[fmi]), **kw), fmpy.simulate_fmu(str(rebuilt), **kw)
    assert all(np.array_equal(a[n], b[n]) for n in NAMES)


# ------------------------------------------------------------------------- other hosts
def _clean_env(tmp_path) -> dict:
    """``env -i``: nothing of this process's environment, no LD_PRELOAD, no PYTHONPATH."""
    return {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}


@pytest.mark.parametrize("fmi", [2, 3])
def test_ecos_runs_it_from_a_clean_environment_with_the_same_results(fmus, fmi, tmp_path):
    ecospy = pytest.importorskip("ecospy")
    bindir = tmp_path / "ecos"
    shutil.copytree(Path(ecospy.__file__).parent / "binaries", bindir)
    exe = bindir / "ecos"
    exe.chmod(0o755)  # the wheel ships it without the executable bit
    write_ssp(fmus[fmi], tmp_path / "fishsys.ssp", {"P1": 10.0, "P2": 10.0, "hydro3.c_L1": 0.9})
    cmd = ["env", "-i", *[f"{k}={v}" for k, v in _clean_env(tmp_path).items()], str(exe), "simulate", "--path",
           str(tmp_path / "fishsys.ssp"), "--parameterSet", "run", "--stopTime", "1.0", "--stepSize", str(H),
           "--noParallel"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    with open(tmp_path / "fishsys.csv", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    head = [h.strip() for h in rows[0]]
    names = ["X", "Y", "Z", "yaw", "Vx", "zeta3"]
    cols = [head.index(f"fish::{n}[REAL]") for n in names]
    t = np.array([float(r[head.index("time")]) for r in rows[1:]])
    data = np.array([[float(r[c]) for c in cols] for r in rows[1:]])
    ref = native(1.0, ["hydro3.c_L1=0.9"])
    k = np.rint(t / H).astype(int)
    assert len(k) >= 100 and data[-1, 0] > 5e-4  # it swam with the FMU's start commands (f = 1, P3 = 15)
    ref_rows = np.column_stack([ref[n][:, 0] for n in names])[k]
    assert np.max(np.abs(data - ref_rows)) < 1.5e-6  # ecos's CSV has 6 decimals


def test_libcosimpy_runs_it_from_a_clean_environment_with_the_same_results(fmus, tmp_path):
    pytest.importorskip("libcosimpy")
    names = ["X", "Y", "Z", "yaw", "Vx", "zeta3"]
    clean = ["env", "-i", *[f"{k}={v}" for k, v in _clean_env(tmp_path).items()]]
    rows = np.array(run_host(libcosim_script(fmus[2], H, CMD, names), tmp_path, clean, timeout=120))
    ref = native(1.5, schedule=[(0.0, CMD), (1.0, {"f": 1.5, "O3": 10.0})])
    assert relative_error(rows, names, ref, k0=1) < 1e-9


# ------------------------------------------------------------------ one FMU, low level
class Instance(FmuInstance):
    default_inputs = CMD


@pytest.mark.parametrize("fmi", [2, 3])
def test_state_round_trip_is_bit_for_bit(fmus, fmi):
    a = Instance(fmus[fmi], "a")
    a.run(1.0)
    saved = a.state()
    blob = a.serialize(saved)
    after = a.run(1.5, [(1.2, {"P3": 25.0})])
    a.restore(saved)
    a.t = 1.0
    assert np.array_equal(after, a.run(1.5, [(1.2, {"P3": 25.0})]))
    a.restore(a.deserialize(blob))  # and from bytes
    a.t = 1.0
    assert np.array_equal(after, a.run(1.5, [(1.2, {"P3": 25.0})]))
    a.free()
    b = Instance(fmus[fmi], "uninterrupted")
    b.run(1.0)
    assert np.array_equal(after, b.run(1.5, [(1.2, {"P3": 25.0})]))
    b.free()


@pytest.mark.parametrize("fmi", [2, 3])
def test_reset_repeats_the_run_and_two_instances_do_not_interfere(fmus, fmi):
    a = Instance(fmus[fmi], "a", start={"hydro3.S": 0.012})
    b = Instance(fmus[fmi], "b")
    rows_a, rows_b = [], []
    for k in range(50):  # interleaved steps
        rows_a.append(a.run(round((k + 1) * H, 9))[0])
        rows_b.append(b.run(round((k + 1) * H, 9))[0])
    rows_a, rows_b = np.array(rows_a), np.array(rows_b)
    assert relative_error(rows_a, a.outputs, native(0.5, ["hydro3.S=0.012"]), k0=1) < 1e-9
    assert relative_error(rows_b, b.outputs, native(0.5), k0=1) < 1e-9
    assert not np.allclose(rows_a, rows_b)
    b.s.reset()
    b.start()
    assert np.array_equal(b.run(0.5), rows_b)
    a.free()
    b.free()


@pytest.mark.parametrize("fmi", [2, 3])
def test_refused_calls_return_error_with_a_message_naming_variable_and_time(fmus, fmi):
    s = Instance(fmus[fmi], "bad")
    s.run(0.5)

    def refused(call, *args):
        with pytest.raises(FMICallException) as e:
            call(*args)
        assert e.value.status == 3  # error, not fatal: the instance lives on
        return s.messages[-1][1]

    msg = refused(s.set, {"f": float("nan")})
    assert "input f" in msg and "t = 0.5 s" in msg and "not a finite number" in msg
    msg = refused(s.step)  # the refused value is not used: the step is refused too
    assert "f has a refused value" in msg and "t = 0.5 s" in msg
    s.set({"f": 1.0})  # a good value clears it
    s.run(0.6)
    assert "input f = 9 Hz at t = 0.6 s is outside [0, 5] Hz" in refused(s.set, {"f": 9.0})
    s.set({"f": 1.0})
    msg = refused(s.set, {"hydro3.S": -0.1})
    assert "parameter hydro3.S = -0.1 at t = 0.6 s: hydro3.S = -0.1 is below its lower bound 0 m^2" in msg
    msg = refused(s.set, {"dt": 1e-4})  # fixed parameters only before initialisation
    assert "dt" in msg and "before initialisation" in msg
    msg = refused(s.set, {"hull.strike_model": 1})
    assert "hull.strike_model is a fixed parameter" in msg
    s.run(0.7)  # still healthy
    s.s.reset()  # switches are checked before initialisation too
    if fmi == 2:
        s.s.setupExperiment(startTime=0.0)
    s.s.enterInitializationMode()
    msg = refused(s.set, {"fin1.side": 0})
    assert "parameter fin1.side = 0 at t = 0 s: fin1.side = 0 is not one of -1, 1" in msg
    s.free()


@pytest.mark.parametrize("fmi", [2, 3])
def test_a_step_after_a_divergence_is_refused_and_reset_recovers(fmus, fmi):
    s = Instance(fmus[fmi], "diverge", start={"hull.C_D": 1e6}, inputs={"f": 3.0, "P3": 80.0})
    with pytest.raises(FMICallException):
        s.run(1.0)
    assert "member 0 diverged at t = " in s.messages[-1][1] and "doStep from t = " in s.messages[-1][1]
    assert "(first non-finite value in hydro1.F (FinHydrodynamics)" in s.messages[-1][1]  # the block, as the simulator says
    with pytest.raises(FMICallException):
        s.s.doStep(s.t, H)
    assert "already failed" in s.messages[-1][1]
    s.s.reset()
    s.start()
    assert relative_error(s.run(0.1), s.outputs, native(0.1), k0=1) < 1e-9  # a reset recovers the instance
    s.free()


def test_cli_exports_natively_and_reports_bad_input_in_one_line(tmp_path, capsys):
    out = tmp_path / "Fish.fmu"
    assert cli_main(["export-fmu", "robofish", "--native", "--fmi", "3", "-o", str(out), "--set", "hydro3.S=0.01"]) == 0
    assert "native C" in capsys.readouterr().out and read_model_description(str(out)).fmiVersion == "3.0"
    v = {x.name: x for x in read_model_description(str(out)).modelVariables}
    assert float(v["hydro3.S"].start) == 0.01
    assert cli_main(["export-fmu", "robofish", "--native", "-o", str(tmp_path / "x.fmu"), "--set",
                     "hull.strike_model=1.5"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("robofish: error:") and "not one of 0, 1, 2" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.fmu").exists()


SHIPPED = sorted(p.stem for p in Path(__import__("robofish.assemblies").assemblies.__file__).parent.glob("*.yaml"))


@pytest.mark.parametrize("assembly", SHIPPED)
def test_every_shipped_assembly_exports_natively_and_equals_the_numpy_path(assembly, builds):
    from fmpy.validation import validate_fmu

    layout = load_layout(assembly)
    fmu = builds.native_fmu(assembly)

    assert validate_fmu(str(fmu)) == []
    names = list(layout.channels)
    res = fmpy.simulate_fmu(str(fmu), stop_time=0.1, output_interval=H, output=names)
    sim = Simulator(layout, batch=1, backend="numpy")
    sim.set_inputs(**input_starts(layout))
    ref = sim.simulate(0.1, record_dt=H)
    assert relative_error(np.column_stack([res[n] for n in names]), names, ref) < 1e-9
