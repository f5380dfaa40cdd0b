"""Code specialised for the switches (parameters with ``choices``): the C backends compile a diagram for
its members' switch values, so the branches they turn off are never computed, and fall back to code
for other values (or to the general code, for members that differ) without a wrong step."""
import numpy as np
import pytest

from robofish.assembly import load_layout
from robofish.codegen.c_emit import ordered_nodes
from robofish.codegen.c_library import batch_library
from robofish.codegen.trace import switch_indices, switch_values, trace_layout
from robofish.simulator import Simulator

STRIKE = "hull.strike_model"


@pytest.fixture(scope="module")
def fish():
    return load_layout("robofish")


def _ops(trace) -> dict:
    count: dict = {}
    for n in ordered_nodes(list(trace.derivs.values())):
        count[n.op] = count.get(n.op, 0) + 1
    return count


def test_the_switches_are_the_parameters_with_choices(fish):
    names = {f"{b}.{p}" for (b, p), off in fish.par_offset.items() if off in switch_indices(fish)}
    assert {STRIKE, "fin1.side", "fin2.side", "fin1.z_sign"} <= names
    assert "hull.eps" not in names and "hydro3.c_L1" not in names
    values = switch_values(fish)
    assert values[fish.par_offset[("hull", "strike_model")]] == 1.0   # the regularised eq. 16 by default


def test_specialised_code_leaves_out_the_branches_a_switch_turns_off(fish):
    general = _ops(trace_layout(fish, updates=False))
    canonical = _ops(trace_layout(fish, updates=False, switches=switch_values(fish)))
    off = dict(switch_values(fish))
    off[fish.par_offset[("hull", "strike_model")]] = 0.0
    no_strike = _ops(trace_layout(fish, updates=False, switches=off))
    # eq. 16 written both ways, a|b|/(b² + ε²) and a/sqrt(b² + ε²), 6 times over the pairs of Vx, Vy,
    # Vz: the regularised form keeps its 6 divisions and drops the literal form's 6 divisions and its
    # 3 square roots (one per b)
    assert general["div"] - canonical["div"] == 6
    assert general["sqrt"] - canonical["sqrt"] == 3
    assert canonical["div"] - no_strike["div"] == 6          # no strike moment: neither form
    assert sum(canonical.values()) < sum(general.values())
    assert "eq" not in canonical and "where" in general      # no select on a switch is left


def _run(layout, backend, plan, batch=1, duration=0.3):
    """Simulate ``duration`` per step of ``plan`` (a list of {param: values per member}), changing the
    parameters between the steps, and return the concatenated records."""
    sim = Simulator(layout, batch=batch, backend=backend)
    sim.set_inputs(f=1.2, P1=20.0, P3=25.0, O3=15.0)
    parts = []
    for params in plan:
        for k, v in params.items():
            sim.set_param(k, v)
        parts.append(sim.simulate(duration, record_dt=0.01).data)
    return np.concatenate(parts), sim


@pytest.mark.parametrize("backend", ["c", "simd"])
def test_a_switch_changed_between_runs_takes_the_code_for_its_value(fish, backend):
    plan = [{}, {STRIKE: 2.0}, {STRIKE: 0.0}, {STRIKE: 1.0}]
    fast, sim = _run(fish, backend, plan)
    ref, _ = _run(fish, "numpy", plan)
    scale = np.abs(ref).max(axis=(0, 1))
    assert (np.abs(fast - ref).max(axis=(0, 1)) <= 1e-9 * np.maximum(scale, 1e-12)).all()
    # the strike moment matters on this swim: a run that ignored the change would differ
    still, _ = _run(fish, "numpy", [{}, {}, {}, {}])
    assert np.abs(still - ref).max() > 1e-6
    # one library per value met, each specialised for it
    values = sorted(dict(k)[fish.par_offset[("hull", "strike_model")]] for k in sim._backend._libs)
    assert values == [0.0, 1.0, 2.0]


@pytest.mark.parametrize("backend", ["c", "simd"])
def test_members_with_different_switches_run_the_general_code_bit_for_bit(fish, backend):
    per_member = {STRIKE: np.array([0.0, 1.0, 2.0])}
    mixed, sim = _run(fish, backend, [per_member], batch=3)
    assert sim._backend._lib is sim._backend._libs[()]          # the general code: switches read at run time
    for m, value in enumerate(per_member[STRIKE]):
        alone, one = _run(fish, "c", [{STRIKE: value}])       # specialised for this member's value
        (key,) = [k for k, lib in one._backend._libs.items() if lib is one._backend._lib]
        assert dict(key)[fish.par_offset[("hull", "strike_model")]] == value
        assert np.array_equal(mixed[:, m, :], alone[:, 0, :]), value


def test_specialised_code_refuses_other_values_and_leaves_the_members_alone(fish):
    lib = batch_library(fish, switch_values(fish))
    sim = Simulator(fish, batch=1, backend="numpy")
    sim.set_inputs(f=1.2, P3=25.0)
    sim.set_param(STRIKE, 2.0)
    X, Y, PAR = sim.X.copy(), sim.Y.copy(), sim.PAR.copy()
    failed, fail_time = np.zeros(1, bool), np.zeros(1)
    none = (np.zeros((1, 1, 1)), np.zeros(0, np.int64))
    assert not lib.advance(0.0, 1e-3, 10, X, Y, PAR, None, failed, fail_time, *none, 0, 0, 0)
    assert np.array_equal(X, sim.X) and np.array_equal(Y, sim.Y)
    assert not lib.all_outputs(0.0, X, Y, PAR)
    general = batch_library(fish)
    assert general.advance(0.0, 1e-3, 10, X, Y, PAR, None, failed, fail_time, *none, 0, 0, 0)
    assert not np.array_equal(X, sim.X)


def test_simulators_of_one_layout_on_two_threads_each_run_their_own_switches(fish):
    """The backend is shared by a layout's simulators; each call runs the code it checked."""
    from concurrent.futures import ThreadPoolExecutor

    plans = {value: [{STRIKE: value}] * 300 for value in (0.0, 1.0, 2.0)}   # many short calls: many swaps
    alone = {value: _run(fish, "c", plan, duration=0.003)[0] for value, plan in plans.items()}
    with ThreadPoolExecutor(3) as pool:
        together = dict(zip(plans, pool.map(lambda plan: _run(fish, "c", plan, duration=0.003)[0], plans.values())))
    for value in plans:
        assert np.array_equal(together[value], alone[value]), value
