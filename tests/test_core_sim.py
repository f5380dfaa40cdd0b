"""The simulator API: complete state capture, reset, backends, batches, sampled blocks, errors."""
import numpy as np
import pytest

from robofish.errors import AssemblyError, CommandError, RobofishError, SimulationError
from robofish.framework import Block, Param, Port, State
from robofish.diagram import Diagram, Ref, SystemInput, SystemOutput
from robofish.layout import Layout
from robofish.simulator import SimState, Simulator

CMD = dict(f=1.9, P1=25, P2=10, O1=30, O2=30, P3=15, O3=10)


def test_state_round_trip_is_bit_for_bit(layout):
    ref = Simulator(layout)
    ref.set_inputs(**CMD)
    ref.advance_to(5.0)
    blob = ref.get_state().to_bytes()
    ref.advance_to(8.0)
    other = Simulator(layout)
    other.advance_to(1.234)  # anything: set_state must overwrite it all
    other.set_param("hydro3.S", 0.02)
    other.set_state(SimState.from_bytes(blob))
    assert other.t == 5.0
    other.advance_to(8.0)
    np.testing.assert_array_equal(other.X, ref.X)
    np.testing.assert_array_equal(other.Y, ref.Y)
    with pytest.raises(RobofishError):
        SimState.from_bytes(b"\x80\x04K\x01.")


def test_reset_and_chunked_stepping_match_one_run(layout):
    a = Simulator(layout)
    a.set_inputs(**CMD)
    a.advance_to(3.0)
    xa = a.X.copy()
    a.reset()
    assert a.t == 0.0 and np.all(a.state("body.V") == 0)
    a.set_inputs(**CMD)
    for k in range(1, 31):  # communication steps of 0.1 s
        a.advance_to(0.1 * k)
    np.testing.assert_array_equal(a.X, xa)


def test_off_grid_advance_takes_a_partial_step(layout):
    s = Simulator(layout, dt=1e-3)
    s.set_inputs(f=1.0, P3=15)
    s.advance_to(0.0105)
    assert s.t == 0.0105
    r = Simulator(layout, dt=5e-4)
    r.set_inputs(f=1.0, P3=15)
    r.advance_to(0.0105)
    np.testing.assert_allclose(s.X, r.X, atol=1e-12)


def test_numpy_and_compiled_paths_agree(layout):
    sims = [Simulator(layout, batch=2, backend=b) for b in ("numpy", "compiled")]
    for s in sims:
        s.set_inputs(f=np.array([1.5, 1.1]), P1=15, P2=np.array([15, 10]), O1=-45, O2=np.array([-45, 8]),
                     P3=np.array([0, 10]), O3=np.array([0, 35]))
        s.set_param("hydro3.c_L1", np.array([0.8, 0.6]))
    res = [s.simulate(1.0, record_dt=0.05) for s in sims]
    scale = np.maximum(np.abs(res[1].data), 1e-3)
    assert np.max(np.abs(res[0].data - res[1].data) / scale) < 1e-9


def test_batch_members_equal_single_runs(layout):
    f = np.array([0.8, 1.2, 1.6])
    O3 = np.array([0.0, 20.0, -30.0])
    # on one backend, bit for bit (auto runs a batch on the vector C and one member on the C backend,
    # which agree to rounding only: tests/test_backends.py)
    batch = Simulator(layout, batch=3, backend="numba")
    batch.set_inputs(f=f, P3=15, O3=O3)
    batch.set_param("hydro3.S", np.array([0.008, 0.009, 0.01]))
    rb = batch.simulate(3.0)
    for b in range(3):
        one = Simulator(layout, backend="numba")
        one.set_inputs(f=f[b], P3=15, O3=O3[b])
        one.set_param("hydro3.S", [0.008, 0.009, 0.01][b])
        np.testing.assert_array_equal(one.simulate(3.0).data[:, 0], rb.data[:, b])


def test_a_diverging_member_does_not_spoil_the_others(layout):
    s = Simulator(layout, batch=3)
    s.set_inputs(f=2.0, P3=60)
    s.set_param("hydro3.c_D0", np.array([0.1, -1e6, 0.1]))
    res = s.simulate(2.0)
    assert [f.member for f in res.failures] == [1]
    assert res.failures[0].time < 0.1 and "hydro" in res.failures[0].block
    assert np.all(np.isfinite(res.data[:, [0, 2]]))
    np.testing.assert_array_equal(res.data[:, 0], res.data[:, 2])
    assert np.isnan(res["X"][-1, 1])
    with pytest.raises(SimulationError, match="member 1 diverged"):
        res.raise_for_failures()


def test_input_and_parameter_errors_name_the_thing(layout):
    s = Simulator(layout)
    s.advance_to(0.5)
    with pytest.raises(CommandError, match=r"input f = nan at t = 0.5 s"):
        s.set_input("f", float("nan"))
    with pytest.raises(CommandError, match=r"P3 = 100 deg at t = 0.5 s is outside \[-90, 90\]"):
        s.set_input("P3", 100)
    with pytest.raises(AssemblyError, match="unknown parameter 'c_X'"):
        s.set_param("hydro3.c_X", 1.0)
    with pytest.raises(ValueError, match="body.mass = -1 is below"):
        s.set_param("body.mass", [-1, 1, 1])


