"""Issue 19: a component's connectors (``fish1.motion``), declared from its inner ports, and the
shipped fin component used three times.  The same rules as a block's connectors: joined by port
name, a list of sources sums, a mismatch is a one-line error naming both sides."""
from pathlib import Path

import numpy as np
import pytest

from robofish.assembly import load_assembly, load_layout
from robofish.layout import Layout
from robofish.simulator import Simulator

FIN = ("{type: PectoralFin, params: {side: 1, a: 0.06 m, b: 0.05 m, c: 0.0 m, r_x: 0.03 m, r_y: 0.05 m, "
       "z_sign: -1}}")


def _write(folder: Path, name: str, text: str) -> Path:
    p = folder / name
    p.write_text(text, encoding="utf-8")
    return p


def _wiring(d, block):
    return {c.dest.port: str(c.source) for c in d.connections if c.dest.block == block}


def _error(capsys, path):
    from robofish.cli import main
    rc = main(["params", str(path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("robofish: error: ") and "\n" not in err and "Traceback" not in err, err
    return err


# ------------------------------------------------------------------- re-exported or listed ports
@pytest.mark.parametrize("declared", ["body.motion", "[body.V, body.omega]"])
def test_a_component_connector_connects_its_inner_ports_by_name(tmp_path, declared):
    _write(tmp_path, "fishc.yaml", f"extends: robofish\nconnectors:\n  mv: {declared}\n")
    p = _write(tmp_path, "two.yaml", f"blocks:\n  fish1: {{type: fishc}}\n  probe: {FIN}\n"
               "connections:\n  probe.motion: fish1.mv\n  probe.drive: fish1.cpg.drive[1]\n")
    d = load_assembly(p)
    assert _wiring(d, "probe") == {"V": "fish1.body.V", "omega": "fish1.body.omega",
                                   "zeta": "fish1.cpg.zeta[1]", "zeta_dot": "fish1.cpg.zeta_dot[1]"}
    # the probe is fish1's right fin seen from outside: the same kinematics on the same signals
    L = Layout(d)
    sim = Simulator(L, batch=1, backend="numpy")
    sim.set_inputs(**{"fish1.f": 1.5, "fish1.P2": 30.0, "fish1.P3": 20.0})
    sim.advance_to(0.4)
    for port in ("r", "v", "n"):
        inner, outer = sim.output(f"fish1.fin2.{port}"), sim.output(f"probe.{port}")
        assert np.abs(inner).max() > 1e-3 and np.array_equal(inner, outer), port


def test_the_shipped_fish_declares_motion_and_pose():
    from robofish import compose
    from robofish.assembly import find_assembly
    groups = compose.flatten(find_assembly("school"))["connectors"]
    assert groups["fish3.motion"][0] == ["fish3.body.motion"]
    assert groups["fish3.pose"][0] == ["fish3.body.position", "fish3.body.q"]


def test_a_nested_component_connector_stands_for_the_inner_one(tmp_path):
    _write(tmp_path, "pod.yaml", "blocks:\n  fish: {type: robofish}\nconnectors:\n  motion: fish.motion\n")
    p = _write(tmp_path, "top.yaml", f"blocks:\n  pod1: {{type: pod}}\n  probe: {FIN}\n"
               "connections:\n  probe.motion: pod1.motion\n  probe.drive: pod1.fish.cpg.drive[0]\n")
    assert _wiring(load_assembly(p), "probe")["omega"] == "pod1.fish.body.omega"


# --------------------------------------------------------------------------- the flow rule
BARE = """\
# a rigid body alone: what drives it comes from outside
blocks:
  body: {type: RigidBody, params: {mass: [2.517 kg, 6.257 kg, 6.257 kg], inertia: [0.021 kg*m^2, 0.102 kg*m^2, 0.102 kg*m^2]}}
connectors:
  wrench: body.wrench
  motion: [body.V, body.omega]
outputs:
  X Y Z: {from: body.position, unit: m}
  Vx: {from: "body.V[0]", unit: m/s}
"""
FORCES = """\
  hull: {type: BodyHydrodynamics, params: {rho: 1000 kg/m^3, C_D: 0.672, A: [0.03 m^2, 0.05 m^2, 0.05 m^2], C_w: [0.015 N*m*s, 0.01 N*m*s, 0.02 N*m*s], C_v: [0.025 m, 0.05 m, 0.05 m]}}
  weight: {type: GravityBuoyancy, params: {m: 3.093 kg, g: 9.8 m/s^2, r_b: [0 m, 0 m, -0.005 m], buoyancy: 0.9}}
"""


def test_a_list_of_sources_on_a_component_input_connector_sums_them(tmp_path):
    _write(tmp_path, "bare.yaml", BARE)
    p = _write(tmp_path, "sink.yaml", "blocks:\n  hulk: {type: bare}\n" + FORCES +
               "connections:\n  hull.motion: hulk.motion\n  weight.q: hulk.body.q\n"
               "  hulk.wrench: [hull.wrench, weight.wrench]\n"
               "initial:\n  hulk.body.V: [0.2 m/s, 0 m/s, 0 m/s]\n")
    flat = _write(tmp_path, "flat.yaml", "blocks:\n" + BARE.split("blocks:\n")[1].split("connectors:")[0] + FORCES +
                  "connections:\n  hull.motion: body.motion\n  weight.q: body.q\n"
                  "  body.wrench: [hull.wrench, weight.wrench]\n"
                  "initial:\n  body.V: [0.2 m/s, 0 m/s, 0 m/s]\n" + "outputs:" + BARE.split("outputs:")[1])
    L, F = load_layout(p), load_layout(flat)
    assert "hulk.body_F_sum" in L.blocks and "hulk.body_M_sum" in L.blocks
    a, b = (Simulator(x, batch=1, backend="numpy").simulate(0.5, record_dt=0.05) for x in (L, F))
    col = lambda r, n: r.data[:, 0, r.names.index(n)]  # noqa: E731
    assert col(b, "Z")[-1] > 1e-3 and col(b, "Vx")[-1] < 0.2   # it sinks (buoyancy 0.9) and the hull drags
    for n in ("X", "Y", "Z", "Vx"):
        assert np.array_equal(col(a, f"hulk.{n}"), col(b, n)), n


# ------------------------------------------------------------------------------- the errors
LAB = '''\
from robofish import Block, Port, register


@register
class SlowProbe(Block):
    """Takes the body's motion in cm/s: a unit mismatch."""
    inputs = (Port("V", 3, "cm/s"), Port("omega", 3, "rad/s"))
    connectors = {"motion": ("V", "omega")}


@register
class FlatProbe(Block):
    """Takes a planar motion: a size mismatch."""
    inputs = (Port("V", 2, "m/s"), Port("omega", 3, "rad/s"))
    connectors = {"motion": ("V", "omega")}
'''


@pytest.mark.parametrize("case, text, expected", [
    ("missing", "  probe: " + FIN + "\nconnections:\n  probe.motion: fish1.pose\n",
     ["top.yaml:6: connector mismatch: probe.motion (V, omega) <- fish1.pose (position, q): "
      "fish1.pose has no port 'V'"]),
    ("extra", "  hydro: {type: FinHydrodynamics}\nconnections:\n  hydro.fin: fish1.fin\n",
     ["top.yaml:6: connector mismatch: hydro.fin (r, v, n) <- fish1.fin (r, v, n, alpha)", "hydro.fin has no port 'alpha'"]),
    ("unit", "  probe: {type: SlowProbe}\nconnections:\n  probe.motion: fish1.motion\n",
     ["top.yaml:6: unit mismatch", "fish1.body.V", "probe.V is [cm/s]"]),
    ("size", "  probe: {type: FlatProbe}\nconnections:\n  probe.motion: fish1.motion\n",
     ["top.yaml:6: size mismatch", "fish1.body.V has 3", "probe.V needs 2"]),
    ("direction", "  probe: " + FIN + "\nconnections:\n  fish1.motion: probe.motion\n",
     ["top.yaml:6: fish1.motion is a connector of outputs (fish1.body.motion, ", "robofish.yaml:",
      "connect it as a source"]),
    ("port_to_connector", "  probe: " + FIN + "\nconnections:\n  probe.V: fish1.motion\n",
     ["top.yaml:6: fish1.motion is a connector, probe.V is a port"]),
])
def test_component_connector_mismatches_are_one_line_errors_naming_both_sides(tmp_path, capsys, case, text, expected):
    _write(tmp_path, "lab_probes.py", LAB)
    _write(tmp_path, "fishc.yaml", "extends: robofish\nconnectors:\n  fin: [fin1.fin, hydro1.alpha]\n")
    p = _write(tmp_path, "top.yaml", "imports: [lab_probes]\nblocks:\n  fish1: {type: fishc}\n" + text)
    err = _error(capsys, p)
    for e in expected:
        assert e in err, (e, err)


@pytest.mark.parametrize("declared, expected", [
    ("  mv: [body.V, body.nope]\n", "fishc.yaml:4: connector fish1.mv: fish1.body (RigidBody) has no port or connector 'nope'"),
    ("  mv: [body.V, body.F]\n", "fishc.yaml:4: connector fish1.mv mixes inputs and outputs (fish1.body.V, fish1.body.F)"),
    ("  mv: [body.motion, body.V]\n", "fishc.yaml:4: connector fish1.mv: two members have a port 'V'"),
    ("  mv: [ghost.V]\n", "fishc.yaml:4: "),
    ("  X: body.motion\n", "fishc.yaml:4: connector 'X': the assembly already has an output 'X'"),
])
def test_a_bad_connector_declaration_is_an_error_at_its_line(tmp_path, capsys, declared, expected):
    _write(tmp_path, "fishc.yaml", "extends: robofish\n# a fish with a connector\nconnectors:\n" + declared)
    p = _write(tmp_path, "top.yaml", "blocks:\n  fish1: {type: fishc}\n")
    assert expected in _error(capsys, p)


def test_the_schema_knows_the_connectors_key(tmp_path, capsys):
    _write(tmp_path, "fishc.yaml", "extends: robofish\nconnectors:\n  mv: {from: body.motion}\n")
    p = _write(tmp_path, "top.yaml", "blocks:\n  fish1: {type: fishc}\n")
    assert "fishc.yaml:3" in _error(capsys, p)


# ------------------------------------------------------------------ the fin component, three times
THREE_FINS = """\
# the prototype again, its three fins one component used three times
blocks:
  cpg: {type: CPG, structure: {n: 3}, params: {kappa: [3 1/s, 3 1/s, 3 1/s], nu: [3 1/s, 3 1/s, 3 1/s]}}
  left: {type: components/fin, params: {kin.side: -1, hydro.S: 0.0056 m^2}}
  right: {type: components/fin, params: {kin.side: 1, hydro.S: 0.0056 m^2}}
  tail: {type: components/fin, replace: {kin: {type: CaudalFin, params: {a: 0.10 m, r_c: 0.14 m}}},
         params: {hydro.S: 0.00875 m^2, hydro.c_L1: 0.8}}
  hull: {type: BodyHydrodynamics, params: {C_D: 0.672, A: [0.030 m^2, 0.050 m^2, 0.050 m^2], C_w: [0.015 N*m*s, 0.010 N*m*s, 0.020 N*m*s],
    C_v: [0.025 m, 0.050 m, 0.050 m], strike_model: 1, eps: 0.01 m/s}}
  weight: {type: GravityBuoyancy, params: {m: 3.093 kg, g: 9.8 m/s^2, r_b: [0 m, 0 m, -0.005 m], buoyancy: 1.0}}
  body: {type: RigidBody, params: {mass: [2.517 kg, 6.257 kg, 6.257 kg], inertia: [0.021 kg*m^2, 0.102 kg*m^2, 0.102 kg*m^2]}}
connections:
  left.drive: cpg.drive[0]
  right.drive: cpg.drive[1]
  tail.drive: cpg.drive[2]
  left.motion: body.motion
  right.motion: body.motion
  tail.motion: body.motion
  hull.motion: body.motion
  weight.q: body.q
  body.wrench: [left.wrench, right.wrench, tail.wrench, hull.wrench, weight.wrench]
inputs:
  f: {to: cpg.f, unit: Hz}
  P1 P2 P3: {to: cpg.P, unit: deg}
  O1 O2 O3: {to: cpg.O, unit: deg}
outputs:
  X Y Z: {from: body.position, unit: m}
  roll pitch yaw: {from: body.euler, unit: deg}
  Vx Vy Vz: {from: body.V, unit: m/s}
  wx wy wz: {from: body.omega, unit: deg/s}
"""


@pytest.mark.parametrize("backend", ["numpy", pytest.param("c", marks=pytest.mark.slow)])
def test_a_fish_built_from_the_fin_component_matches_the_prototype(tmp_path, backend):
    import shutil
    if backend == "c" and shutil.which("gcc") is None:
        pytest.skip("needs gcc")
    mine, proto = load_layout(_write(tmp_path, "three.yaml", THREE_FINS)), load_layout("robofish")
    assert {"left.kin", "left.hydro", "tail.kin", "body_F_sum"} <= set(mine.blocks)
    assert type(mine.blocks["tail.kin"]).__name__ == "CaudalFin"
    cmd = {"f": 1.5, "P1": 20.0, "P2": -15.0, "P3": 30.0, "O1": 5.0, "O3": -10.0}
    runs = []
    for L in (mine, proto):
        sim = Simulator(L, batch=1, backend=backend)
        sim.set_inputs(**cmd)
        r = sim.simulate(0.4, record_dt=0.02)
        runs.append({n: r.data[:, 0, j] for j, n in enumerate(r.names)})
    a, b = runs
    assert np.abs(b["X"]).max() > 1e-4 and np.abs(b["yaw"]).max() > 0.1      # it swam and turned
    for n in ("X", "Y", "Z", "roll", "pitch", "yaw", "Vx", "Vy", "Vz", "wx", "wy", "wz"):
        assert np.abs(a[n] - b[n]).max() <= 1e-12 * max(np.abs(b[n]).max(), 1e-300), n
