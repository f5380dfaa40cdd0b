"""The one-member C generator: the RK4 step as one graph, packing into vector lanes, invariants, folds."""
import numpy as np
import pytest

from robofish.assembly import load_layout
from robofish.codegen import slp
from robofish.codegen.c import VECTOR_CALLS, model_sources, ordered_nodes, vector_flags
from robofish.codegen.c_library import batch_library
from robofish.codegen.step import rk4_step
from robofish.codegen.trace import Expr, evaluate, trace_layout
from robofish.framework import Block, Port, State, clip, register, where
from robofish.graph import Diagram
from robofish.integrators import advance_numpy

needs_avx2 = pytest.mark.skipif(vector_flags() is None, reason="the packed build needs AVX2 + FMA")


def _state(L, seed=5):
    rng = np.random.default_rng(seed)
    x = L.initial_state() + rng.normal(0, 0.2, L.x_size)
    for off, size in L.unit_norm:
        x[off:off + size] /= np.linalg.norm(x[off:off + size])
    y = np.zeros(L.y_size)
    for name, i in L.input_index.items():
        y[i] = rng.uniform(0.1, 0.4)
    return x, y, L.default_params()


def test_the_traced_rk4_step_is_the_integrators_step():
    """The step graph, run by the graph interpreter, is one step of the numpy RK4 (an independent code)."""
    L = load_layout("robofish")
    tr = trace_layout(L, updates=False)
    g = rk4_step(L, tr)
    x, y, par = _state(L)
    t, h = 0.7, 2e-3
    leaves = {"x": x, "par": par, "y": y}
    got = evaluate(dict(enumerate(g.new_state)),
                   lambda kind, i: t if kind == "t" else h if kind == "h" else leaves[kind][i])
    outputs, rhs = L.glue(compiled=False)
    X, Y, PAR = x[None].copy(), y[None].copy(), par[None].copy()
    failed, fail_time = np.zeros(1, bool), np.zeros(1)
    advance_numpy(outputs, rhs, t, h, 1, X, Y, PAR, L.unit_norm, failed, fail_time)
    want = X[0]
    assert not failed[0] and not np.allclose(want, x)  # it moved
    np.testing.assert_allclose([got[i] for i in range(L.x_size)], want, rtol=1e-13, atol=1e-15)


def test_the_instances_of_one_block_class_share_packs_lane_by_lane():
    """hydro1..3 are one class: each of their force components is one pack, in instance order."""
    L = load_layout("robofish")
    tr = trace_layout(L)
    nodes = ordered_nodes(list(tr.derivs.values()))
    home, _ = slp.plan(nodes, slp.seed_groups(L, tr), VECTOR_CALLS)
    for i in range(3):
        f = [tr.outputs[L.out_offset[(f"hydro{k}", "F")] + i] for k in (1, 2, 3)]
        packs = {home[n.id][0].id for n in f}
        assert len(packs) == 1, f"F[{i}] of the three fins is not one pack"
        assert [home[n.id][1] for n in f] == [0, 1, 2]
    assert len(home) > len(nodes) / 2  # most of one derivative evaluation runs in lanes


def test_dependent_nodes_are_never_packed_together():
    L = load_layout("robofish")
    tr = trace_layout(L)
    nodes = ordered_nodes(list(tr.derivs.values()))
    outer = next(n for n in nodes if n.op == "add" and any(isinstance(a, Expr) and a.op == "add" for a in n.args))
    inner = next(a for a in outer.args if isinstance(a, Expr) and a.op == "add")  # outer reads inner
    home = slp.find_packs(nodes, [(slp.ELEMENTS, (inner, outer))], VECTOR_CALLS)
    assert inner.id not in home and outer.id not in home


# --------------------------------------------------------------- packed arithmetic, bit for bit
@register
class _LaneOps(Block):
    """Every operation a pack holds, on states a and b, each result scaled by a common factor g of a
    third state c (a chain long enough that packing pays; the test sets the states)."""
    states = (State("s", 3, "1"),)
    outputs = (Port("y", 10, "1"),)

    @staticmethod
    def output(t, x, u, p, y):
        a, b, c = x.s[0], x.s[1], x.s[2]
        g = 1.0 + c * (0.5 + c * (0.25 + c * (0.125 + c * (0.0625 + c * (0.03125 + c * 0.015625)))))
        g = g / np.sqrt(c * c + 1.0) + c / (c + 3.0)
        y.y[0] = (a + b * 3.0) * g
        y.y[1] = (a - b) / (b * b + 1e-300) * g
        y.y[2] = (np.sqrt(np.abs(a)) - (-b)) * g
        y.y[3] = (np.minimum(a, b) + np.maximum(b, 0.5)) * g
        y.y[4] = where((a > b) & ~(b >= 0.0), a, b * 2.0) * g
        y.y[5] = (where((a < 1.0) | (b <= -1.0), 1.0, 0.0) + np.square(b)) * g
        y.y[6] = (where(a == b, 7.0, 8.0) - where(a != 0.0, a, 9.0)) * g
        y.y[7] = clip(a, -2.0, 2.0) * b * g
        y.y[8] = np.abs(b) / a * g
        y.y[9] = np.sqrt(a) * g

    @staticmethod
    def derivative(t, x, u, p, dx):
        for i in range(3):
            dx.s[i] = 0.0 * x.s[i]


