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
from .identify_params import IdentifyError
from .identify_problem import _PENALTY, Problem, start_points


class _Recorded:
    """What :meth:`Problem.predictions` reads of a run's result: ``t`` and ``res[channel]`` (T, M),
    here M = 1 + p: the channel, then its derivative by each θ."""

    def __init__(self, t, columns: dict):
        self.t, self._columns = t, columns

    def __getitem__(self, name):
        return self._columns[name]


def gradient_available(problem: Problem) -> str | None:
    """None if ``--method gradient`` can serve ``problem``, else why not (one phrase)."""
    from ..codegen.toolchain import c_compiler, missing_reason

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
        from ..codegen import CodegenError
        from ..codegen.sensitivity import sensitivities

        why = gradient_available(problem)
        if why:
            raise IdentifyError(f"--method gradient: {why}; use --method lsq")
        self.problem = P = problem
        L = P.layout
        self.index = [[L.param_decl(key)[0] + (idx or 0) for key, idx in p.slots] for p in P.params]
        self.channels = sorted({c for r in P.runs for c in list(r.data) + list(r.targets)})
        self.scale = np.array([L.channels[c][1] for c in self.channels])
        try:
            self.sens = sensitivities(L, self.index, [L.channels[c][0] for c in self.channels])
        except CodegenError as e:
            raise IdentifyError(f"--method gradient: {e}; use --method lsq") from None
        self.every = int(round(P.record_dt / P.dt))
        self.evaluations = 0
        self.steps = 0  # RK4 steps with sensitivities integrated (a resumed run: only its new ones)
        self._ends: dict = {}  # run -> (parameters, steps, Sensitivities.end) of its latest run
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
        if not hasattr(self, "_default_par"):  # (the layout builds it slot by slot: once)
            self._default_par = self.problem.layout.default_params().astype(float)
        par = self._default_par.copy()
        for cols, v in zip(self.index, theta):
            par[cols] = v
        return par

    def _within(self, run, segments, horizon):
        """The run and its input pieces up to ``horizon`` s (None: whole); None if no data is left."""
        import dataclasses

        if horizon is None or horizon >= run.duration:
            return run, segments
        n = int(round(horizon / self.problem.dt)) // self.every * self.every
        cut, step = [], 0
        for k, y in segments:
            if step < n:
                cut.append((min(k, n - step), y))
            step += k
        end = n * self.problem.dt
        keep = run.t <= end + 1e-9 if run.t is not None else None
        data = {c: d[keep] for c, d in run.data.items()} if keep is not None else {}
        targets = {c: s for c, s in run.targets.items() if s["window"][1] <= end + 1e-9}
        if not targets and not any(np.isfinite(d).any() for d in data.values()):
            return None
        return dataclasses.replace(run, t=None if keep is None else run.t[keep], data=data, targets=targets,
                                   duration=end), cut

    def residuals_jacobian(self, theta, horizon=None):
        """(r (m,), J (m, p)) at θ; a diverged run gets the penalty residual and a zero Jacobian.
        ``horizon``: only the first ``horizon`` s of every run."""
        P = self.problem
        theta = np.asarray(theta, dtype=float)
        p = len(theta)
        par = self._par(theta)
        self.evaluations += 1
        rs, Js = [], []
        key = par.tobytes()
        for i, (run, (x0, segments)) in enumerate(zip(P.runs, self._setup)):
            part = self._within(run, segments, horizon)
            if part is None:
                continue
            run, segments = part
            n_steps = sum(int(n) for n, _ in segments)
            prev = self._ends.get(i)  # the same θ over a shorter horizon (the last stage's point)
            resume = prev[2] if prev is not None and prev[0] == key and prev[1] <= n_steps else None
            t, Y, dY, fail = self.sens.run(par, x0, segments, P.dt, self.every, resume=resume)
            self.steps += n_steps - (prev[1] if resume is not None else 0)
            self._ends[i] = (key, n_steps, self.sens.end)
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
    from .identify_data import ANGLES
    return ANGLES


