"""export-ssp: the tail-only fish with an independent controller FMU as an SSP 1.0 archive runs in
fmpy's SSP runner and in ecos (a C++ host) and gives robofish's own run; --split makes a block a
component of its own, with its wiring and parameter set; --native SSPs (FMI 2 and 3) of the fish
and of a fish with an FMU block run in ecos and on fmpy's FMU classes, each connector and bound
value typed as its FMU variable, the fish swimming under the SSP's own parameter set."""
import os
import shutil
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pythonfmu")
pytest.importorskip("fmpy")
from fmpy import read_model_description  # noqa: E402
from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd  # noqa: E402
from fmpy.ssp.simulation import simulate_ssp  # noqa: E402

import yaw_controller  # noqa: E402
from c_fmus import build_probe, scalar_md3  # noqa: E402
from fmu_helpers import run_ecos, run_ssp_fmpy  # noqa: E402
from robofish.assembly import ASSEMBLY_DIR, load_layout  # noqa: E402
from robofish.cli import main as cli_main  # noqa: E402
from robofish.simulator import Simulator  # noqa: E402

pytestmark = pytest.mark.fmu
H, T = 0.05, 2.0  # communication step = the controller's step; duration


@pytest.fixture(scope="module")
def system(tmp_path_factory, builds):
    """(folder, the SSP archive, robofish's own run of the same assembly)."""
    folder = tmp_path_factory.mktemp("ssp") / "tail"
    shutil.copytree(yaw_controller.shared_tail(builds), folder)
    ssp = folder / "Tail.ssp"
    assert cli_main(["export-ssp", str(folder / "tail.yaml"), "-o", str(ssp), "--stop-time", str(T),
                     "--set", "hydro3.c_L1=0.9"]) == 0
    sim = Simulator(load_layout(folder / "tail.yaml", ["hydro3.c_L1=0.9"]), batch=1)
    own = sim.simulate(T, record_dt=H)
    own.raise_for_failures()
    return folder, ssp, own


def bound_values(ssp, typed=False) -> dict:
    """{component: {variable: value (or (SSP type, value))}} of the parameter sets bound inside the components."""
    out = {}
    for comp in read_ssd(str(ssp)).system.elements:  # (read_ssd validates against the SSP 1.0 schema)
        out[comp.name] = {p.name: (p.type, p.value) if typed else float(p.value == "true" or p.value)
                          for b in comp.parameterBindings for s in b.parameterValues for p in s.parameters}
    return out


def test_the_archive_holds_both_fmus_their_wiring_and_the_assemblys_values(system):
    folder, ssp, _ = system
    with zipfile.ZipFile(ssp) as z:
        assert sorted(z.namelist()) == ["SystemStructure.ssd", "resources/Ctrl.fmu", "resources/TailYawFmu.fmu"]
    ssd = read_ssd(str(ssp))
    links = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections}
    assert links == {("fish", "ctrl.yaw", "ctrl", "yaw"), ("ctrl", "O3", "fish", "cpg.O[0]")}
    values = bound_values(ssp)
    assert values["ctrl"]["kp"] == 2.5 and values["ctrl"]["yaw_ref"] == pytest.approx(np.radians(10))
    assert values["fish"]["hydro3.c_L1"] == 0.9 and values["fish"]["f"] == 1.0 and values["fish"]["P3"] == 15.0


def test_fmpy_runs_the_ssp_and_gives_robofishs_own_run(system):
    folder, ssp, own = system
    # fmpy's runner applies a parameter set passed in, with names prefixed by the component
    pset = ParameterSet(name="assembly")
    for comp, values in bound_values(ssp).items():
        for name, value in values.items():
            p = Parameter(name=f"{comp}.{name}")
            p.type, p.value = "Real", value
            pset.parameters.append(p)
    res = simulate_ssp(str(ssp), stop_time=T - H / 2, step_size=H, parameter_set=pset)
    n = len(res)
    assert n == round(T / H)
    assert abs(own["yaw"][-1, 0]) > 3.0  # the controller turned the fish (deg)
    for name in ("yaw", "X", "Y", "zeta3"):
        # fmpy's row k holds the values after the step from t_k, i.e. at t_(k+1)
        assert np.max(np.abs(res[f"fish.{name}"] - own[name][1:n + 1, 0])) <= 1e-9, name