def _three_lanes():
    d = Diagram("lanes")
    for k in range(3):
        d.add(f"b{k}", _LaneOps())
    return d.compile()


@needs_avx2
def test_packed_arithmetic_gives_the_numpy_bits_on_special_values():
    """Three instances in lanes: NaN, ±inf, ±0, subnormals and ordinary values give numpy's exact bits."""
    L = _three_lanes()
    src = model_sources(L, vector=True)["rf_model.c"]
    assert "rf_v4_sel(" in src and "rf_v4_min(" in src and "rf_v4_sqrt(" in src  # the ops really are packed
    special = [np.nan, np.inf, -np.inf, 0.0, -0.0, 5e-324, -5e-324, 1.0, -1.0, 2.5, -0.3, 1e300, -7.0]
    rng = np.random.default_rng(2)
    pairs = [(a, b) for a in special for b in special] + [tuple(v) for v in rng.normal(0, 3, (64, 2))]
    n = len(pairs) // 3 * 3
    abc = np.column_stack([np.array(pairs[:n], dtype=float), rng.uniform(0, 1, n)])
    X = abc.reshape(-1, 3 * 3)  # 3 blocks x (a, b, c) per member
    N = X.shape[0]
    Y = np.zeros((N, L.y_size))
    PAR = np.tile(L.default_params(), (N, 1)) if L.par_size else np.zeros((N, 0))
    batch_library(L).all_outputs(0.0, X, Y, PAR)
    outputs, _ = L.glue(compiled=False)
    want = np.zeros((L.y_size, N))
    with np.errstate(all="ignore"):
        outputs(0.0, X.T.copy(), want, PAR.T.copy())
    want = want.T
    same = (Y == want) & (np.signbit(Y) == np.signbit(want)) | (np.isnan(Y) & np.isnan(want))
    bad = np.argwhere(~same)
    assert bad.size == 0, f"member {bad[0][0]}, signal {bad[0][1]}: {Y[tuple(bad[0])]!r} != {want[tuple(bad[0])]!r}"


# ---------------------------------------------------------------------------------- the folds
@register
class _AngleOfAttack(Block):
    inputs = (Port("u", 1, "1"),)
    outputs = (Port("y", 3, "1"),)

    @staticmethod
    def output(t, x, u, p, y):
        c = clip(u.u, -1.0, 1.0)
        y.y[0] = np.sin(np.abs(np.arcsin(c)))  # = |c|
        y.y[1] = np.sin(np.arcsin(c))          # = c
        y.y[2] = np.sin(np.arcsin(u.u))        # not clipped: NaN outside [-1, 1], kept


def test_the_generator_computes_what_the_kernel_writes_sin_of_asin_is_not_folded():
    """sin(|asin c|) = |c| is the kernel's to write (FinHydrodynamics does): a fold in the generator
    alone would give the C backends other bits than numba, which runs the kernel as written."""
    d = Diagram("aoa")
    d.add("src", __import__("robofish.blocks.math", fromlist=["Constant"]).Constant(size=1))
    d.add("aoa", _AngleOfAttack())
    d.connect("src.y", "aoa.u")
    L = d.compile()
    tr = trace_layout(L)
    off = L.out_offset[("aoa", "y")]
    roots = [tr.outputs[off + i] for i in range(3)]
    assert [r.op for r in roots] == ["sin"] * 3
    assert roots[0].args[0].op == "abs" and roots[0].args[0].args[0].op == "asin"
    for u in (-3.0, -1.0, -0.4, 0.0, 0.7, 1.0, 2.0, np.nan):
        got = evaluate(dict(enumerate(roots)), lambda kind, i: u if kind == "par" else 0.0)
        c = np.clip(u, -1, 1)
        with np.errstate(invalid="ignore"):  # asin outside [-1, 1]: NaN, on purpose
            want = [np.sin(np.abs(np.arcsin(c))), np.sin(np.arcsin(c)), np.sin(np.arcsin(u))]
        np.testing.assert_array_equal([got[0], got[1], got[2]], want)


def test_the_fins_lift_direction_is_the_clipped_cosine_itself():
    """Eq. (9)'s sin α is |n·v̂| (clipped) in the block, with no sin of an asin in the fins' graph."""
    L = load_layout("robofish")
    tr = trace_layout(L)
    for fin in ("hydro1", "hydro2", "hydro3"):
        F = [tr.outputs[L.out_offset[(fin, "F")] + i] for i in range(3)]
        ops = {(n.op, getattr(n.args[0], "op", None)) for n in ordered_nodes(F)}
        assert ("sin", "abs") not in ops and ("sin", "asin") not in ops, fin
        assert ("abs", "min") in ops  # |clip(n·v̂, -1, 1)|


def test_values_of_the_parameters_alone_are_computed_once_per_advance():
    """The fins' 0.5 ρ (eq. 5) depends on parameters only: it lives in rf_invariants, not in the step."""
    L = load_layout("robofish")
    src = model_sources(L)["rf_model.c"]
    invariants = src[src.index("static void rf_invariants"):]
    invariants = invariants[:invariants.index("\n}\n")]
    step = src[src.index("static int rf_rk4_step"):]
    step = step[:step.index("\n}\n")]
    rho = L.par_offset[("hydro1", "rho")]
    assert f"par[{rho}]" in invariants and f"par[{rho}]" not in step