def compressed(r, J):
    """(r_c, J_c) of p + 1 rows with the same cost and the same local model as (r, J):
    J = QR gives ‖r + Jδ‖² = ‖Qᵀr + Rδ‖² + (‖r‖² - ‖Qᵀr‖²), so r_c = [Qᵀr; the rest's norm] and
    J_c = [R; 0].  The trust-region steps, the cost and the gradient Jᵀr are those of the full
    problem, while the solver's SVD per iteration is p x p instead of m x p."""
    from .identify_stats import triangular

    R, Q = triangular(J)
    head = Q.T @ r if Q is not None else np.linalg.solve(R.T, J.T @ r)  # Qᵀr = R⁻ᵀ Jᵀr
    rest = math.sqrt(max(float(r @ r) - float(head @ head), 0.0))
    return np.append(head, rest), np.vstack([R, np.zeros((1, J.shape[1]))])


def gauss_newton_step(x, r_c, J_c, lo, hi):
    """The Gauss-Newton step δ from ``x`` (least-squares solution of J δ = -r), or None if x + δ
    leaves the bounds."""
    step = np.linalg.lstsq(J_c, -r_c, rcond=None)[0]
    return step if bool(np.all(x + step > lo) and np.all(x + step < hi)) else None


def gauss_newton_converged(x, r_c, J_c, lo, hi, rtol: float) -> bool:
    """Whether the Gauss-Newton step δ from ``x`` (the exact J is at hand) stays inside the bounds
    and moves no parameter by ``rtol`` relative to its value (:func:`robofish.sims.identify_stats.scales`:
    a value near zero by 1 % of its range).  With exact derivatives the error of x is then δ to
    first order (the Gauss-Newton error squares per step), so each parameter is within about
    ``rtol`` of the optimum; trust-region reflective would evaluate that step only to stop after
    it, and the whole-run evaluation it costs is saved.  (Relative per parameter, unlike scipy's
    ‖δ‖ < xtol ‖x‖, which lets a small parameter beside a large one stay far off.)"""
    from .identify_stats import scales

    step = gauss_newton_step(x, r_c, J_c, lo, hi)
    return step is not None and float(np.max(np.abs(step) / scales(x, lo, hi))) < rtol


#: a stage's fit hands on its Gauss-Newton point when that step is at most this, relative to the
#: values (:func:`robofish.sims.identify_stats.scales`): near enough for the error to square
JUMP = 1e-3


def stage_jump(x, r_c, J_c, lo, hi):
    """Where a growing-horizon stage hands over: x + δ (its Gauss-Newton step, already known from
    the exact J at x) when δ is inside the bounds and small (:data:`JUMP`), else x.  The step costs
    no run, and the next stage starts where this one's next evaluation would have gone: on
    noise-free data that is the whole data's optimum too, so the last stage's first run ends it."""
    from .identify_stats import scales

    step = gauss_newton_step(x, r_c, J_c, lo, hi)
    if step is None or np.max(np.abs(step) / scales(x, lo, hi)) > JUMP:
        return x
    return x + step


#: evaluations per growing-horizon stage (each stage only brings the start closer)
_STAGE_NFEV = 4
#: the Gauss-Newton tolerance of a stage (relative; it only brings the start closer) and of the
#: fit on all data: 1e-9, three orders below issue 20's 1e-6 (lsq stops at scipy's xtol = 1e-8 of ‖x‖)
STAGE_RTOL, FINAL_RTOL = 1e-4, 1e-9


def growing_horizons(duration: float, shortest: float = 2.0) -> list:
    """The shorter horizons fitted first: 1/8 and 1/4 of the longest run, each at least
    ``shortest`` s.  Far from the optimum a long run's cost is wiggly (a phase slips by whole beats)
    and each evaluation costs the whole run; the first seconds pull the parameters near for a
    fraction of it, then the whole data finish the fit.  (A 1/2 stage cost one more whole run and
    saved none: from the 1/4 fit the exact-Jacobian steps on all data converge in 3 evaluations.)"""
    return [h for h in (duration / 8, duration / 4) if h >= shortest]


