"""Parameter identification (paper Section IV-A): fit a parameter group to motion data.

    robofish identify --group caudal --run fwd.csv f=1 P3=15 --method both --out fit.json --plot fit.png
    robofish identify --manifest runs.yaml --params hull.C_w[2] hull.C_v[2] --bounds hull.C_w[2]=0:0.5

Data are CSVs as ``robofish simulate`` writes them (a ``t`` column plus any subset of its channels),
one per run, each with the commands that produced it; or, for calibration against numbers stated in
a paper, a run with ``targets`` (a channel's mean over a time window, or with ``kind: rate`` its
change per second, e.g. Z -> climb rate) instead of a CSV.  Residuals are
(model - data) / sigma with sigma the sensor accuracy of each channel, so the cost is a chi-square and
the parameter covariance is cov = s² (JᵀJ)⁻¹ with s² = cost / (m - p).

Two methods: the paper's exhaustive grid (every combination, batched; step 0.1 for fin coefficients
and 0.05 for moment coefficients as in the paper, or coarser) and bounded least squares
(``scipy.optimize.least_squares``, trust-region reflective) from a few starts with a batched
finite-difference Jacobian.  ``both`` runs the grid and refines its best point by least squares.
"""
from __future__ import annotations

import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from robofish.errors import RobofishError
from robofish.io import read_yaml

# ------------------------------------------------------------------ the paper's groups and bounds
#: Table II: bounds of the hydrodynamic parameters (the same for both fin kinds)
TABLE_II = {"c_L1": (-1.0, 1.0), "c_L2": (-3.0, 3.0), "c_D0": (-1.0, 1.0), "c_D1": (-1.0, 1.0),
            "c_D2": (0.0, 3.0), "C_w": (0.0, 1.0), "C_v": (0.0, 1.0)}
#: the paper's grid intervals: 0.1 for fin lift/drag, 0.05 for moment-related coefficients
PAPER_STEP = {"c_L1": 0.1, "c_L2": 0.1, "c_D0": 0.1, "c_D1": 0.1, "c_D2": 0.1, "C_w": 0.05, "C_v": 0.05}
_FIN_COEFFS = ("c_L1", "c_L2", "c_D0", "c_D1", "c_D2")
#: Section IV-A's five groups; the two pectorals share their coefficients (tied with '+')
GROUPS = {
    "pectoral": [f"hydro1.{c}+hydro2.{c}" for c in _FIN_COEFFS],
    "caudal": [f"hydro3.{c}" for c in _FIN_COEFFS],
    "roll": ["hull.C_w[0]", "hull.C_v[0]"],
    "pitch": ["hull.C_w[1]", "hull.C_v[1]"],
    "yaw": ["hull.C_w[2]", "hull.C_v[2]"],
}
#: default measurement accuracy per channel (residual scale).  Angles and rates: the paper's IMU
#: (yaw 2°, pitch/roll 1°, rates 0.5°/s).  Positions/speeds: not stated; our choice (vision tracking
#: ~1 cm, pressure depth ~5 mm, speeds 1 cm/s).
SIGMA = {"X": 0.01, "Y": 0.01, "Z": 0.005, "roll": 1.0, "pitch": 1.0, "yaw": 2.0,
         "Vx": 0.01, "Vy": 0.01, "Vz": 0.01, "wx": 0.5, "wy": 0.5, "wz": 0.5,
         "q0": 0.01, "q1": 0.01, "q2": 0.01, "q3": 0.01, "zeta1": 1.0, "zeta2": 1.0, "zeta3": 1.0}
ANGLES = {"roll", "pitch", "yaw"}
_PENALTY = 1e3  # residual (in sigmas) given to every sample of a diverged simulation


class IdentifyError(RobofishError):
    """Bad identification input: data files, manifests, parameters, bounds."""


# --------------------------------------------------------------------------------- parameters
_KEY = re.compile(r"^([A-Za-z_]\w*)\.([A-Za-z_]\w*)(?:\[(\d+)\])?$")


@dataclass
class FitParam:
    """One fitted number, written to one or more tied parameter slots ``block.param[index]``."""

    name: str
    slots: list          # [(block.param, index or None)]
    lo: float
    hi: float
    step: float

    @property
    def coeff(self) -> str:
        return self.slots[0][0].split(".", 1)[1]


