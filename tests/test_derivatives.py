"""Exact derivatives from the traced graph (robofish.codegen.ad, robofish.codegen.derivatives):
tangent (J v) and adjoint (wᵀ J) against central finite differences of the same graph at random
(state, input, parameter) points of the shipped assemblies, C against numpy, the adjoint identity,
and the structural sparsity against the one observed."""
from __future__ import annotations

import numpy as np
import pytest

from robofish.assembly import load_layout
from robofish.codegen import ad
from robofish.codegen.derivatives import Derivatives, c_sources
from robofish.codegen.trace import DiagramTrace, evaluate, extending, leaf, node

from helpers import needs_cc  # tests/helpers.py

ASSEMBLIES = ("robofish", "robofish-depth-hold", "robofish-waypoints")
N_POINTS = 100


@pytest.fixture(scope="module", params=ASSEMBLIES)
def model(request):
    L = load_layout(request.param)
    return L, Derivatives(L, "numpy")


def random_points(L, der, n, seed=0, spread=1.0):
    """(t, x, u, p) with a trailing axis of n points around the initial state and defaults: states
    moved by ~0.1 · spread (quaternions renormalised), inputs uniform in their range (or ± spread
    around the start), parameters by ± 20 % · spread, and zero ones by ± 0.05 · spread."""
    rng = np.random.default_rng(seed)
    x = L.initial_state()[:, None] + 0.1 * spread * rng.standard_normal((L.x_size, n))
    for off, size in L.unit_norm:
        x[off:off + size] /= np.linalg.norm(x[off:off + size], axis=0)
    u = np.empty((len(L.diagram.inputs), n))
    for k, si in enumerate(L.diagram.inputs.values()):
        lo, hi = (si.min, si.max) if np.isfinite(si.min) and np.isfinite(si.max) else (si.start - spread, si.start + spread)
        u[k] = rng.uniform(lo, hi, n)
    p0 = L.default_params()[:, None]
    p = p0 * (1 + 0.2 * spread * rng.uniform(-1, 1, (L.par_size, n))) \
        + np.where(p0 == 0, 0.05 * spread * rng.uniform(-1, 1, (L.par_size, n)), 0.0)
    known_par = np.zeros(L.par_size, bool)
    known_par[[v.index for v in der.knowns[der.graph.n_states + der.graph.n_inputs:]]] = True
    p[~known_par] = p0[~known_par]  # switches stay at their values (they are not knowns)
    t = rng.uniform(0, 10, n)
    return t, x, u, p


def central_difference(der, t, x, u, p, v, h):
    """(f(v + h v̇) − f(v − h v̇)) / 2h at every point (one numpy evaluation per side)."""
    dx, du, dp = der.displacement(v * h)
    return (der.f(t, x + dx, u + du, p + dp) - der.f(t, x - dx, u - du, p - dp)) / (2 * h)


def scaled_direction(der, x, u, p, rng):
    """A random direction, each known moved on its own scale (its value, at least 0.01)."""
    vals = der.values(x, u, p)
    return rng.standard_normal(vals.shape) * np.maximum(np.abs(vals), 1e-2)


def test_tangent_matches_central_differences(model):
    L, der = model
    t, x, u, p = random_points(L, der, N_POINTS)
    v = scaled_direction(der, x, u, p, np.random.default_rng(1))
    jv = der.jvp(t, x, u, p, v)
    fd = central_difference(der, t, x, u, p, v, 1e-6)
    # each row relative to the size of the terms it sums: Σ_j |J_ij v_j| (from the exact Jacobian)
    scale = np.einsum("ijn,jn->in", np.abs(_jacobians(der, t, x, u, p)), np.abs(v))
    err = np.abs(fd - jv) / np.maximum(scale, 1e-300)
    worst = np.unravel_index(np.argmax(np.where(scale > 0, err, 0)), err.shape)
    assert np.all(np.isfinite(jv))
    assert np.all((err <= 1e-6) | (scale == 0)), (
        f"{der.unknowns[worst[0]].name} at point {worst[1]}: J v = {jv[worst]!r}, central difference {fd[worst]!r}")
    assert np.all(fd[scale == 0] == 0)  # nothing the graph misses: a row with no terms does not move


