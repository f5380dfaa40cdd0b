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


REPO = BASE.parent.parent


def test_run_sh_runs_the_command_in_the_callers_folder(tmp_path):
    """run.sh may change folder to bootstrap, never for the user's command: a relative assembly and a
    relative --out are the caller's."""
    (tmp_path / "my.yaml").write_text(f"extends: {BASE}\nname: mine\n", encoding='utf-8')
    r = subprocess.run([str(REPO / "run.sh"), "simulate", "my.yaml", "--backend", "numpy", "--duration", "0.02",
                        "--out", "x.csv", "--quiet"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "x.csv").is_file() and not (REPO / "x.csv").exists()


class _ClosedPipe:
    """A stdout whose reader has gone (``| head`` after its lines)."""

    def write(self, s):
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self):
        raise BrokenPipeError(32, "Broken pipe")

    def fileno(self):
        raise ValueError("not a real file")


def test_a_closed_pipe_ends_quietly(monkeypatch, capsys):
    monkeypatch.setattr(sys, "stdout", _ClosedPipe())
    assert main(["params", "robofish"]) == 141
    monkeypatch.undo()
    assert capsys.readouterr().err == ""


def test_a_closed_pipe_ends_quietly_in_a_real_process():
    """The reader closes before the first write: the writer gets EPIPE, exits without a traceback."""
    p = subprocess.Popen([sys.executable, "-m", "robofish.cli", "params", "robofish"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 141 and err == "", err


def test_a_warning_is_one_line_like_the_errors(monkeypatch, capsys):
    """A warning raised under a command (here from params' run) prints as `robofish: warning: ...`, not
    as Python's file, line number and source line; outside the command, warnings are Python's again."""
    import warnings

    from robofish import cli_params

    real = cli_params.run

    def warn_then_run(args):
        warnings.warn("the cache folder is read-only: nothing is kept for the next run")
        return real(args)
    monkeypatch.setattr(cli_params, "run", warn_then_run)
    before = warnings.showwarning
    assert main(["params", "robofish"]) == 0
    err = capsys.readouterr().err
    assert err == "robofish: warning: the cache folder is read-only: nothing is kept for the next run\n", err
    assert warnings.showwarning is before


def test_top_level_help_and_version(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    description = out.split("\n\n")[1].replace("\n", " ")
    assert description.startswith("robofish simulates") and description.rstrip().endswith(".") and "``" not in out
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    from importlib.metadata import version

    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"robofish {version('robofish')}"


def test_export_fmu_native_refuses_backend(tmp_path, capsys):
    rc = main(["export-fmu", "robofish", "--native", "--backend", "numpy", "-o", str(tmp_path / "F.fmu")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "--backend numpy does not apply to --native" in err
    assert not (tmp_path / "F.fmu").exists()


def test_the_build_is_its_own_step_and_reported_apart_from_the_run(tmp_path, capsys, monkeypatch):
    """A slow first build (numba, C) is announced as such and not counted as simulation time."""
    import time as _time

    import robofish.cli_simulate as cs
    from robofish.assembly import load_layout
    from robofish.simulator import Simulator

    class SlowBuild(Simulator):  # a cold cache: the build takes a while, then runs like numpy
        def __init__(self, layout, **kw):
            _time.sleep(0.8)
            super().__init__(layout, **{**kw, "backend": "numpy"})

    monkeypatch.setattr(cs, "Simulator", SlowBuild)
    sim, build, what = cs.build_simulator(load_layout("robofish"), announce=True, backend="c")
    assert build >= 0.8 and what.startswith("building the C model, or loading it from the cache (built once)")
    assert capsys.readouterr().err.strip() == f"{what} ..."
    rc = main(["simulate", "robofish", "--backend", "c", "--duration", "0.05", "--out", str(tmp_path / "x.csv")])
    out = capsys.readouterr().out
    built = float(out.split("wall (+ ")[1].split(" s building the C model, or loading it from the cache)")[0])
    assert rc == 0 and built >= 0.8, out


def test_readme_fmu_block_example_makes_its_fmu_first():
    """The README's FMU-as-block example is self-contained: the FMU its YAML names is made by a
    command shown before it (from a shipped assembly), and its parameter exists on that FMU's block."""
    import re

    text = (REPO / "README.md").read_text(encoding="utf-8")
    section = text[text.index("## FMUs as blocks"):]
    section = section[:section.index("\n## ", 5)]
    yaml_at = section.index("```yaml")
    fmu = re.search(r"path: (\S+\.fmu)", section[yaml_at:])[1]
    made = re.search(rf"robofish export-fmu (\S+) --block (\w+) -o {re.escape(fmu)}", section[:yaml_at])
    assert made, f"no command before the YAML makes {fmu}"
    from robofish.assembly import load_layout

    layout = load_layout(made[1])
    block = layout.blocks[made[2]]
    params = re.search(r"params: \{(\w+):", section[yaml_at:])[1]
    assert params.startswith(f"{made[2]}_")  # an exported block names its parameters block_param
    assert params.split("_", 1)[1] in {p.name for p in block.params}
    assert "--duration 30" in section and "depth_ref=0.5 --duration 60" in text