def _default_bounds(pname: str):
    return TABLE_II.get(pname)


def parse_params(specs, layout, bounds=None, steps=None, default_step=None) -> list:
    """``['hydro1.c_L1+hydro2.c_L1', 'hull.C_w[2]']`` -> [FitParam]; bounds {name: (lo, hi)}."""
    bounds = dict(bounds or {})
    steps = dict(steps or {})
    out = []
    for spec in specs:
        slots = []
        for part in str(spec).split("+"):
            m = _KEY.match(part.strip())
            if not m:
                raise IdentifyError(f"parameter '{part}': expected block.param or block.param[i]")
            key = f"{m.group(1)}.{m.group(2)}"
            try:
                _, decl = layout.param_decl(key)
            except RobofishError as e:
                raise IdentifyError(f"parameter '{part}': {e}") from None
            idx = None if m.group(3) is None else int(m.group(3))
            if idx is None and decl.size != 1:
                raise IdentifyError(f"parameter '{part}' has {decl.size} components: write {key}[0] .. "
                                    f"{key}[{decl.size - 1}]")
            if idx is not None and idx >= decl.size:
                raise IdentifyError(f"parameter '{part}': index {idx} out of range (size {decl.size})")
            slots.append((key, idx))
        name = str(spec).strip()
        pname = slots[0][0].split(".", 1)[1]
        # a tied parameter's bounds/step may be given under any of its slots
        aliases = [name] + [k if i is None else f"{k}[{i}]" for k, i in slots]
        alias = next((a for a in aliases if a in bounds), None)
        step_alias = next((a for a in aliases if a in steps), None)
        if alias is not None:
            lo, hi = bounds.pop(alias)
        elif _default_bounds(pname) is not None:
            lo, hi = _default_bounds(pname)
        else:
            raise IdentifyError(f"parameter '{name}' has no Table II bounds: give --bounds {name}=LO:HI")
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise IdentifyError(f"bounds of '{name}' must be finite numbers, got {lo}:{hi}")
        if lo >= hi:
            raise IdentifyError(f"bounds of '{name}': low {lo:g} must be below high {hi:g}")
        p_lo, p_hi = layout.param_decl(slots[0][0])[1].bounds
        if (p_lo is not None and lo < p_lo) or (p_hi is not None and hi > p_hi):
            raise IdentifyError(f"bounds of '{name}' [{lo:g}, {hi:g}] leave the parameter's physical range "
                                f"[{p_lo if p_lo is not None else '-inf'}, {p_hi if p_hi is not None else 'inf'}]")
        step = steps.pop(step_alias) if step_alias else (default_step or PAPER_STEP.get(pname, (hi - lo) / 10))
        if not step > 0:
            raise IdentifyError(f"grid step of '{name}' must be positive, got {step}")
        out.append(FitParam(name, slots, float(lo), float(hi), float(step)))
    for left in (bounds, steps):
        if left:
            raise IdentifyError(f"bounds/step given for '{next(iter(left))}', which is not fitted "
                                f"(fitted: {', '.join(p.name for p in out)})")
    return out


def parse_ranges(items, what="--bounds") -> dict:
    """['hydro3.c_L1=0:2'] -> {'hydro3.c_L1': (0.0, 2.0)}."""
    out = {}
    for item in items or ():
        name, sep, rng = str(item).rpartition("=")
        lo, sep2, hi = rng.partition(":")
        try:
            if not sep or not sep2:
                raise ValueError
            out[name.strip()] = (float(lo), float(hi))
        except ValueError:
            raise IdentifyError(f"{what} {item}: expected NAME=LOW:HIGH (e.g. hydro3.c_L1=-1:1)") from None
    return out


def parse_steps(items) -> tuple:
    """['0.2'] -> (0.2, {}); ['hull.C_w[2]=0.1'] -> (None, {...})."""
    default, per = None, {}
    for item in items or ():
        name, sep, val = str(item).rpartition("=")
        try:
            v = float(val)
        except ValueError:
            raise IdentifyError(f"--grid-step {item}: expected a number or NAME=NUMBER") from None
        if sep:
            per[name] = v
        else:
            default = v
    return default, per