def test_ecos_runs_the_ssp_and_gives_robofishs_own_run(system, tmp_path):
    # the fish native beside the Python controller: one pythonfmu binary in the process (ecos hosting
    # two of them aborts now and then at exit, after its results: their shared interpreter's teardown)
    folder, _, own = system
    lib = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    if not lib.exists():
        pytest.skip(f"ecos needs a shared libpython to LD_PRELOAD; {lib} does not exist")
    ssp = tmp_path / "Tail.ssp"
    assert cli_main(["export-ssp", str(folder / "tail.yaml"), "-o", str(ssp), "--native", "--stop-time", str(T),
                     "--set", "hydro3.c_L1=0.9"]) == 0
    env = {**os.environ, "LD_PRELOAD": str(lib), "PYTHONPATH": sysconfig.get_paths()["purelib"]}
    proc, cols = run_ecos(ssp, tmp_path, T, H, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    k = np.rint(cols["time"] / H).astype(int)
    assert len(k) >= round(T / H) and np.array_equal(k, np.arange(len(k)))  # every step, from t = 0
    for name in ("yaw", "X", "Y", "zeta3"):
        data = cols[f"fish::{name}[REAL]"]
        assert np.max(np.abs(data - own[name][k, 0])) < 1.5e-6, name  # ecos's CSV prints 6 decimals
    assert abs(cols["ctrl::O3[REAL]"][-1]) > 0.05  # (the set values reached both FMUs)


def test_split_makes_a_block_a_component_with_its_wiring_and_values(tmp_path, capsys):
    ssp = tmp_path / "DH.ssp"
    assert cli_main(["export-ssp", "robofish-depth-hold", "-o", str(ssp), "--split", "depth",
                     "--backend", "numpy"]) == 0
    assert "2 components: fish, depth; 3 connections" in capsys.readouterr().out
    ssd = read_ssd(str(ssp))
    links = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections}
    assert links == {("fish", "depth.depth", "depth", "depth"), ("depth", "offset", "fish", "offsets.O1"),
                     ("depth", "offset", "fish", "offsets.O2")}
    values = bound_values(ssp)
    assert values["depth"]["depth_ref"] == 0.2 and values["depth"]["depth.kp"] == 26.18
    assert values["fish"]["pressure.std"] == 20.0 and "depth_ref" not in values["fish"]
    with zipfile.ZipFile(ssp) as z:
        z.extract("resources/RobofishDepthHold.fmu", tmp_path)
    md = read_model_description(str(tmp_path / "resources" / "RobofishDepthHold.fmu"))
    causality = {v.name: v.causality for v in md.modelVariables}
    assert causality["offsets.O1"] == causality["offsets.O2"] == "input" and causality["depth.depth"] == "output"


def test_export_ssp_errors_are_one_line(tmp_path, capsys):
    for argv, text in ((["-o", str(tmp_path / "x.ssp"), "--split", "nope"], "--split nope: no such block"),
                       (["-o", str(tmp_path / "x.zip")], "must end in .ssp")):
        full = ["export-ssp", "robofish-depth-hold"] + argv
        assert cli_main(full) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("robofish: error: ") and "\n" not in err and text in err, err


# ----------------------------------------------------------------------------------- --native
PROBE_YAML = """\
name: tail-probe
extends: {base}
blocks:
  ft: {{type: FMU, structure: {{path: Probe.fmu, step: 0.05}}}}
connections:
  ft.x: "body.euler[2]"
"""


def _fmu_starts(ssp, component, tmp_path) -> dict:
    """{variable: (SSP type, start)} of a component FMU's modelDescription inside the archive."""
    from robofish.fmu_export.ssp import SSP_TYPES

    ssd = read_ssd(str(ssp))
    source = next(c.source for c in ssd.system.elements if c.name == component)
    with zipfile.ZipFile(ssp) as z:
        z.extract(source, tmp_path)
    md = read_model_description(str(tmp_path / source))
    return {v.name: (SSP_TYPES[v.type], v.start) for v in md.modelVariables}


