"""Code specialised for the members' parameters (robofish.codegen.trace.fixed_values): the C backends
compile a diagram for the switches (parameters with ``choices``) its members share and for the
parameters that are zero in all of them, so the branches and terms those turn off are never
computed, and fall back to code for other values without a wrong step."""
import numpy as np
import pytest

from robofish.assembly import load_layout
from robofish.codegen.c_emit import ordered_nodes
from robofish.codegen.c_library import batch_library
from robofish.codegen.trace import fixed_values, switch_values, trace_layout
from robofish.simulator import Simulator

STRIKE = "hull.strike_model"
DRAG1 = "hydro2.c_D1"    # eq. 6's drag term linear in the angle of attack: 0 in the shipped fish


@pytest.fixture(scope="module")
def fish():
    return load_layout("robofish")


def _ops(trace) -> dict:
    count: dict = {}
    for n in ordered_nodes(list(trace.derivs.values())):
        count[n.op] = count.get(n.op, 0) + 1
    return count


def test_the_switches_are_the_parameters_with_choices(fish):
    names = {f"{b}.{p}" for (b, p), off in fish.par_offset.items() if off in fish.switch_index}
    assert {STRIKE, "fin1.side", "fin2.side", "fin1.z_sign"} <= names
    assert "hull.eps" not in names and "hydro3.c_L1" not in names
    values = switch_values(fish)
    assert values[fish.par_offset[("hull", "strike_model")]] == 1.0   # the regularised eq. 16 by default


def test_specialised_code_leaves_out_the_branches_a_switch_turns_off(fish):
    general = _ops(trace_layout(fish, updates=False))
    canonical = _ops(trace_layout(fish, updates=False, fixed=switch_values(fish)))
    off = dict(switch_values(fish))
    off[fish.par_offset[("hull", "strike_model")]] = 0.0
    no_strike = _ops(trace_layout(fish, updates=False, fixed=off))
    # eq. 16 written both ways, a|b|/(b² + ε²) and a/sqrt(b² + ε²), 6 times over the pairs of Vx, Vy,
    # Vz: the regularised form keeps its 6 divisions and drops the literal form's 6 divisions and its
    # 3 square roots (one per b)
    assert general["div"] - canonical["div"] == 6
    assert general["sqrt"] - canonical["sqrt"] == 3
    assert canonical["div"] - no_strike["div"] == 6          # no strike moment: neither form
    assert sum(canonical.values()) < sum(general.values())
    assert "eq" not in canonical and "where" in general      # no select on a switch is left


def _simple(ops: dict) -> int:
    return sum(n for op, n in ops.items() if op not in ("div", "sqrt", "sin", "cos", "atan2", "asin"))


def test_the_code_is_fixed_for_the_zero_parameters_every_member_shares(fish):
    par = fish.default_params()
    zeros = {i for i, v in enumerate(par) if v == 0.0}
    assert zeros and set(fixed_values(fish)) == zeros | set(fish.switch_index.tolist())
    i = fish.par_offset[("hydro2", "c_D1")]
    rows = np.repeat(par[None], 3, axis=0)
    rows[1, i] = 0.2                                              # one member's term is on
    assert i not in fixed_values(fish, rows) and set(fixed_values(fish, rows)) == set(fixed_values(fish)) - {i}
    rows[1, i] = -0.0                                             # -0 is not the +0 the code folds
    assert i not in fixed_values(fish, rows)
    strike = fish.par_offset[("hull", "strike_model")]
    rows[1, strike] = 2.0                                         # members differ: the switch is read at run time
    assert strike not in fixed_values(fish, rows)
    # a zero coefficient's products and sums are gone, and nothing else
    with_zeros = _ops(trace_layout(fish, updates=False, fixed=fixed_values(fish)))
    switches_only = _ops(trace_layout(fish, updates=False, fixed=switch_values(fish)))
    assert _simple(with_zeros) < _simple(switches_only) - 20
    assert {op: n for op, n in with_zeros.items() if _simple({op: n}) == 0} == \
        {op: n for op, n in switches_only.items() if _simple({op: n}) == 0}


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


_REFERENCE: dict = {}


def _reference(layout, plan):
    """The numpy run of ``plan`` (one member), once per test process: the C and the vector C tests
    compare with the same run (each costs seconds on the numpy path)."""
    key = (id(layout), repr(plan))
    if key not in _REFERENCE:
        _REFERENCE[key] = _run(layout, "numpy", plan)[0]
    return _REFERENCE[key]


