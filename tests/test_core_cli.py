"""The CLI: the main job, `graph`, and every bad input of issue 2 as a one-line error."""
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from robofish.cli import main
from robofish.io import read_csv

BASE = Path(__file__).resolve().parent.parent / "assemblies" / "robofish.yaml"


def cli(*args, capsys=None):
    rc = main([str(a) for a in args])
    out = capsys.readouterr() if capsys else None
    return rc, out


def test_simulate_writes_csv_and_plot(tmp_path, capsys):
    out, png = tmp_path / "run.csv", tmp_path / "run.png"
    rc, io = cli("simulate", "robofish", "--cmd", "f=1.0", "P3=15", "--duration", "4", "--out", out,
                 "--plot", png, capsys=capsys)
    assert rc == 0, io.err
    cols = read_csv(out)
    want = "t,X,Y,Z,roll,pitch,yaw,Vx,Vy,Vz,wx,wy,wz,zeta1,zeta2,zeta3".split(",")
    assert list(cols)[:len(want)] == want
    assert len(cols["t"]) == 401 and cols["t"][-1] == pytest.approx(4.0)
    assert cols["X"][-1] > 0.01 and np.max(np.abs(cols["zeta3"])) > 10  # swims; fin angle in degrees
    assert png.stat().st_size > 20_000


def test_schedule_and_set_and_init(tmp_path, capsys):
    sched = tmp_path / "s.yaml"
    sched.write_text("- {t: 0, f: 1.0, P3: 15}\n- {t: 2, O3: 30}\n", encoding="utf-8")
    out = tmp_path / "run.csv"
    rc, io = cli("simulate", "robofish", "--schedule", sched, "--duration", "4", "--set", "hull.strike_model=0",
                 "--init", "Z=0.3", "yaw=90", "--out", out, "--quiet", capsys=capsys)
    assert rc == 0, io.err
    c = read_csv(out)
    assert c["Z"][0] == pytest.approx(0.3) and c["yaw"][0] == pytest.approx(90)
    before, after = c["wz"][(c["t"] > 1) & (c["t"] < 2)], c["wz"][c["t"] > 3]
    assert np.mean(after) > np.mean(before) + 1.0  # the tail offset at t = 2 s turns the fish


def test_graph_prints_order_and_draws(tmp_path, capsys):
    rc, io = cli("graph", "robofish", "--draw", tmp_path / "g.png", capsys=capsys)
    assert rc == 0
    assert "evaluation order" in io.out and "cpg -> body" in io.out and "fin3.zeta" in io.out
    assert (tmp_path / "g.png").stat().st_size > 10_000


