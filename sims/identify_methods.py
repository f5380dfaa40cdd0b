"""How identification fits: the paper's exhaustive grid, bounded least squares from several starts,
and the parameter covariance at the result."""
from __future__ import annotations

import itertools
import math

import numpy as np
from .identify_params import IdentifyError
from .identify_problem import Problem, start_points
from .identify_report import report_dict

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

    points = start_points(problem, starts, seed, x0, explore, progress)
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


def uncertainty(problem: Problem, x, J=None, r=None) -> dict:
    """cov = s² (JᵀJ)⁻¹ at ``x`` (J of the sigma-scaled residuals: the exact one when given, else
    forward differences), with s² = Σr² / (m - p); and what the data do not determine
    (:func:`robofish.sims.identify_stats.determination`)."""
    if r is None:
        r = problem.residuals(x[None, :])[0]
    if J is None:
        J = _jacobian(problem, x, r)
    from .identify_stats import determination

    return determination(J, r, x, problem.lo, problem.hi)


METHODS = ("gradient", "lsq", "grid", "both")


def default_method(problem: Problem) -> str:
    """``gradient`` where the exact sensitivities can be generated (a C compiler, no sampled or
    Python-only blocks), else ``lsq``."""
    from .identify_gradient import gradient_available

    return "gradient" if gradient_available(problem) is None else "lsq"


def identify(problem: Problem, method="lsq", starts=None, seed=0, max_points=20000, progress=True,
             max_nfev=60, explore=0) -> dict:
    """Run the chosen method(s); returns a JSON-ready report (see :func:`report_dict`).
    ``method``: gradient (exact Jacobian), lsq (finite differences), grid, both (grid then lsq),
    or auto (:func:`default_method`); ``starts``: default 1 for gradient, 3 for lsq."""
    import time

    if method == "auto":
        method = default_method(problem)
    if starts is None:
        starts = 1 if method == "gradient" else 3
    if method not in METHODS:
        raise IdentifyError(f"unknown method '{method}' ({', '.join(METHODS)})")
    t0 = time.perf_counter()
    grid = lsq = None
    J = r = None
    if method in ("grid", "both"):
        grid = grid_search(problem, max_points, progress)
    if method in ("lsq", "both"):
        x0 = grid["x"] if grid is not None else None
        lsq = least_squares_fit(problem, starts if grid is None else 1, seed, x0, progress, max_nfev,
                                explore if grid is None else 0)
    if method == "gradient":
        from .identify_gradient import gradient_fit

        lsq = gradient_fit(problem, starts, seed, None, progress, max(max_nfev, 100), explore)
        J, r = lsq["jacobian"], lsq["residuals"]
    best = lsq if lsq is not None else grid
    unc = uncertainty(problem, np.asarray(best["x"], float), J, r)
    out = report_dict(problem, method, best, grid, lsq, unc)
    out["wall_s"] = time.perf_counter() - t0
    if method == "gradient":
        out["sensitivity_runs"] = lsq["evaluations"]
    return out