# ---------------------------------------------------------------------------------- the data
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
    from robofish.io import read_csv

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
    from robofish import schema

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
        _check_schedule(run.schedule, run.duration, where)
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
    _check_schedule(extra["schedule"], duration, where)
    return Run(str(entry.get("name", f"run{i + 1}")), commands, duration, targets=targets, **extra)


def _check_schedule(schedule, duration, where) -> None:
    from robofish.validate import schedule_times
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
    from robofish.commands import parse_assignments

    runs = []
    for g in groups or ():
        if not g:
            raise IdentifyError("--run needs a CSV file and its commands, e.g. --run fwd.csv f=1 P3=15")
        runs.append(load_csv_run(g[0], parse_assignments(g[1:], f"--run {g[0]}"), channels, layout=layout))
    return runs


# --------------------------------------------------------------------------------- the problem
class Problem:
    """Residuals r(θ) of every run for a batch of parameter vectors θ (M, p), via ``run_batch``."""

    def __init__(self, assembly, runs, params, *, overrides=(), dt=1e-3, record_dt=0.02, sigma=None,
                 chunk_size=None, scheduler=None, underdetermined_ok=False):
        from robofish.assembly import load_layout
        from robofish.commands import check_commands

        if not runs:
            raise IdentifyError("no data: give --run CSV COMMANDS... or --manifest FILE")
        if not params:
            raise IdentifyError("no parameters to fit: give --group or --params")
        self.assembly, self.overrides = str(assembly), tuple(overrides)
        self.layout = load_layout(self.assembly, list(self.overrides))
        self.runs, self.params = runs, params
        self.dt, self.record_dt = float(dt), float(record_dt)
        self.chunk_size, self.scheduler = chunk_size, scheduler
        self.sigma = {**SIGMA, **(sigma or {})}
        self.evaluations = 0
        for r in runs:
            check_commands(r.commands, self.layout.diagram.inputs, where=f"run {r.name}: ")
            for c in list(r.data) + list(r.targets):
                if c not in self.layout.channels:
                    raise IdentifyError(f"run {r.name}: '{c}' is not an output channel of {self.assembly}")
        defaults = self.layout.default_params()
        self.base = {}
        for p in params:
            for key, _ in p.slots:
                off, decl = self.layout.param_decl(key)
                self.base[key] = defaults[off:off + decl.size].copy()
        self.default = np.array([self._read_default(p) for p in params])
        self.lo = np.array([p.lo for p in params])
        self.hi = np.array([p.hi for p in params])
        self._init = [self._init_states(r.init) for r in runs]
        self.m = len(self.residuals(self.default[None, :], progress=False)[0])
        if self.m < len(params) and not underdetermined_ok:
            raise IdentifyError(f"{self.m} data values cannot determine {len(params)} parameters")

    def _read_default(self, p: FitParam) -> float:
        key, idx = p.slots[0]
        return float(self.base[key][0 if idx is None else idx])

    def _init_states(self, pose: dict):
        if not pose:
            return None
        from robofish.pose import apply_pose, rigid_body_name
        from robofish.simulator import Simulator

        sim = Simulator(self.layout, batch=1, backend="numpy")
        apply_pose(sim, pose)
        body = rigid_body_name(self.layout)
        return {f"{body}.{s}": sim.state(f"{body}.{s}")[0] for s in ("position", "q", "V", "omega")}

    def members(self, thetas) -> list:
        """Parameter vectors -> run_batch member dicts (tied slots all get the value)."""
        out = []
        for th in np.atleast_2d(thetas):
            m = {}
            for p, v in zip(self.params, th):
                for key, idx in p.slots:
                    if idx is None:
                        m[key] = float(v)
                    else:
                        vec = np.array(m.get(key, self.base[key]), dtype=float)
                        vec[idx] = v
                        m[key] = vec
            out.append(m)
        return out

    def simulate(self, run: Run, thetas, progress=False):
        from robofish.sims.runner import run_batch

        members = [{**run.commands, **m} for m in self.members(thetas)]
        duration = math.ceil(run.duration / self.record_dt - 1e-9) * self.record_dt
        try:
            return run_batch(self.assembly, members, duration, dt=self.dt, record_dt=self.record_dt,
                             channels=sorted(set(run.data) | set(run.targets)), schedule=run.schedule or None,
                             init=self._init[self.runs.index(run)], overrides=self.overrides,
                             chunk_size=self.chunk_size,
                             scheduler=self.scheduler, progress=progress)
        except ValueError as e:  # a parameter outside a block's physical bounds
            raise IdentifyError(f"run {run.name}: {e}") from None

    def predictions(self, run: Run, res) -> dict:
        """Model values matching each data value of ``run``: channel -> (M, n)."""
        out = {}
        for c, d in run.data.items():
            sim = res[c]  # (T, M)
            out[c] = np.stack([np.interp(run.t, res.t, sim[:, b]) for b in range(sim.shape[1])])
        for c, spec in run.targets.items():
            t0, t1 = spec["window"]
            if spec.get("kind", "mean") == "rate":  # e.g. Z -> inertial vertical speed
                ends = np.stack([np.interp([t0, t1], res.t, res[c][:, b]) for b in range(res[c].shape[1])])
                out[c] = ((ends[:, 1] - ends[:, 0]) / (t1 - t0))[:, None]
                continue
            sel = (res.t >= t0 - 1e-9) & (res.t <= t1 + 1e-9)
            out[c] = res[c][sel].mean(axis=0)[:, None]
        return out

    def _scaled(self, run: Run, pred: dict) -> np.ndarray:
        parts = []
        for c, d in run.data.items():
            diff = pred[c] - d[None, :]
            if c in ANGLES:
                diff = (diff + 180.0) % 360.0 - 180.0
            diff = diff[:, np.isfinite(d)]
            parts.append(diff / run.sigma.get(c, self.sigma.get(c, 1.0)))
        for c, spec in run.targets.items():
            parts.append((pred[c] - spec["value"]) / spec["sigma"])
        return np.concatenate(parts, axis=1)

    def residuals(self, thetas, progress=False) -> np.ndarray:
        """(M, m) scaled residuals; a diverged member gets a large finite penalty."""
        thetas = np.atleast_2d(thetas)
        self.evaluations += len(thetas)
        rows = []
        for run in self.runs:
            res = self.simulate(run, thetas, progress)
            r = self._scaled(run, self.predictions(run, res))
            r[~np.isfinite(r)] = _PENALTY
            for f in res.failures:
                r[f.member] = _PENALTY
            rows.append(r)
        return np.concatenate(rows, axis=1)


