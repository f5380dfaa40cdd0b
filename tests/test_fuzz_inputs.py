"""Fuzz: mutated shipped YAML files and absurd CLI options end in exit 0 with a sensible result or in
exit 2 with one short line; never a traceback, a hang, or a changed output file.

The cases are drawn with a fixed seed.  Commands whose work is long (sweep, identify, report, bench,
export-fmu, view, scenario runs) have their work replaced by a marker: a bad input must be refused
before it, a good one may reach it.
"""
from __future__ import annotations

import math
import random
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from fuzzing import assert_clean, mutate, run

ROOT = Path(__file__).resolve().parent.parent
ASSEMBLIES = sorted((ROOT / "assemblies").glob("*.yaml"))
SCENARIOS = sorted((ROOT / "sims" / "scenarios").glob("*.yaml"))
SEED = 20261215
SENTINEL = "an earlier output\n"
SCHEDULE = "# commands over a 1 s run\n- {t: 0, f: 1.0, P3: 15}\n- {t: 0.4, O3: 20}\n- {t: 0.8, O3: -20, P3: 10}\n"
MANIFEST = ("runs:\n  - name: fwd\n    commands: {f: 1, P3: 15}\n    schedule: [{t: 1, O3: 10}]\n"
            "    targets:\n      Vx: {value: 0.02, sigma: 0.005, window: [1, 2]}\n")


class Reached(Exception):
    """The command passed validation and started its (here replaced) work."""


@pytest.fixture
def no_long_work(monkeypatch):
    """Replace the long work of each command by raising Reached."""
    import robofish.fmu_export.builder as builder
    import robofish.sims.bench as bench
    import robofish.sims.identify as identify
    import robofish.sims.report as report
    import robofish.sims.scenarios as scenarios
    import robofish.sims.sweep as sweep
    import robofish.web_viewer.app as app

    def reached(*a, **k):
        raise Reached()

    for mod, name in ((sweep, "run_parts"), (identify, "Problem"), (report, "run_all"), (bench, "run_bench"),
                      (builder, "build_fmu"), (app, "ViewerApp"), (scenarios, "run_scenario")):
        monkeypatch.setattr(mod, name, reached)


def run_guarded(argv, timeout=60):
    """run() that treats Reached as 'accepted' (exit 0)."""
    try:
        return run(argv, timeout)
    except Reached:
        return 0, "", ""


def outputs(tmp_path):
    """An existing CSV and plot that a failed run must leave as they are."""
    csv, png = tmp_path / "old.csv", tmp_path / "old.png"
    csv.write_text(SENTINEL, encoding="utf-8")
    png.write_text(SENTINEL, encoding="utf-8")
    return csv, png


def check_simulate_outputs(rc, csv, png, argv):
    if rc == 2:
        assert csv.read_text(encoding="utf-8") == SENTINEL and png.read_text(encoding="utf-8") == SENTINEL, f"{argv}: output changed"
        return
    head = csv.read_text(encoding="utf-8").splitlines()
    assert head[0].startswith("t,") and len(head) >= 2, argv
    data = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    assert np.all(np.diff(data[:, 0]) > 0), argv


# ------------------------------------------------------------------------------ YAML files
def test_mutated_assemblies(tmp_path):
    """Every shipped assembly, mutated (a copy of the whole folder, so `extends` still resolves)."""
    rng = random.Random(SEED)
    kinds = {}
    for src in ASSEMBLIES:
        for k in range(10):
            folder = tmp_path / f"{src.stem}-{k}"
            shutil.copytree(ROOT / "assemblies", folder, ignore=shutil.ignore_patterns("*.py", "__pycache__"))
            kind, text = mutate(src.read_text(encoding="utf-8"), rng)
            target = folder / src.name
            target.write_text(text, encoding="utf-8")
            csv, png = outputs(folder)
            if k % 3 == 0:  # a short run in numpy (no compile): CSV and plot, both kept if anything fails
                argv = ["simulate", target, "--backend", "numpy", "--duration", "0.02", "--record-dt", "0.01",
                        "--out", csv, "--quiet"]
                rc, _, err = run(argv)
                assert_clean(rc, err, argv)
                check_simulate_outputs(rc, csv, png, argv)
            else:
                argv = ["graph", target]
                rc, _, err = run(argv)
                assert_clean(rc, err, argv)
            kinds.setdefault(kind, []).append(rc)
    assert set(kinds) >= {"delete", "swap", "number", "empty", "truncate"}, kinds
    assert any(2 in v for v in kinds.values()) and any(0 in v for v in kinds.values())


def test_mutated_scenarios(tmp_path, no_long_work):
    rng = random.Random(SEED + 1)
    seen = set()
    for src in SCENARIOS:
        for k in range(10):
            p = tmp_path / f"{src.stem}-{k}.yaml"
            kind, text = mutate(src.read_text(encoding="utf-8"), rng)
            p.write_text(text, encoding="utf-8")
            argv = ["scenario", p, "--out", tmp_path / "out"]
            rc, _, err = run_guarded(argv)
            assert_clean(rc, err, argv)
            seen.add((kind, rc))
            assert not (tmp_path / "out").exists()
    assert {rc for _, rc in seen} == {0, 2}


