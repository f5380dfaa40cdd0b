"""Sweeps: axis parsing, one tiny batch with a tidy CSV and plots, trend claims, bad input."""
import numpy as np
import pytest

from robofish.cli import main
from robofish.sims import sweep as W


def test_inclusive_ranges_lists_and_ties():
    assert W.parse_axis("f=0.5:1.5:0.1") == ("f", [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5])
    assert W.parse_axis("P3=10:30:5")[1] == [10, 15, 20, 25, 30]
    assert W.parse_axis("hydro3.c_L1=0.6,0.8")[1] == [0.6, 0.8]
    part = W.Part("p", "t", {"f": [1.0, 2.0], "P1+P2": [10.0]}, {"P3": 5.0})
    assert part.members() == [{"P3": 5.0, "f": 1.0, "P1": 10.0, "P2": 10.0},
                              {"P3": 5.0, "f": 2.0, "P1": 10.0, "P2": 10.0}]


def test_paper_grids():
    fig7 = W.preset("fig7")
    assert [len(p.members()) for p in fig7] == [55, 55]          # 11 frequencies x 5 amplitudes
    assert len(W.preset("fig8")[0].members()) == 66               # 11 x offsets 15..40
    fig9b = W.preset("fig9b")[0]
    assert fig9b.axes["f"] == [1.5, 2.0] and fig9b.axes["O1+O2"] == list(range(10, 91, 10))


@pytest.mark.parametrize("item, message", [
    ("f=0.5:1.5", "a range is lo:hi:step"),
    ("f=1.5:0.5:0.1", "has no points"),
    ("f=0.5:1.5:0", "step must be positive"),
    ("f=a:b:c", "'a' is not a number"),
    ("f", "expected KEY=lo:hi:step"),
])
def test_malformed_ranges_are_one_clear_error(tmp_path, capsys, item, message):
    assert main(["sweep", "robofish", item, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_unknown_key_or_metric_leaves_nothing_behind(tmp_path, capsys):
    assert main(["sweep", "robofish", "Q=1:2:1", "--out", str(tmp_path / "o")]) == 2
    assert "Q" in capsys.readouterr().err
    assert main(["sweep", "robofish", "f=1:2:1", "--metric", "zoom", "--out", str(tmp_path / "o")]) == 2
    assert "unknown metric 'zoom'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() and not list(tmp_path.glob(".o.*"))


def test_tiny_sweep_runs_as_one_batch_and_speed_grows_with_frequency(tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["sweep", "robofish", "f=0.5:1.5:0.5", "P3=10,20", "--metric", "Vx", "turn_rate",
                 "--duration", "12", "--out", str(out), "--quiet"]) == 0
    csv = np.genfromtxt(out / "sweep.csv", delimiter=",", names=True)
    assert len(csv) == 6 and set(csv["f"]) == {0.5, 1.0, 1.5}
    vx = csv["Vx"].reshape(3, 2)                  # f slowest, P3 fastest
    assert np.all(np.diff(vx, axis=0) > 0) and np.all(np.diff(vx, axis=1) > 0)
    assert (out / "sweep-Vx.png").stat().st_size > 10_000
    # a second run replaces the earlier output in one piece; the folder given as 'sw/' prints once
    assert main(["sweep", "robofish", "f=1", "P3=10", "--metric", "Vx", "--duration", "2",
                 "--out", str(out) + "/"]) == 0
    wrote = capsys.readouterr().out.strip().splitlines()[-1]
    assert wrote.startswith(f"wrote {out}/ (") and "//" not in wrote, wrote
    assert len(np.atleast_1d(np.genfromtxt(out / "sweep.csv", delimiter=",", names=True))) == 1


def test_trend_claims_on_a_synthetic_grid():
    part = W.Part("p", "Fig. X: t", {"f": [0.5, 1.0, 1.5], "O3": [10.0, 20.0, 30.0]}, {},
                  ["turn_rate", "turn_radius"], [
        dict(text="up", metric="turn_rate", along="f", trend="increasing"),
        dict(text="flat", metric="turn_radius", along="f", trend="constant"),
        dict(text="down", metric="turn_radius", along="O3", trend="decreasing"),
    ])
    rows = part.grid()
    f, o = (np.array([r[k] for r in rows]) for k in ("f", "O3"))
    wobble = 1 + 0.05 * np.sin(7 * f)                       # radius nearly independent of f
    table = {"f": f, "O3": o, "turn_rate": f * o / 10, "turn_radius": 10 / o * wobble}
    v = W.evaluate_trends([W.PartResult(part, rows, table)])
    assert [r["verdict"] for r in v] == ["reproduced", "reproduced", "reproduced"]
    assert v[0]["model"] == pytest.approx(1.0) and v[2]["model"] == pytest.approx(-1.0)
    table["turn_radius"] = o / 10 * (1 + f)                 # grows with both: neither flat nor down
    assert [r["verdict"] for r in W.evaluate_trends([W.PartResult(part, rows, table)])[1:]] == \
        ["not reproduced", "not reproduced"]


def test_a_parameter_axis_with_a_fixed_command(tmp_path):
    out = tmp_path / "area"
    assert main(["sweep", "robofish", "hydro3.S=0.005,0.0175", "f=1", "P3=15", "--metric", "Vx",
                 "--duration", "4", "--out", str(out), "--quiet"]) == 0
    csv = np.genfromtxt(out / "sweep.csv", delimiter=",", names=True)
    assert list(csv["hydro3S"]) == [0.005, 0.0175]          # numpy drops the '.' from the name
    assert csv["Vx"][1] > 1.1 * csv["Vx"][0]                # a bigger caudal fin swims faster
