"""Issue 11 items 2-3: extends resolution, null removal, `robofish params`, bindings, --set syntax."""
import json
import textwrap

import numpy as np
import pytest

from robofish.assembly import list_assemblies, load_assembly, load_layout
from robofish.cli import main
from robofish.errors import AssemblyError
from robofish.simulator import Simulator


def cli(capsys, *args):
    rc = main([str(a) for a in args])
    return rc, capsys.readouterr()


def write(path, text):
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


# ------------------------------------------------------------------------------------ extends
def test_extends_a_shipped_name_a_relative_path_and_robofish_path(tmp_path, monkeypatch):
    lib = tmp_path / "lib"
    lib.mkdir()
    write(lib / "slow.yaml", "extends: robofish\nblocks:\n  hull: {params: {C_D: 1.2}}\n")
    work = tmp_path / "work"
    work.mkdir()
    write(work / "rel.yaml", "extends: ../lib/slow.yaml\nblocks:\n  hull: {params: {eps: 0.02 m/s}}\n")
    write(work / "named.yaml", "extends: slow\n")
    d = load_assembly(work / "rel.yaml")
    assert d.param_values[("hull", "C_D")] == pytest.approx(1.2) and d.param_values[("hull", "eps")] == pytest.approx(0.02)
    with pytest.raises(AssemblyError) as e:
        load_assembly(work / "named.yaml")
    msg = str(e.value)  # the not-found message lists every folder it searched
    assert "named.yaml:1: extends: no such assembly 'slow'" in msg and str(work) in msg and "assemblies" in msg
    monkeypatch.setenv("ROBOFISH_PATH", str(lib))
    assert load_assembly(work / "named.yaml").param_values[("hull", "C_D")] == pytest.approx(1.2)
    monkeypatch.chdir(tmp_path)
    assert load_assembly("slow").name == "slow"  # the CLI's names: ROBOFISH_PATH too


def test_a_removed_block_takes_its_sum_terms_with_it(tmp_path):
    v = write(tmp_path / "v.yaml", """\
        extends: robofish
        blocks:
          fin1: null
          hydro1: null
        """)
    L = load_layout(v)
    assert L.blocks["sum"].structure["terms"] == ["fin2", "fin3", "hull", "weight"]
    assert "zeta1" in L.channels and "P1" in L.diagram.inputs  # the CPG keeps three oscillators; the fin is gone
    sim = Simulator(L, backend="numpy")
    sim.set_inputs(f=1.0, P2=30.0)
    sim.advance_to(0.5)  # the right pectoral alone pushes with a moment, nothing is left unconnected
    assert abs(sim.output("sum.M")[0]).max() > 0


def test_a_removal_that_leaves_an_input_open_points_at_the_null_line(tmp_path, capsys):
    v = write(tmp_path / "v.yaml", "extends: robofish\nblocks:\n\n  fin1: null\n")
    rc, io = cli(capsys, "graph", v)
    assert rc == 2
    assert io.err.strip() == (f"robofish: error: {v}:4: removing block 'fin1' leaves input hydro1.r "
                              "(FinHydrodynamics) unconnected: connect hydro1.r to another source in this "
                              "file, or remove or restructure 'hydro1' too")


# ------------------------------------------------------------------------------------- params
@pytest.mark.parametrize("name", list_assemblies())
def test_params_lists_every_parameter_of_every_shipped_assembly(capsys, name):
    rc, io = cli(capsys, "params", name, "--json")
    assert rc == 0, io.err
    rows = json.loads(io.out)
    L = load_layout(name)
    assert [r["name"] for r in rows] == [f"{b}.{p}" for (b, p) in L.par_offset]
    assert sum(np.size(r["value"]) for r in rows) == L.par_size
    for r in rows:
        assert r["unit"] and r["description"], r
        assert r["source"] == "default" or ".yaml:" in r["source"], r
    rc, io = cli(capsys, "params", name)
    assert rc == 0 and io.out.count("\n") == len(rows) + 2  # title, header, one line each


def test_params_sources_values_and_the_graph_table(capsys):
    rc, io = cli(capsys, "params", "robofish", "--json", "--set", "hydro3.S=60 cm^2")
    rows = {r["name"]: r for r in json.loads(io.out)}
    assert rows["hydro3.S"]["value"] == pytest.approx(0.006) and rows["hydro3.S"]["source"] == "--set hydro3.S=60 cm^2"
    shipped = load_layout("robofish").diagram.source
    line = open(shipped, encoding="utf-8").read().splitlines().index("      C_D: 0.672") + 1
    assert rows["hull.C_D"]["source"] == f"{shipped}:{line}" and rows["hull.C_D"]["min"] == 0
    assert rows["hydro3.delta"]["source"] == "default" and rows["hydro3.delta"]["value"] == pytest.approx(1e-3)
    rc, io = cli(capsys, "graph", "robofish")
    assert rc == 0 and "parameters:" in io.out and "body.mass" in io.out and "kg*m^2" in io.out


# ----------------------------------------------------------------------------------- bindings
def test_imu_mass_follows_the_body_everywhere():
    L = load_layout("robofish-sensors")
    d = L.diagram
    assert d.param_values[("imu", "mass")] == pytest.approx([2.517, 6.257, 6.257])
    assert d.where["imu.mass"].endswith("robofish-sensors.yaml:18 (= body.mass)")
    d2 = load_layout("robofish-sensors", ["body.mass=[3 kg, 6 kg, 6 kg]"]).diagram
    assert d2.param_values[("imu", "mass")] == pytest.approx([3, 6, 6])  # --set moves both
    sim = Simulator(L, batch=2, backend="numpy")
    sim.set_param("body.mass", [[2, 3, 4], [5, 6, 7]])  # per member, as batches and the FMU set it
    assert sim.get_param("imu.mass") == pytest.approx(np.array([[2, 3, 4], [5, 6, 7]]))
    d3 = load_layout("robofish-sensors", ["imu.mass=[1, 1, 1]", "body.mass[0]=2"]).diagram
    assert d3.param_values[("imu", "mass")] == pytest.approx([1, 1, 1])  # setting it replaces the binding


