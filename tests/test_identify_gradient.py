"""Gradient identification (issue 20, item 4): exact output sensitivities from the tangent system
integrated in C, least squares on them, standard errors that cover the truth, and fits that name
what the data do not determine."""
import json

import numpy as np
import pytest

from robofish.codegen.toolchain import c_compiler
from robofish.sims import identify as ident
from robofish.sims.identify_gradient import GradientProblem, gradient_available, gradient_fit
from robofish.sims.runner import cached_layout, run_batch

pytestmark = pytest.mark.skipif(c_compiler() is None, reason="the sensitivities are compiled C")

IMU = ["roll", "pitch", "yaw", "wx", "wy", "wz"]
POSE = ["X", "Y", "Z", "Vx", "Vy", "Vz"]


def _data(cmd, duration, channels, sets=(), schedule=None, dt=1e-3, record_dt=0.02):
    res = run_batch("robofish", [dict(cmd)], duration, dt=dt, record_dt=record_dt, channels=channels,
                    schedule=schedule, overrides=tuple(sets), progress=False)
    return res.t, {c: res[c][:, 0].copy() for c in channels}


def _problem(cmd, duration, names, bounds, start=(), channels=IMU + POSE, schedule=None, truth=()):
    t, data = _data(cmd, duration, channels, truth, schedule)
    run = ident.Run("synthetic", dict(cmd), float(t[-1]), t=t, data=data, schedule=list(schedule or []))
    layout = cached_layout("robofish", tuple(start))
    params = ident.parse_params(names, layout, bounds)
    return ident.Problem("robofish", [run], params, overrides=list(start))


# ------------------------------------------------------------------ sensitivities vs the simulator
def test_sensitivities_match_central_differences_of_the_simulator():
    """dY/dθ of every probed channel against (Y(θ + h) - Y(θ - h)) / 2h of the simulator itself,
    for a fin coefficient, a tied pair (both pectorals), a vector element and a geometric one."""
    cmd = {"f": 1.2, "P1": 25, "P2": 15, "P3": 20, "O3": 10, "O1": -10}
    names = ["hydro3.c_D2", "hydro1.c_L1+hydro2.c_L1", "hull.C_v[1]", "weight.r_b[2]", "body.mass[0]"]
    bounds = {"hull.C_v[1]": (0, 1), "weight.r_b[2]": (-0.02, 0.02), "body.mass[0]": (1, 5)}
    problem = _problem(cmd, 4.0, names, bounds, schedule=[(2.0, {"O3": -15})])
    G = GradientProblem(problem)
    theta = problem.default.copy()
    run = problem.runs[0]
    x0, segments = G._setup[0]
    t, Y, dY, fail = G.sens.run(G._par(theta), x0, segments, problem.dt, G.every)
    assert fail is None and Y.shape == (len(t), len(G.channels))
    for c, p in enumerate(problem.params):
        h = 1e-5 * max(abs(theta[c]), 1e-2)
        plus, minus = theta.copy(), theta.copy()
        plus[c] += h
        minus[c] -= h
        res = problem.simulate(run, np.stack([plus, minus]))
        for j, ch in enumerate(G.channels):
            fd = (res[ch][:, 0] - res[ch][:, 1]) / (2 * h)
            exact = dY[:, j, c] * G.scale[j]
            scale = np.abs(fd).max()
            if scale == 0:
                assert np.abs(exact).max() == 0, (p.name, ch)
                continue
            assert np.abs(exact - fd).max() <= 1e-6 * scale + 1e-12, (p.name, ch, np.abs(exact - fd).max() / scale)


def test_primal_of_the_sensitivity_run_is_the_simulator():
    problem = _problem({"f": 1.0, "P3": 20, "O3": 15}, 3.0, ["hydro3.c_L1"], {})
    G = GradientProblem(problem)
    r, J = G.residuals_jacobian(problem.default)
    assert np.allclose(r, problem.residuals(problem.default[None, :])[0], rtol=0, atol=1e-8)
    assert J.shape == (len(r), 1) and np.isfinite(J).all()


