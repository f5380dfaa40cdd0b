"""Scenario files: every shipped one loads; one runs end to end; bad input is one clear error."""
import json

import numpy as np
import pytest

from robofish.cli import main
from robofish.sims import scenarios as S

PAPER = {  # the CPG parameters Section IV states for each experiment
    "forward": {"f": 1.0, "P3": 15},
    "ascending": {"f": 1.5, "P1": 15, "P2": 15, "O1": -45, "O2": -45},
    "rolling": {"f": 1.9, "P1": 25, "P2": 10, "O1": 30, "O2": 30},
    "spiral": {"f": 1.1, "P1": 10, "P2": 10, "O1": 8, "O2": 8, "O3": 35},
}


def test_every_section_iv_experiment_is_shipped_with_the_papers_commands():
    names = S.list_scenarios()
    for n in ("forward", "backward", "turning", "ascending", "descending", "rolling", "spiral"):
        assert n in names
        sc = S.load_scenario(n)
        assert sc.claims and sc.metrics and sc.figure.startswith("Fig.")
    for n, cmds in PAPER.items():
        assert S.load_scenario(n).commands == {k: float(v) for k, v in cmds.items()}
    assert S.load_scenario("spiral").initial["Z"] == 0.0          # starts at the surface
    assert S.load_scenario("backward").commands.get("O1", 0) == 0  # zero offsets


def test_claims_are_judged_against_the_model_value():
    claims = [{"text": "a", "metric": "Vx", "paper": 0.122, "rel_tol": 0.25},
              {"text": "b", "metric": "pitch_mean", "above": 1.0},
              {"text": "c", "metric": "turn_rate", "abs_below": 0.5}]
    rows = S.evaluate_claims(claims, {"Vx": 0.13, "pitch_mean": 0.2, "turn_rate": float("nan")})
    assert [r["verdict"] for r in rows] == ["reproduced", "not reproduced", "not reproduced"]


def test_forward_scenario_runs_and_writes_csv_figure_and_metrics(tmp_path, capsys):
    assert main(["scenario", "forward", "--duration", "12", "--out", str(tmp_path), "--quiet"]) == 0
    csv = np.genfromtxt(tmp_path / "forward.csv", delimiter=",", names=True)
    assert csv["t"][-1] == pytest.approx(12.0)
    assert csv["X"][-1] > 0.1                              # it swims forward
    assert (tmp_path / "forward.png").stat().st_size > 20_000
    m = json.loads((tmp_path / "forward.json").read_text(encoding="utf-8"))
    assert 0.015 < m["metrics"]["Vx"] < 0.04               # docs/model.md: ~0.025 m/s at f = 1, P3 = 15
    assert m["metrics"]["yaw_amp"] > 2                     # yaw oscillates about +-2.9 deg
    assert {c["verdict"] for c in m["claims"]} == {"reproduced"}


def test_ascending_rises_and_the_initial_depth_is_applied():
    r = S.run_scenario(S.load_scenario("ascending"), duration=6.0)
    assert r.cols["Z"][0] == pytest.approx(0.6)
    assert r.cols["Z"][-1] < 0.6                           # negative offsets: up (Z is depth)
    assert r.metrics["climb_rate"] > 0


def test_unknown_scenario_is_one_clear_error(tmp_path, capsys):
    assert main(["scenario", "sideways", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "unknown scenario 'sideways'" in err and "forward" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("text, message", [
    ("duration: 5\ncommands: {f: 1, Q9: 3}\n", "unknown command 'Q9'"),
    ("duration: 5\ncommands: {f: 9}\n", "outside"),
    ("commands: {f: 1}\n", "missing 'duration'"),
    ("duration: 5\ncommands: {f: 1}\nmetrics: [speediness]\n", "unknown metric 'speediness'"),
    ("duration: 5\ncommands: {f: 1}\ninitial: {depth: 3}\n", "initial.depth is not a pose key"),
    ("duration: 5\ncommands: {f: 1}\nclaims: [{text: x, metric: Vx}]\n", "exactly one of"),
    ("duration: 5\ncommands: {f: [1\n", "malformed YAML"),
])
def test_bad_scenario_files_name_the_file_and_key(tmp_path, capsys, text, message):
    p = tmp_path / "bad.yaml"
    p.write_text(text, encoding="utf-8")
    assert main(["scenario", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert message in err and "bad.yaml" in err
    assert not (tmp_path / "o").exists()


def test_a_scenario_file_with_a_schedule(tmp_path):
    p = tmp_path / "zigzag.yaml"
    p.write_text("name: zigzag\nduration: 6\ncommands: {f: 1, P3: 15}\nschedule: [{t: 2, O3: 40}]\n"
                 "initial: {yaw: 90}\npanels: [xy, yaw]\nmetrics: [turn_rate]\n", encoding="utf-8")
    r = S.run_scenario(S.load_scenario(p))
    t, yaw = r.cols["t"], r.cols["yaw"]
    assert yaw[0] == pytest.approx(90.0)
    assert abs(yaw[t <= 2].mean() - 90) < 5                 # straight until the offset arrives
    assert r.metrics["turn_rate"] > 1.0                     # then it turns (positive O3: +yaw)
    S.write_run(r, tmp_path)
    assert (tmp_path / "zigzag.png").is_file() and (tmp_path / "zigzag.csv").is_file()
