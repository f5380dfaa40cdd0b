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
    return re.findall(r"```python\n(.*?)```", doc.read_text(), re.S)


def test_docs_api_examples_run_as_written(tmp_path, monkeypatch, capsys):
    pytest.importorskip("pandas")
    pytest.importorskip("xarray")
    monkeypatch.chdir(tmp_path)
    blocks = python_blocks(REPO / "docs" / "api.md")
    assert len(blocks) >= 5
    ns = {}
    for i, code in enumerate(blocks):
        exec(compile(code, f"docs/api.md, python block {i + 1}", "exec"), ns)
    assert "robofish.Model('robofish', 12 blocks" in capsys.readouterr().out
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
            and (REPO / f).is_file() and outside in (REPO / f).read_text(errors="ignore")]
    assert hits == []