# --------------------------------------------------------------------------- recovery
@pytest.fixture(scope="module")
def six_parameter_fit():
    """The issue's target: 30 s with caudal and pectoral fins beating and two turns, six
    parameters from +-30 %, noise-free data."""
    truth = {"hydro3.c_L1": 0.8, "hydro3.c_D2": 2.5, "hull.C_D": 0.672, "hull.C_w[2]": 0.02,
             "hydro1.S": 0.0056, "weight.r_b[2]": -0.005}
    bounds = {"hull.C_D": (0.1, 2.0), "hydro1.S": (0.001, 0.02), "weight.r_b[2]": (-0.02, 0.0)}
    start = [f"{k}={v * f}" for (k, v), f in zip(truth.items(), (1.2, 0.7, 1.3, 0.7, 1.3, 0.7))]
    cmd = {"f": 1.0, "P1": 20, "P2": 20, "P3": 20, "O1": -20, "O2": -20}
    problem = _problem(cmd, 30.0, list(truth), bounds, start, schedule=[(10.0, {"O3": 20}), (20.0, {"O3": -10, "P2": 5})])
    rep = ident.identify(problem, "gradient", starts=1, progress=False)
    return truth, rep


@pytest.mark.slow
def test_recovers_six_parameters_of_a_30_s_turn(six_parameter_fit):
    truth, rep = six_parameter_fit
    assert rep["method"] == "gradient" and rep["identifiable"]
    for p in rep["params"]:
        assert abs(p["value"] / truth[p["name"]] - 1) <= 1e-6, p
        assert p["std"] is not None and p["std"] < 1e-6 * abs(truth[p["name"]])  # noise-free: s² ~ 0
    assert rep["s2"] < 1e-10


@pytest.mark.parametrize("names, truth, bounds, cmd", [
    (["hydro1.c_L1+hydro2.c_L1", "hull.C_w[0]"], {"hydro1.c_L1": 0.7, "hydro2.c_L1": 0.7, "hull.C_w[0]": 0.03},
     {}, {"f": 1.5, "P1": 30, "P2": 10, "P3": 10, "O1": -30, "O2": 20}),
    (["hull.C_v[2]", "hydro3.c_D0", "body.inertia[2]"], {"hull.C_v[2]": 0.08, "hydro3.c_D0": 0.2, "body.inertia[2]": 0.12},
     {"body.inertia[2]": (0.01, 1.0)}, {"f": 1.0, "P3": 25, "O3": 20}),
])
def test_recovers_other_parameter_sets(names, truth, bounds, cmd):
    """Other groups, tied slots and a body parameter, from the assembly's printed values."""
    sets = [f"{k}={v}" for k, v in truth.items()]
    problem = _problem(cmd, 10.0, names, bounds, truth=sets)
    rep = ident.identify(problem, "gradient", starts=1, progress=False)
    for name, p in zip(names, rep["params"]):
        want = truth[name.split("+")[0]]
        assert abs(p["value"] / want - 1) <= 1e-6, (name, p["value"], want)
    assert rep["identifiable"]


def test_standard_errors_cover_the_truth_over_20_noise_seeds():
    """IMU noise at the stated accuracy: |θ̂ - θ| / σ̂ within 1.96 for ~95 % of 20 seeds x 2
    parameters (at least 34 of 40, which an under-estimate of σ by 1.5x fails), and the mean
    z² near 1."""
    names = ["hydro3.c_L1", "hull.C_w[2]"]
    truth = np.array([0.6, 0.03])
    cmd = {"f": 1.0, "P3": 20, "O3": 20}
    problem = _problem(cmd, 6.0, names, {}, truth=[f"{n}={v}" for n, v in zip(names, truth)], channels=IMU)
    clean = {c: v.copy() for c, v in problem.runs[0].data.items()}
    G = GradientProblem(problem)
    z = []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        problem.runs[0].data = {c: v + rng.normal(0, ident.SIGMA[c], v.shape) for c, v in clean.items()}
        fit = gradient_fit(
            problem, x0=truth * 1.1, progress=False, gradient=G, grow=False)
        unc = ident.uncertainty(problem, fit["x"], fit["jacobian"], fit["residuals"])
        assert 0.8 < unc["s2"] < 1.25
        z += list((fit["x"] - truth) / unc["std"])
    z = np.abs(np.array(z))
    assert np.sum(z <= 1.96) >= 34, z
    assert 0.5 < np.mean(z ** 2) < 1.6, z


