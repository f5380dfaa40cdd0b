"""Issue 11 items 4-5: the Python API (docs/api.md's examples, run as written), a cheap
``import robofish``, and a repository that points at nothing outside itself."""
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import robofish
from robofish.errors import CommandError, RobofishError

REPO = Path(__file__).resolve().parent.parent


def python_blocks(doc: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", doc.read_text(encoding="utf-8"), re.S)


def test_docs_api_examples_run_as_written(tmp_path, monkeypatch, capsys):
    pytest.importorskip("pandas")
    pytest.importorskip("xarray")
    monkeypatch.chdir(tmp_path)
    blocks = python_blocks(REPO / "docs" / "api.md")
    assert len(blocks) >= 5
    ns = {}
    for i, code in enumerate(blocks):
        exec(compile(code, f"docs/api.md, python block {i + 1}", "exec"), ns)
    assert "robofish.Model('robofish', 11 blocks" in capsys.readouterr().out
    assert ns["df"].index.name == "t" and ns["df"].attrs["units"]["Vx"] == "m/s"
    assert list(ns["ds"]["P3"].values) == [10, 20, 30]


def test_import_is_cheap_and_exports_the_block_api():
    code = "import sys, robofish; print(sorted(m for m in sys.modules if m.startswith(('robofish.', 'numba', 'numpy'))))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stdout  # lazy: nothing heavy on import
    from robofish import ALL, Block, Param, Port, State, clip, kernel_helper, register, where  # noqa: F401
    from robofish.framework import Block as B

    assert Block is B and set(robofish.__all__) >= {"Block", "load", "Model", "Run", "RobofishError"}
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        robofish.nope


def test_single_run_matches_the_simulator_and_takes_block_states():
    from robofish.assembly import load_layout
    from robofish.simulator import Simulator

    model = robofish.load("robofish-no-strike")
    run = model.simulate(0.5, cmd={"f": 1.0, "P3": 20}, init={"Z": 0.2, "yaw": 30, "cpg.p": [0, 0, 0.1]},
                         backend="numpy", record_dt=0.1)
    sim = Simulator(load_layout("robofish-no-strike"), backend="numpy")
    sim.set_initial("body.position", [0, 0, 0.2])
    from robofish.pose import apply_pose

    apply_pose(sim, {"yaw": 30})
    sim.set_initial("cpg.p", [0, 0, 0.1])
    sim.set_inputs(f=1.0, P3=20)
    ref = sim.simulate(0.5, record_dt=0.1)
    assert np.array_equal(run["X"], ref["X"][:, 0]) and run["yaw"][0] == pytest.approx(30)
    assert len(run) == 1 and run.units["Z"] == "m"


def test_api_errors_are_robofish_errors():
    model = robofish.load("robofish")
    with pytest.raises(CommandError, match="command P3 = 120 deg at t = 0 s is outside"):
        model.simulate(1, cmd={"P3": 120})
    with pytest.raises(CommandError, match=r"schedule: entry 2: unknown command 'Q'"):
        model.simulate(1, schedule=[{"t": 0, "f": 1}, {"t": 0.5, "Q": 1}])
    with pytest.raises(RobofishError, match=r"member 1: hydro3.S = -1 is below its lower bound 0"):
        model.simulate(1, members=[{"hydro3.S": 0.01}, {"hydro3.S": -1}])
    with pytest.raises(RobofishError, match=r"no such assembly 'robofsh'"):
        robofish.load("robofsh")
    with pytest.raises(KeyError, match="no channel 'x'"):
        model.simulate(0.01, backend="numpy")["x"]


def test_nothing_in_the_repository_points_at_shared():
    files = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True).stdout.split()
    outside = "../" + "shared"  # spelled in two pieces so that this file itself does not match a grep
    hits = [f for f in files if not f.endswith((".png", ".fmu", ".so"))
            and (REPO / f).is_file() and outside in (REPO / f).read_text(errors="ignore", encoding="utf-8")]
    assert hits == []