# ---------------------------------------------------------------------------------- the methods
def check_grid_size(params, max_points: int) -> None:
    """Count the grid's points from the bounds and steps (before building it, before any simulation)."""
    n = math.prod(math.floor((p.hi - p.lo) / p.step + 1e-6) + 1 for p in params)
    if n > max_points:
        raise IdentifyError(f"the grid has {n:.4g} points (> --max-grid {max_points}); use a coarser "
                            f"--grid-step, fewer parameters or narrower --bounds")


def grid_search(problem: Problem, max_points=20000, progress=True, batch=512) -> dict:
    """The paper's exhaustive search: every combination of the per-parameter grids."""
    check_grid_size(problem.params, max_points)
    axes = [np.round(np.arange(p.lo, p.hi + p.step * 1e-6, p.step), 10) for p in problem.params]
    n = int(np.prod([len(a) for a in axes]))
    points = np.array(list(itertools.product(*axes)))
    cost = np.empty(n)
    from tqdm import tqdm

    with tqdm(total=n, desc="grid", unit="pt", disable=not progress, leave=False) as bar:
        for a in range(0, n, batch):
            r = problem.residuals(points[a:a + batch])
            cost[a:a + batch] = 0.5 * np.sum(r * r, axis=1)
            bar.update(len(r))
    best = int(np.argmin(cost))
    return {"x": points[best], "cost": float(cost[best]), "points": points, "costs": cost, "axes": axes}


