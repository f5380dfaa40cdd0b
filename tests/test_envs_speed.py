"""The environments' fast paths give the simulator's bits: a period in one C call equals
Simulator.advance_to, and the one input path (Simulator.set_input_columns) equals set_input."""
import shutil

import numpy as np
import pytest

from robofish.api import load
from robofish.simulator import Simulator

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="the C backends need gcc")


@pytest.fixture(scope="module")
def layout():
    return load("robofish").layout


def _commanded(sim, rng):
    cols = np.array([sim.layout.input_column[n] for n in ("f", "P3", "O3")])
    sim.set_input_columns(cols, np.stack([rng.uniform(0.5, 3.0, sim.N), rng.uniform(0, 30, sim.N),
                                          rng.uniform(-20, 20, sim.N)], axis=1))


@pytest.mark.parametrize("backend,n", [("simd", 1), ("simd", 7), ("c", 3)])
def test_a_period_in_one_call_equals_advance_to_bit_for_bit(layout, backend, n):
    """Several periods with new commands each (a partial last chunk for simd, a member diverging
    on purpose): states, every signal, time and divergence marks equal advance_to's."""
    from robofish.envs.one_call import one_call_advance

    ref, fast = (Simulator(layout, batch=n, dt=0.005, backend=backend) for _ in range(2))
    advance = one_call_advance(fast, 10)
    assert advance is not None
    r1, r2 = np.random.default_rng(1), np.random.default_rng(1)
    for k in range(1, 7):
        _commanded(ref, r1)
        _commanded(fast, r2)
        if k == 3:  # member n - 1 diverges: a non-finite velocity
            for s in (ref, fast):
                s.X[n - 1, layout.state_decl("body.V")[0]] = np.nan
        try:
            ref.advance_to(k * 0.05, events_at_end=False)
        except Exception:
            pass
        advance(k * 0.05)
        assert fast.t == ref.t
        np.testing.assert_array_equal(fast.X, ref.X)
        np.testing.assert_array_equal(fast.Y, ref.Y)
        np.testing.assert_array_equal(fast.failed, ref.failed)
        np.testing.assert_array_equal(fast.fail_time, ref.fail_time)
    assert fast.failed[n - 1] and (n == 1 or not fast.failed[:n - 1].any())
    assert np.ptp(fast.X[:, layout.state_decl("body.position")[0]]) > 0 or n == 1   # the members differ


def test_the_batch_segments_cover_every_member_once(layout):
    """SimdBatch.segments (what the one-call period chunks by): consecutive, covering 0..N, whole
    chunks of its library but for the last segment's tail; threads() a positive count."""
    from robofish.codegen.simd_batch import simd_batch, threads

    batch = simd_batch(layout)
    for n in (1, 3, 4, 5, 8, 9, 13, 1024, 1027):
        segs = batch.segments(n)
        assert segs[0][1] == 0 and segs[-1][2] == n
        assert all(b1 == a2 for (_, _, b1), (_, a2, _) in zip(segs, segs[1:]))
        assert all((b - a) % lib.W == 0 for lib, a, b in segs[:-1]) and all(b > a for _, a, b in segs)
    assert isinstance(threads(), int) and threads() >= 1


def test_parameters_changed_in_place_are_read_after_reload_parameters(layout):
    from robofish.envs.one_call import one_call_advance

    ref, fast, stale = (Simulator(layout, batch=2, dt=0.005, backend="simd") for _ in range(3))
    advance, stale_advance = one_call_advance(fast, 10), one_call_advance(stale, 10)
    for s in (ref, fast, stale):
        s.set_inputs(f=2.0, P3=20.0)
    ref.advance_to(0.05, events_at_end=False)
    advance(0.05)
    stale_advance(0.05)
    for s in (ref, fast, stale):
        s.set_param("hull.C_D", [[0.3], [1.2]])
    advance.reload_parameters()
    ref.advance_to(0.1, events_at_end=False)
    advance(0.1)
    stale_advance(0.1)
    np.testing.assert_array_equal(fast.X, ref.X)
    assert not np.array_equal(stale.X, ref.X)     # without the reload the old drag coefficients stay