def test_mutated_schedules(tmp_path):
    rng = random.Random(SEED + 2)
    csv, png = outputs(tmp_path)
    codes = []
    for k in range(20):
        p = tmp_path / f"s{k}.yaml"
        _, text = mutate(SCHEDULE, rng)
        p.write_text(text, encoding="utf-8")
        argv = ["simulate", "robofish", "--backend", "numpy", "--duration", "1", "--record-dt", "0.1",
                "--dt", "0.01", "--schedule", p, "--out", csv, "--quiet"] + (["--plot", png] if k % 4 == 0 else [])
        rc, _, err = run(argv)
        assert_clean(rc, err, argv)
        check_simulate_outputs(rc, csv, png, argv)
        if rc == 0:  # restore for the next case
            csv.write_text(SENTINEL, encoding="utf-8")
            png.write_text(SENTINEL, encoding="utf-8")
        codes.append(rc)
    assert 2 in codes and 0 in codes, codes


def test_mutated_manifests(tmp_path, no_long_work):
    rng = random.Random(SEED + 3)
    for k in range(12):
        p = tmp_path / f"m{k}.yaml"
        _, text = mutate(MANIFEST, rng)
        p.write_text(text, encoding="utf-8")
        argv = ["identify", "--assembly", "robofish", "--params", "hydro3.c_L1", "--manifest", p,
                "--quiet"]
        rc, _, err = run_guarded(argv)
        assert_clean(rc, err, argv)


# ------------------------------------------------------------------------------ CLI options
BAD_NUMBERS = ("nan", "inf", "-inf", "-5", "abc", "", "1e400", "9" * 30)


def _with(argv, option, value):
    """argv with ``option`` set to ``value`` (None: the option given without a value, at the end)."""
    out = list(argv)
    if option in out:
        i = out.index(option)
        del out[i:i + 2]
    return out + ([option] if value is None else [option, value])


SIMULATE = ["simulate", "robofish", "--backend", "numpy", "--duration", "0.1", "--dt", "0.01",
            "--record-dt", "0.05", "--quiet", "--cmd", "f=1", "P3=15"]