def _jacobian(problem: Problem, x, r0=None):
    """Forward differences, all p perturbations in one batch (stepping inward at an upper bound)."""
    h = 1e-4 * (problem.hi - problem.lo)
    h = np.where(x + h > problem.hi, -h, h)
    pts = x[None, :] + np.diag(h)
    if r0 is None:
        r0 = problem.residuals(x[None, :])[0]
    R = problem.residuals(pts)
    return (R - r0[None, :]).T / h[None, :]


def least_squares_fit(problem: Problem, starts=3, seed=0, x0=None, progress=True, max_nfev=60,
                      explore=0) -> dict:
    """Bounded least squares from ``starts`` points: the given/default start, then seeded random
    ones; with ``explore`` = K, the random starts are the best of K random points (one batch)."""
    from scipy.optimize import least_squares
    from tqdm import tqdm

    rng = np.random.default_rng(seed)
    first = np.clip(problem.default if x0 is None else np.asarray(x0, float), problem.lo, problem.hi)
    n_random = max(0, starts - 1)
    cands = problem.lo + rng.random((max(n_random, explore), len(first))) * (problem.hi - problem.lo)
    if explore and n_random:
        r = problem.residuals(cands, progress=progress)
        cands = cands[np.argsort(np.sum(r * r, axis=1))]
    points = [first] + list(cands[:n_random])
    fits = []
    bar = tqdm(desc="least squares", unit="sim", disable=not progress, leave=False)
    cache = {}

    def fun(x):
        r = problem.residuals(x[None, :])[0]
        cache["x"], cache["r"] = x.copy(), r
        bar.update(1)
        return r

    def jac(x):
        r0 = cache["r"] if "x" in cache and np.array_equal(cache["x"], x) else None
        bar.update(len(x))
        return _jacobian(problem, x, r0)

    for s in points:
        sol = least_squares(fun, s, jac=jac, bounds=(problem.lo, problem.hi), x_scale=problem.hi - problem.lo,
                            method="trf", max_nfev=max_nfev, xtol=1e-8, ftol=1e-10, gtol=1e-10)
        fits.append({"start": s, "x": sol.x, "cost": float(sol.cost), "nfev": int(sol.nfev),
                     "status": sol.message})
    bar.close()
    best = min(fits, key=lambda f: f["cost"])
    return {**best, "starts": fits}


def uncertainty(problem: Problem, x) -> dict:
    """cov = s² (JᵀJ)⁻¹ at ``x`` (J of the sigma-scaled residuals), with s² = Σr² / (m - p)."""
    r = problem.residuals(x[None, :])[0]
    J = _jacobian(problem, x, r)
    m, p = J.shape
    dof = max(m - p, 1)
    # with no redundancy (m <= p) the residual says nothing about the noise: trust the given sigmas
    s2 = float(r @ r / dof) if m > p else 1.0
    JtJ = J.T @ J
    cond = float(np.linalg.cond(JtJ)) if p else 0.0
    cov = s2 * np.linalg.pinv(JtJ, rcond=1e-12)
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    d = np.where(std > 0, std, 1.0)
    return {"residuals": r, "jacobian": J, "s2": s2, "dof": dof, "cov": cov, "std": std,
            "corr": cov / np.outer(d, d), "cond": cond, "identifiable": bool(m >= p and cond < 1e12)}


def identify(problem: Problem, method="lsq", starts=3, seed=0, max_points=20000, progress=True,
             max_nfev=60, explore=0) -> dict:
    """Run the chosen method(s); returns a JSON-ready report (see :func:`report_dict`)."""
    if method not in ("grid", "lsq", "both"):
        raise IdentifyError(f"unknown method '{method}' (grid, lsq or both)")
    grid = lsq = None
    if method in ("grid", "both"):
        grid = grid_search(problem, max_points, progress)
    if method in ("lsq", "both"):
        x0 = grid["x"] if grid is not None else None
        lsq = least_squares_fit(problem, starts if grid is None else 1, seed, x0, progress, max_nfev,
                                explore if grid is None else 0)
    best = lsq if lsq is not None else grid
    unc = uncertainty(problem, np.asarray(best["x"], float))
    return report_dict(problem, method, best, grid, lsq, unc)


