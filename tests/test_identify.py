"""Parameter identification: recovery from noisy synthetic data, the two methods agree, bad input."""
import json

import numpy as np
import pytest

from robofish.assembly import load_layout
from robofish.cli import main
from robofish.io import write_csv
from robofish.sims import identify as ident
from robofish.sims.runner import run_batch

TURN = {"f": 1.0, "P3": 20.0, "O3": 20.0}          # a tail-driven turn: yaw and yaw rate respond to the tail
TRUE = {"hydro3.c_L1": 0.6, "hydro3.c_D2": 1.5}     # "unknown" coefficients (printed: 0.8, 2.5)
IMU = {"roll": 1.0, "pitch": 1.0, "yaw": 2.0, "wx": 0.5, "wy": 0.5, "wz": 0.5}  # the paper's IMU accuracy


@pytest.fixture(scope="module")
def layout():
    return load_layout("robofish")


@pytest.fixture(scope="module")
def truth():
    """8 s of the turn simulated with the TRUE coefficients, sampled at the IMU's 50 Hz."""
    res = run_batch("robofish", [{**TURN, **TRUE}], 8.0, record_dt=0.02, channels=list(IMU), progress=False)
    return res.member(0)


def _noisy_csv(path, truth, seed):
    rng = np.random.default_rng(seed)
    cols = {"t": truth["t"]}
    for c, s in IMU.items():
        cols[c] = truth[c] + rng.normal(0.0, s, len(truth["t"]))
    write_csv(path, cols)
    return path


def test_recovers_known_coefficients_from_noisy_imu_data(tmp_path, layout, truth):
    csv = _noisy_csv(tmp_path / "turn.csv", truth, seed=3)
    runs = ident.parse_run_args([[str(csv), "f=1", "P3=20", "O3=20"]], layout)
    params = ident.parse_params(["hydro3.c_L1", "hydro3.c_D2"], layout)
    problem = ident.Problem("robofish", runs, params)
    rep = ident.identify(problem, "lsq", starts=1, progress=False)
    fit = {p["name"]: p for p in rep["params"]}
    # stated tolerances: c_L1 within 0.03, c_D2 within 0.1, and each within 5 reported sigmas
    for name, tol in (("hydro3.c_L1", 0.03), ("hydro3.c_D2", 0.1)):
        err = abs(fit[name]["value"] - TRUE[name])
        assert err < tol, (name, fit[name])
        assert 0 < fit[name]["std"] < tol and err < 5 * fit[name]["std"] + 1e-3, (name, fit[name])
    # noise at the stated accuracy: the reduced chi-square is about one, and the fit beats the start
    assert 0.8 < rep["s2"] < 1.25
    ch = rep["runs"][0]["channels"]
    assert ch["wz"]["rms_fit"] < 0.6 * ch["wz"]["rms_start"]
    assert rep["identifiable"]


def test_grid_and_least_squares_agree(tmp_path, layout, truth):
    csv = _noisy_csv(tmp_path / "turn.csv", truth, seed=4)
    runs = ident.parse_run_args([[str(csv), "f=1", "P3=20", "O3=20"]], layout, channels=["yaw", "wz"])
    params = ident.parse_params(["hydro3.c_L1", "hydro3.c_D2"], layout,
                                bounds={"hydro3.c_L1": (0.3, 0.9), "hydro3.c_D2": (0.5, 2.5)},
                                steps={"hydro3.c_L1": 0.1, "hydro3.c_D2": 0.5})
    problem = ident.Problem("robofish", runs, params)
    grid = ident.grid_search(problem, progress=False)
    assert len(grid["costs"]) == 7 * 5
    lsq = ident.least_squares_fit(problem, starts=1, progress=False)
    # the least-squares optimum lies within one grid cell of the grid's best point, and is no worse
    assert np.all(np.abs(lsq["x"] - grid["x"]) <= np.array([0.1, 0.5]) + 1e-9), (lsq["x"], grid["x"])
    assert lsq["cost"] <= grid["cost"] + 1e-9


def test_cli_writes_json_with_fit_and_uncertainty(tmp_path, truth):
    """One parameter through the command line, the other held at its true value with --set."""
    csv = _noisy_csv(tmp_path / "turn.csv", truth, seed=5)
    out = tmp_path / "fit.json"
    rc = main(["identify", "--run", str(csv), "f=1", "P3=20", "O3=20", "--params", "hydro3.c_L1",
               "--set", "hydro3.c_D2=1.5", "--channels", "wz", "--starts", "1", "--out", str(out), "--quiet"])
    assert rc == 0
    rep = json.loads(out.read_text(encoding="utf-8"))
    (p,) = rep["params"]
    assert abs(p["value"] - 0.6) < 0.05 and p["std"] > 0
    assert p["table_ii"] == [-1.0, 1.0] and p["beyond_table_ii"] == 0.0