# (argv prefix, numeric options that take a positive number or a count)
COMMANDS = {
    "simulate": (SIMULATE, ["--duration", "--dt", "--record-dt", "--seed"]),
    "sweep": (["sweep", "robofish", "f=0.5:1:0.5", "--quiet"], ["--duration"]),
    "scenario": (["scenario", "forward", "--quiet"], ["--duration"]),
    "identify": (["identify", "--assembly", "robofish", "--params", "hydro3.c_L1", "--quiet"],
                 ["--dt", "--record-dt", "--starts", "--max-grid", "--seed", "--explore"]),
    "bench": (["bench", "--no-fmu", "--quick"], ["--n-large"]),
    "export-fmu": (["export-fmu", "robofish"], ["--dt", "--stop-time", "--step-size"]),
    "view": (["view", "robofish"], ["--port", "--fps", "--dt"]),
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_bad_numeric_options_are_refused_before_any_work(tmp_path, no_long_work, command):
    base, options = COMMANDS[command]
    base = _outputs_for(command, base, tmp_path)
    for opt in options:
        for value in BAD_NUMBERS + (None,):
            if value in ("-5",) and opt in ("--explore",):
                continue
            argv = _with(base, opt, value)
            rc, _, err = run_guarded(argv)
            assert_clean(rc, err, argv)
            assert rc == 2, f"robofish {' '.join(map(str, argv))} was accepted"
            assert opt in err, f"robofish {' '.join(map(str, argv))}: the error does not name {opt}: {err}"
        argv = base + [opt, "1", opt, "2"]
        rc, _, err = run_guarded(argv)
        assert rc == 2 and "given twice" in err, (argv, err)
    for file in tmp_path.iterdir():
        assert file.name in ("old.csv", "old.png", "data.csv"), f"{command}: wrote {file}"
        assert file.name == "data.csv" or file.read_text(encoding="utf-8") == SENTINEL, f"{command}: {file} changed"


def _outputs_for(command, base, tmp_path):
    csv, png = outputs(tmp_path)
    data = tmp_path / "data.csv"
    if command == "simulate":
        return base + ["--out", csv, "--plot", png]
    if command == "identify":
        t = np.arange(0, 2.01, 0.02)
        data.write_text("t,Vx\n" + "".join(f"{a:g},{0.01 * a:g}\n" for a in t), encoding="utf-8")
        return base + ["--run", data, "f=1", "P3=15", "--out", tmp_path / "fit.json", "--plot", png]
    if command in ("sweep", "scenario"):
        return base + ["--out", tmp_path / "out"]
    if command == "bench":
        return base + ["--json", tmp_path / "b.json", "--plot", png]
    if command == "export-fmu":
        return base + ["-o", tmp_path / "F.fmu"]
    return base


@pytest.mark.parametrize("option, values", [
    ("--out", ["", "{d}", "{d}/nodir/x.csv"]),
    ("--plot", ["{d}/p.txt", "{d}/p", "{d}/nodir/p.png", "{d}", "{d}/p.pgf"]),
    ("--schedule", ["{d}/missing.yaml", "{d}"]),
    ("--integrator", ["rk5", ""]),
    ("--backend", ["cuda"]),
    ("--cmd", ["f", "f=", "=1", "f=nan", "f=inf", "f=1e300", "P3=-1e9", "Q=1"]),
    ("--init", ["Z=nan", "Z=inf", "Z", "depth=1", "roll=abc"]),
    ("--set", ["hydro3.S=-1", "hydro3.S=nan", "hydro3", "nobody.x=1", "hydro3.S=1 kg"]),
])
def test_bad_simulate_options(tmp_path, option, values):
    csv, png = outputs(tmp_path)
    base = SIMULATE + ["--out", csv]
    for v in values:
        v = v.format(d=tmp_path)
        argv = _with(base, option, v)
        if option == "--cmd":
            argv = [a for a in argv if a not in ("f=1", "P3=15")]
        rc, _, err = run(argv)
        assert_clean(rc, err, argv)
        assert rc == 2, f"robofish {' '.join(map(str, argv))} was accepted"
        assert csv.read_text(encoding="utf-8") == SENTINEL and png.read_text(encoding="utf-8") == SENTINEL


def test_random_simulate_command_lines(tmp_path):
    """Random combinations of plausible and absurd values: clean exit, sensible CSV or untouched files."""
    rng = random.Random(SEED + 4)
    csv, png = outputs(tmp_path)
    values = {"--duration": ["0.05", "0.1", "0.02", "1e12", "0", "-1", "nan"],
              "--dt": ["0.01", "0.005", "0.02", "0.2", "1e-9", "0"],
              "--record-dt": ["0.01", "0.02", "0.05", "0.015", "0.5", "inf"],
              "--cmd": ["f=1", "P3=15", "f=6", "O3=-30", "P3=nan"],
              "--init": ["Z=0.5", "yaw=90", "Vx=0.1", "Z=1e308", "wz=inf"]}
    codes = []
    for _ in range(40):
        argv = ["simulate", "robofish", "--backend", "numpy", "--quiet", "--out", csv,
                "--plot", png]
        for opt, vals in values.items():
            if opt in ("--duration", "--dt") or rng.random() < 0.7:  # (the defaults would run 20 s)
                argv += [opt, rng.choice(vals)]
        rc, _, err = run(argv)
        assert_clean(rc, err, argv)
        check_simulate_outputs(rc, csv, png, argv)
        if rc == 0:
            data = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
            assert np.isfinite(data).all(), argv
            csv.write_text(SENTINEL, encoding="utf-8")
            png.write_text(SENTINEL, encoding="utf-8")
        codes.append(rc)
    assert 0 in codes and 2 in codes


@pytest.mark.parametrize("axis", ["f=nan", "f=0:5:1e-9", "f=0:inf:1", "f=", "=1", "f=1:0:0.1", "f=a,b", "f=0:1:0",
                                  "f=0:1:-0.1", "f=0:1", "f=0:5:0.01 P3=0:90:0.1"])
def test_bad_sweep_axes_are_refused_before_any_run(tmp_path, no_long_work, axis):
    argv = ["sweep", "robofish", *axis.split(), "--out", tmp_path / "out", "--quiet"]
    rc, _, err = run_guarded(argv)
    assert_clean(rc, err, argv)
    assert rc == 2 and not (tmp_path / "out").exists(), (argv, err)


@pytest.mark.parametrize("extra", ["--bounds hydro3.c_L1=nan:1", "--bounds hydro3.c_L1=1:0", "--grid-step nan",
                                   "--grid-step -1", "--sigma Vx=0", "--sigma Vx=nan", "--channels nope",
                                   "--params nobody.x", "--method grid --grid-step 1e-9",
                                   "--run {d}/missing.csv f=1", "--run", "--group caudal"])
def test_bad_identify_options_are_refused_before_any_simulation(tmp_path, no_long_work, extra):
    """(Commands of a run are checked by Problem itself, before its first simulation.)"""
    data = tmp_path / "data.csv"
    data.write_text("t,Vx\n" + "".join(f"{0.02 * k:g},{0.001 * k:g}\n" for k in range(101)), encoding="utf-8")
    argv = ["identify", "--params", "hydro3.c_L1", "--run", data, "f=1", "P3=15", "--quiet",
            *extra.format(d=data if "missing" not in extra else tmp_path).split()]
    if extra.startswith("--params"):
        argv = argv[:1] + argv[3:]
    rc, _, err = run_guarded(argv)
    assert_clean(rc, err, argv)
    assert rc == 2, (argv, err)