def report_dict(problem, method, best, grid, lsq, unc) -> dict:
    x = np.asarray(best["x"], float)
    params = []
    for i, p in enumerate(problem.params):
        tb = TABLE_II.get(p.coeff.split("[")[0])
        params.append({
            "name": p.name, "slots": [f"{k}[{j}]" if j is not None else k for k, j in p.slots],
            "value": float(x[i]), "start": float(problem.default[i]),
            # a std only where the data determine the parameters; else the pseudo-inverse's, marked so
            "std": float(unc["std"][i]) if unc["identifiable"] else None,
            "std_pseudo_inverse": None if unc["identifiable"] else float(unc["std"][i]),
            "bounds": [p.lo, p.hi], "table_ii": list(tb) if tb else None,
            "at_bound": bool(np.isclose(x[i], p.lo, atol=1e-6 * (p.hi - p.lo))
                             or np.isclose(x[i], p.hi, atol=1e-6 * (p.hi - p.lo))),
            "beyond_table_ii": (None if not tb else float(max(tb[0] - x[i], x[i] - tb[1], 0.0))),
        })
    fit_runs = _run_summaries(problem, x)
    out = {"assembly": problem.assembly, "overrides": list(problem.overrides), "method": method,
           "params": params, "cost": float(0.5 * unc["residuals"] @ unc["residuals"]),
           "n_residuals": int(len(unc["residuals"])), "dof": unc["dof"], "s2": unc["s2"],
           "condition_JtJ": unc["cond"], "identifiable": unc["identifiable"],
           "correlation": np.round(unc["corr"], 4).tolist(), "runs": fit_runs,
           "simulations": problem.evaluations}
    if grid is not None:
        out["grid"] = {"x": [float(v) for v in grid["x"]], "cost": grid["cost"], "points": len(grid["costs"]),
                       "steps": [p.step for p in problem.params]}
    if lsq is not None:
        out["least_squares"] = {"x": [float(v) for v in lsq["x"]], "cost": lsq["cost"],
                                "starts": [{"start": [float(v) for v in f["start"]], "x": [float(v) for v in f["x"]],
                                            "cost": f["cost"], "nfev": f["nfev"]} for f in lsq["starts"]]}
    return out


def _run_summaries(problem: Problem, x) -> list:
    out = []
    for run in problem.runs:
        res = problem.simulate(run, np.stack([problem.default, x]))
        pred = problem.predictions(run, res)
        entry = {"name": run.name, "commands": run.commands, "channels": {}}
        for c, d in run.data.items():
            ok = np.isfinite(d)
            def rms(m):
                diff = m[ok] - d[ok]
                if c in ANGLES:
                    diff = (diff + 180.0) % 360.0 - 180.0
                return float(np.sqrt(np.mean(diff ** 2)))
            entry["channels"][c] = {"rms_start": rms(pred[c][0]), "rms_fit": rms(pred[c][1]),
                                    "sigma": run.sigma.get(c, problem.sigma.get(c, 1.0))}
        for c, spec in run.targets.items():
            entry["channels"][c] = {"target": spec["value"], "sigma": spec["sigma"], "window": list(spec["window"]),
                                    "model_start": float(pred[c][0, 0]), "model_fit": float(pred[c][1, 0])}
        out.append(entry)
    return out


