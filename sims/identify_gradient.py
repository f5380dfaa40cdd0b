"""Gradient identification: the residuals r(θ) and their exact Jacobian ∂r/∂θ from one run per data
set with forward sensitivities (:mod:`robofish.codegen.sensitivity`: the tangent system integrated
beside the RK4 step in C), then bounded least squares on them.

The model values a run is compared with are linear in the recorded outputs (interpolation to the
data times, a window's mean, a rate), so the same :meth:`Problem.predictions` maps the recorded
output sensitivities to the predictions' sensitivities; the residual's scale (1 / sigma) and the
angle wrapping (a shift) leave the derivative as it is."""
from __future__ import annotations

import math

import numpy as np
from robofish.sims.identify_params import IdentifyError
from robofish.sims.identify_problem import _PENALTY, Problem


class _Recorded:
    """What :meth:`Problem.predictions` reads of a run's result: ``t`` and ``res[channel]`` (T, M),
    here M = 1 + p: the channel, then its derivative by each θ."""

    def __init__(self, t, columns: dict):
        self.t, self._columns = t, columns

    def __getitem__(self, name):
        return self._columns[name]


def gradient_available(problem: Problem) -> str | None:
    """None if ``--method gradient`` can serve ``problem``, else why not (one phrase)."""
    from robofish.codegen.toolchain import c_compiler, missing_reason

    if c_compiler() is None:
        return f"{missing_reason()} (the sensitivities are compiled C)"
    L = problem.layout
    if L.discrete_blocks:
        name = L.discrete_blocks[0]
        return (f"sampled block {name} ({type(L.blocks[name]).__name__}): forward sensitivities through "
                "discrete updates are not generated")
    for name, b in L.blocks.items():
        if getattr(b, "native", True) is False or getattr(b, "external", False):
            return f"block {name} ({type(b).__name__}) runs Python code that cannot be compiled to C"
    return None


class GradientProblem:
    """r(θ) and J(θ) = ∂r/∂θ of a :class:`Problem`, one sensitivity run per data set."""

    def __init__(self, problem: Problem):
        from robofish.codegen import CodegenError
        from robofish.codegen.sensitivity import Sensitivities

        why = gradient_available(problem)
        if why:
            raise IdentifyError(f"--method gradient: {why}; use --method lsq")
        self.problem = P = problem
        L = P.layout
        self.index = [[L.param_decl(key)[0] + (idx or 0) for key, idx in p.slots] for p in P.params]
        self.channels = sorted({c for r in P.runs for c in list(r.data) + list(r.targets)})
        self.scale = np.array([L.channels[c][1] for c in self.channels])
        try:
            self.sens = Sensitivities(L, self.index, [L.channels[c][0] for c in self.channels])
        except CodegenError as e:
            raise IdentifyError(f"--method gradient: {e}; use --method lsq") from None
        self.every = int(round(P.record_dt / P.dt))
        self.evaluations = 0
        self._setup = [self._run_setup(r, i) for i, r in enumerate(P.runs)]

    def _signals(self, commands: dict, U) -> np.ndarray:
        L = self.problem.layout
        for k, v in commands.items():
            U[L.input_column[k]] = float(v)
        Y = np.zeros((1, L.y_size))
        L.inputs_to_signals(U[None, :], Y)
        return Y[0]

    def _run_setup(self, run, i):
        """(x0, segments) of one run: its initial state and its pieces of constant inputs."""
        P, L = self.problem, self.problem.layout
        x0 = L.initial_state().astype(float).copy()
        for key, value in (P._init[i] or {}).items():
            off, decl = L.state_decl(key)
            x0[off:off + decl.size] = value
        duration = math.ceil(run.duration / P.record_dt - 1e-9) * P.record_dt
        n_total = int(round(duration / P.dt))
        U = L.default_inputs().astype(float).copy()
        y = self._signals(run.commands, U)
        segments, step = [], 0
        for t, cmd in sorted(run.schedule or [], key=lambda e: e[0]):
            k = min(int(round(t / P.dt)), n_total)
            segments.append((k - step, y))
            step = k
            y = self._signals(cmd, U)
        segments.append((n_total - step, y))
        return x0, segments

    def _par(self, theta) -> np.ndarray:
        par = self.problem.layout.default_params().astype(float).copy()
        for cols, v in zip(self.index, theta):
            par[cols] = v
        return par

    def residuals_jacobian(self, theta):
        """(r (m,), J (m, p)) at θ; a diverged run gets the penalty residual and a zero Jacobian."""
        P = self.problem
        theta = np.asarray(theta, dtype=float)
        p = len(theta)
        par = self._par(theta)
        self.evaluations += 1
        rs, Js = [], []
        for run, (x0, segments) in zip(P.runs, self._setup):
            t, Y, dY, fail = self.sens.run(par, x0, segments, P.dt, self.every)
            cols = {}
            for j, c in enumerate(self.channels):
                cols[c] = np.concatenate([Y[:, j:j + 1], dY[:, j, :]], axis=1) * self.scale[j]
            pred = P.predictions(run, _Recorded(t, cols))
            r, J = [], []
            for c, d in run.data.items():
                ok = np.isfinite(d)
                diff = pred[c][0] - d
                if c in _angles():
                    diff = (diff + 180.0) % 360.0 - 180.0
                s = run.sigma.get(c, P.sigma.get(c, 1.0))
                r.append(diff[ok] / s)
                J.append(pred[c][1:, ok].T / s)
            for c, spec in run.targets.items():
                r.append((pred[c][0] - spec["value"]) / spec["sigma"])
                J.append(pred[c][1:, :].T / spec["sigma"])
            r, J = np.concatenate(r), np.concatenate(J).reshape(-1, p)
            bad = ~np.isfinite(r) | ~np.all(np.isfinite(J), axis=1)
            if fail is not None:
                bad[:] = True
            r[bad], J[bad] = _PENALTY, 0.0
            rs.append(r)
            Js.append(J)
        return np.concatenate(rs), np.concatenate(Js)