# --------------------------------------------------------------------- identifiability, bounds
def test_a_degenerate_pair_is_named_and_gets_no_std():
    """ρ and S of one fin enter only as their product: the fit names both, claims no ± for them,
    and keeps the ± of a parameter the data do determine."""
    names = ["hydro3.rho", "hydro3.S", "hull.C_w[2]"]
    bounds = {"hydro3.rho": (500, 2000), "hydro3.S": (0.001, 0.05)}
    problem = _problem({"f": 1.0, "P3": 20, "O3": 20}, 6.0, names, bounds, start=["hydro3.rho=1100"])
    rep = ident.identify(problem, "gradient", starts=1, progress=False)
    assert not rep["identifiable"]
    assert any(set(u["parameters"]) == {"hydro3.rho", "hydro3.S"} for u in rep["undetermined"])
    std = {p["name"]: p["std"] for p in rep["params"]}
    assert std["hydro3.rho"] is None and std["hydro3.S"] is None and std["hull.C_w[2]"] is not None
    text = ident.format_report(rep)
    assert "not determined by the data: hydro3.rho, hydro3.S" in text and "NOT identifiable" in text


def test_readme_case_caudal_group_from_a_straight_swim_says_what_it_cannot_determine():
    """The issue's case: five caudal coefficients from a straight tail-beat swim, noise-free data
    made with c_L1 = 0.6, c_D2 = 1.5: either the truth comes back or the fit says it cannot."""
    problem = _problem({"f": 1.0, "P3": 15}, 10.0, ident.GROUPS["caudal"], {},
                       truth=["hydro3.c_L1=0.6", "hydro3.c_D2=1.5"])
    rep = ident.identify(problem, "gradient", starts=1, progress=False)
    truth = {"c_L1": 0.6, "c_L2": -0.2, "c_D0": 0.1, "c_D1": 0.0, "c_D2": 1.5}
    for p in rep["params"]:
        assert p["bounds"][0] <= p["value"] <= p["bounds"][1]
        assert p["value"] >= 0 or not p["name"].endswith(("c_D0", "c_D1"))  # never negative drag
        error = abs(p["value"] - truth[p["name"].split(".")[1]])
        if error > 1e-3 and (p["std"] is None or error > 3 * p["std"]):  # then it is named, without ±
            assert p["std"] is None and not rep["identifiable"], p
            assert any(p["name"] in u["parameters"] for u in rep["undetermined"])


def test_bounds_are_respected_and_flagged():
    """Truth C_D = 0.672 outside the given [0.8, 2]: the fit stops at the bound and says so."""
    problem = _problem({"f": 1.0, "P3": 20}, 6.0, ["hull.C_D", "hydro3.c_L1"], {"hull.C_D": (0.8, 2.0)})
    rep = ident.identify(problem, "gradient", starts=1, progress=False)
    cd = rep["params"][0]
    assert cd["value"] >= 0.8 and cd["at_bound"]
    with pytest.raises(ident.IdentifyError, match="physical range"):
        ident.parse_params(["hydro3.c_D0"], cached_layout("robofish", ()), {"hydro3.c_D0": (-0.5, 1)})


# ------------------------------------------------------------------------------- the CLI
def test_cli_defaults_to_gradient_and_writes_std_and_correlation(tmp_path):
    from robofish.cli import main
    from robofish.io import write_csv

    # sampled at 0.01 s as `robofish simulate` writes: the model records there too (interpolating
    # 0.02 s records onto these times biased c_L1 by 2e-4, 30 of its tight sigmas)
    t, data = _data({"f": 1.0, "P3": 20, "O3": 20}, 5.0, IMU, ["hydro3.c_L1=0.6", "hydro3.c_D2=1.5"],
                    record_dt=0.01)
    write_csv(tmp_path / "turn.csv", {"t": t, **data})
    out = tmp_path / "fit.json"
    rc = main(["identify", "--run", str(tmp_path / "turn.csv"), "f=1", "P3=20", "O3=20",
               "--params", "hydro3.c_L1", "hydro3.c_D2", "--bounds", "hydro3.c_L1=0:1", "hydro3.c_D2=0:3",
               "--out", str(out), "--quiet"])
    assert rc == 0
    rep = json.loads(out.read_text(encoding="utf-8"))
    assert rep["method"] == "gradient" and rep["identifiable"]
    assert abs(rep["params"][0]["value"] / 0.6 - 1) < 1e-6 and abs(rep["params"][1]["value"] / 1.5 - 1) < 1e-6
    assert len(rep["correlation"]) == 2 and rep["sensitivity_runs"] >= 2


