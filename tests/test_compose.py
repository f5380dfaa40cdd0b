"""Issue 19: components, connectors, modifiers, replaceable parts, the flow-sum rule, several fish.

The shipped assemblies were rewritten in this style; ``tests/fixtures/assemblies_before`` keeps
them as they were (flat wiring, WrenchSum), and every one must still give the same trajectories."""
from pathlib import Path
import shutil
import subprocess
import sys

import numpy as np
import pytest

from robofish.assembly import ASSEMBLY_DIR, load_layout
from robofish.errors import AssemblyError
from robofish.layout import Layout
from robofish.simulator import Simulator

BEFORE = Path(__file__).parent / "fixtures" / "assemblies_before"
CMD = {"f": 1.5, "P1": 20.0, "P2": -15.0, "P3": 30.0, "O1": 5.0, "O3": -10.0, "P4": 25.0, "yaw_ref": 20.0}


def _run(layout, backend="numpy", duration=0.3, cmd=CMD, prefix=""):
    sim = Simulator(layout, batch=1, backend=backend)
    for k, v in cmd.items():
        if prefix + k in layout.diagram.inputs:
            sim.set_input(prefix + k, v)
    res = sim.simulate(duration, record_dt=0.02)
    return {n: res.data[:, 0, j] for j, n in enumerate(res.names)}


def _same(a: dict, b: dict, rel=1e-12, names=None):
    for n in names or b:
        x, y = a[n], b[n]
        assert np.abs(x - y).max() <= rel * max(np.abs(y).max(), 1e-300), n


def _write(folder: Path, name: str, text: str) -> Path:
    p = folder / name
    p.write_text(text, encoding="utf-8")
    return p


# ------------------------------------------------------------------ shipped assemblies unchanged
@pytest.mark.parametrize("name", sorted(p.stem for p in BEFORE.glob("*.yaml")))
def test_rewritten_assembly_gives_the_trajectories_of_the_flat_one(name):
    new, old = load_layout(name), load_layout(BEFORE / f"{name}.yaml")
    assert list(new.channels) == list(old.channels) and list(new.diagram.inputs) == list(old.diagram.inputs)
    for section in ("inputs", "outputs"):  # the same names, units, ranges and descriptions
        for k, v in getattr(old.diagram, section).items():
            w = getattr(new.diagram, section)[k]
            assert (str(w.to if section == "inputs" else w.source), w.unit, w.description) == \
                (str(v.to if section == "inputs" else v.source), v.unit, v.description), k
    assert not any(type(b).__name__ == "WrenchSum" for b in new.blocks.values())
    a, b = _run(new), _run(old)
    assert np.abs(b["X"]).max() > 1e-4          # it swam
    _same(a, b, rel=0.0)                         # bit for bit on the numpy path


# numba, the fallback, compiles each assembly for 15-80 s: test_backends runs it on every block type
@pytest.mark.parametrize("name,backend", [("robofish", "c"), ("robofish", "simd"),
                                          *(pytest.param(n, b, marks=pytest.mark.slow)
                                            for n in ("robofish-tail-only", "robofish-sensors") for b in ("c", "simd"))])
def test_rewritten_assembly_is_unchanged_on_every_backend(name, backend):
    if backend in ("c", "simd") and shutil.which("gcc") is None:
        pytest.skip("needs gcc")
    _same(_run(load_layout(name), backend), _run(load_layout(BEFORE / f"{name}.yaml"), backend))


def test_robofish_yaml_is_short_and_has_no_wrench_sum():
    text = (ASSEMBLY_DIR / "robofish.yaml").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 40 and "WrenchSum" not in text and "body.wrench: [" in text


