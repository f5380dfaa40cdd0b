"""The C backend: traced kernels, generated C against the numpy path, and the translation errors."""
import numpy as np
import pytest

from robofish.assembly import load_layout
from robofish.codegen import CodegenError
from robofish.codegen.c import model_sources
from robofish.codegen.c_library import ModelLibrary
from robofish.codegen.trace import evaluate, trace_layout
from robofish.framework import Block, Param, Port, State, register
from robofish.diagram import Diagram
from robofish.layout import Layout
from robofish.simulator import Simulator

SWIM = dict(f=1.2, P1=12.0, P2=8.0, P3=18.0, O1=10.0, O2=-5.0, O3=15.0)


def _numpy_sim(layout, n=1, **cmd):
    s = Simulator(layout, batch=n, backend="numpy")
    s.set_inputs(**cmd)
    return s


def test_trace_evaluates_like_the_numpy_glue():
    """The traced graph, evaluated by an independent interpreter, gives the glue's outputs and derivatives."""
    L = load_layout("robofish")
    tr = trace_layout(L)
    rng = np.random.default_rng(3)
    x = L.initial_state() + rng.normal(0, 0.1, L.x_size)
    q = L.state_offset[("body", "q")]
    x[q:q + 4] /= np.linalg.norm(x[q:q + 4])
    par = L.default_params()
    y = np.zeros(L.y_size)
    for name, i in L.input_index.items():
        y[i] = rng.uniform(0.1, 0.5)
    outputs, rhs = L.glue()
    Y = y[:, None].copy()
    dx = np.zeros((L.x_size, 1))
    rhs(0.3, x[:, None], Y, par[:, None], dx)
    leaves = lambda kind, i: {"x": x, "par": par, "y": y}[kind][i] if kind != "t" else 0.3
    got_y = evaluate({k: v for k, v in tr.outputs.items()}, leaves)
    got_dx = evaluate(tr.derivs, leaves)
    for k, v in got_y.items():
        assert np.isclose(v, Y[k, 0], rtol=1e-13, atol=1e-15), k
    for k, v in got_dx.items():
        assert np.isclose(v, dx[k, 0], rtol=1e-13, atol=1e-15), k


def test_euler_angles_drop_out_of_the_derivatives():
    """Outputs no derivative reads (the Euler angles: atan2, asin) are not in the RK4 stages."""
    L = load_layout("robofish")
    c = model_sources(L)["rf_model.c"]
    step = c[c.index("static int rf_rk4_step"):]
    step = step[:step.index("\n}\n")]
    assert "atan2(" not in step and "atan2(" in c


@pytest.mark.parametrize("name", ["robofish", "robofish-dorsal", "robofish-tail-only"])
def test_c_batch_agrees_with_numpy(name):
    L = load_layout(name)
    cmd = {k: v for k, v in SWIM.items() if k in L.diagram.inputs}
    runs = {}
    for backend in ("numpy", "c"):
        s = Simulator(L, batch=3, backend=backend)
        s.set_inputs(**cmd)
        s.set_param("hull.C_D", np.array([[0.5], [0.672], [0.9]]))
        runs[backend] = s.simulate(2.0, record_dt=0.05).data
    ref = runs["numpy"]
    assert np.all(np.isfinite(ref))
    scale = np.maximum(np.abs(ref).max(axis=0, keepdims=True), 1e-6)
    assert np.max(np.abs(runs["c"] - ref) / scale) < 1e-9
    assert not np.allclose(ref[:, 0], ref[:, 2])  # members really differ (C_D per member)


def test_one_member_model_steps_like_the_simulator():
    """rf_advance_to (what a native FMU runs) follows Simulator.advance_to, off-grid stops included."""
    L = load_layout("robofish")
    m = ModelLibrary(L)
    s = m.new()
    sim = _numpy_sim(L, **SWIM)
    for k, v in SWIM.items():
        m.set_input(s, k, v)
    for t_end in (0.25, 0.2505, 1.0, 2.3333):
        sim.advance_to(t_end)
        assert m.advance_to(s, t_end) == 0
        assert s.t == pytest.approx(sim.t, abs=1e-15)
        for ch in ("X", "Y", "Z", "yaw", "Vx", "zeta3"):
            ref = sim.channel(ch)[0]
            assert m.channel(s, ch) == pytest.approx(ref, rel=1e-10, abs=1e-12), (ch, t_end)


def test_divergence_is_reported_by_the_model():
    L = load_layout("robofish")
    m = ModelLibrary(L)
    s = m.new()
    off = L.par_offset[("body", "mass")]
    s.par[off] = 1e-300  # an absurdly light body: the state overflows within a step
    m.set_input(s, "f", 2.0)
    m.set_input(s, "P3", 40.0)
    assert m.advance_to(s, 1.0) == 1
    assert s.failed == 1 and 0.0 <= s.fail_time < 1.0