@pytest.mark.parametrize("backend", ["c", "simd"])
def test_a_switch_changed_between_runs_takes_the_code_for_its_value(fish, backend):
    plan = [{}, {STRIKE: 2.0}, {STRIKE: 0.0}, {STRIKE: 1.0}]
    fast, sim = _run(fish, backend, plan)
    ref = _reference(fish, plan)
    scale = np.abs(ref).max(axis=(0, 1))
    assert (np.abs(fast - ref).max(axis=(0, 1)) <= 1e-9 * np.maximum(scale, 1e-12)).all()
    # the strike moment matters on this swim: a run that ignored the change would differ
    still = _reference(fish, [{}, {}, {}, {}])
    assert np.abs(still - ref).max() > 1e-6
    # one library per value met, each specialised for it
    values = sorted(dict(k)[fish.par_offset[("hull", "strike_model")]] for k in sim._backend._libs)
    assert values == [0.0, 1.0, 2.0]


def _key(sim) -> dict:
    """The parameter values the code a simulator's backend runs was specialised for."""
    (key,) = [k for k, lib in sim._backend._libs.items() if lib is sim._backend._lib]
    return dict(key)


@pytest.mark.parametrize("backend", ["c", "simd"])
def test_members_with_different_switches_run_the_general_code_bit_for_bit(fish, backend):
    per_member = {STRIKE: np.array([0.0, 1.0, 2.0])}
    mixed, sim = _run(fish, backend, [per_member], batch=3)
    assert fish.par_offset[("hull", "strike_model")] not in _key(sim)   # the switch read at run time
    for m, value in enumerate(per_member[STRIKE]):
        alone, one = _run(fish, "c", [{STRIKE: value}])       # specialised for this member's value
        assert _key(one)[fish.par_offset[("hull", "strike_model")]] == value
        assert np.array_equal(mixed[:, m, :], alone[:, 0, :]), value


@pytest.mark.parametrize("backend", ["c", "simd"])
def test_a_zero_parameter_set_on_takes_the_code_that_computes_its_term(fish, backend):
    plan = [{}, {DRAG1: 0.8}, {DRAG1: -0.0}, {DRAG1: 0.0}]
    fast, sim = _run(fish, backend, plan)
    ref = _reference(fish, plan)
    scale = np.abs(ref).max(axis=(0, 1))
    assert (np.abs(fast - ref).max(axis=(0, 1)) <= 1e-9 * np.maximum(scale, 1e-12)).all()
    still = _reference(fish, [{}, {}, {}, {}])
    assert np.abs(still - ref).max() > 1e-6                      # the term matters on this swim
    assert fish.par_offset[("hydro2", "c_D1")] in _key(sim)       # the last run: 0 again, folded again
    # members that differ: the term computed for all, each member as it runs alone, to the bit
    per_member = {DRAG1: np.array([0.0, 0.8, 0.0])}
    mixed, batch = _run(fish, backend, [per_member], batch=3)
    assert fish.par_offset[("hydro2", "c_D1")] not in _key(batch)
    for m, value in enumerate(per_member[DRAG1]):
        alone, _ = _run(fish, backend, [{DRAG1: value}])
        assert np.array_equal(mixed[:, m, :], alone[:, 0, :]), value


def test_a_run_after_a_mixed_batch_takes_the_specialised_code_again(fish):
    _run(fish, "c", [{DRAG1: np.array([0.0, 0.8])}], batch=2)
    _, sim = _run(fish, "c", [{}])                                # the same layout: the backend is shared
    assert _key(sim) == fixed_values(fish)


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
    for name, value in ((STRIKE, 1.0), (DRAG1, 0.3), (DRAG1, -0.0)):   # a zero the code folded, set on (or -0)
        sim.set_param(STRIKE, 1.0)
        sim.set_param(DRAG1, 0.0)
        sim.set_param(name, value)
        PAR = sim.PAR.copy()
        refused = not batch_library(fish, fixed_values(fish)).advance(0.0, 1e-3, 10, X, Y, PAR, None, failed,
                                                                      fail_time, *none, 0, 0, 0)
        assert refused == (name == DRAG1), (name, value)
        X[...] = sim.X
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