# ------------------------------------------------------------------------------- components
def _alone_and_in_school(backend, duration=0.3):
    from robofish.pose import apply_pose
    school, alone = load_layout("school"), load_layout("robofish")
    cmd = {"f": 1.2, "P1": 25.0, "P3": 30.0, "O2": -10.0}
    s = Simulator(school, batch=1, backend=backend)
    s.set_inputs(**{f"fish2.{k}": v for k, v in cmd.items()}, **{"fish3.f": 2.0, "fish3.P3": 40.0})
    a = Simulator(alone, batch=1, backend=backend)
    apply_pose(a, {"Y": -0.15})             # fish2's place in the school (its init: in school.yaml)
    a.set_inputs(**cmd)
    rs, ra = s.simulate(duration, record_dt=0.02), a.simulate(duration, record_dt=0.02)
    return ({n[len("fish2."):]: rs.data[:, 0, j] for j, n in enumerate(rs.names) if n.startswith("fish2.")},
            {n: ra.data[:, 0, j] for j, n in enumerate(ra.names)})


@pytest.mark.parametrize("backend", ["numpy", "c", "simd"])  # numba: test_backends runs a composed pair on it
def test_a_fish_used_as_a_component_gives_the_trajectory_of_the_fish_alone(backend):
    if backend in ("c", "simd") and shutil.which("gcc") is None:
        pytest.skip("needs gcc")
    inner, alone = _alone_and_in_school(backend)
    assert set(inner) == set(alone) and np.abs(alone["yaw"]).max() > 0.1
    _same(inner, alone, rel=0.0 if backend == "numpy" else 1e-12)


def test_the_school_is_four_fish_with_dotted_names_and_their_own_poses():
    L = load_layout("school")
    assert [n for n in L.diagram.inputs if n.startswith("fish2.")] == [f"fish2.{k}" for k in
                                                                        ("f", "P1", "P2", "P3", "O1", "O2", "O3")]
    assert "fish4.X" in L.channels and "fish2.hydro3" in L.blocks and "fish2.body_F_sum" in L.blocks
    ys = [L.initial_state()[L.state_offset[(f"fish{i}.body", "position")] + 1] for i in range(1, 5)]
    assert ys == pytest.approx([-0.45, -0.15, 0.15, 0.45])
    sim = Simulator(L, backend="numpy")      # no coupling: a fish left alone stays where it is
    sim.set_inputs(**{"fish1.f": 1.5, "fish1.P3": 30.0})
    sim.advance_to(0.5)
    assert abs(sim.channel("fish1.X")[0]) > 1e-4 and sim.channel("fish2.X")[0] == 0.0


def test_modifiers_reach_inner_parameters_and_elements(tmp_path):
    from robofish.assembly import apply_overrides, load_assembly
    p = _write(tmp_path, "two.yaml", "blocks:\n  fish1: {type: robofish}\n"
               "  fish2: {type: robofish, params: {hydro3.S: 60 cm^2, \"body.mass[0]\": 3 kg, cpg.kappa: [2 1/s, 2 1/s, 2 1/s]}}\n")
    d = load_assembly(p)
    assert d.param_values[("fish2.hydro3", "S")] == pytest.approx(0.006)
    assert d.param_values[("fish2.body", "mass")] == pytest.approx([3.0, 6.257, 6.257])
    assert d.param_values[("fish1.hydro3", "S")] == pytest.approx(0.00875)
    assert d.where["fish2.hydro3.S"].startswith(f"{p}:3")
    ref = load_assembly("robofish")
    apply_overrides(ref, ["hydro3.S=60 cm^2", "body.mass[0]=3 kg", "cpg.kappa=[2, 2, 2]"])
    L = Layout(d)
    for (b, n), v in ref.param_values.items():
        assert np.array_equal(L.diagram.param_values[(f"fish2.{b}", n)], v), (b, n)


WET = """\
# a fish whose water is one parameter
extends: robofish
parameters:
  rho: {value: 1000 kg/m^3, min: 900, max: 1100, description: water density}
blocks:
  hydro1: {params: {rho: = rho}}
  hydro2: {params: {rho: = rho}}
  hydro3: {params: {rho: = rho}}
  hull: {params: {rho: = rho}}
"""