@pytest.mark.parametrize("key, value", [("body.mass", 1e-9), ("hydro3.c_L1", 1e12), ("hull.C_D", 1e6)])
def test_the_model_names_the_failing_block_as_the_simulator_does(key, value):
    """After a divergence the C model names the first non-finite block of the failing step: the
    simulator's own diagnosis of the same run (an independent replay, block by block in numpy)."""
    L = load_layout("robofish")
    m = ModelLibrary(L)
    s = m.new()
    off = L.par_offset[tuple(key.split("."))]
    s.par[off] = value
    m.set_input(s, "f", 3.0)
    m.set_input(s, "P3", 80.0)
    assert m.advance_to(s, 2.0) == 1
    sim = Simulator(L, batch=1, backend="numpy")
    sim.set_inputs(f=3.0, P3=80.0)
    sim.set_param(key, value)
    with np.errstate(all="ignore"):
        fail = sim.simulate(2.0, record_dt=0.1).failures[0]
    assert fail.time == s.fail_time
    # the block; the state before the blow-up ("; before it ...") is chaotic in its last digits
    assert m.failure_cause(s).split(";")[0] == fail.block.split(";")[0] != ""


# ------------------------------------------------------------------------ translation errors
@register
class _BranchyGain(Block):
    inputs = (Port("u", 1, "1"),)
    outputs = (Port("y", 1, "1"),)
    params = (Param("k", 2.0, "1"),)

    @staticmethod
    def output(t, x, u, p, y):
        if u.u > 0:  # a Python branch on a value: outside the kernel rules
            y.y[0] = p.k * u.u
        else:
            y.y[0] = 0.0


@register
class _StackingBlock(Block):
    inputs = (Port("u", 2, "1"),)
    outputs = (Port("y", 2, "1"),)
    states = (State("s", 2, "1"),)

    @staticmethod
    def output(t, x, u, p, y):
        y.y[0] = x.s[0]
        y.y[1] = x.s[1]

    @staticmethod
    def derivative(t, x, u, p, dx):
        v = np.stack([u.u[0], u.u[1]])
        dx.s[0] = v[0]


def _diagram(block, size):
    d = Diagram("bad")
    d.add("src", __import__("robofish.blocks.math", fromlist=["Constant"]).Constant(size=size))
    d.add("bad", block)
    d.connect("src.y", "bad.u")
    return Layout(d)


def test_a_python_branch_names_block_kernel_and_line():
    with pytest.raises(CodegenError) as e:
        model_sources(_diagram(_BranchyGain(), 1))
    msg = str(e.value)
    assert "bad (_BranchyGain)" in msg and "kernel output" in msg and "test_codegen.py:" in msg
    assert "if u.u > 0" in msg and "where()" in msg


def test_an_unsupported_numpy_call_is_named():
    with pytest.raises(CodegenError) as e:
        model_sources(_diagram(_StackingBlock(), 2))
    msg = str(e.value)
    assert "kernel derivative" in msg and "np.stack" in msg and "np.stack([u.u[0], u.u[1]])" in msg


@pytest.mark.parametrize("name,cmd", [("robofish-depth-hold", dict(f=1.0, P3=15.0, depth_ref=0.5)),
                                      ("robofish-waypoints", {})])
def test_sampled_noisy_closed_loop_in_c_draws_the_same_noise(name, cmd):
    """Sample hits, the sampled updates and the counter-based noise in C follow the numpy simulator."""
    L = load_layout(name)
    cmd = {k: v for k, v in cmd.items() if k in L.diagram.inputs}
    sim = Simulator(L, batch=1, backend="numpy", seed=11)
    sim.set_inputs(**cmd)
    m = ModelLibrary(L)
    s = m.new(seed=11)
    for k, v in cmd.items():
        m.set_input(s, k, v)
    for t_end in (0.4, 0.8, 1.2):  # the camera, the Kalman, the autopilots and the guidance each hit
        sim.advance_to(t_end)
        m.advance_to(s, t_end)
        ref, got = sim.Y[0], np.array(s.y[:L.y_size])
        assert np.max(np.abs(got - ref) / np.maximum(np.abs(ref), 1e-3)) < 1e-10, t_end
    assert list(s.next_hit[:len(L.discrete_blocks)]) == [sim._next_hit[b] for b in L.discrete_blocks]
    other = m.new(seed=12)
    for k, v in cmd.items():
        m.set_input(other, k, v)
    m.advance_to(other, 1.2)
    assert not np.allclose(np.array(other.y[:L.y_size]), np.array(s.y[:L.y_size]))  # the seed matters
