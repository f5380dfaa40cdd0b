"""Issue 11, done-when: from a folder outside the clone (only the installed package), a variant that
`extends: robofish`, imports a user block module next to it (a water current added to the force sum)
and changes parameters simulates from the CLI and the Python API with the expected drift, and runs as
a Python-backed FMU in fmpy.  The files are the ones docs/blocks.md shows, extracted from it."""
import json
import math
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from robofish.assembly import load_assembly, load_layout
from robofish.errors import AssemblyError
from robofish.io import read_csv

REPO = Path(__file__).resolve().parent.parent
DOC = REPO / "docs" / "blocks.md"

# the hand calculation of docs/blocks.md: quadratic body drag (eq. 14) against a 5 cN cross-current
F, RHO, C_D, A_YY, M_YY = 0.05, 1000.0, 0.672, 0.05, 6.257
V_INF = math.sqrt(2 * F / (RHO * C_D * A_YY))
TAU = M_YY / (0.5 * RHO * C_D * A_YY * V_INF)


def doc_files(dest: Path) -> list[str]:
    """Write every fenced block of docs/blocks.md that starts with '# file: NAME' to dest/NAME."""
    names = []
    for block in re.findall(r"```\w+\n(.*?)```", DOC.read_text(encoding="utf-8"), re.S):
        m = re.match(r"# file: (\S+)\n", block)
        if m:
            (dest / m[1]).write_text(block, encoding="utf-8")
            names.append(m[1])
    return names


@pytest.fixture(scope="module")
def outside(tmp_path_factory):
    d = tmp_path_factory.mktemp("lab")
    assert doc_files(d) == ["my_blocks.py", "current.yaml", "my_sensors.py"]
    return d