def test_component_parameters_are_set_once_and_drive_their_bindings(tmp_path, capsys):
    from robofish.cli import main
    _write(tmp_path, "wet.yaml", WET)
    p = _write(tmp_path, "sea.yaml", "blocks:\n  fish1: {type: wet.yaml, params: {rho: 1025 kg/m^3}}\n"
               "  fish2: {type: wet.yaml}\n")
    L = load_layout(p)
    for b in ("hydro1", "hydro2", "hydro3", "hull"):
        assert L.diagram.param_values[(f"fish1.{b}", "rho")] == pytest.approx(1025.0)
        assert L.diagram.param_values[(f"fish2.{b}", "rho")] == pytest.approx(1000.0)
    L = load_layout(p, ["fish2.rho=1010"])
    assert L.diagram.param_values[("fish2.hull", "rho")] == pytest.approx(1010.0)
    sim = Simulator(L, backend="numpy")     # at run time too, as every binding
    sim.set_param("fish1.rho", 990.0)
    assert sim.get_param("fish1.hydro2.rho")[0, 0] == 990.0
    rc = main(["params", str(p), "--json"])
    rows = {r["name"]: r for r in __import__("json").loads(capsys.readouterr().out)}
    assert rc == 0 and rows["fish1.rho"]["unit"] == "kg/m^3" and rows["fish1.rho"]["max"] == 1100
    assert set(rows["fish1.rho"]["drives"]) == {"fish1.hydro1.rho", "fish1.hydro2.rho", "fish1.hydro3.rho", "fish1.hull.rho"}


