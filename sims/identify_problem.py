"""The identification problem: scaled residuals r(θ) of every run for a batch of parameter vectors."""
from __future__ import annotations

import math

import numpy as np
from .identify_data import ANGLES, SIGMA, Run
from .identify_params import FitParam, IdentifyError

_PENALTY = 1e3  # residual (in sigmas) given to every sample of a diverged simulation


class Problem:
    """Residuals r(θ) of every run for a batch of parameter vectors θ (M, p), via ``run_batch``."""

    def __init__(self, assembly, runs, params, *, overrides=(), dt=1e-3, record_dt=0.02, sigma=None,
                 chunk_size=None, scheduler=None, underdetermined_ok=False):
        from ..commands import check_commands
        from ..batch import cached_layout

        if not runs:
            raise IdentifyError("no data: give --run CSV COMMANDS... or --manifest FILE")
        if not params:
            raise IdentifyError("no parameters to fit: give --group or --params")
        self.assembly, self.overrides = str(assembly), tuple(overrides)
        self.layout = cached_layout(self.assembly, self.overrides)  # the batches' own copy: loaded once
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
        from ..pose import apply_pose, rigid_body_name
        from ..simulator import Simulator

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
        from ..batch import run_batch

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


def start_points(problem: Problem, starts: int, seed, x0=None, explore: int = 0, progress=True) -> list:
    """The fits' starts: the given/default start (inside the bounds), then ``starts`` - 1 seeded random
    points; with ``explore`` = K, the best of K random points (their residuals in one batch)."""
    rng = np.random.default_rng(seed)
    first = np.clip(problem.default if x0 is None else np.asarray(x0, float), problem.lo, problem.hi)
    n_random = max(0, starts - 1)
    cands = problem.lo + rng.random((max(n_random, explore), len(first))) * (problem.hi - problem.lo)
    if explore and n_random:
        r = problem.residuals(cands, progress=progress)
        cands = cands[np.argsort(np.sum(r * r, axis=1))]
    return [first] + list(cands[:n_random])