def test_set_errors_speak_the_apis_words():
    """robofish.load(set=...) names the dict item, never the CLI's --set."""
    for bad, says in (({"hydro3.nope": 1}, "no parameter 'nope'"), ({"hydro3.S": "3 kg"}, "does not match"),
                      ({"hull": 1}, "block.param"), ({"hull.C_D": None}, "expected a number"),
                      ({"nope.x": 1}, "unknown block 'nope'")):
        with pytest.raises(RobofishError) as e:
            robofish.load("robofish", set=bad)
        msg = str(e.value)
        key = next(iter(bad))
        assert msg.startswith(f"set['{key}'] = ") and says in msg and "--set" not in msg, msg
    with pytest.raises(RobofishError, match=r"^set\['body.nope'\]"):
        robofish.load("robofish").with_params({"body.nope": 2})


def test_cmd_and_init_errors_name_the_item():
    model = robofish.load("robofish")
    for kw, says in ((dict(cmd={"f": "x"}), "cmd['f'] = 'x' is not a number"),
                     (dict(init={"Z": "deep"}), "init['Z'] = 'deep' is not a number"),
                     (dict(cmd=[1]), "cmd= takes a dict")):
        with pytest.raises(RobofishError, match=re.escape(says)):
            model.simulate(0.01, backend="numpy", **kw)


def test_params_show_values_as_written():
    """90 cm^2 is 0.009 m^2 in params() and its source is the API's item (not 0.009000000000000001)."""
    model = robofish.load("robofish", set={"hydro3.S": "90 cm^2", "body.mass[0]": "3100 g"})
    rows = {r["name"]: r for r in model.params()}
    assert repr(rows["hydro3.S"]["value"]) == "0.009" and rows["hydro3.S"]["source"] == "set['hydro3.S'] = 90 cm^2"
    assert repr(rows["body.mass"]["value"][0]) == "3.1"
    # the simulation keeps the converted value untouched (display only)
    off, _ = model.layout.param_decl("hydro3.S")
    assert model.layout.default_params()[off] == 90 * 1e-4


def test_to_xarray_has_every_member_key_with_the_models_value_where_unset():
    pytest.importorskip("xarray")
    model = robofish.load("robofish")
    default_cl1 = model.value("hydro3.c_L1")
    runs = model.simulate(0.05, cmd={"f": 1.0}, members=[{"P3": 10}, {"P3": 20, "hydro3.c_L1": 0.9},
                                                           {"hydro3.S": "90 cm^2"}], backend="numpy", record_dt=0.05)
    ds = runs.to_xarray()
    assert list(ds["hydro3.c_L1"].values) == [default_cl1, 0.9, default_cl1]
    assert list(ds["P3"].values) == [10, 20, model.inputs["P3"][3]]  # the input's start where unset
    assert ds["hydro3.S"].values[2] == pytest.approx(0.009) and ds["hydro3.S"].attrs["units"] == "m^2"
    assert list(ds["f"].values) == [1.0, 1.0, 1.0] and ds["P3"].attrs["units"] == "deg"


def test_run_to_csv_and_plot_are_the_clis(tmp_path):
    from robofish.cli import main

    run = robofish.load("robofish").simulate(0.3, cmd={"f": 1.0, "P3": 15}, backend="numpy", record_dt=0.05)
    run.to_csv(tmp_path / "api.csv")
    assert main(["simulate", "robofish", "--cmd", "f=1", "P3=15", "--duration", "0.3", "--record-dt", "0.05",
                 "--backend", "numpy", "--quiet", "--out", str(tmp_path / "cli.csv")]) == 0
    assert (tmp_path / "api.csv").read_text(encoding="utf-8") == (tmp_path / "cli.csv").read_text(encoding="utf-8")
    assert run.plot(tmp_path / "api.png").stat().st_size > 20_000
    batch = robofish.load("robofish").simulate(0.1, members=[{"P3": 10}, {"P3": 30}], backend="numpy")
    with pytest.raises(RobofishError, match="give member=0..1"):
        batch.to_csv(tmp_path / "b.csv")
    batch.to_csv(tmp_path / "b1.csv", member=1)
    from robofish.io import read_csv

    assert np.allclose(read_csv(tmp_path / "b1.csv")["zeta3"], batch["zeta3"][:, 1], rtol=1e-8, atol=1e-12)