def _angles():
    from robofish.sims.identify_data import ANGLES
    return ANGLES


def gradient_fit(problem: Problem, starts=1, seed=0, x0=None, progress=True, max_nfev=100, explore=0,
                 gradient: GradientProblem | None = None) -> dict:
    """Bounded least squares (trust-region reflective) with the exact Jacobian, from ``starts``
    points (the given/default start, then seeded random ones, as :func:`least_squares_fit`)."""
    from scipy.optimize import least_squares
    from tqdm import tqdm

    G = GradientProblem(problem) if gradient is None else gradient
    rng = np.random.default_rng(seed)
    first = np.clip(problem.default if x0 is None else np.asarray(x0, float), problem.lo, problem.hi)
    n_random = max(0, starts - 1)
    cands = problem.lo + rng.random((max(n_random, explore), len(first))) * (problem.hi - problem.lo)
    if explore and n_random:
        r = problem.residuals(cands, progress=progress)
        cands = cands[np.argsort(np.sum(r * r, axis=1))]
    cache = {}
    bar = tqdm(desc="least squares (exact Jacobian)", unit="run", disable=not progress, leave=False)

    def evaluate(x):
        if "x" not in cache or not np.array_equal(cache["x"], x):
            cache["r"], cache["J"] = G.residuals_jacobian(x)
            cache["x"] = x.copy()
            bar.update(1)
        return cache

    fits = []
    for s in [first] + list(cands[:n_random]):
        sol = least_squares(lambda x: evaluate(x)["r"], s, jac=lambda x: evaluate(x)["J"],
                            bounds=(problem.lo, problem.hi), x_scale=problem.hi - problem.lo, method="trf",
                            max_nfev=max_nfev, xtol=1e-12, ftol=1e-14, gtol=1e-14)
        fits.append({"start": s, "x": sol.x, "cost": float(sol.cost), "nfev": int(sol.nfev),
                     "njev": int(sol.njev), "status": sol.message})
    bar.close()
    best = min(fits, key=lambda f: f["cost"])
    r, J = G.residuals_jacobian(best["x"])
    return {**best, "starts": fits, "residuals": r, "jacobian": J, "evaluations": G.evaluations}