def test_main_job_as_subprocess_has_no_traceback(tmp_path):
    r = subprocess.run([sys.executable, "-m", "robofish.cli", "simulate", "robofish", "--cmd", "f=-1",
                        "--out", str(tmp_path / "x.csv")], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "f = -1" in r.stderr


def variant(tmp_path, name, text):
    p = tmp_path / f"{name}.yaml"
    p.write_text(f"extends: {BASE}\n" + textwrap.dedent(text), encoding="utf-8")
    return p


BAD_ASSEMBLIES = {
    "unknown_type": ("blocks:\n  hull: {type: BodyHydro}\n", ["bad.yaml:3", "unknown block type 'BodyHydro'"]),
    "misspelt_param": ("blocks:\n  hull: {params: {C_DD: 0.5}}\n", ["bad.yaml:3", "hull", "unknown parameter 'C_DD'"]),
    "unknown_port": ("connections:\n  hull.Vel: body.V\n", ["bad.yaml:3", "no input port 'Vel'"]),
    "unknown_source_port": ("connections:\n  hull.V: body.speed\n", ["bad.yaml:3", "no output port 'speed'"]),
    "connected_twice": ("connections:\n  hull.V: body.V\n  hull.V: body.omega\n", ["bad.yaml:4", "hull.V", "twice"]),
    "not_connected": ("connections:\n  hull.V: null\n", ["input hull.V is not connected"]),
    "size_mismatch": ("connections:\n  hull.V: body.q\n", ["bad.yaml:3", "size mismatch", "body.q", "hull.V"]),
    "unit_mismatch": ("connections:\n  hull.V: body.omega\n", ["bad.yaml:3", "unit mismatch", "rad/s", "m/s"]),
    "param_unit": ("blocks:\n  hydro3: {params: {S: 0.01 m}}\n", ["bad.yaml:3", "hydro3.S", "unit 'm'"]),
    "param_bound": ("blocks:\n  hull: {params: {C_D: -1}}\n", ["bad.yaml:3", "C_D = -1", "lower bound"]),
    "unknown_section": ("blockz: {}\n", ["bad.yaml:2", "unknown section 'blockz'"]),
    "malformed": ("blocks:\n  a: {type: CPG\n  b: 3\n", ["bad.yaml:", "malformed YAML"]),
}


@pytest.mark.parametrize("case", sorted(BAD_ASSEMBLIES))
def test_bad_assembly_is_one_line_error(tmp_path, capsys, case):
    text, expected = BAD_ASSEMBLIES[case]
    path = variant(tmp_path, "bad", text)
    rc, io = cli("simulate", path, "--out", tmp_path / "o.csv", "--duration", "0.01", "--backend", "numpy",
                 capsys=capsys)
    assert rc == 2
    line = io.err.strip()
    assert line.startswith("robofish: error:") and "\n" not in line
    for e in expected:
        assert e in line, (e, line)
    assert not (tmp_path / "o.csv").exists()


def test_algebraic_loop_names_the_cycle(tmp_path, capsys):
    p = tmp_path / "loop.yaml"
    p.write_text(textwrap.dedent("""\
        blocks:
          a: {type: WrenchSum, structure: {terms: [x, y]}}
          b: {type: WrenchSum, structure: {terms: [x, y]}}
          c: {type: Constant, structure: {size: 3, unit: N}}
          d: {type: Constant, structure: {size: 3, unit: "N*m"}}
        connections:
          a.F_x: b.F
          a.F_y: c.y
          a.M_x: d.y
          a.M_y: d.y
          b.F_x: a.F
          b.F_y: c.y
          b.M_x: d.y
          b.M_y: d.y
        """), encoding="utf-8")
    rc, io = cli("graph", p, capsys=capsys)
    assert rc == 2
    assert "algebraic loop: a.F -> b.F_x -> b.F -> a.F_x -> a.F" in io.err


@pytest.mark.parametrize("cmd, expected", [
    ("f=nan", "f = nan at t = 0 s is not a finite number"),
    ("f=-0.5", "f = -0.5 Hz at t = 0 s is outside [0, 5] Hz"),
    ("P1=95", "P1 = 95 deg at t = 0 s is outside [-90, 90] deg"),
    ("O3=-91", "O3 = -91 deg"),
    ("Q=1", "unknown command 'Q'"),
    ("f=abc", "'abc' is not a number"),
])
def test_bad_commands(tmp_path, capsys, cmd, expected):
    rc, io = cli("simulate", "robofish", "--cmd", cmd, "--out", tmp_path / "o.csv", capsys=capsys)
    assert rc == 2 and expected in io.err


def test_bad_schedule_names_entry_and_time(tmp_path, capsys):
    s = tmp_path / "s.yaml"
    s.write_text("- {t: 0, f: 1}\n- {t: 3.5, P3: 120}\n", encoding="utf-8")
    rc, io = cli("simulate", "robofish", "--schedule", s, "--out", tmp_path / "o.csv", capsys=capsys)
    assert rc == 2 and "entry 2" in io.err and "P3 = 120 deg at t = 3.5 s" in io.err


def test_divergence_names_time_and_block(tmp_path, capsys):
    rc, io = cli("simulate", "robofish", "--cmd", "f=2", "P3=60", "--set", "hydro3.c_D0=-1e6",
                 "--duration", "2", "--out", tmp_path / "o.csv", "--quiet", capsys=capsys)
    assert rc == 2
    assert "diverged at t = " in io.err and "first non-finite value in" in io.err
    assert not (tmp_path / "o.csv").exists()


def test_unwritable_output_and_existing_file_kept(tmp_path, capsys):
    rc, io = cli("simulate", "robofish", "--out", tmp_path / "missing" / "o.csv", capsys=capsys)
    assert rc == 2 and "missing" in io.err and "does not exist" in io.err
    existing = tmp_path / "keep.csv"
    existing.write_text("precious\n", encoding="utf-8")
    # the run fails (divergence) after the file was checked: the old content must survive intact
    rc, io = cli("simulate", "robofish", "--cmd", "f=2", "P3=60", "--set", "hydro3.c_D0=-1e6",
                 "--duration", "1", "--out", existing, "--quiet", capsys=capsys)
    assert rc == 2 and existing.read_text(encoding="utf-8") == "precious\n"
    if os.geteuid() != 0:  # root can write anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        rc, io = cli("simulate", "robofish", "--out", ro / "o.csv", capsys=capsys)
        assert rc == 2 and "permission denied" in io.err
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".keep.csv")]  # no temp files left