def _jacobians(der, t, x, u, p):
    """J at every point, (rows, columns, points), in one numpy evaluation (the columns batched)."""
    nf, nv = der.shape
    n = x.shape[1]
    rep = lambda a: np.repeat(a, nv, axis=-1)  # noqa: E731 - point k, column j -> k * nv + j
    eye = np.tile(np.eye(nv), (1, n))
    J = der.jvp(rep(t), rep(x), rep(u), rep(p), eye)
    return J.reshape(nf, n, nv).transpose(0, 2, 1)


def test_adjoint_matches_central_differences_and_the_tangent(model):
    L, der = model
    n = 20
    t, x, u, p = random_points(L, der, n, seed=2)
    nf, nv = der.shape
    rng = np.random.default_rng(3)
    w = rng.standard_normal((nf, n))
    wj = der.vjp(t, x, u, p, w)
    J = _jacobians(der, t, x, u, p)
    # the adjoint against the finite-difference Jacobian, column by column (all batched)
    vals = der.values(x, u, p)
    h = 1e-6 * np.maximum(np.abs(vals), 1e-2)                       # (nv, n)
    rep = lambda a: np.repeat(a, nv, axis=-1)  # noqa: E731
    steps = (np.eye(nv)[:, None, :] * h.T[None, :, :]).reshape(nv, n * nv)  # point k, column j
    dx, du, dp = der.displacement(steps)
    tt, xx, uu, pp = rep(t), rep(x), rep(u), rep(p)
    fd = (der.f(tt, xx + dx, uu + du, pp + dp) - der.f(tt, xx - dx, uu - du, pp - dp))
    fd = fd.reshape(nf, n, nv) / (2 * h.T[None])                     # (nf, n, nv)
    fd = fd.transpose(0, 2, 1)                                       # (nf, nv, n)
    # the change each column makes to each row over its step, relative to the row's largest
    change, fd_change = J * h[None], fd * h[None]
    row = np.abs(change).max(axis=1, keepdims=True)
    err = np.abs(fd_change - change) / np.maximum(row, 1e-300)
    i, j, k = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() <= 1e-6, (f"d {der.unknowns[i].name} / d {der.knowns[j].name} at point {k}: "
                               f"{J[i, j, k]!r}, central difference {fd[i, j, k]!r}")
    expected = np.einsum("in,ijn->jn", w, J)
    terms = np.einsum("in,ijn->jn", np.abs(w), np.abs(J))
    assert np.all(np.abs(wj - expected) <= 1e-12 * terms + 1e-300)
    fd_adjoint = np.einsum("in,ijn->jn", w, fd)
    assert np.all(np.abs(fd_adjoint - wj) * h <= 1e-6 * np.maximum((terms * h).max(axis=0), 1e-300))
    # the adjoint identity <J v, w> = <v, Jᵀ w>
    v = scaled_direction(der, x, u, p, rng)
    lhs, rhs = np.sum(der.jvp(t, x, u, p, v) * w, axis=0), np.sum(v * wj, axis=0)
    size = np.einsum("in,ijn,jn->n", np.abs(w), np.abs(J), np.abs(v))
    assert np.all(np.abs(lhs - rhs) <= 1e-12 * size)


def test_structural_sparsity_equals_the_observed_one(model):
    """The sparsity read from the graph is what the derivatives show at random points: every
    structural entry is non-zero somewhere (nothing extra), and outside it the finite differences
    do not move (nothing missing; test_tangent... checks whole rows, this every entry)."""
    L, der = model
    t, x, u, p = random_points(L, der, 60, seed=4, spread=3.0)
    J = _jacobians(der, t, x, u, p)
    S = der.sparsity
    observed = np.any((J != 0) & np.isfinite(J), axis=2)
    extra = np.argwhere(S & ~observed)
    assert not len(extra), "never non-zero: " + ", ".join(
        f"d {der.unknowns[i].name}/d {der.knowns[j].name}" for i, j in extra[:5])
    assert not np.any(J[~S]), "non-zero outside the structural sparsity"
    # finite differences of f see nothing outside it either (one step per known, all points)
    nf, nv = der.shape
    t, x, u, p = (a[..., :5] for a in (t, x, u, p))
    n = 5
    vals = der.values(x, u, p)
    h = 1e-3 * np.maximum(np.abs(vals), 1e-2)
    steps = (np.eye(nv)[:, None, :] * h.T[None, :, :]).reshape(nv, n * nv)
    dx, du, dp = der.displacement(steps)
    rep = lambda a: np.repeat(a, nv, axis=-1)  # noqa: E731
    moved = der.f(rep(t), rep(x) + dx, rep(u) + du, rep(p) + dp) - der.f(rep(t), rep(x), rep(u), rep(p))
    moved = np.any(moved.reshape(nf, n, nv) != 0, axis=1)
    missing = np.argwhere(moved & ~S)
    assert not len(missing), "moves but not in the sparsity: " + ", ".join(
        f"{der.unknowns[i].name} by {der.knowns[j].name}" for i, j in missing[:5])
    assert S[:der.graph.n_states].any() and S.sum() < S.size  # a real pattern, not all or nothing