# ---------------------------------------------------------------- sampled blocks (generic)
class Ramp(Block):
    """y = slope * t (continuous state), a test source."""
    outputs = (Port("y", 1, "1"),)
    states = (State("x", 1, "1"),)
    params = (Param("slope", 1.0, "1"),)
    feedthrough = {}

    @staticmethod
    def output(t, x, u, p, y):
        y.y[0] = x.x[0]

    @staticmethod
    def derivative(t, x, u, p, dx):
        dx.x[0] = p.slope + 0.0 * x.x[0]


class NoisySampler(Block):
    """Samples its input every period (zero-order hold) and adds seeded Gaussian noise."""
    inputs = (Port("u", 1, "1"),)
    outputs = (Port("y", 1, "1"),)
    discrete_states = (State("held", 1, "1"),)
    params = (Param("sigma", 0.0, "1", bounds=(0, None)),)
    feedthrough = {}
    sample = (0.1, 0.0)
    uses_rng = True

    @staticmethod
    def output(t, x, u, p, y):
        y.y[0] = x.held[0]

    def update(self, t, x, u, p, xn, rng):
        xn.held[0] = u.u + p.sigma * rng.normal(0)


def sampled_layout():
    d = Diagram(name="sampled")
    d.add("ramp", Ramp())
    d.add("s", NoisySampler())
    d.connect("ramp.y", "s.u")
    d.outputs["y"] = SystemOutput("y", Ref.parse("s.y[0]"))
    d.outputs["ramp"] = SystemOutput("ramp", Ref.parse("ramp.y[0]"))
    return Layout(d)


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_sample_and_hold_is_exact_at_sample_hits(backend):
    s = Simulator(sampled_layout(), dt=0.01, backend=backend)
    res = s.simulate(1.0, record_dt=0.01)
    y, t = res["y"][:, 0], res.t
    expected = np.floor(np.round(t / 0.1, 9)) * 0.1  # the value sampled at the last hit, held
    np.testing.assert_allclose(y, expected, atol=1e-12)


def test_sampler_noise_is_reproducible_and_part_of_the_state():
    L = sampled_layout()
    a = Simulator(L, batch=500, seed=7)
    a.set_param("s.sigma", 0.5)
    a.advance_to(0.55)
    st = a.get_state()
    ya = a.simulate(1.0, record_dt=0.1)["y"]
    b = Simulator(L, batch=500, seed=7)
    b.set_state(st)
    np.testing.assert_array_equal(b.simulate(1.0, record_dt=0.1)["y"], ya)
    noise = ya[-1] - (a.channel("ramp") - (a.t - 1.5))  # held sample at t = 1.5 minus the true ramp there
    assert np.mean(noise) == pytest.approx(0.0, abs=0.07) and np.std(noise) == pytest.approx(0.5, rel=0.1)
    c = Simulator(L, batch=500, seed=8)
    c.set_param("s.sigma", 0.5)
    c.advance_to(0.55)
    assert not np.array_equal(c.simulate(1.0, record_dt=0.1)["y"], ya)


def test_system_input_feeding_a_vector_port_needs_every_element(layout):
    d = layout.diagram
    bad = Diagram(name="x", blocks=dict(d.blocks), connections=list(d.connections),
                  inputs={k: v for k, v in d.inputs.items() if k != "P2"}, outputs=dict(d.outputs))
    with pytest.raises(AssemblyError, match=r"cpg.P\[1\] is not fed"):
        Layout(bad)
    dup = dict(d.inputs)
    dup["P2b"] = SystemInput("P2b", Ref.parse("cpg.P[1]"), "deg")
    with pytest.raises(AssemblyError, match="fed twice"):
        Layout(Diagram(name="x", blocks=dict(d.blocks), connections=list(d.connections), inputs=dup))


def test_changing_recomputes_the_signals_once_with_the_same_result():
    """Inside Simulator.changing() the signals wait; at its end they are what one set at a time gives."""
    from robofish.assembly import load_layout
    from robofish.simulator import Simulator

    L = load_layout("robofish")
    one, many = (Simulator(L, batch=3, backend="numpy") for _ in range(2))
    for s in (one, many):
        s.set_initial("body.V", [0.2, 0.0, 0.05])
    one.set_input("P3", [10.0, 20.0, 30.0])
    one.set_param("hull.C_D", [[0.5], [0.7], [0.9]])
    before = many.Y.copy()
    with many.changing():
        many.set_input("P3", [10.0, 20.0, 30.0])
        many.set_param("hull.C_D", [[0.5], [0.7], [0.9]])
        assert np.array_equal(many.Y, before)  # nothing recomputed yet
    assert np.array_equal(many.Y, one.Y) and not np.array_equal(many.Y, before)


def test_set_inputs_recomputes_the_signals_once_with_one_set_at_a_times_result(monkeypatch):
    from robofish.assembly import load_layout
    from robofish.simulator import Simulator

    L = load_layout("robofish")
    one, many = (Simulator(L, batch=2, backend="numpy") for _ in range(2))
    for name, value in (("f", 1.5), ("P3", [10.0, 20.0]), ("O3", -5.0)):
        one.set_input(name, value)
    calls = []
    real = many._backend.all_outputs
    monkeypatch.setattr(many._backend, "all_outputs", lambda *a: (calls.append(1), real(*a))[1])
    many.set_inputs(f=1.5, P3=[10.0, 20.0], O3=-5.0)
    assert len(calls) == 1 and np.array_equal(many.Y, one.Y)
