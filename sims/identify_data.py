"""The data identification fits: CSV time series as ``robofish simulate`` writes them, manifests of
runs, and stated targets (a channel's mean or rate over a window); each channel's accuracy."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from ..errors import RobofishError
from ..io import read_yaml
from .identify_params import IdentifyError

#: default measurement accuracy per channel (residual scale).  Angles and rates: the paper's IMU
#: (yaw 2°, pitch/roll 1°, rates 0.5°/s).  Positions/speeds: not stated; our choice (vision tracking
#: ~1 cm, pressure depth ~5 mm, speeds 1 cm/s).
SIGMA = {"X": 0.01, "Y": 0.01, "Z": 0.005, "roll": 1.0, "pitch": 1.0, "yaw": 2.0,
         "Vx": 0.01, "Vy": 0.01, "Vz": 0.01, "wx": 0.5, "wy": 0.5, "wz": 0.5,
         "q0": 0.01, "q1": 0.01, "q2": 0.01, "q3": 0.01, "zeta1": 1.0, "zeta2": 1.0, "zeta3": 1.0}
ANGLES = {"roll", "pitch", "yaw"}


@dataclass
class Run:
    """One experiment: its commands and either a time series (CSV) or stated steady targets."""

    name: str
    commands: dict
    duration: float
    t: np.ndarray | None = None                      # data times (time series)
    data: dict = field(default_factory=dict)         # channel -> samples at t (NaN = missing)
    targets: dict = field(default_factory=dict)      # channel -> {value, sigma, window}
    schedule: list = field(default_factory=list)
    init: dict = field(default_factory=dict)         # pose keys (X .. wz), as --init
    sigma: dict = field(default_factory=dict)


def load_csv_run(path, commands: dict, channels=None, name=None, layout=None, **extra) -> Run:
    """A CSV like ``robofish simulate`` writes; ``channels`` (default: every known column) are fitted."""
    from ..io import read_csv

    path = Path(path)
    if not path.is_file():
        raise IdentifyError(f"{path}: no such data file")
    try:
        cols = read_csv(path)
    except RobofishError as e:
        raise IdentifyError(str(e)) from None
    if "t" not in cols:
        raise IdentifyError(f"{path}: missing column 't' (time in s); columns: {', '.join(cols)}")
    known = list(layout.channels) if layout is not None else list(SIGMA)
    if channels:
        missing = [c for c in channels if c not in cols]
        if missing:
            raise IdentifyError(f"{path}: missing column '{missing[0]}' (has: {', '.join(cols)})")
        unknown = [c for c in channels if c not in known]
        if unknown:
            raise IdentifyError(f"{path}: column '{unknown[0]}' is not an output channel of the model "
                                f"(channels: {', '.join(known)})")
    else:
        channels = [c for c in cols if c in known]
        if not channels:
            raise IdentifyError(f"{path}: no column matches a model channel ({', '.join(known)})")
    t = cols["t"]
    if len(t) < 2:
        raise IdentifyError(f"{path}: needs at least two data rows, has {len(t)}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0) or t[0] < 0:
        raise IdentifyError(f"{path}: column 't' must be finite, >= 0 and increasing")
    data = {c: cols[c] for c in channels}
    for c, v in data.items():
        if not np.isfinite(v).any():
            raise IdentifyError(f"{path}: column '{c}' has no finite value")
    return Run(name or path.stem, dict(commands), float(t[-1]), t=t, data=data, **extra)


def load_manifest(path, layout) -> list:
    """A YAML (or JSON) list of runs; see the module docstring and docs/calibration.md."""
    path = Path(path)
    from .. import schema

    raw = read_yaml(path, IdentifyError, schema.MANIFEST, "manifest")
    runs = raw.get("runs") if isinstance(raw, dict) else raw
    if not isinstance(runs, list) or not runs:
        raise IdentifyError(f"{path}: expected 'runs:' with a list of runs (csv + commands, or targets)")
    out = []
    for i, entry in enumerate(runs):
        where = f"{path}: run {i + 1}"
        if not isinstance(entry, dict):
            raise IdentifyError(f"{where}: must be a mapping (csv, commands, ...)")
        unknown = set(entry) - {"name", "csv", "commands", "channels", "targets", "duration", "schedule",
                                "init", "sigma"}
        if unknown:
            raise IdentifyError(f"{where}: unknown key '{sorted(unknown)[0]}'")
        out.append(_manifest_run(entry, path.parent, where, layout, i))
    return out


def _numbers(d, where, what) -> dict:
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise IdentifyError(f"{where}: '{what}' must be a mapping of NAME: number")
    try:
        return {str(k): float(v) for k, v in d.items()}
    except (TypeError, ValueError):
        raise IdentifyError(f"{where}: '{what}' values must be numbers") from None


def _manifest_run(entry, base: Path, where, layout, i) -> Run:
    commands = _numbers(entry.get("commands"), where, "commands")
    extra = dict(init=_numbers(entry.get("init"), where, "init"),
                 sigma=_numbers(entry.get("sigma"), where, "sigma"),
                 schedule=_manifest_schedule(entry.get("schedule"), where))
    if ("csv" in entry) == ("targets" in entry):
        raise IdentifyError(f"{where}: give exactly one of 'csv' (a time series) or 'targets' (stated values)")
    if "csv" in entry:
        run = load_csv_run(base / str(entry["csv"]), commands, entry.get("channels"), entry.get("name"),
                           layout, **extra)
        if "duration" in entry:
            raise IdentifyError(f"{where}: 'duration' comes from the CSV; remove it")
        check_schedule(run.schedule, run.duration, where)
        return run
    targets = {}
    if not isinstance(entry["targets"], dict) or not entry["targets"]:
        raise IdentifyError(f"{where}: 'targets' must map channels to {{value, sigma, window: [t0, t1]}}")
    for ch, spec in entry["targets"].items():
        w = f"{where}: target {ch}"
        if ch not in layout.channels:
            raise IdentifyError(f"{w}: unknown channel (channels: {', '.join(layout.channels)})")
        if not isinstance(spec, dict) or not {"value", "window"} <= set(spec):
            raise IdentifyError(f"{w}: needs 'value' and 'window: [t0, t1]' (and optionally 'sigma')")
        try:
            t0, t1 = (float(x) for x in spec["window"])
            value = float(spec["value"])
            sigma = float(spec.get("sigma", SIGMA.get(ch, 1.0)))
        except (TypeError, ValueError):
            raise IdentifyError(f"{w}: value, sigma and window must be numbers") from None
        if not 0 <= t0 < t1:
            raise IdentifyError(f"{w}: window [{t0:g}, {t1:g}] must satisfy 0 <= t0 < t1")
        if not sigma > 0:
            raise IdentifyError(f"{w}: sigma must be positive")
        kind = str(spec.get("kind", "mean"))
        if kind not in ("mean", "rate"):
            raise IdentifyError(f"{w}: kind must be 'mean' (channel mean over the window) or 'rate' "
                                f"(its change per second, e.g. Z -> climb rate)")
        targets[ch] = {"value": value, "sigma": sigma, "window": (t0, t1), "kind": kind}
    duration = float(entry.get("duration", max(s["window"][1] for s in targets.values())))
    if duration < max(s["window"][1] for s in targets.values()):
        raise IdentifyError(f"{where}: duration {duration:g} s ends before a target window")
    check_schedule(extra["schedule"], duration, where)
    return Run(str(entry.get("name", f"run{i + 1}")), commands, duration, targets=targets, **extra)


def check_schedule(schedule, duration, where) -> None:
    from ..validate import schedule_times
    schedule_times(schedule, duration, f"{where}: schedule", None, IdentifyError)


def _manifest_schedule(sched, where) -> list:
    if sched is None:
        return []
    if not isinstance(sched, list):
        raise IdentifyError(f"{where}: 'schedule' must be a list of {{t: s, NAME: value}}")
    out = []
    for e in sched:
        d = _numbers(e, where, "schedule")
        if "t" not in d:
            raise IdentifyError(f"{where}: every schedule entry needs a time 't'")
        t = d.pop("t")
        out.append((t, d))
    return out


def parse_run_args(groups, layout, channels=None) -> list:
    """``--run data.csv f=1 P3=15`` (repeatable) -> [Run]."""
    from ..commands import parse_assignments

    runs = []
    for g in groups or ():
        if not g:
            raise IdentifyError("--run needs a CSV file and its commands, e.g. --run fwd.csv f=1 P3=15")
        runs.append(load_csv_run(g[0], parse_assignments(g[1:], f"--run {g[0]}"), channels, layout=layout))
    return runs


def data_record_dt(runs, dt: float, default: float = 0.02) -> float:
    """The model's record interval that hits every data time of ``runs`` (a multiple of ``dt``):
    the data's smallest spacing if every time is a multiple of it, else ``default`` (the model is
    then interpolated linearly between its records)."""
    spacings = [float(np.min(np.diff(r.t))) for r in runs if r.t is not None and len(r.t) > 1]
    if not spacings:
        return default
    step = max(1, round(min(spacings) / dt)) * dt
    for r in runs:
        if r.t is not None and not np.allclose(r.t / step, np.round(r.t / step), rtol=0, atol=1e-6):
            return default
    return step