def _cli_error(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("robofish: error:") and "\n" not in err and "Traceback" not in err
    return err


def test_csv_missing_column_is_one_clear_error(tmp_path, capsys):
    csv = tmp_path / "d.csv"
    csv.write_text("t,yaw\n0,0\n0.02,0.1\n", encoding="utf-8")
    out = tmp_path / "fit.json"
    err = _cli_error(capsys, ["identify", "--run", str(csv), "f=1", "P3=15", "--group", "caudal",
                              "--channels", "wz", "--out", str(out)])
    assert "d.csv" in err and "missing column 'wz'" in err
    assert not out.exists() and not list(tmp_path.glob(".fit.json*"))


def test_csv_without_time_or_with_text_is_one_clear_error(tmp_path, capsys):
    csv = tmp_path / "notime.csv"
    csv.write_text("yaw,wz\n0,0\n1,1\n", encoding="utf-8")
    err = _cli_error(capsys, ["identify", "--run", str(csv), "f=1", "--group", "yaw"])
    assert "notime.csv" in err and "'t'" in err
    csv = tmp_path / "text.csv"
    csv.write_text("t,yaw\n0,0\n0.02,abc\n", encoding="utf-8")
    err = _cli_error(capsys, ["identify", "--run", str(csv), "f=1", "--group", "yaw"])
    assert "text.csv:3" in err and "'yaw'" in err and "abc" in err


def test_bounds_low_above_high_is_one_clear_error(tmp_path, capsys, layout):
    csv = tmp_path / "d.csv"
    csv.write_text("t,yaw\n0,0\n0.02,0.1\n", encoding="utf-8")
    err = _cli_error(capsys, ["identify", "--run", str(csv), "f=1", "P3=15", "--params", "hydro3.c_L1",
                              "--bounds", "hydro3.c_L1=2:1"])
    assert "hydro3.c_L1" in err and "low 2 must be below high 1" in err
    err = _cli_error(capsys, ["identify", "--run", str(csv), "f=1", "--params", "hydro3.c_L1",
                              "--bounds", "hydro3.c_L1=abc"])
    assert "NAME=LOW:HIGH" in err
    with pytest.raises(ident.IdentifyError, match="no Table II bounds"):
        ident.parse_params(["fin1.r_x"], layout)
    with pytest.raises(ident.IdentifyError, match="physical range"):
        ident.parse_params(["hydro3.S"], layout, bounds={"hydro3.S": (-0.01, 0.01)})
    with pytest.raises(ident.IdentifyError, match=r"write hull.C_w\[0\]"):
        ident.parse_params(["hull.C_w"], layout)


def test_groups_follow_the_paper(layout):
    pect = ident.parse_params(ident.GROUPS["pectoral"], layout)
    assert [p.slots for p in pect][0] == [("hydro1.c_L1", None), ("hydro2.c_L1", None)]  # both pectorals tied
    # Table II, with the drag's c_D0, c_D1 >= 0 (issue 20: no negative drag comes out of a fit)
    assert [(p.lo, p.hi) for p in pect] == [(-1, 1), (-3, 3), (0, 1), (0, 1), (0, 3)]
    with pytest.raises(ident.IdentifyError, match="physical range"):
        ident.parse_params(["hydro3.c_D0"], layout, bounds={"hydro3.c_D0": (-1, 1)})
    wide = ident.parse_params(ident.GROUPS["pectoral"], layout, bounds={"hydro2.c_D2": (0, 6)})
    assert (wide[4].lo, wide[4].hi) == (0, 6)   # a tied parameter's bounds under any of its slots
    yaw = ident.parse_params(ident.GROUPS["yaw"], layout)
    assert [p.slots for p in yaw] == [[("hull.C_w", 2)], [("hull.C_v", 2)]] and yaw[0].step == 0.05


def test_manifest_targets_and_errors(tmp_path, layout):
    m = tmp_path / "m.yaml"
    m.write_text("runs:\n  - name: fig9a\n    commands: {f: 1.5, P1: 15, P2: 15, O1: -45, O2: -45}\n"
                 "    targets: {Vx: {value: 0.122, sigma: 0.01, window: [12, 20]}}\n", encoding="utf-8")
    (run,) = ident.load_manifest(m, layout)
    assert run.duration == 20 and run.targets["Vx"]["value"] == 0.122
    m.write_text("runs:\n  - commands: {f: 1}\n    targets: {Vq: {value: 1, window: [0, 1]}}\n", encoding="utf-8")
    with pytest.raises(ident.IdentifyError, match="m.yaml: run 1: target Vq: unknown channel"):
        ident.load_manifest(m, layout)
    m.write_text("runs:\n  - commands: {f: 1}\n", encoding="utf-8")
    with pytest.raises(ident.IdentifyError, match="exactly one of 'csv'"):
        ident.load_manifest(m, layout)


def test_manifest_with_two_runs_fits_both(tmp_path, layout, truth):
    """Several runs, each with its own commands: a turn and a straight swim, fitted together."""
    straight = run_batch("robofish", [{"f": 1.0, "P3": 20.0, **TRUE}], 6.0, record_dt=0.02,
                         channels=["wz", "yaw"], progress=False).member(0)
    rng = np.random.default_rng(8)
    write_csv(tmp_path / "straight.csv", {"t": straight["t"], "wz": straight["wz"] + rng.normal(0, 0.5, len(straight["t"]))})
    _noisy_csv(tmp_path / "turn.csv", truth, seed=9)
    (tmp_path / "runs.yaml").write_text(
        "runs:\n"
        "  - {csv: turn.csv, commands: {f: 1, P3: 20, O3: 20}, channels: [wz, yaw]}\n"
        "  - {csv: straight.csv, commands: {f: 1, P3: 20}, sigma: {wz: 0.5}}\n", encoding="utf-8")
    runs = ident.load_manifest(tmp_path / "runs.yaml", layout)
    assert [r.name for r in runs] == ["turn", "straight"] and list(runs[1].data) == ["wz"]
    problem = ident.Problem("robofish", runs, ident.parse_params(["hydro3.c_L1", "hydro3.c_D2"], layout))
    rep = ident.identify(problem, "lsq", starts=1, progress=False)
    got = {p["name"]: p["value"] for p in rep["params"]}
    assert abs(got["hydro3.c_L1"] - 0.6) < 0.03 and abs(got["hydro3.c_D2"] - 1.5) < 0.1, got
    assert {r["name"] for r in rep["runs"]} == {"turn", "straight"}


def test_target_mean_and_rate_on_a_known_trajectory():
    """A channel's window mean and its rate (e.g. dZ/dt) on a trajectory with known answers."""
    from robofish.simulator import Result

    t = np.arange(0, 20.0001, 0.02)
    Z = -0.05 * t + 0.01 * np.sin(2 * np.pi * 1.5 * t)        # climbing at 0.05 m/s, oscillating
    Vx = 0.1 + 0.02 * np.sin(2 * np.pi * 1.5 * t)              # 12 whole periods in [12, 20]
    res = Result(t, ["Vx", "Z"], np.stack([Vx, Z], axis=1)[:, None, :])
    run = ident.Run("r", {}, 20.0, targets={
        "Vx": {"value": 0.1, "sigma": 0.01, "window": (12.0, 20.0)},
        "Z": {"value": -0.05, "sigma": 0.01, "window": (12.0, 20.0), "kind": "rate"}})
    pred = ident.Problem.predictions(None, run, res)
    assert abs(pred["Vx"][0, 0] - 0.1) < 1e-3      # mean of whole periods (endpoints both included)
    assert abs(pred["Z"][0, 0] + 0.05) < 1e-9       # the sine is at the same phase at both ends


def test_fit_figure_draws_the_channels_that_show_something(tmp_path, layout):
    """identify --plot: no flat panels (listed in the title instead), units on every y axis, data as
    open markers beneath the model's lines."""
    from robofish.sims.identify_report import fit_figure

    csv = tmp_path / "swim.csv"
    assert main(["simulate", "robofish", "--cmd", "f=1", "P3=20", "--duration", "1", "--out", str(csv), "--quiet"]) == 0
    runs = ident.parse_run_args([[str(csv), "f=1", "P3=20"]], layout)  # every channel of the CSV
    problem = ident.Problem("robofish", runs, ident.parse_params(["hydro3.c_L1"], layout))
    fig = fit_figure(problem, {"params": [{"name": "hydro3.c_L1", "value": 0.5, "std": None}]})
    drawn = [ax for ax in fig.axes if ax.get_title()]
    assert fig.flat_channels and len(drawn) + len(fig.flat_channels) == len(runs[0].data)
    assert "not drawn (flat in data and model): " + fig.flat_channels[0] in fig._suptitle.get_text()
    units = {n: so.unit for n, so in layout.diagram.outputs.items()}
    for ax in drawn:
        channel = ax.get_title().split(": ")[1]
        assert f"[{units[channel]}]" in ax.get_ylabel()
        data, start, fit = ax.get_lines()[:3]
        assert data.get_linestyle() == "None" and data.get_markerfacecolor() == "none"
        assert fit.get_zorder() > data.get_zorder() and start.get_linestyle() == "--"
        assert max(np.ptp(line.get_ydata()) for line in (data, start, fit)) > 0  # not a flat panel


def test_identify_loads_the_layout_once(tmp_path, monkeypatch):
    """The CLI, the problem and every batch share one layout (issue 24: it was loaded twice)."""
    import robofish.assembly

    csv = tmp_path / "swim.csv"
    assert main(["simulate", "robofish", "--cmd", "f=1", "P3=20", "--duration", "0.4", "--backend", "numpy",
                 "--out", str(csv), "--quiet"]) == 0
    calls, load = [], robofish.assembly.load_layout
    monkeypatch.setattr(robofish.assembly, "load_layout", lambda *a, **k: calls.append(a) or load(*a, **k))
    assert main(["identify", "--run", str(csv), "f=1", "P3=20", "--channels", "wz", "--params", "hydro3.c_L1",
                 "--bounds", "hydro3.c_L1=0.4:0.6", "--method", "grid", "--grid-step", "0.1",
                 "--set", "hydro3.c_D2=1.4321", "--quiet"]) == 0
    assert len(calls) == 1, calls