def gradient_fit(problem: Problem, starts=1, seed=0, x0=None, progress=True, max_nfev=100, explore=0,
                 gradient: GradientProblem | None = None, grow: bool = True) -> dict:
    """Bounded least squares (trust-region reflective) with the exact Jacobian, from ``starts``
    points (the given/default start, then seeded random ones, as :func:`least_squares_fit`);
    ``grow``: each start first fitted on :func:`growing_horizons` of the data."""
    from scipy.optimize import OptimizeResult, least_squares
    from tqdm import tqdm

    G = GradientProblem(problem) if gradient is None else gradient
    points = start_points(problem, starts, seed, x0, explore, progress)
    seen: dict = {}
    bar = tqdm(desc="least squares (exact Jacobian)", unit="run", disable=not progress, leave=False)

    def solve(x, horizon, rtol, **tol):
        seen.clear()  # this stage's evaluations: x -> (r, J, r_c, J_c)

        def ev(x):
            key = x.tobytes()
            if key not in seen:
                r, J = G.residuals_jacobian(x, horizon)
                seen[key] = (r, J, *compressed(r, J))
                bar.update(1)
            return seen[key]
        def converged(x):  # at the start and after each iteration: no evaluation that only confirms
            return gauss_newton_converged(x, *ev(x)[2:], problem.lo, problem.hi, rtol)

        def stop_if_converged(x):
            if converged(x):
                raise StopIteration  # (scipy's way; it ignores a returned True)

        inside = np.all(x > problem.lo) and np.all(x < problem.hi)  # (else the solver moves it inside first)
        if inside and converged(x):  # e.g. all data from a start the shorter horizons already fitted
            r_c = ev(x)[2]
            return OptimizeResult(x=x, cost=0.5 * float(r_c @ r_c), nfev=1, njev=1, status=2,
                                  message=f"the Gauss-Newton step at the start is below {rtol:g} (relative)")
        sol = least_squares(lambda x: ev(x)[2], x, jac=lambda x: ev(x)[3], bounds=(problem.lo, problem.hi),
                            x_scale=problem.hi - problem.lo, method="trf", callback=stop_if_converged, **tol)
        if sol.status == -2:
            sol.status, sol.message = 2, f"the next Gauss-Newton step is below {rtol:g} (relative)"
        return sol

    longest = max(r.duration for r in problem.runs)
    fits = []
    for s in points:
        x, used = s, 0
        stages = []
        for h in growing_horizons(longest) if grow else ():  # short runs first: cheap, and less wiggly
            sol = solve(x, h, STAGE_RTOL, max_nfev=_STAGE_NFEV, xtol=1e-4, ftol=1e-4, gtol=1e-8)
            x, used = stage_jump(sol.x, *seen[sol.x.tobytes()][2:], problem.lo, problem.hi), used + sol.nfev
            stages.append({"horizon_s": h, "nfev": int(sol.nfev)})
        sol = solve(x, None, FINAL_RTOL, max_nfev=max_nfev, xtol=1e-12, ftol=1e-14, gtol=1e-14)
        stages.append({"horizon_s": longest, "nfev": int(sol.nfev)})
        fits.append({"start": s, "x": sol.x, "cost": float(sol.cost), "nfev": int(sol.nfev) + used,
                     "njev": int(sol.njev), "status": sol.message, "stages": stages,
                     "rJ": seen.get(sol.x.tobytes(), (None, None))[:2]})
    bar.close()
    best = min(fits, key=lambda f: f["cost"])
    r, J = best.pop("rJ")
    if r is None:  # the solver's answer is one of its evaluations; else run it once more
        r, J = G.residuals_jacobian(best["x"])
    for f in fits:
        f.pop("rJ", None)
    return {**best, "starts": fits, "residuals": r, "jacobian": J, "evaluations": G.evaluations}
