"""Every bad input is one line ``robofish: error: ...`` with exit status 2, before any work, and a
failed command leaves the outputs it would have replaced untouched (issue 12's cases, one test each)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

import robofish.io as rio
from fuzzing import run
from robofish.errors import OutputError, RobofishError

ROOT = Path(__file__).resolve().parent.parent
FAST = ["--backend", "numpy", "--quiet"]
OLD = "earlier output\n"


def error_of(argv) -> str:
    rc, _, err = run(argv)
    assert rc == 2, (argv, err)
    assert err.count("\n") == 1 and err.startswith("robofish: error: ") and "Traceback" not in err, err
    return err.strip()


@pytest.fixture
def old(tmp_path):
    """Existing outputs that must survive a failed command."""
    files = {s: tmp_path / f"old.{s}" for s in ("csv", "png", "json")}
    for f in files.values():
        f.write_text(OLD, encoding="utf-8")
    yield files
    for f in files.values():
        assert f.read_text(encoding="utf-8") == OLD, f"{f} was changed by a failed command"


@pytest.mark.parametrize("value, words", [("-5", "must be > 0"), ("nan", "not a finite number"),
                                          ("inf", "not a finite number"), ("0", "must be > 0"),
                                          ("five", "'five' is not a number")])
def test_duration_must_be_a_positive_finite_number(old, value, words):
    err = error_of(["simulate", "robofish", "--duration", value, "--out", old["csv"]])
    assert err.startswith("robofish: error: --duration ") and value in err and words in err


def test_empty_assembly_file(tmp_path, old):
    p = tmp_path / "empty.yaml"
    p.write_text("# nothing yet\n", encoding="utf-8")
    assert error_of(["simulate", p, "--out", old["csv"], *FAST]) == f"robofish: error: {p}: the assembly file is empty"


@pytest.mark.parametrize("key", ["min", "max", "start"])
def test_system_input_limits_must_be_numbers(tmp_path, old, key):
    p = tmp_path / "v.yaml"
    p.write_text(f"extends: {ROOT / 'assemblies' / 'robofish.yaml'}\ninputs:\n  f: {{to: cpg.f, {key}: lots}}\n", encoding='utf-8')
    err = error_of(["simulate", p, "--out", old["csv"], *FAST])
    assert f"{p}:3: inputs.f.{key}: expected a" in err and "number, got the string 'lots'" in err


def test_unknown_key_names_the_line_and_the_keys_allowed(tmp_path, old):
    p = tmp_path / "v.yaml"
    p.write_text(f"extends: {ROOT / 'assemblies' / 'robofish.yaml'}\nblocks:\n  hull:\n"
                 "    params: {C_D: 0.7}\n    parms: {rho: 1000}\n", encoding='utf-8')
    err = error_of(["simulate", p, "--out", old["csv"], *FAST])
    assert f"{p}:5: blocks.hull.parms: unknown key 'parms' (keys: description, params, structure, type)" in err


def test_shipped_prototype_keeps_its_whole_description():
    from robofish.assembly import load_assembly
    d = load_assembly("robofish")
    assert d.outputs["Z"].description == "inertial Z (depth, down positive)"


@pytest.mark.parametrize("suffix", ["txt", "", "pgf"])
def test_plot_format_checked_before_the_run_and_the_csv_survives(tmp_path, old, suffix):
    plot = tmp_path / (f"p.{suffix}" if suffix else "p")
    err = error_of(["simulate", "robofish", "--out", old["csv"], "--plot", plot, *FAST])
    assert "--plot" in err and "is not a figure format" in err and "png" in err
    assert not plot.exists()


def test_identify_plot_format_checked_before_any_fit(tmp_path, old):
    err = error_of(["identify", "--group", "caudal", "--out", old["json"], "--plot", tmp_path / "fit.txt"])
    assert "--plot" in err and "fit.txt" in err


def test_bench_outputs_checked_before_the_benchmark(tmp_path, old, monkeypatch):
    import robofish.sims.bench as bench
    monkeypatch.setattr(bench, "run_bench", lambda **k: pytest.fail("the benchmark ran"))
    assert "is not a figure format" in error_of(["bench", "--plot", tmp_path / "b.txt"])
    err = error_of(["bench", "--plot", tmp_path / "nodir" / "b.png"])
    assert "--plot" in err and "does not exist" in err


def test_graph_draws_only_png(tmp_path):
    err = error_of(["graph", "robofish", "--draw", tmp_path / "g.txt"])
    assert "--draw" in err and ".png" in err and not (tmp_path / "g.txt").exists()


def test_parameter_bounds_are_checked():
    assert "below its lower bound" in error_of(["simulate", "robofish", "--set", "hydro3.S=-1", "--out", "x.csv",
                                                *FAST])


@pytest.mark.parametrize("text, words", [
    ("- {t: 0, f: 1}\n- {t: 1.5, P3: 10}\n- {t: 1, P3: 20}\n", ":3: entry 3 (t = 1 s): times must increase"),
    ("- {t: 0, f: 1}\n- {t: 1, P3: 10}\n- {t: 1, P3: 20}\n", ":3: entry 3 (t = 1 s): times must increase"),
    ("- {t: 0, f: 1}\n- {t: 5, P3: 10}\n", ":2: entry 2 (t = 5 s): is not inside the run"),
    ("- {t: 0, f: 1}\n- {t: 0.5, P3: lots}\n", ":2: entry 2.P3: expected a finite number"),
    ("- {t: 0, f: 1, speed: 3}\n", ":1: entry 1: unknown command 'speed'"),
    ("- {f: 1}\n", ":1: entry 1: missing 't'"),
    ("schedule: {t: 0}\n", ":1: schedule: expected a non-empty list"),
    ("", ": the schedule is empty"),
    ("42\n", ":1: expected a non-empty list (each item an entry {t: s, NAME: value}) or a mapping"),
])
def test_bad_schedules_name_the_entry(tmp_path, old, text, words):
    p = tmp_path / "s.yaml"
    p.write_text(text, encoding="utf-8")
    err = error_of(["simulate", "robofish", "--duration", "2", "--schedule", p, "--out", old["csv"], *FAST])
    assert f"{p}{words}" in err or (str(p) in err and words in err), err


def test_schedule_at_zero_must_not_silently_override_cmd(tmp_path, old):
    p = tmp_path / "s.yaml"
    p.write_text("- {t: 0, P3: 15}\n- {t: 0.5, P3: 20}\n", encoding="utf-8")
    err = error_of(["simulate", "robofish", "--duration", "1", "--cmd", "f=1", "P3=30", "--schedule", p,
                    "--out", old["csv"], *FAST])
    assert "--cmd P3=30" in err and "t = 0 entry" in err and "set it in one place" in err


@pytest.mark.parametrize("argv, words", [
    (["--record-dt", "5", "--duration", "1"], "--record-dt 5 s is longer than --duration 1 s"),
    (["--dt", "2", "--duration", "1"], "--dt 2 s is longer than --duration 1 s"),
    (["--record-dt", "0.0015"], "--record-dt 0.0015 s is not a multiple of --dt 0.001 s"),
    (["--duration", "1e12"], "steps (at most"),
    (["--dt", "1e-12", "--duration", "1"], "--dt 1e-12 s is below"),
])
def test_time_options_must_agree(old, argv, words):
    assert words in error_of(["simulate", "robofish", *argv, "--out", old["csv"], *FAST])


def test_init_nan_names_the_option():
    assert error_of(["simulate", "robofish", "--init", "Z=nan", "--out", "x.csv", *FAST]) == \
        "robofish: error: --init Z=nan: not a finite number"


def test_a_repeated_single_option_is_refused(old):
    err = error_of(["simulate", "robofish", "--duration", "1", "--duration", "2", "--out", old["csv"]])
    assert "--duration is given twice (--duration 1, --duration 2)" in err


def test_options_that_conflict_are_refused(tmp_path, old):
    assert "same file as --out" in error_of(["simulate", "robofish", "--out", tmp_path / "a.png",
                                             "--plot", tmp_path / "a.png"])
    assert "give one of them" in error_of(["bench", "--fmu", old["json"], "--no-fmu"])
    assert "longer than --stop-time" in error_of(["export-fmu", "robofish", "-o", tmp_path / "F.fmu",
                                                  "--stop-time", "1", "--step-size", "2"])
    assert "--cmd does not apply to --replay" in error_of(["view", "--replay", old["csv"], "--cmd", "f=1"])


def test_scenario_duration_shorter_than_its_schedule(tmp_path):
    p = tmp_path / "zig.yaml"
    p.write_text("duration: 6\ncommands: {f: 1, P3: 15}\nschedule: [{t: 2, O3: 40}]\n", encoding="utf-8")
    err = error_of(["scenario", p, "--duration", "1", "--out", tmp_path / "o"])
    assert "entry 1 (t = 2 s): is not inside the run" in err and not (tmp_path / "o").exists()


def test_unknown_scenario_and_manifest_keys(tmp_path):
    p = tmp_path / "sc.yaml"
    p.write_text("duration: 6\ncommands: {f: 1}\ncomands: {P3: 1}\n", encoding="utf-8")
    assert f"{p}:3: comands: unknown key 'comands'" in error_of(["scenario", p, "--out", tmp_path / "o"])
    m = tmp_path / "m.yaml"
    m.write_text("runs:\n  - commands: {f: 1}\n    targets: {Vx: {value: 0.1, window: [1, 2], sigma: -1}}\n", encoding="utf-8")
    err = error_of(["identify", "--group", "caudal", "--manifest", m])
    assert f"{m}:3: runs[0].targets.Vx.sigma: expected a finite number > 0, got the number -1" in err


# ------------------------------------------------------------------------------ all or nothing
def test_a_failing_plot_keeps_the_old_csv(old, monkeypatch):
    import robofish.cli_simulate as cs

    def broken_plot(result, path, **_):
        raise OutputError(f"{path}: cannot write (disk full)")
    monkeypatch.setattr(cs, "plot_run", broken_plot)
    err = error_of(["simulate", "robofish", "--duration", "0.02", "--out", old["csv"], "--plot", old["png"], *FAST])
    assert "disk full" in err


def test_outputs_are_replaced_together(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old a", encoding="utf-8")
    b.write_text("old b", encoding="utf-8")
    with pytest.raises(RobofishError):
        with rio.all_or_nothing():
            with rio.atomic_path(a) as tmp:
                tmp.write_text("new a", encoding="utf-8")
            assert a.read_text(encoding="utf-8") == "old a"  # not yet: the group decides at its end
            raise RobofishError("the second output failed")
    assert a.read_text(encoding="utf-8") == "old a" and b.read_text(encoding="utf-8") == "old b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]  # no temporary file left
    with rio.all_or_nothing():
        for p in (a, b):
            with rio.atomic_path(p) as tmp:
                tmp.write_text(f"new {p.stem}", encoding='utf-8')
    assert a.read_text(encoding="utf-8") == "new a" and b.read_text(encoding="utf-8") == "new b"


def test_a_rename_that_fails_midway_puts_the_old_files_back(tmp_path, monkeypatch):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old a", encoding="utf-8")
    b.write_text("old b", encoding="utf-8")
    real = os.replace

    def flaky(src, dst):
        if Path(dst) == b and ".b.txt." in str(src) and ".old-" not in str(src) and ".old-" not in str(dst):
            raise OSError(28, "No space left on device")
        return real(src, dst)
    monkeypatch.setattr(rio.os, "replace", flaky)
    with pytest.raises(OutputError, match="no output was replaced"):
        with rio.all_or_nothing():
            for p in (a, b):
                with rio.atomic_path(p) as tmp:
                    tmp.write_text(f"new {p.stem}", encoding='utf-8')
    assert a.read_text(encoding="utf-8") == "old a" and b.read_text(encoding="utf-8") == "old b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]