# ---------------------------------------------------------------------------------- errors
def _error(capsys, path, *more):
    from robofish.cli import main
    rc = main(["params", str(path), *map(str, more)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("robofish: error: ") and "\n" not in err and "Traceback" not in err, err
    return err


def test_a_component_cycle_names_the_chain_with_file_and_line(tmp_path, capsys):
    _write(tmp_path, "a.yaml", "blocks:\n  inner: {type: b}\n")
    _write(tmp_path, "b.yaml", "description: uses a\nblocks:\n  back: {type: a.yaml}\n")
    err = _error(capsys, tmp_path / "a.yaml")
    assert f"{tmp_path / 'b.yaml'}:3: component cycle" in err
    assert f"{tmp_path / 'a.yaml'} -> {tmp_path / 'b.yaml'} -> {tmp_path / 'a.yaml'}" in err
    _write(tmp_path, "self.yaml", "blocks:\n  me: {type: self}\n")
    assert f"{tmp_path / 'self.yaml'}:2: component cycle" in _error(capsys, tmp_path / "self.yaml")


BAD_FIN = '''\
from robofish import Block, Port, register


@register
class CentimetreFin(Block):
    """Fin geometry in the wrong unit: a connector mismatch."""
    outputs = (Port("r", 3, "cm"), Port("v", 3, "m/s"), Port("n", 3, "1"))
    connectors = {"fin": ("r", "v", "n")}


@register
class TwoFin(Block):
    outputs = (Port("r", 3, "m"), Port("v", 3, "m/s"))
    connectors = {"fin": ("r", "v")}


@register
class WideHydro(Block):
    """A fin model with one input too many for the replaceable FinHydrodynamics."""
    inputs = (Port("r", 3, "m"), Port("v", 3, "m/s"), Port("n", 3, "1"), Port("w", 1, "1"))
    outputs = (Port("F", 3, "N"), Port("M", 3, "N*m"), Port("alpha", 1, "rad"))
    connectors = {"wrench": ("F", "M")}
'''


@pytest.mark.parametrize("case, text, expected", [
    ("missing", "connections:\n  hydro1.fin: two.fin\n",
     ["v.yaml:5: connector mismatch: hydro1.fin (r, v, n) <- two.fin (r, v): two.fin has no port 'n'"]),
    ("kind", "connections:\n  hydro1.fin: body.motion\n", ["v.yaml:5: connector mismatch", "body.motion has no port 'r'"]),
    ("unit", "connections:\n  hydro1.fin: cm.fin\n", ["v.yaml:5: unit mismatch", "cm.r is [cm]", "hydro1.r is [m]"]),
    ("size", "connections:\n  fin1.drive: cpg.drive\n", ["v.yaml:5: size mismatch", "cpg.zeta has 3", "fin1.zeta needs 1"]),
    ("port_to_connector", "connections:\n  hydro1.fin: fin1.r\n", ["v.yaml:5", "fin1.r is a port", "hydro1.fin is a connector"]),
])
def test_connector_mismatches_are_one_line_errors_naming_both_sides(tmp_path, capsys, case, text, expected):
    _write(tmp_path, "lab_fins.py", BAD_FIN)
    p = _write(tmp_path, "v.yaml", "extends: robofish\nimports: [lab_fins]\nblocks: {cm: {type: CentimetreFin}, two: {type: TwoFin}}\n"
               + text)
    err = _error(capsys, p)
    for e in expected:
        assert e in err, (e, err)


def test_bound_unknown_and_replacement_errors(tmp_path, capsys):
    _write(tmp_path, "wet.yaml", WET)
    _write(tmp_path, "lab_fins.py", BAD_FIN)
    cases = {
        "blocks:\n  fish1: {type: wet, params: {hydro2.rho: 1025}}\n":
            ["v.yaml:3: fish1: hydro2.rho is bound (hydro2.rho: = rho, ", "wet.yaml:7", "set what it follows instead"],
        "blocks:\n  fish1: {type: robofish, params: {hydro9.S: 1}}\n":
            ["v.yaml:3: fish1: unknown parameter 'hydro9.S': robofish has no block 'hydro9'"],
        "blocks:\n  fish1: {type: robofish, params: {hydro3.SS: 1}}\n":
            ["v.yaml:3: fish1.hydro3: unknown parameter 'SS'"],
        "blocks:\n  fish1: {type: robofish, params: {density: 1}}\n":
            ["v.yaml:3: fish1: unknown parameter 'density'"],
        "blocks:\n  fish1: {type: robofish, replace: {hydro3: {type: CaudalFin}}}\n":
            ["v.yaml:3: replace fish1.hydro3: CaudalFin has no input port 'r'"],
        "blocks:\n  fish1: {type: robofish, replace: {hydro3: {type: WideHydro}}}\n":
            ["v.yaml:3: replace fish1.hydro3: WideHydro has an extra input port 'w'"],
        "blocks:\n  fish1: {type: robofish, replace: {body: {type: RigidBody}}}\n":
            ["v.yaml:3: fish1: replace 'body': block body of robofish is not 'replaceable: true'"],
    }
    for text, expected in cases.items():
        p = _write(tmp_path, "v.yaml", "imports: [lab_fins]\n" + text)
        err = _error(capsys, p)
        for e in expected:
            assert e in err, (e, err)
    p = _write(tmp_path, "v.yaml", "blocks:\n  fish1: {type: wet}\n")
    err = _error(capsys, p, "--set", "fish1.hull.rho=1020")
    assert "--set fish1.hull.rho=1020: fish1.hull.rho follows the component parameter fish1.rho" in err


# ---------------------------------------------------------------------------- several fish
def test_a_school_runs_from_the_cli_with_prefixed_commands_poses_and_columns(tmp_path, capsys):
    from robofish.cli import main
    from robofish.io import read_csv
    out = tmp_path / "school.csv"
    rc = main(["simulate", "school", "--cmd", "fish1.f=1.5", "fish1.P3=30", "fish2.P3=20", "--init", "fish2.Y=0.3",
               "fish2.yaw=10", "--duration", "0.2", "--backend", "numpy", "--out", str(out), "--quiet",
               "--plot", str(tmp_path / "school.png")])
    assert rc == 0, capsys.readouterr().err
    assert (tmp_path / "school.png").stat().st_size > 10_000     # the fish overlaid in one figure
    cols = read_csv(out)
    assert {"fish1.X", "fish2.yaw", "fish4.zeta3"} <= set(cols) and "X" not in cols
    assert cols["fish2.Y"][0] == pytest.approx(0.3) and cols["fish2.yaw"][0] == pytest.approx(10.0)
    assert cols["fish3.Y"][0] == pytest.approx(0.15)          # the others keep school.yaml's init:
    assert abs(cols["fish1.X"][-1]) > 1e-5 and cols["fish4.X"][-1] == 0.0   # only fish1 beats its tail
    rc = main(["simulate", "school", "--init", "Y=1", "--duration", "0.1", "--out", str(out), "--backend", "numpy"])
    err = capsys.readouterr().err
    assert rc == 2 and "found 4 (fish1.body, fish2.body, fish3.body, fish4.body)" in err and "fish2.Y" in err


def test_a_school_runs_from_the_api():
    import robofish
    run = robofish.load("school").simulate(0.1, cmd={"fish3.f": 2.0, "fish3.P3": 30.0}, init={"fish4.X": 0.5},
                                           backend="numpy")
    assert run["fish4.X"][0] == pytest.approx(0.5) and abs(run["fish3.zeta3"]).max() > 0.5
    assert np.all(run["fish1.zeta3"] == 0.0)


@pytest.mark.slow
def test_the_follower_turns_after_the_leader():
    L = load_layout("leader-follower")
    assert "fish2.yaw_ref" not in L.diagram.inputs and "fish2.f" in L.diagram.inputs  # the set-point is wired
    sim = Simulator(L)  # the default backend (C): 6 s of two fish on numpy cost a minute of CPU
    sim.set_inputs(**{"fish1.f": 1.0, "fish1.P3": 20.0, "fish1.O3": 10.0})
    res = sim.simulate(6.0, record_dt=0.5)
    r = {n: res.data[:, 0, j] for j, n in enumerate(res.names)}
    bearing = np.degrees(np.arctan2(r["fish1.Y"] - r["fish2.Y"], r["fish1.X"] - r["fish2.X"]))
    assert bearing[0] == pytest.approx(26.57, abs=0.01)       # fish1 at (0, 0.5), fish2 at (-1, 0)
    assert r["fish2.yaw"][-1] > 15 and abs(r["fish2.yaw"][-1] - bearing[-1]) < 8


# ------------------------------------------------------------- the worked example of docs/blocks.md
def _doc_components(dest: Path) -> list[str]:
    """Write every fenced block of docs/blocks.md that starts with '# component file: NAME'."""
    import re
    names = []
    doc = Path(__file__).resolve().parent.parent / "docs" / "blocks.md"
    for block in re.findall(r"```\w+\n(.*?)```", doc.read_text(encoding="utf-8"), re.S):
        m = re.match(r"# component file: (\S+)\n", block)
        if m:
            (dest / m[1]).write_text(block, encoding="utf-8")
            names.append(m[1])
    return names


def test_the_users_two_fin_component_and_replacement_work_outside_the_clone(tmp_path):
    import os
    assert _doc_components(tmp_path) == ["my_fins.py", "twofin.yaml", "pair.yaml"]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    cmd = [sys.executable, "-m", "robofish.cli", "simulate", "pair.yaml", "--cmd", "a.f=1", "a.P1=30", "a.P2=30",
           "b.f=1", "b.P1=30", "b.P2=30", "--duration", "1.5", "--out", "pair.csv", "--quiet"]
    r = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    code = ("import json, robofish; m = robofish.load('pair.yaml'); "
            "run = m.simulate(1.5, cmd={'a.f': 1, 'a.P1': 30, 'a.P2': 30, 'b.f': 1, 'b.P1': 30, 'b.P2': 30}); "
            "rows = {p['name']: p for p in m.params()}; "
            "print(json.dumps([float(run['a.yaw'][-1]), float(run['b.yaw'][-1]), float(run['a.X'][-1]), "
            "float(run['b.Y'][0]), rows['b.rho']['value'], sorted(rows['b.rho']['drives']), "
            "rows['b.hright.S']['value'], rows['a.hright.rho']['value']]))")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    import json
    a_yaw, b_yaw, a_x, b_y0, b_rho, drives, b_S, a_rho = json.loads(r.stdout.strip().splitlines()[-1])
    from robofish.io import read_csv
    cols = read_csv(tmp_path / "pair.csv")
    assert cols["b.yaw"][-1] == pytest.approx(b_yaw, rel=1e-9)        # the CLI and the API agree
    assert abs(a_yaw) < 1e-9 and abs(a_x) > 1e-4, (a_yaw, a_x)         # symmetric: straight ahead
    assert abs(b_yaw) > 1e-2 and b_y0 == pytest.approx(0.5), b_yaw     # the drag-only right fin turns b
    assert b_rho == 1025 and drives == ["b.hleft.rho", "b.hull.rho"] and b_S == pytest.approx(0.006) and a_rho == 1000


# ------------------------------------------------------------------------------- downstream
@pytest.mark.fmu
@pytest.mark.slow
def test_native_fmu_of_a_school_uses_structured_names_validates_and_matches_the_fish_alone(builds):
    if shutil.which("gcc") is None:
        pytest.skip("needs gcc")
    import xml.etree.ElementTree as ET
    import zipfile
    import fmpy
    from fmpy.validation import validate_fmu

    school = builds.native_fmu("school", fmi=2)
    alone = builds.native_fmu("robofish", fmi=2)
    assert validate_fmu(str(school)) == []
    root = ET.fromstring(zipfile.ZipFile(school).read("modelDescription.xml"))
    names = {v.get("name") for v in root.iter("ScalarVariable")}
    assert root.get("variableNamingConvention") == "structured"
    assert {"fish2.X", "fish2.f", "fish2.hydro3.S", "fish4.body.mass[0]"} <= names
    cmd = {"f": 1.2, "P1": 20.0, "P3": 30.0}
    kw = dict(stop_time=0.3, output_interval=0.01)
    a = fmpy.simulate_fmu(str(school), start_values={**{f"fish2.{k}": v for k, v in cmd.items()},
                                                     "fish2.hydro3.S": 0.006, "fish3.f": 2.0}, **kw,
                          output=["fish2.X", "fish2.Y", "fish2.yaw", "fish2.Vx", "fish3.X"])
    b = fmpy.simulate_fmu(str(alone), start_values={**cmd, "hydro3.S": 0.006, "initial.Y": -0.15}, **kw,
                          output=["X", "Y", "yaw", "Vx"])
    for n in ("X", "Y", "yaw", "Vx"):
        assert np.abs(a[f"fish2.{n}"] - b[n]).max() <= 1e-12 * max(np.abs(b[n]).max(), 1e-300), n
    assert np.abs(b["yaw"]).max() > 0.1


def test_graph_draws_a_school_clustered_by_component(tmp_path):
    from robofish.cli_graph import component_clusters, draw
    L = load_layout("school")
    clusters = component_clusters(L, list(L.blocks) + [f"[{n}]" for n in L.diagram.inputs])
    assert sorted(clusters) == ["fish1", "fish2", "fish3", "fish4"]
    assert "fish2.body_F_sum" in clusters["fish2"] and "[fish2.P3]" in clusters["fish2"]
    draw(L, tmp_path / "school.png")
    assert (tmp_path / "school.png").stat().st_size > 10_000


def test_a_sweep_over_an_inner_parameter_of_one_fish(tmp_path, capsys):
    from robofish.cli import main
    out = tmp_path / "sweep"
    rc = main(["sweep", "school", "fish2.hydro3.S=0.004,0.012", "fish2.f=1.5", "fish2.P3=30", "--duration", "0.4",
               "--metric", "fish2.Vx", "fish1.Vx", "--out", str(out)])
    io = capsys.readouterr()
    assert rc == 0, io.err
    import csv
    rows = list(csv.DictReader(open(next(out.glob("*.csv")), encoding="utf-8")))
    assert {r.get("fish2.hydro3.S") for r in rows} >= {"0.004", "0.012"}, rows[0]


@pytest.mark.fmu
@pytest.mark.slow
def test_python_fmu_of_a_school_carries_its_components_and_validates(tmp_path):
    import xml.etree.ElementTree as ET
    import zipfile
    import fmpy
    from fmpy.validation import validate_fmu
    from robofish.cli import main

    fmu = tmp_path / "School.fmu"
    assert main(["export-fmu", "school", "-o", str(fmu), "--backend", "numpy"]) == 0
    assert validate_fmu(str(fmu)) == []
    root = ET.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    assert root.get("variableNamingConvention") == "structured"
    r = fmpy.simulate_fmu(str(fmu), stop_time=0.05, output_interval=0.01,
                          start_values={"fish2.f": 1.0, "fish2.P3": 20.0}, output=["fish2.zeta3", "fish1.zeta3"])
    assert abs(r["fish2.zeta3"][-1]) > 0.1 and np.all(r["fish1.zeta3"] == 0.0)