def test_sampled_assembly_is_refused_by_gradient_and_falls_back_to_lsq():
    from robofish.sims.identify_methods import default_method

    t, data = _data({"f": 1.0, "P3": 15}, 1.0, ["yaw"])
    run = ident.Run("d", {"depth_ref": 0.3}, float(t[-1]), t=t, data=data)
    layout = cached_layout("robofish-depth-hold", ())
    problem = ident.Problem("robofish-depth-hold", [run], ident.parse_params(["hull.C_w[2]"], layout))
    why = gradient_available(problem)
    assert why is not None and "sampled block" in why
    assert default_method(problem) == "lsq"
    with pytest.raises(ident.IdentifyError, match="--method gradient: sampled block .*use --method lsq"):
        GradientProblem(problem)


def test_jacobian_of_runs_with_an_initial_pose_and_stated_targets():
    """Two runs: one from an initial pose (depth, roll, speed) with a schedule, one of stated targets
    (a window's mean and a rate): r equals the finite-difference Problem's, J its central differences."""
    names = ["hull.C_w[0]", "hydro3.c_L1"]
    t, data = _data({"f": 1.0, "P3": 20}, 3.0, IMU + ["Z"])
    layout = cached_layout("robofish", ())
    posed = ident.Run("posed", {"f": 1.0, "P3": 20}, float(t[-1]), t=t, data=data, init={"Z": 0.3, "roll": 20, "Vx": 0.05},
                      schedule=[(1.5, {"O3": 15})])
    stated = ident.Run("stated", {"f": 1.5, "P3": 25, "O3": 10}, 4.0,
                       targets={"Vx": {"value": 0.05, "sigma": 0.01, "window": (2.0, 4.0), "kind": "mean"},
                                "Y": {"value": 0.01, "sigma": 0.01, "window": (1.0, 3.0), "kind": "rate"}})
    problem = ident.Problem("robofish", [posed, stated], ident.parse_params(names, layout))
    G = GradientProblem(problem)
    theta = problem.default.copy()
    r, J = G.residuals_jacobian(theta)
    assert np.allclose(r, problem.residuals(theta[None, :])[0], rtol=0, atol=1e-7)
    for c in range(len(theta)):
        h = 1e-5 * abs(theta[c])
        pts = np.stack([theta + h * np.eye(len(theta))[c], theta - h * np.eye(len(theta))[c]])
        R = problem.residuals(pts)
        fd = (R[0] - R[1]) / (2 * h)
        assert np.abs(J[:, c] - fd).max() <= 1e-6 * np.abs(fd).max(), names[c]


def test_compressed_residual_keeps_cost_gradient_and_model():
    from robofish.sims.identify_gradient import compressed

    rng = np.random.default_rng(3)
    for J in (rng.normal(size=(500, 4)), np.column_stack([np.ones(500), np.ones(500), rng.normal(size=500)])):
        r = rng.normal(size=500)
        rc, Jc = compressed(r, J)
        assert rc.shape == (J.shape[1] + 1,) and Jc.shape == (J.shape[1] + 1, J.shape[1])
        assert np.isclose(rc @ rc, r @ r)
        assert np.allclose(Jc.T @ rc, J.T @ r)
        d = rng.normal(size=J.shape[1])
        assert np.isclose(np.sum((rc + Jc @ d) ** 2), np.sum((r + J @ d) ** 2))


def test_gauss_newton_convergence_test_is_relative_per_parameter_inside_the_bounds():
    """A linear least squares r = A x - b: converged at its solution (δ = 0), not a step away, and
    not where the step would leave the bounds; a small parameter beside a large one counts alone."""
    from robofish.sims.identify_gradient import gauss_newton_converged

    A = np.array([[2.0, 0.0], [1.0, 3.0], [0.0, 1.0]])
    x_star = np.array([0.5, 1.5])
    b = A @ x_star
    lo, hi = np.array([0.0, 0.0]), np.array([2.0, 2.0])
    assert gauss_newton_converged(x_star, A @ x_star - b, A, lo, hi, 1e-12)
    near = x_star * (1 + 1e-6)
    assert not gauss_newton_converged(near, A @ near - b, A, lo, hi, 1e-12)
    assert gauss_newton_converged(near, A @ near - b, A, lo, hi, 1e-4)  # |δ| ~ 1e-6 |x|
    assert not gauss_newton_converged(near, A @ near - b, A, lo, np.array([2.0, 1.5]), 1e-4)  # x* on a bound
    big, small = np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([1000.0, 0.01])  # r = x - x*
    off = small * np.array([1.0, 1.0 + 1e-3])  # the small one 1e-3 off: ‖δ‖ / ‖x‖ ~ 1e-8, yet not converged
    lo2, hi2 = np.array([0.0, 0.0]), np.array([2000.0, 1.0])
    assert not gauss_newton_converged(off, big @ off - small, big, lo2, hi2, 1e-4)
    assert gauss_newton_converged(off, big @ off - small, big, lo2, hi2, 1e-2)