@pytest.mark.parametrize("backend", ["simd", "c"])
def test_a_zero_parameter_set_on_mid_run_takes_the_code_that_computes_its_term(layout, backend):
    """The period runs the code specialised for its members' parameters (their zeros folded); a
    zero set on (after reload_parameters, which the vector path needs for any change) takes code
    that computes the term again, bit for bit with advance_to."""
    from robofish.envs.one_call import one_call_advance

    ref, fast = (Simulator(layout, batch=2, dt=0.005, backend=backend) for _ in range(2))
    advance = one_call_advance(fast, 10)
    for s in (ref, fast):
        s.set_inputs(f=2.0, P3=20.0, O3=10.0)
    for k, drag in enumerate(([0.0, 0.0], [0.0, 0.8], [0.0, 0.0]), start=1):
        for s in (ref, fast):
            s.set_param("hydro3.c_D1", [[drag[0]], [drag[1]]])
        if hasattr(advance, "reload_parameters"):
            advance.reload_parameters()
        ref.advance_to(k * 0.05, events_at_end=False)
        advance(k * 0.05)
        np.testing.assert_array_equal(fast.X, ref.X)
        np.testing.assert_array_equal(fast.Y, ref.Y)
    assert not np.array_equal(fast.X[0], fast.X[1])      # the term changed member 1's swim


def test_plants_that_need_the_simulator_get_no_one_call_path():
    from robofish.envs.one_call import one_call_advance

    sensors = load("robofish-sensors").layout     # sampled IMU and pressure blocks
    assert one_call_advance(Simulator(sensors, dt=0.005, backend="simd"), 10) is None
    assert one_call_advance(Simulator(load("robofish").layout, dt=0.005, backend="numpy"), 10) is None


def test_set_input_columns_is_the_one_input_path(layout):
    """set_input writes through set_input_columns: the same U and signals; without outputs the
    inputs' own signals follow at once and the others wait for the next advance."""
    a, b = Simulator(layout, batch=2, backend="numpy"), Simulator(layout, batch=2, backend="numpy")
    a.set_input("P3", 20.0)
    b.set_input_columns(layout.input_column["P3"], np.array([20.0, 20.0]))
    np.testing.assert_array_equal(a.U, b.U)
    np.testing.assert_array_equal(a.Y, b.Y)
    cols = np.array([layout.input_column["f"], layout.input_column["O3"]])
    before = b.Y.copy()
    b.set_input_columns(cols, np.array([[1.0, -5.0], [2.0, 5.0]]), outputs=False)
    np.testing.assert_array_equal(b.U[:, cols], [[1.0, -5.0], [2.0, 5.0]])
    sig = layout.input_offset[cols]
    np.testing.assert_array_equal(b.Y[:, sig], b.U[:, cols] * layout.input_gain[cols])   # O3 in rad
    assert b.Y[1, sig[1]] == pytest.approx(np.radians(5.0))
    others = np.setdiff1d(np.arange(layout.y_size), sig)
    np.testing.assert_array_equal(b.Y[:, others], before[:, others])
    b._refresh()
    c = Simulator(layout, batch=2, backend="numpy")
    c.set_inputs(P3=20.0)
    c.set_input("f", np.array([1.0, 2.0]))
    c.set_input("O3", np.array([-5.0, 5.0]))
    np.testing.assert_array_equal(b.Y, c.Y)


def test_envs_write_commands_through_set_input_columns(monkeypatch):
    from robofish.envs import make

    calls = []
    original = Simulator.set_input_columns
    monkeypatch.setattr(Simulator, "set_input_columns", lambda self, *a, **k: (calls.append(a), original(self, *a, **k)))
    env = make(task="Cruise")
    env.reset(seed=0)
    env.step(np.array([1.0, 1.0, 1.0]))
    assert len(calls) == 2          # the reset's period and the step's: one call each
    sim = env.core.plant.sim
    f = sim.layout.input_column["f"]
    assert sim.U[0, f] > sim.layout.diagram.inputs["f"].start   # the command moved up, rate limited


def test_the_bench_section_runs_and_reports_both_paths():
    """robofish bench (f) on a small batch: figures for the env and its physics, measured in turns
    (no speed asserted: the machine is shared)."""
    from robofish.envs.bench import run_rl

    lines = []
    r = run_rl(quick=True, say=lines.append, n=8, per_block=3)
    v, s = r["vector"], r["single"]
    assert v["one_call"] and v["env_steps_per_s"] > 0 and v["physics_steps_per_s"] > 0
    assert s["env_step_us"] > 0 and s["c_physics_step_us"] > 0 and s["wrapped_step_us"] > 0
    text = "\n".join(lines)
    assert "load average" in text and "gymnasium.make's wrappers" in text and "backend='c'" in text
    # the two figures, each on its own line with what it is judged against
    assert any(l.strip().startswith("N = 8 vector env:") and "physics alone" in l for l in lines)
    assert any(l.strip().startswith("one env step beyond its physics:") and "µs of CPU" in l for l in lines)
    assert set(r["targets"]) == {"RL: N = 8 >= 100 000 env-steps/s",
                                 "RL: one env step <= 50 µs beyond its physics (CPU time, gymnasium.make's env)"}
    assert s["wrapped_overhead_cpu_us"] == s["wrapped_step_cpu_us"] - s["physics_step_cpu_us"]