def run_outside(folder: Path, *args, code=None):
    """robofish (or python -c code) in ``folder`` with nothing of the clone on sys.path."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    cmd = [sys.executable, "-c", code] if code else [sys.executable, "-m", "robofish.cli", *map(str, args)]
    return subprocess.run(cmd, cwd=folder, env=env, capture_output=True, text=True, timeout=600)


def test_nothing_of_the_clone_is_on_the_path_outside(outside):
    r = run_outside(outside, code="import json, sys, robofish, importlib.util as u; "
                                  "print(json.dumps([sys.path, u.find_spec('blocks') is None, u.find_spec('sims') is None]))")
    assert r.returncode == 0, r.stderr
    path, no_blocks, no_sims = json.loads(r.stdout)
    assert str(REPO) not in [str(Path(p or outside).resolve()) for p in path] and no_blocks and no_sims


def test_cli_simulates_the_variant_and_the_fish_drifts_with_the_current(outside):
    r = run_outside(outside, "simulate", "current.yaml", "--cmd", "f=1", "--cmd", "P3=15", "--duration", "20",
                    "--out", "swim.csv", "--quiet")
    assert r.returncode == 0, r.stderr
    c = read_csv(outside / "swim.csv")
    late = c["t"] >= 15
    drift = np.polyfit(c["t"][late], c["Y"][late], 1)[0]  # inertial dY/dt over the last 5 s
    assert c["X"][-1] > 0.05          # still swims forward...
    assert c["Y"][-1] > 0.5 and 0.03 < drift < V_INF * 1.2   # ...and is carried towards +Y by the current


def test_python_api_outside_matches_the_hand_calculation(outside):
    code = textwrap.dedent("""\
        import json, robofish
        still = {"hydro1.S": 0, "hydro2.S": 0, "hydro3.S": 0}     # fins out of the flow: body drag only
        model = robofish.load("current.yaml", set=still)
        run = model.simulate(20)
        calm = robofish.load("current.yaml", set={**still, "current.force": [0, 0, 0]}).simulate(20)
        from robofish.simulator import BACKENDS
        c = model.simulate(20, backend="c")["Y"][-1] if "c" in BACKENDS else None   # the kernel traced into C
        print(json.dumps({"Y": run["Y"][-1], "Vy": run["Vy"][-1], "yaw": abs(run["yaw"]).max(), "Y_c": c,
                          "calm": abs(calm["Y"]).max(), "source": model.layout.diagram.source}))
        """)
    r = run_outside(outside, code=code)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.splitlines()[-1])
    assert got["source"] == str(outside / "current.yaml")
    assert got["Vy"] == pytest.approx(V_INF * math.tanh(20 / TAU), rel=1e-4)           # 0.0542 m/s
    assert got["Y"] == pytest.approx(V_INF * TAU * math.log(math.cosh(20 / TAU)), rel=1e-4)  # 0.834 m
    assert got["yaw"] < 1e-9 and got["calm"] == 0.0   # a force at the C.M. does not turn it; no current, no drift
    if got["Y_c"] is not None:
        assert got["Y_c"] == pytest.approx(got["Y"], rel=1e-9)


def test_params_lists_the_user_block_with_its_source(outside):
    r = run_outside(outside, "params", "current.yaml", "--json")
    assert r.returncode == 0, r.stderr
    rows = {p["name"]: p for p in json.loads(r.stdout)}
    assert rows["current.force"]["value"] == pytest.approx([0, 0.05, 0]) and rows["current.force"]["unit"] == "N"
    assert rows["current.force"]["source"] == f"{outside / 'current.yaml'}:10"
    assert rows["hull.strike_model"]["source"].endswith("current.yaml:14")
    assert rows["body.mass"]["source"].endswith("assemblies/robofish.yaml:56")


@pytest.mark.fmu
def test_python_fmu_carries_the_user_block_and_runs_in_fmpy(outside):
    fmpy = pytest.importorskip("fmpy")
    pytest.importorskip("pythonfmu")
    r = run_outside(outside, "export-fmu", "current.yaml", "-o", "Current.fmu", "--backend", "numpy")
    assert r.returncode == 0, r.stderr
    fmu = str(outside / "Current.fmu")
    still = {"hydro1.S": 0.0, "hydro2.S": 0.0, "hydro3.S": 0.0}
    res = fmpy.simulate_fmu(fmu, stop_time=1.0, output_interval=0.1, start_values=still, output=["Y", "Vy"])
    assert res["Y"][-1] == pytest.approx(V_INF * TAU * math.log(math.cosh(1 / TAU)), rel=1e-4)  # 3.98 mm
    calm = fmpy.simulate_fmu(fmu, stop_time=1.0, output_interval=0.1, output=["Y"],
                             start_values={**still, "current.force[1]": 0.0})
    assert np.all(calm["Y"] == 0.0)
    pytest.importorskip("pythonfmu3")
    r = run_outside(outside, "export-fmu", "current.yaml", "-o", "Current3.fmu", "--fmi", "3", "--backend", "numpy")
    assert r.returncode == 0, r.stderr
    res3 = fmpy.simulate_fmu(str(outside / "Current3.fmu"), stop_time=0.5, output_interval=0.1, output=["Y"],
                             start_values=still)
    assert res3["Y"][-1] == pytest.approx(V_INF * TAU * math.log(math.cosh(0.5 / TAU)), rel=1e-4)


def test_the_viewer_places_the_fins_of_the_variant(outside):
    from robofish.web_viewer.scene import fish_geometry

    assert [f.name for f in fish_geometry(load_layout(outside / "current.yaml")).fins] == ["fin1", "fin2", "fin3"]


def test_entry_point_packages_register_blocks(tmp_path, monkeypatch):
    from robofish import plugins

    site = tmp_path / "site"
    (site / "labgain-0.1.dist-info").mkdir(parents=True)
    (site / "labgain.py").write_text(textwrap.dedent("""\
        from robofish import Block, Param, Port, register

        @register
        class LabGain(Block):
            inputs = (Port("u", 3, "N"),)
            outputs = (Port("y", 3, "N"),)
            params = (Param("k", 2.0, "1", "gain"),)

            @staticmethod
            def output(t, x, u, p, y):
                for i in range(3):
                    y.y[i] = p.k * u.u[i]
        """), encoding="utf-8")
    (site / "labgain-0.1.dist-info" / "METADATA").write_text("Metadata-Version: 2.1\nName: labgain\nVersion: 0.1\n", encoding="utf-8")
    (site / "labgain-0.1.dist-info" / "entry_points.txt").write_text("[robofish.blocks]\nlab = labgain\n", encoding="utf-8")
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setattr(plugins, "_entry_points_loaded", False)
    a = tmp_path / "a.yaml"
    a.write_text("blocks:\n  c: {type: Constant, structure: {size: 3, unit: N}, params: {value: [1, 2, 3]}}\n"
                 "  g: {type: LabGain}\nconnections:\n  g.u: c.y\noutputs:\n  y1: {from: 'g.y[1]', unit: N}\n", encoding="utf-8")
    from robofish.simulator import Simulator

    sim = Simulator(load_layout(a), backend="numpy")
    assert sim.channel("y1")[0] == pytest.approx(4.0)


def test_import_errors_name_the_file_line_and_module(tmp_path):
    (tmp_path / "broken.py").write_text("x = 1\ny = 1 / 0\n", encoding="utf-8")
    a = tmp_path / "a.yaml"
    a.write_text("extends: robofish\nimports: [broken]\n", encoding="utf-8")
    with pytest.raises(AssemblyError, match=r"a\.yaml:2: imports: broken: ZeroDivisionError: division by zero \(broken\.py:2\)"):
        load_assembly(a)
    a.write_text("extends: robofish\n\nimports: [no_such_module_here]\n", encoding="utf-8")
    with pytest.raises(AssemblyError, match=r"a\.yaml:3: imports: no module 'no_such_module_here' \(looked next to"):
        load_assembly(a)
    a.write_text("extends: robofish\nblocks:\n  x: {type: NoSuchBlock}\n", encoding="utf-8")
    with pytest.raises(AssemblyError, match=r"a\.yaml:3: block 'x': unknown block type 'NoSuchBlock'.*docs/blocks\.md"):
        load_assembly(a)


def test_two_folders_with_modules_of_one_name_both_load(tmp_path):
    for name, force in (("one", 0.01), ("two", 0.02)):
        d = tmp_path / name
        d.mkdir()
        doc_files(d)
        text = (d / "my_blocks.py").read_text(encoding="utf-8").replace("class CurrentForce", f"class CurrentForce{name.title()}")
        (d / "my_blocks.py").write_text(text, encoding="utf-8")
        y = (d / "current.yaml").read_text(encoding="utf-8").replace("type: CurrentForce", f"type: CurrentForce{name.title()}")
        (d / "current.yaml").write_text(y.replace("5 cN", f"{force} N"), encoding="utf-8")
    one, two = load_assembly(tmp_path / "one" / "current.yaml"), load_assembly(tmp_path / "two" / "current.yaml")
    assert type(one.blocks["current"]).__name__ == "CurrentForceOne"
    assert type(two.blocks["current"]).__name__ == "CurrentForceTwo"
    assert two.param_values[("current", "force")][1] == pytest.approx(0.02)


def test_the_sampled_block_of_the_docs_holds_noisy_readings(tmp_path):
    import importlib.util

    if importlib.util.find_spec("robofish.noise") is None:
        pytest.skip("the update(t, x, u, p, xn, rng) convention arrives with the counter-based noise (branch rng)")
    from robofish.simulator import BACKENDS, Simulator

    doc_files(tmp_path)
    a = tmp_path / "depth.yaml"
    a.write_text("extends: robofish\nimports: [my_sensors]\nblocks:\n  sensor: {type: NoisyDepth}\n"
                 "connections:\n  sensor.depth: 'body.position[2]'\n"
                 "outputs:\n  depth_meas: {from: 'sensor.depth[0]', unit: m}\ninitial:\n  body.position: [0 m, 0 m, 0.3 m]\n", encoding="utf-8")
    backend = "c" if "c" in BACKENDS else "numpy"   # C: a second or two to build, numpy: ~5 s per simulated s
    res = Simulator(load_layout(a), backend=backend, seed=3).simulate(2.0, record_dt=0.01)
    z = res["depth_meas"][:, 0]
    assert np.all(z[1:10] == z[0]) and z[10] != z[0]      # held for 0.1 s, then a new sample
    samples = z[::10]
    assert abs(samples.mean() - 0.3) < 0.002 and 0.001 < samples.std() < 0.0035   # std 2 mm about the true 0.3 m


def test_a_kernel_that_breaks_the_rules_is_named_by_its_line(tmp_path, capsys):
    from robofish.cli import main
    from robofish.simulator import BACKENDS

    (tmp_path / "badblk.py").write_text(textwrap.dedent("""\
        from robofish import Block, Port, register


        @register
        class HalfWave(Block):
            inputs = (Port("u", 3, "N"),)
            outputs = (Port("y", 3, "N"),)

            @staticmethod
            def output(t, x, u, p, y):
                for i in range(3):
                    if u.u[i] > 0:
                        y.y[i] = u.u[i]
        """), encoding="utf-8")
    a = tmp_path / "bad.yaml"
    a.write_text("imports: [badblk]\nblocks:\n  c: {type: Constant, structure: {size: 3, unit: N}, "
                 "params: {value: [1, -2, 3]}}\n  b: {type: HalfWave}\nconnections:\n  b.u: c.y\n"
                 "outputs:\n  y0: {from: 'b.y[0]', unit: N}\n", encoding="utf-8")
    # checked when the assembly is loaded (issue 23): numpy, numba and C all name the line first
    for backend in ("numpy", "compiled", "c"):
        assert main(["simulate", str(a), "--backend", backend, "--duration", "0.01", "--out", str(tmp_path / "o.csv")]) == 2
        err = capsys.readouterr().err
        assert f"{tmp_path / 'badblk.py'}:12: `if u.u[i] > 0:`" in err and err.count("\n") == 1, backend
    assert not (tmp_path / "o.csv").exists()


def test_a_package_next_to_the_file_and_its_fmu_copy(tmp_path):
    from robofish.fmu_export.builder import write_assembly

    (tmp_path / "lab").mkdir()
    (tmp_path / "lab" / "__init__.py").write_text("", encoding="utf-8")
    doc_files(tmp_path)
    (tmp_path / "lab" / "fins.py").write_text((tmp_path / "my_blocks.py").read_text(encoding="utf-8").replace(
        "class CurrentForce", "class LabCurrent"), encoding="utf-8")
    y = (tmp_path / "current.yaml").read_text(encoding="utf-8").replace("[my_blocks]", "[lab.fins]").replace("CurrentForce", "LabCurrent")
    (tmp_path / "lab.yaml").write_text(y, encoding="utf-8")
    assert type(load_assembly(tmp_path / "lab.yaml").blocks["current"]).__name__ == "LabCurrent"
    dest = tmp_path / "fmu"
    assert write_assembly(tmp_path / "lab.yaml", dest, "robofish_fmu_x") == "lab.yaml"
    assert sorted(p.name for p in dest.rglob("*") if p.is_file()) == ["__init__.py", "fins.py", "lab.yaml", "robofish.yaml"]
    assert "from robofish_fmu_x import Block" in (dest / "lab" / "fins.py").read_text(encoding="utf-8")
    assert re.search(r"^extends: robofish\.yaml +# the shipped prototype", (dest / "lab.yaml").read_text(encoding="utf-8"), re.M)


@pytest.mark.fmu
@pytest.mark.parametrize("fmi", ["2", "3"])
def test_native_fmu_compiles_the_user_block_and_runs_in_fmpy(outside, fmi):
    """The user block's kernels keep the kernel rules, so `--native` translates them into the C FMU."""
    fmpy = pytest.importorskip("fmpy")
    name = f"CurrentC{fmi}.fmu"
    r = run_outside(outside, "export-fmu", "current.yaml", "-o", name, "--native", "--fmi", fmi)
    assert r.returncode == 0, r.stderr
    still = {"hydro1.S": 0.0, "hydro2.S": 0.0, "hydro3.S": 0.0}
    res = fmpy.simulate_fmu(str(outside / name), stop_time=1.0, output_interval=0.1, start_values=still,
                            output=["Y"])
    assert res["Y"][-1] == pytest.approx(V_INF * TAU * math.log(math.cosh(1 / TAU)), rel=1e-4)  # 3.98 mm
    calm = fmpy.simulate_fmu(str(outside / name), stop_time=1.0, output_interval=0.1, output=["Y"],
                             start_values={**still, "current.force[1]": 0.0})
    assert np.all(calm["Y"] == 0.0)