@needs_cc
def test_c_agrees_with_numpy(model):
    L, der = model
    dc = Derivatives(L, "c")
    t, x, u, p = random_points(L, der, 10, seed=5)
    rng = np.random.default_rng(6)
    nf, nv = der.shape
    for k in range(10):
        pt = (t[k], x[:, k], u[:, k], p[:, k])
        v, w = rng.standard_normal(nv), rng.standard_normal(nf)
        for fn, arg in (("f", ()), ("jvp", (v,)), ("vjp", (w,)), ("jacobian", ())):
            a, b = getattr(dc, fn)(*pt, *arg), getattr(der, fn)(*pt, *arg)
            assert a.shape == b.shape
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max(), err_msg=fn)
        cols = [0, nv // 2, nv - 1]
        np.testing.assert_array_equal(dc.jacobian(*pt, columns=cols), a[:, cols])
        np.testing.assert_allclose(der.jacobian(*pt, columns=cols), b[:, cols], rtol=1e-12, atol=1e-300)
    src = c_sources(L, der.graph)["rf_deriv.c"]
    assert "void rf_jvp(" in src and "void rf_vjp(" in src and "RF_JAC_ROWPTR" in src


# ------------------------------------------------------------------------ the rules themselves
def _graph(build):
    """Roots built by ``build(a, b)`` over two leaves; returns (f, tangent, adjoint) callables."""
    tr = DiagramTrace()
    with extending(tr):
        a, b = leaf("x", 0), leaf("x", 1)
        roots = dict(enumerate(build(a, b)))
        tan = ad.forward(roots, lambda e: leaf("dir", e.args[0]) if e.op == "x" else 0.0)
        adj = ad.reverse(roots, {k: leaf("dir", k) for k in roots})
    by_leaf = {e.args[0]: v for e, v in adj.values()}

    def at(xs, d):
        return lambda kind, i: xs[i] if kind == "x" else d[i]
    return (lambda xs: evaluate(roots, at(xs, None)),
            lambda xs, d: evaluate(tan, at(xs, d)),
            lambda xs, w: evaluate({i: by_leaf.get(i, 0.0) for i in (0, 1)}, at(xs, w)))


@pytest.mark.parametrize("op", ["add", "sub", "mul", "div", "pow", "mod", "atan2", "hypot", "copysign",
                                "min", "max", "fmin", "fmax", "sqrt", "square", "exp", "expm1", "log",
                                "log10", "log1p", "sin", "cos", "tan", "asin", "acos", "atan", "sinh",
                                "cosh", "tanh", "abs", "neg", "floor", "rint", "sign"])
def test_each_rule_against_central_differences(op):
    binary = op in ("add", "sub", "mul", "div", "pow", "mod", "atan2", "hypot", "copysign", "min", "max",
                    "fmin", "fmax")
    f, tangent, adjoint = _graph(lambda a, b: [node(op, a, b) if binary else node(op, a), node(op, b, 0.7)
                                               if binary else node(op, node("mul", a, b))])
    rng = np.random.default_rng(7)
    for _ in range(20):
        xs = rng.uniform(0.1, 0.9, 2) * rng.choice([-1, 1], 2) if op not in ("sqrt", "log", "log10", "pow") \
            else rng.uniform(0.1, 0.9, 2)
        d, w = rng.standard_normal(2), rng.standard_normal(2)
        h = 1e-6
        fd = {k: (f(xs + h * d)[k] - f(xs - h * d)[k]) / (2 * h) for k in (0, 1)}
        tan = tangent(xs, d)
        for k in (0, 1):
            assert abs(float(np.asarray(tan[k])) - fd[k]) <= 1e-7 * (1 + abs(fd[k])), (op, xs, k)
        adj = adjoint(xs, w)
        assert abs(sum(float(np.asarray(tan[k])) * w[k] for k in (0, 1))
                   - sum(float(np.asarray(adj[i])) * d[i] for i in (0, 1))) <= 1e-12 * (1 + abs(fd[0]) + abs(fd[1]))


def test_selects_take_the_derivative_of_the_branch_taken():
    """where() passes only the taken branch's derivative (a NaN in the other does not leak);
    clip() is flat where it saturates; abs() has the sign of its argument's side."""
    f, tangent, adjoint = _graph(lambda a, b: [
        node("where", node("gt", a, 0.0), node("sqrt", a), node("mul", 3.0, a)),
        node("min", node("max", node("mul", a, b), -1.0), 1.0),
        node("abs", a)])
    # a < 0: sqrt(a)'s derivative is NaN there, the select takes 3 a
    tan = tangent(np.array([-0.5, 1.0]), np.array([1.0, 0.0]))
    assert tan[0] == 3.0 and tan[2] == -1.0
    adj = adjoint(np.array([-0.5, 1.0]), np.array([1.0, 0.0, 0.0]))
    assert adj[0] == 3.0 and adj[1] == 0.0
    # clip(a b, -1, 1): slope b inside, flat where saturated
    assert tangent(np.array([0.5, 1.0]), np.array([1.0, 0.0]))[1] == 1.0
    assert tangent(np.array([2.0, 1.0]), np.array([1.0, 0.0]))[1] == 0.0
    assert tangent(np.array([-2.0, 1.0]), np.array([1.0, 1.0]))[1] == 0.0
    assert np.isfinite(tan[0]) and tangent(np.array([0.25, 1.0]), np.array([1.0, 0.0]))[0] == 1.0  # 1 / (2 sqrt a)


def test_flat_operations_and_conditions_have_no_derivative():
    f, tangent, adjoint = _graph(lambda a, b: [node("floor", a), node("where", node("gt", a, b), 1.0, 2.0),
                                               node("add", node("sign", a), b)])
    tan = tangent(np.array([0.3, 0.1]), np.array([1.0, 1.0]))
    assert tan[0] == 0.0 and tan[1] == 0.0 and tan[2] == 1.0


def test_at_rest_the_derivatives_are_finite(model):
    """At the initial state the fish is at rest (|V| = 0): the drag's √|V|² has an infinite slope
    there, behind a select the kernels take to avoid it; neither mode may turn it into NaN."""
    L, der = model
    x, u, p = L.initial_state(), L.default_inputs(), L.default_params()
    J = der.jacobian(0.0, x, u, p)
    w = np.random.default_rng(8).standard_normal(der.shape[0])
    wj = der.vjp(0.0, x, u, p, w)
    assert np.all(np.isfinite(J)) and np.all(np.isfinite(wj))
    np.testing.assert_allclose(wj, w @ J, rtol=1e-12, atol=1e-12 * np.abs(w) @ np.abs(J).max(axis=1))


@needs_cc
def test_cost_measurement_runs_the_generated_functions():
    """The bench's measurement (robofish bench, part f) times the four generated functions; only
    that it measures is checked here (speed is the benchmark's business, not a test's)."""
    from robofish.codegen.derivatives_bench import KINDS, jvp_cost

    r = jvp_cost(load_layout("robofish"), repeats=1, budget_s=1e-3)
    assert all(r[f"{k}_s"] > 0 and np.isfinite(r[f"{k}_s"]) for k in KINDS)
    assert 0 < r["nnz"] < r["rows"] * r["columns"]


def test_jacobian_column_groups_share_no_row(model):
    """rf_jacobian seeds each group of columns with one tangent: that is exact only if no two
    columns of a group have an entry in the same row."""
    from robofish.codegen.derivatives import column_groups

    L, der = model
    groups = np.array(column_groups(der.graph.sparsity, der.shape[1]))
    S = der.sparsity
    for c in np.unique(groups):
        assert S[:, groups == c].sum(axis=1).max() <= 1, f"group {c} has two columns in one row"
    assert len(np.unique(groups)) <= der.shape[1]