def test_binding_elements_chains_and_errors(tmp_path):
    v = write(tmp_path / "v.yaml", """\
        extends: robofish
        blocks:
          weight: {params: {m: "= body.mass[1]"}}   # quoted: [ ] inside { } is YAML flow syntax
          hull:   {params: {rho: = hydro3.rho}}
          hydro3: {params: {rho: = hydro2.rho}}
        """)
    d = load_layout(v, ["hydro2.rho=998"]).diagram
    assert d.param_values[("weight", "m")] == pytest.approx(6.257)
    assert d.param_values[("hull", "rho")] == pytest.approx(998) == d.param_values[("hydro3", "rho")]
    write(v, "extends: robofish\nblocks:\n  hull: {params: {rho: = hydro3.rho}}\n  hydro3: {params: {rho: = hull.rho}}\n")
    with pytest.raises(AssemblyError, match=r"v\.yaml:\d: parameter bindings form a cycle"):
        load_assembly(v)
    write(v, "extends: robofish\nblocks:\n  hull: {params: {rho: = hydro3.rhoo}}\n")
    with pytest.raises(AssemblyError, match=r"v\.yaml:3: binding = hydro3\.rhoo: hydro3 has no parameter 'rhoo'"):
        load_assembly(v)
    write(v, "extends: robofish\nblocks:\n  hull: {params: {rho: = body.mass}}\n")
    with pytest.raises(AssemblyError, match=r"v\.yaml:3: hull\.rho: expected 1 value\(s\), got 3"):
        load_assembly(v)


# ----------------------------------------------------------------------------------- --set
def test_set_takes_yaml_values_units_and_element_names():
    d = load_layout("robofish", ["body.mass=[3 kg, 6 kg, 6 kg]", "hydro3.S=60 cm^2", "body.inertia[2]=0.2",
                                 "fin3.r_c=14 cm", "hull.C_w=[15 g*m^2/s, 0.01, 0.02]"]).diagram
    assert d.param_values[("body", "mass")] == pytest.approx([3, 6, 6])
    assert d.param_values[("hydro3", "S")] == pytest.approx(0.006)
    assert d.param_values[("body", "inertia")] == pytest.approx([0.021, 0.102, 0.2])
    assert d.param_values[("fin3", "r_c")] == pytest.approx(0.14)
    assert d.param_values[("hull", "C_w")] == pytest.approx([0.015, 0.01, 0.02])


@pytest.mark.parametrize("item, expected", [
    ("body.mass[3]=1", "--set body.mass[3]=1: body.mass[3]: body.mass has 3 element(s) (body.mass[0]..[2])"),
    ("hydro3.S=60 cm", "--set hydro3.S=60 cm: hydro3.S: unit 'cm' does not match the declared unit 'm^2'"),
    ("hydro3.S=", "--set hydro3.S=: no value after '='"),
    ("hydro3.Q=1", "--set hydro3.Q=1: hydro3 has no parameter 'Q' (has rho, S, c_L1, c_L2, c_D0, c_D1, c_D2, delta, v_min)"),
    ("mass=1", "--set mass=1: expected block.param=VALUE or block.param[i]=VALUE"),
    ("hull.C_D=-1", "--set hull.C_D=-1: hull.C_D = -1 is below its lower bound 0"),
])
def test_bad_set_is_one_line_naming_the_option(tmp_path, capsys, item, expected):
    rc, io = cli(capsys, "simulate", "robofish", "--set", item, "--out", tmp_path / "o.csv")
    assert rc == 2 and io.err.strip() == f"robofish: error: {expected}"
    assert not (tmp_path / "o.csv").exists()


def test_repeated_cmd_and_set_options_add_up():
    import argparse

    from robofish.cli import SUBCOMMANDS, build_parser

    seen = 0
    for command in SUBCOMMANDS:
        sub = build_parser([command])._subparsers._group_actions[0].choices[command]
        for action in sub._actions:
            if {"--cmd", "--set", "--init"} & set(action.option_strings):
                assert isinstance(action, argparse._ExtendAction), (command, action.option_strings)
                seen += 1
    assert seen >= 9
    argv = ["simulate", "robofish", "--cmd", "f=1", "--cmd", "P3=15", "--set", "a.b=1", "c.d=2", "--set", "e.f=3",
            "--init", "Z=1", "--init", "roll=5", "--out", "x"]
    args = build_parser(argv).parse_args(argv)
    assert args.cmd == ["f=1", "P3=15"] and args.init == ["Z=1", "roll=5"] and args.set == ["a.b=1", "c.d=2", "e.f=3"]


def test_unit_conversions_pint_and_the_angle_guard():
    from robofish.units import scale

    assert scale("cm^2", "m^2") == pytest.approx(1e-4) and scale("kPa", "Pa") == pytest.approx(1e3)
    assert scale("deg", "rad") == pytest.approx(np.pi / 180) and scale("N*m*s", "kg*m^2/s") == pytest.approx(1)
    # pint calls angles dimensionless: Hz -> rad/s would lose 2π, 1 -> deg would invent an angle
    assert scale("Hz", "rad/s") is None and scale("1", "deg") is None and scale("m", "m^2") is None