def test_set_input_goes_through_set_input_columns_after_its_checks(layout, monkeypatch):
    from robofish.errors import RobofishError

    sim = Simulator(layout, batch=3, backend="numpy")
    seen = []
    original = Simulator.set_input_columns
    monkeypatch.setattr(Simulator, "set_input_columns", lambda self, c, v, **k: (seen.append((c, np.array(v))),
                                                                                original(self, c, v, **k)))
    sim.set_input("P3", 12.0)
    assert seen[0][0] == layout.input_column["P3"] and np.array_equal(seen[0][1], [12.0] * 3)
    with pytest.raises(RobofishError):
        sim.set_input("P3", 1e9)          # out of the declared range: refused before the write
    assert len(seen) == 1 and np.array_equal(sim.U[:, layout.input_column["P3"]], [12.0] * 3)
    sim.set_input_columns([layout.input_column["f"], layout.input_column["O3"]], 0.5)   # a scalar broadcasts
    assert np.array_equal(sim.U[:, [layout.input_column["f"], layout.input_column["O3"]]], np.full((3, 2), 0.5))


@pytest.mark.parametrize("task,obs,assembly", [("Cruise", "state", None), ("DepthHold", "sensors", None),
                                               ("PathFollow", "state", "robofish-heading-hold"),
                                               ("PoseControl", "state", None), ("Schooling", "state", None)])
def test_the_one_member_float_path_equals_the_numpy_batch_bit_for_bit(task, obs, assembly):
    """FishEnv steps its member on Python floats (robofish.envs.one_member); a one-member vector env
    steps the same task code on numpy arrays: the same observations, rewards, ends and info flags,
    through autoresets, set-point inputs (an autopilot assembly) and a member that diverges."""
    pytest.importorskip("gymnasium")
    from robofish.envs import make

    kw = dict(task=task, obs=obs, assembly=assembly, max_episode_steps=5)
    one, batch = make(**kw), make(num_envs=1, **kw)
    o1, _ = one.reset(seed=4)
    o2, _ = batch.reset(seed=4)
    assert o1.dtype == np.float32 and np.array_equal(o1, o2[0])
    rng = np.random.default_rng(1)
    ends, ended, diverged = 0, False, False
    for k in range(16):
        if k == 9:   # diverge both: the float path's checks and NaN handling against numpy's
            for env in (one, batch):
                sim = env.core.plant.sim
                sim.X[0, sim.layout.state_decl(f"{env.core.plant.body}.V")[0]] = np.nan
        a = rng.uniform(-1, 1, one.action_space.shape).astype(np.float32)
        o2, r2, te2, tr2, info2 = batch.step(a[None])
        if ended:   # the vector env's next-step autoreset is the single env's reset()
            o1, info1 = one.reset()
            r1, te1, tr1 = 0.0, False, False
        else:
            o1, r1, te1, tr1, info1 = one.step(a)
        assert np.array_equal(o1, o2[0]) and r1 == r2[0] and type(r1) is float
        assert (te1, tr1) == (bool(te2[0]), bool(tr2[0]))
        assert info1 == {**{key: bool(v[0]) for key, v in info2.items()}, "t": one.t}
        ended, diverged = te1 or tr1, diverged or info1["diverged"]
        ends += ended
    assert ends >= 3 and diverged and one.t == batch.t


def test_the_one_member_maths_equals_numpys_on_arrays():
    """The float maths (robofish.envs.readings.ONE) gives the bits of numpy's array functions the
    batch uses, non-finite values included (libm's math.sin(inf) raises; numpy's gives NaN)."""
    from robofish.envs.readings import BATCH, ONE
    from robofish.envs.tasks import wrap

    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-10, 10, 3000), rng.normal(0, 1e3, 1000), [np.inf, -np.inf, np.nan, 0.0, -0.0]])
    y = rng.permutation(x)
    with np.errstate(invalid="ignore"):
        for name in ("sin", "cos", "sqrt", "degrees", "abs"):
            arg = np.abs(x) if name == "sqrt" else x
            got = np.array([getattr(ONE, name)(float(v)) for v in arg])
            np.testing.assert_array_equal(got, getattr(BATCH, name)(arg), err_msg=name)
        np.testing.assert_array_equal([ONE.atan2(float(a), float(b)) for a, b in zip(x, y)], BATCH.atan2(x, y))
        np.testing.assert_array_equal([wrap(float(v)) for v in x], wrap(x))