def plot_fit(problem: Problem, report: dict, path) -> None:
    """Data vs the model at the start and at the fit, one panel per (run, channel) time series; the
    title says the assembly, each run's commands (and schedule) and the fitted values."""
    from robofish.plots import command_text, depth_axis, new_figure, save_figure

    x = np.array([p["value"] for p in report["params"]])
    panels = [(run, c) for run in problem.runs for c in run.data] + \
             [(run, c) for run in problem.runs for c in run.targets]
    ncol = min(3, len(panels))
    nrow = math.ceil(len(panels) / ncol)
    fig = new_figure((4.6 * ncol, 3.0 * nrow + 0.9))
    axes = fig.subplots(nrow, ncol, squeeze=False)
    sims = {run.name: problem.simulate(run, np.stack([problem.default, x])) for run in problem.runs}
    for ax, (run, c) in zip(axes.ravel(), panels):
        res = sims[run.name]
        ax.plot(res.t, res[c][:, 0], color="0.6", lw=1, label="start")
        ax.plot(res.t, res[c][:, 1], color="C3", lw=1.2, label="fit")
        if c in run.data:
            ax.plot(run.t, run.data[c], ".", ms=2, color="C0", label="data")
        else:
            spec = run.targets[c]
            ax.hlines(spec["value"], *spec["window"], color="C0", lw=2, label="target")
            ax.axhspan(spec["value"] - spec["sigma"], spec["value"] + spec["sigma"], color="C0", alpha=0.15)
        ax.set_title(f"{run.name}: {c}", fontsize=9)
        if c == "Z":
            depth_axis(ax, label="depth Z [m]")
        ax.set_xlabel("t [s]", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    axes.ravel()[0].legend(fontsize=7)
    import textwrap

    inputs = problem.layout.diagram.inputs
    runs = "; ".join(f"{run.name}: {command_text(run.commands, inputs, run.schedule)}" for run in problem.runs)
    fitted = ", ".join(f"{p['name']} = {p['value']:.3g}" + (f" ± {p['std']:.2g}" if p["std"] is not None else "")
                       for p in report["params"])
    fig.suptitle(textwrap.fill(f"{problem.assembly} — {runs}", 60 * ncol) + "\nfit: "
                 + textwrap.fill(fitted, 60 * ncol), fontsize=8)
    save_figure(fig, path)


def format_report(report: dict) -> str:
    lines = [f"{'parameter':32s} {'fit':>10s} {'± std':>9s} {'start':>8s}  bounds"]
    for p in report["params"]:
        flag = "  (at bound)" if p["at_bound"] else ""
        if p["beyond_table_ii"]:
            flag += f"  ({p['beyond_table_ii']:.3g} beyond Table II)"
        std = f"{p['std']:9.2g}" if p["std"] is not None else f"{'n/a':>9s}"
        lines.append(f"{p['name']:32s} {p['value']:10.4g} {std} {p['start']:8.3g}  "
                     f"[{p['bounds'][0]:g}, {p['bounds'][1]:g}]{flag}")
    lines.append(f"cost ½Σr² = {report['cost']:.4g} over {report['n_residuals']} residuals, "
                 f"s² = {report['s2']:.3g} (1 = fits to the stated accuracy), cond(JᵀJ) = "
                 f"{report['condition_JtJ']:.2g}{'' if report['identifiable'] else ' - NOT identifiable'}")
    for run in report["runs"]:
        for c, v in run["channels"].items():
            if "target" in v:
                lines.append(f"  {run['name']}: {c} target {v['target']:.4g} ± {v['sigma']:.2g}, model "
                             f"{v['model_start']:.4g} -> {v['model_fit']:.4g}")
            else:
                lines.append(f"  {run['name']}: {c} rms {v['rms_start']:.4g} -> {v['rms_fit']:.4g} "
                             f"(sigma {v['sigma']:g})")
    if "grid" in report:
        lines.append(f"grid: {report['grid']['points']} points, best cost {report['grid']['cost']:.4g} at "
                     + ", ".join(f"{v:.4g}" for v in report["grid"]["x"]))
    lines.append(f"{report['simulations']} simulations")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------ CLI
def add_arguments(p):
    from robofish import validate as V

    p.add_argument("--assembly", default="robofish", help="assembly YAML or shipped name (default robofish)")
    p.add_argument("--run", nargs="+", action="append", metavar="ARG",
                   help="a data CSV and its commands, e.g. --run fwd.csv f=1 P3=15 (repeatable)")
    p.add_argument("--manifest", metavar="FILE.yaml", type=V.input_file, help="runs (csv + commands, or stated targets)")
    p.add_argument("--group", choices=sorted(GROUPS), help="one of the paper's five parameter groups")
    p.add_argument("--params", nargs="+", default=[], metavar="KEY",
                   help="parameters to fit: block.param, block.param[i], tied with '+'")
    p.add_argument("--bounds", nargs="+", default=[], metavar="NAME=LO:HI", help="override Table II bounds")
    p.add_argument("--channels", nargs="+", metavar="NAME", help="CSV columns to fit (default: all known)")
    p.add_argument("--sigma", nargs="+", default=[], metavar="NAME=S", help="channel accuracies (residual scale)")
    p.add_argument("--method", choices=("grid", "lsq", "both"), default="lsq",
                   help="grid (the paper's exhaustive search), lsq (bounded least squares) or both")
    p.add_argument("--grid-step", nargs="+", default=[], metavar="STEP",
                   help="grid step for all parameters, or NAME=STEP (default: the paper's 0.1 / 0.05)")
    p.add_argument("--max-grid", type=V.integer(1, 10**7), default=20000, help="refuse grids larger than this (default 20000)")
    p.add_argument("--starts", type=V.integer(1, 1000), default=3, help="least-squares starts (default 3)")
    p.add_argument("--explore", type=V.integer(0, 100_000), default=0, metavar="K",
                   help="pick the random starts as the best of K random points (one batch)")
    p.add_argument("--seed", type=V.integer(0, 2**63 - 1), default=0, help="seed of the random starts")
    p.add_argument("--set", nargs="*", action="extend", default=[], metavar="block.param=V", help="fixed parameter overrides")
    p.add_argument("--dt", type=V.positive, default=1e-3)
    p.add_argument("--record-dt", type=V.positive, default=0.02, help="model sampling before interpolation [s]")
    p.add_argument("--out", metavar="FIT.json", type=V.output_file(), help="write the fit as JSON")
    p.add_argument("--plot", metavar="FIT.png", type=V.figure_file, help="plot data vs model at the start and at the fit")
    p.add_argument("--scheduler", help="run the batches on dask: 'local' (a LocalCluster here) or tcp://host:port "
                   "(default: in-process, both cores)")
    p.add_argument("--quiet", action="store_true")


def run(args) -> int:
    from robofish.assembly import load_layout
    from robofish.commands import parse_assignments
    from robofish.io import all_or_nothing, atomic_path
    from robofish.validate import UsageError, finite_values, run_times

    if args.out and args.plot and Path(args.out).resolve() == Path(args.plot).resolve():
        raise UsageError(f"--plot {args.plot} is the same file as --out")
    if bool(args.group) == bool(args.params):
        raise IdentifyError("give exactly one of --group (pectoral, caudal, roll, pitch, yaw) or --params")
    layout = load_layout(args.assembly, args.set)
    runs = parse_run_args(args.run, layout, args.channels)
    if args.manifest:
        runs += load_manifest(args.manifest, layout)
    default_step, steps = parse_steps(args.grid_step)
    params = parse_params(GROUPS[args.group] if args.group else args.params, layout,
                          parse_ranges(args.bounds), steps, default_step)
    if not runs:
        raise UsageError("no data: give --run DATA.csv NAME=VALUE ... or --manifest FILE.yaml")
    if args.method in ("grid", "both"):
        check_grid_size(params, args.max_grid)
    sigma = parse_assignments(args.sigma, "--sigma")
    finite_values(sigma, "--sigma")
    for k, v in sigma.items():
        if not v > 0:
            raise UsageError(f"--sigma {k}={v:g}: an accuracy must be > 0")
    for run_ in runs:
        _check_schedule(run_.schedule, run_.duration, f"run {run_.name}")
        run_times(run_.duration, args.dt, args.record_dt, names=(f"run {run_.name}'s duration", "--dt", "--record-dt"))
    problem = Problem(args.assembly, runs, params, overrides=args.set, dt=args.dt, record_dt=args.record_dt,
                      sigma=sigma, scheduler=args.scheduler)
    report = identify(problem, args.method, args.starts, args.seed, args.max_grid, progress=not args.quiet,
                      explore=args.explore)
    with all_or_nothing():  # the JSON and the plot replace the old ones together, or neither does
        if args.out:
            with atomic_path(args.out) as tmp:
                tmp.write_text(json.dumps(report, indent=1), encoding="utf-8")
        if args.plot:
            plot_fit(problem, report, args.plot)
    if not args.quiet:
        print(format_report(report))
        for path in (args.out, args.plot):
            if path:
                print(f"wrote {path}")
    return 0