def test_a_stage_hands_on_its_gauss_newton_point_only_when_it_is_near():
    from robofish.sims.identify_gradient import JUMP, stage_jump

    A = np.array([[2.0, 0.0], [1.0, 3.0], [0.0, 1.0]])
    x_star = np.array([0.5, 1.5])
    lo, hi = np.array([0.0, 0.0]), np.array([2.0, 2.0])
    near = x_star * (1 + 0.1 * JUMP)
    assert np.allclose(stage_jump(near, A @ near - A @ x_star, A, lo, hi), x_star, rtol=0, atol=1e-14)
    far = x_star * (1 + 10 * JUMP)
    assert np.array_equal(stage_jump(far, A @ far - A @ x_star, A, lo, hi), far)  # not near: where it was
    assert np.array_equal(stage_jump(near, A @ near - A @ x_star, A, lo, np.array([2.0, 1.5])), near)  # bound


def test_fit_from_a_converged_start_costs_one_run():
    """From the truth of noise-free data the exact Gauss-Newton step is nil: one sensitivity run,
    no evaluation only to confirm it (trust-region reflective alone takes two or more)."""
    names, truth = ["hydro3.c_L1", "hull.C_w[2]"], np.array([0.6, 0.03])
    problem = _problem({"f": 1.0, "P3": 20, "O3": 20}, 3.0, names, {}, channels=IMU,
                       truth=[f"{n}={v}" for n, v in zip(names, truth)])
    fit = gradient_fit(problem, x0=truth, progress=False, grow=False)
    assert fit["nfev"] == 1 and fit["evaluations"] == 1, fit["status"]
    assert np.abs(fit["x"] / truth - 1).max() < 1e-8
    start = gradient_fit(problem, x0=truth * 1.05, progress=False, grow=False)  # a real fit still runs
    assert start["nfev"] >= 2 and np.abs(start["x"] / truth - 1).max() < 1e-6


def test_model_records_where_the_data_are():
    from robofish.sims.identify_data import data_record_dt

    t = np.arange(0, 5.0001, 0.01)
    assert data_record_dt([ident.Run("a", {}, 5.0, t=t)], 1e-3) == pytest.approx(0.01)
    assert data_record_dt([ident.Run("a", {}, 5.0, t=t[::2])], 1e-3) == pytest.approx(0.02)
    jitter = t + np.r_[0, np.full(len(t) - 1, 3e-4)]  # off the grid: interpolate the default records
    assert data_record_dt([ident.Run("a", {}, 5.0, t=jitter)], 1e-3) == 0.02


def test_a_run_resumed_from_a_shorter_horizon_is_the_whole_run():
    """The growing horizons' last point is the next stage's first: continued from the shorter run's
    end (a schedule piece cut in the middle) the records equal a run from t = 0, bit for bit,
    and only the new steps are integrated."""
    schedule = [(1.0, {"O3": 15}), (2.5, {"O3": -10})]
    problem = _problem({"f": 1.0, "P3": 20}, 3.0, ["hydro3.c_L1", "hull.C_w[2]"], {}, channels=IMU,
                       schedule=schedule)
    G = GradientProblem(problem)
    theta = problem.default * 1.1
    r0, J0 = G.residuals_jacobian(theta, horizon=2.0)
    steps = G.steps
    r, J = G.residuals_jacobian(theta)
    assert G.steps - steps == 1000  # 2 s were done already
    G2 = GradientProblem(problem)  # no earlier run: from t = 0
    r2, J2 = G2.residuals_jacobian(theta)
    assert np.array_equal(r, r2) and np.array_equal(J, J2) and len(r0) < len(r)
    other = G.residuals_jacobian(theta * 1.01)  # another θ is not resumed
    assert G.steps - steps == 1000 + 3000 and not np.array_equal(other[0], r)