@pytest.fixture(scope="module", params=[2, 3])
def native(request, tmp_path_factory):
    """(fmi, folder, {system: SSP}, {system: robofish's own run}) for the fish and a fish with an FMU block."""
    fmi = request.param
    folder = tmp_path_factory.mktemp(f"native{fmi}")
    build_probe(folder / "Probe.fmu", fmi, scalar_md3() if fmi == 3 else None)  # (ecos has no FMI 3 arrays)
    (folder / "tp.yaml").write_text(PROBE_YAML.format(base=ASSEMBLY_DIR / "robofish-tail-only.yaml"), encoding="utf-8")
    ssps, own = {}, {}
    for system, assembly in (("fish", "robofish"), ("probe", str(folder / "tp.yaml"))):
        ssps[system] = folder / f"{system}.ssp"
        assert cli_main(["export-ssp", assembly, "-o", str(ssps[system]), "--native", "--fmi", str(fmi),
                         "--stop-time", str(T)]) == 0
        sim = Simulator(load_layout(assembly))
        sim.set_inputs(f=1.0, P3=15.0)  # the FMUs' defaults: the forward swim
        own[system] = sim.simulate(T, record_dt=H)
        own[system].raise_for_failures()
    return fmi, folder, ssps, own


def test_native_ssp_binds_the_fmus_own_defaults_with_their_types(native, tmp_path, capsys):
    fmi, folder, ssps, _ = native
    values = bound_values(ssps["fish"], typed=True)["fish"]
    starts = _fmu_starts(ssps["fish"], "fish", tmp_path)
    assert values["f"] == ("Real", "1.0") and values["P3"] == ("Real", "15.0")  # not 0: the fish swims
    assert values["hull.strike_model"] == ("Integer", "1")  # a switch: an Integer, as in the FMU
    for name, (kind, value) in values.items():  # the parameter set is the FMU's defaults, typed as the FMU's
        assert starts[name][0] == kind and float(starts[name][1]) == float(value), name
    text = zipfile.ZipFile(ssps["probe"]).read("SystemStructure.ssd").decode()
    assert '<ssd:Connector name="counter" kind="output">\n            <ssc:Integer/>' in text  # (not ssc:Real)
    assert '<ssd:Connector name="x" kind="input">\n            <ssc:Real/>' in text
    with zipfile.ZipFile(ssps["fish"]) as z:  # the component FMUs are native: a binary, no Python
        names = z.namelist()
    inner = tmp_path / "fish.fmu"
    inner.write_bytes(zipfile.ZipFile(ssps["fish"]).read(next(n for n in names if n.endswith(".fmu"))))
    with zipfile.ZipFile(inner) as z:
        platform = "linux64" if fmi == 2 else "x86_64-linux"
        assert any(n.startswith(f"binaries/{platform}/") and n.endswith(".so") for n in z.namelist())
        assert not any(n.endswith(".py") for n in z.namelist())


@pytest.mark.parametrize("system", ["fish", "probe"])
def test_native_ssp_runs_in_ecos_and_fmpy_with_robofishs_numbers(native, system, tmp_path):
    fmi, folder, ssps, own = native
    own = own[system]
    assert own["X"][-1, 0] > 0.01  # the forward swim (m in 2 s)
    res = run_ssp_fmpy(ssps[system], T, H)  # fmpy's FMU2Slave / FMU3Slave under the SSP's own parameter set
    for name in ("X", "yaw", "zeta3"):
        assert np.max(np.abs(res[f"fish.{name}"] - own[name][:, 0])) <= 1e-9, name
    if fmi == 2:  # fmpy's own runner (FMI 2 only: it makes every component an FMU2Slave)
        pset = ParameterSet(name="assembly")
        for comp, values in bound_values(ssps[system], typed=True).items():
            for pname, (kind, value) in values.items():
                p = Parameter(name=f"{comp}.{pname}")
                p.type, p.value = kind, value
                pset.parameters.append(p)
        stock = simulate_ssp(str(ssps[system]), stop_time=T - H / 2, step_size=H, parameter_set=pset)
        assert np.max(np.abs(stock["fish.X"] - own["X"][1:len(stock) + 1, 0])) <= 1e-9
    proc, csv_cols = run_ecos(ssps[system], tmp_path, T, H)  # native FMUs: no LD_PRELOAD, no PYTHONPATH
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    k = np.rint(csv_cols["time"] / H).astype(int)
    assert len(k) >= round(T / H) and np.array_equal(k, np.arange(len(k)))
    for name in ("X", "yaw", "zeta3"):
        assert np.max(np.abs(csv_cols[f"fish::{name}[REAL]"] - own[name][k, 0])) < 1.5e-6, name  # 6 decimals
    if system == "probe":  # the FMU block: its Integer output stepped, its unit-less input took yaw in rad
        assert np.array_equal(csv_cols["ft::counter[INT]"], k)
        assert np.max(np.abs(csv_cols["ft::x[REAL]"][1:] - np.radians(own["yaw"][k[1:], 0]))) < 1.5e-6
