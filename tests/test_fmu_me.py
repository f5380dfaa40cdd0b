"""Native Model Exchange FMUs (--kind me|both), FMI 2.0 and 3.0: fmpy integrates them (CVode and
Euler) to the co-simulation FMU's and the simulator's trajectories, sampled blocks as time events;
directional and adjoint derivatives through the FMU API against central finite differences of the
same FMU; the declared ModelStructure dependencies against the sparsity seen numerically; the
state machine; the CLI's --kind."""
import ctypes
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import FMU2Model  # noqa: E402
from fmpy.fmi3 import FMU3Model  # noqa: E402

from helpers import one_line_error  # noqa: E402
from robofish.assembly import load_layout  # noqa: E402
from robofish.fmu_export.interface import input_starts  # noqa: E402
from robofish.simulator import Simulator  # noqa: E402

pytestmark = pytest.mark.fmu
if not (shutil.which("cc") or shutil.which("gcc")):
    pytest.skip("the native export needs a C compiler", allow_module_level=True)

H = 0.01
POSITION = ["X", "Y", "Z"]


@pytest.fixture(scope="session")
def build(builds):
    """(assembly, fmi, kind) -> the FMU, each built once for the session (both xdist workers)."""
    def get(assembly, fmi, kind="both"):
        return builds.native_fmu(assembly, fmi=fmi, kind=kind)
    return get


class Me:
    """An fmpy Model Exchange instance of either FMI version, initialised and in continuous-time
    mode, with name-based access; ``messages`` collects what the FMU logged."""

    def __init__(self, fmu):
        self.md = read_model_description(str(fmu))
        self.fmi = int(self.md.fmiVersion[0])
        self.var = {v.name: v for v in self.md.modelVariables}
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.nx = self.md.numberOfContinuousStates
        self.states = [u.variable.derivative.name for u in self.md.derivatives]
        self.derivatives = [u.variable.name for u in self.md.derivatives]
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.messages = []
        cls = FMU2Model if self.fmi == 2 else FMU3Model
        self.f = cls(guid=self.md.guid if self.fmi == 2 else self.md.instantiationToken, unzipDirectory=extract(str(fmu)),
                     modelIdentifier=self.md.modelExchange.modelIdentifier, instanceName="fish")
        if self.fmi == 2:
            from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, defaultCallbacks

            def log(env, name, status, category, message):
                self.messages.append(message.decode())
            cb = fmi2CallbackFunctions()
            for field, _ in fmi2CallbackFunctions._fields_:
                setattr(cb, field, getattr(defaultCallbacks, field))
            cb.logger = self._log = fmi2CallbackLoggerTYPE(log)
            self.f.instantiate(callbacks=cb)
            self.f.setupExperiment(startTime=0.0)
        else:
            self.f.instantiate(logMessage=lambda env, status, category, message: self.messages.append(message.decode()))
        self.f.enterInitializationMode()
        self.f.exitInitializationMode()
        self.next_event = self.update()
        self.f.enterContinuousTimeMode()

    def update(self):
        """The event iteration; the next event time (None: none)."""
        info = self.f.newDiscreteStates() if self.fmi == 2 else self.f.updateDiscreteStates()
        assert not info[0] and not info[1]  # no iteration needed, no termination
        return info[5] if info[4] else None

    def get(self, names):
        return np.array(self.f.getReal([self.vr[n] for n in names]) if self.fmi == 2 else
                        self.f.getFloat64([self.vr[n] for n in names]))

    def set(self, values: dict):
        vrs, vals = [self.vr[n] for n in values], [float(v) for v in values.values()]
        (self.f.setReal if self.fmi == 2 else self.f.setFloat64)(vrs, vals)

    def x(self):
        buf = (ctypes.c_double * self.nx)()
        self.f.getContinuousStates(buf, self.nx)
        return np.array(buf)

    def set_x(self, x):
        self.f.setContinuousStates((ctypes.c_double * self.nx)(*x), self.nx)

    def dx(self):
        buf = (ctypes.c_double * self.nx)()
        (self.f.getDerivatives if self.fmi == 2 else self.f.getContinuousStateDerivatives)(buf, self.nx)
        return np.array(buf)

    def f_of(self):
        """[der(states); outputs] as the FMU computes them."""
        return np.concatenate([self.dx(), self.get(self.outputs)])

    def directional(self, unknowns, knowns, seed):
        u, k = [self.vr[n] for n in unknowns], [self.vr[n] for n in knowns]
        return np.array(self.f.getDirectionalDerivative(u, k, list(seed)))

    def adjoint(self, unknowns, knowns, seed):
        u, k = [self.vr[n] for n in unknowns], [self.vr[n] for n in knowns]
        return np.array(self.f.getAdjointDerivative(u, k, list(seed), nSensitivity=len(k)))


# ---------------------------------------------------------------------------- trajectories
def simulator(assembly, stop):
    layout = load_layout(assembly)
    sim = Simulator(layout, batch=1, dt=1e-3)
    sim.set_inputs(**input_starts(layout))
    res = sim.simulate(stop, record_dt=H)
    res.raise_for_failures()
    return np.column_stack([res[n][:, 0] for n in POSITION])


def fmpy_run(fmu, fmi_type, stop, h=H, **options):
    """X, Y, Z every H s; ``h``: fmpy's step (its Euler steps once per output interval)."""
    res = fmpy.simulate_fmu(str(fmu), fmi_type=fmi_type, stop_time=stop, output_interval=h, output=POSITION,
                            record_events=False, **options)
    res = res[::round(H / h)]
    assert np.allclose(res["time"], np.arange(len(res)) * H) and res["time"][-1] == pytest.approx(stop)
    return np.column_stack([res[n] for n in POSITION])


CASES = [("robofish", 2), ("robofish", 3), ("robofish-depth-hold", 2),
         pytest.param("robofish-depth-hold", 3, marks=pytest.mark.slow),
         pytest.param("robofish-waypoints", 2, marks=pytest.mark.slow),
         pytest.param("robofish-waypoints", 3, marks=pytest.mark.slow)]


@pytest.mark.parametrize("assembly,fmi", CASES)
def test_cvode_on_the_me_fmu_agrees_with_the_cs_fmu_and_the_simulator(build, assembly, fmi):
    fmu = build(assembly, fmi)
    sim = simulator(assembly, 10.0)
    cs = fmpy_run(fmu, "CoSimulation", 10.0)
    me = fmpy_run(fmu, "ModelExchange", 10.0, solver="CVode", relative_tolerance=1e-10)
    assert np.max(np.abs(cs - sim)) < 1e-9  # the same RK4 as the simulator
    assert np.max(np.abs(me - cs)) <= 1e-6 and np.max(np.abs(me - sim)) <= 1e-6
    assert np.ptp(me[:, 0]) > 0.05 or np.ptp(me[:, 2]) > 0.05  # it moved: not a trivial agreement


def test_an_input_step_between_steps_is_an_input_event_in_me_as_a_new_value_in_cs(build):
    """fmpy changes an input table's value at its discontinuity: for the ME FMU through event mode
    (continuous inputs: the next derivative evaluation sees the new value), for the CS FMU at that
    communication point; the trajectories agree."""
    fmu = build("robofish-depth-hold", 2)
    sig = np.array([(0.0, 1.0, 15.0), (0.75, 1.0, 15.0), (0.75, 1.5, 25.0), (2.0, 1.5, 25.0)],
                   dtype=[("time", float), ("f", float), ("P3", float)])
    cs = fmpy_run(fmu, "CoSimulation", 2.0, input=sig)
    me = fmpy_run(fmu, "ModelExchange", 2.0, solver="CVode", relative_tolerance=1e-10, input=sig)
    still = fmpy_run(fmu, "ModelExchange", 2.0, solver="CVode", relative_tolerance=1e-10)
    assert np.max(np.abs(me - cs)) <= 1e-6 < np.max(np.abs(me - still))


def test_euler_on_the_me_fmu_converges_to_the_cs_trajectory_at_first_order(build):
    """Forward Euler's error is O(h): halving h halves it, and the Richardson combination of the
    two runs (its leading error term cancelled) agrees with the RK4 co-simulation."""
    fmu = build("robofish-depth-hold", 2)
    stop = 2.0
    cs = fmpy_run(fmu, "CoSimulation", stop)
    coarse, fine = (fmpy_run(fmu, "ModelExchange", stop, h, solver="Euler", step_size=h) for h in (2e-4, 1e-4))
    e_coarse, e_fine = np.max(np.abs(coarse - cs)), np.max(np.abs(fine - cs))
    assert 1.7 < e_coarse / e_fine < 2.3, (e_coarse, e_fine)
    assert np.max(np.abs(2 * fine - coarse - cs)) <= 1e-6 < e_fine


@pytest.mark.slow
def test_euler_on_the_waypoint_mission_is_first_order_and_its_camera_rounding_is_what_breaks_it(build):
    """The waypoint mission closes its loops through the camera, whose reading is rounded to a pixel.
    A rounding is a step in the state: an integrator error ε flips a reading whenever the true value
    is within ε of a rounding edge, and the flipped pixel then steers the rest of the run.  With the
    rounding off (camera.quantum = 0, a parameter of the FMU) Euler is first order on the whole
    closed loop (docs/fmu.md: with it on, Euler's first flipped pixel is where its floor comes from)."""
    fmu = build("robofish-waypoints", 2)
    stop, smooth = 2.0, {"camera.quantum": 0.0}
    cs = fmpy_run(fmu, "CoSimulation", stop, start_values=smooth)
    coarse, fine = (fmpy_run(fmu, "ModelExchange", stop, h, solver="Euler", step_size=h, start_values=smooth)
                    for h in (2e-4, 1e-4))
    e_coarse, e_fine = np.max(np.abs(coarse - cs)), np.max(np.abs(fine - cs))
    assert 1.7 < e_coarse / e_fine < 2.3, (e_coarse, e_fine)
    assert np.max(np.abs(2 * fine - coarse - cs)) <= 0.1 * e_fine


def test_euler_check_reports_the_error_and_the_camera_readings_that_differ(build):
    """The tool behind docs/fmu.md's Euler table: a coarse step is further off than a fine one, and
    with the rounding off every camera reading differs (by the Euler error) from the first frame on."""
    from robofish.fmu_export.euler_check import compare
    fmu = str(build("robofish-waypoints", 2))
    coarse, fine = compare(fmu, 2e-4, stop=0.5), compare(fmu, 1e-4, stop=0.5)
    assert 0 < fine["max_position_error"] < coarse["max_position_error"]
    smooth = compare(fmu, 1e-4, stop=0.5, start_values={"camera.quantum": 0.0})
    assert smooth["camera_differs"] > 0 and smooth["first_difference_t"] < 0.1


# ---------------------------------------------------------------------------- derivatives
def knowns_of(me):
    """The knowns a Jacobian column can be: continuous states, inputs, tunable real parameters."""
    params = [v.name for v in me.md.modelVariables if v.causality == "parameter" and v.variability == "tunable"
              and v.type in ("Real", "Float64")]
    inputs = [v.name for v in me.md.modelVariables if v.causality == "input"]
    return me.states, inputs, params


def bounded(v, value):
    lo = -np.inf if v.min is None else float(v.min)
    hi = np.inf if v.max is None else float(v.max)
    return float(np.clip(value, lo, hi)), lo, hi


def random_point(me, rng, x0):
    """Move the instance to a random (state, input, parameter) point: the states ``x0`` moved by
    ~0.1, inputs uniform in their range, parameters by ± 20 % (zero ones to ~0.05), in bounds."""
    states, inputs, params = knowns_of(me)
    me.f.enterEventMode()
    for name in params:
        p0 = float(me.var[name].start)
        value = p0 * (1 + 0.2 * rng.uniform(-1, 1)) if p0 else 0.05 * rng.uniform(-1, 1)
        me.set({name: bounded(me.var[name], value)[0] if p0 else bounded(me.var[name], value)[0] or abs(value)})
    me.update()
    me.f.enterContinuousTimeMode()
    me.set_x(x0 + 0.1 * rng.standard_normal(x0.size))
    for name in inputs:
        v = me.var[name]
        lo, hi = float(v.min), float(v.max)
        me.set({name: rng.uniform(lo, hi) if np.isfinite(hi - lo) else float(v.start) + rng.standard_normal()})


def known_values(me, columns):
    states = knowns_of(me)[0]
    x = me.x()
    return np.array([x[states.index(n)] if n in states else me.get([n])[0] for n in columns])


def step_of(value):
    return 1e-5 * max(abs(value), 1e-2)


def fd_jacobian(me, columns):
    """Central differences of [der(states); outputs] by each known in ``columns`` (one-sided, second
    order, at a bound), through the FMU's own getDerivatives / getReal."""
    states, inputs, params = knowns_of(me)
    x0 = me.x()
    cols = []
    for name in columns:
        if name in states:
            k = states.index(name)
            h = step_of(x0[k])

            def at(d):
                x = x0.copy()
                x[k] += d
                me.set_x(x)
                return me.f_of()
            col = (at(h) - at(-h)) / (2 * h)
            me.set_x(x0)
        else:
            v0 = me.get([name])[0]
            _, lo, hi = bounded(me.var[name], v0)
            h = step_of(v0)
            event = name in params

            def at(d):
                if event:
                    me.f.enterEventMode()
                me.set({name: v0 + d})
                out = me.f_of()
                if event:
                    me.f.enterContinuousTimeMode()
                return out
            if v0 - h < lo:
                col = (-3 * at(0) + 4 * at(h) - at(2 * h)) / (2 * h)
            elif v0 + h > hi:
                col = (3 * at(0) - 4 * at(-h) + at(-2 * h)) / (2 * h)
            else:
                col = (at(h) - at(-h)) / (2 * h)
            at(0)
        cols.append(col)
    return np.array(cols).T


def ad_jacobian(me, columns):
    unknowns = me.derivatives + me.outputs
    return np.array([me.directional(unknowns, columns, np.eye(len(columns))[j]) for j in range(len(columns))]).T


def derivative_errors(me, rng, n_points):
    """Over ``n_points`` random points: the worst error of the FMU's directional (and, FMI 3,
    adjoint) derivatives against central differences of its own getDerivatives / getReal, each
    entry's change over its step relative to the row's largest; and where J was non-zero."""
    states, inputs, params = knowns_of(me)
    columns, rows = states + inputs + params, me.derivatives + me.outputs
    x0, worst, seen = me.x(), 0.0, np.zeros((len(rows), len(columns)), bool)
    for _ in range(n_points):
        random_point(me, rng, x0)
        J, fd = ad_jacobian(me, columns), fd_jacobian(me, columns)
        assert np.all(np.isfinite(J))
        h = np.array([step_of(v) for v in known_values(me, columns)])
        row = (np.abs(J) * h).max(axis=1, keepdims=True)
        live = row[:, 0] > 0  # rows with no terms: below
        worst = max(worst, float((np.abs(J - fd)[live] * h / row[live]).max()))
        # a row with no terms does not move (but by an ulp: libmvec's 4-lane calls may round a lane
        # differently when another lane's argument changes)
        still = (J * h == 0).all(axis=1)
        assert np.all(np.abs(fd[still] * h) <= 1e-15 * np.maximum(np.abs(me.f_of()[still]), 1)[:, None])
        # all knowns at once, a random direction: the same as the columns combined
        v = rng.standard_normal(len(columns)) * h * 1e6
        jv = me.directional(rows, columns, v)
        assert np.all(np.abs(jv - J @ v) <= 1e-12 * (np.abs(J) @ np.abs(v)) + 1e-300)
        if me.fmi == 3:  # the adjoint: wᵀJ, against the central differences too
            w = rng.standard_normal(len(rows))
            wj = me.adjoint(rows, columns, w)
            terms = np.abs(w) @ np.abs(J)
            assert np.all(np.abs(wj - w @ J) <= 1e-12 * terms + 1e-300)
            worst = max(worst, float((np.abs(wj - w @ fd) * h).max() / max((terms * h).max(), 1e-300)))
        seen |= J != 0
    return worst, seen, columns, rows


def declared(me, columns, rows):
    """ModelStructure's Outputs and Derivatives as a boolean (rows, columns) pattern."""
    S = np.zeros((len(rows), len(columns)), bool)
    for u in list(me.md.derivatives) + list(me.md.outputs):
        for d in u.dependencies:
            S[rows.index(u.variable.name), columns.index(d.name)] = True
        assert u.dependenciesKind == ["dependent"] * len(u.dependencies)
    return S


DERIVATIVE_CASES = [("robofish", 2), ("robofish", 3), ("robofish-depth-hold", 2),
                    pytest.param("robofish-depth-hold", 3, marks=pytest.mark.slow),
                    pytest.param("robofish-waypoints", 2, marks=pytest.mark.slow)]


@pytest.mark.parametrize("assembly,fmi", DERIVATIVE_CASES)
def test_directional_and_adjoint_derivatives_match_central_differences_and_the_declared_sparsity(build, assembly, fmi):
    me = Me(build(assembly, fmi))
    worst, seen, columns, rows = derivative_errors(me, np.random.default_rng(7), 12)
    assert worst <= 1e-6, worst
    # ModelStructure: the states and inputs each derivative and output depends on, as seen
    ct = len(me.states) + len(knowns_of(me)[1])
    S = declared(me, columns, rows)
    missing = np.argwhere(seen[:, :ct] & ~S[:, :ct])
    extra = np.argwhere(~seen[:, :ct] & S[:, :ct])
    assert not len(missing), [(rows[i], columns[j]) for i, j in missing[:5]]
    assert not len(extra), [(rows[i], columns[j]) for i, j in extra[:5]]
    assert 0 < S.sum() < S[:, :ct].size  # a real pattern
    assert not seen[len(me.states):, :len(me.states)].all()  # outputs do not all depend on every state


@pytest.mark.slow
@pytest.mark.parametrize("assembly", ["robofish", "robofish-depth-hold", "robofish-waypoints"])
def test_derivatives_at_a_hundred_random_points(build, assembly):
    me = Me(build(assembly, 3))
    worst, seen, columns, rows = derivative_errors(me, np.random.default_rng(11), 100)
    ct = len(me.states) + len(knowns_of(me)[1])
    assert worst <= 1e-6 and np.array_equal(seen[:, :ct], declared(me, columns, rows)[:, :ct])


# ------------------------------------------------------------------ validation, CLI, misuse
@pytest.mark.parametrize("kind,fmi", [("me", 2), ("both", 2), ("both", 3), ("me", 3)])
def test_fmpy_validates_every_kind_and_the_model_description_declares_the_interfaces(build, kind, fmi, tmp_path):
    """(``cs`` is validated by test_fmu_native with the same builder; FMI 3 ``me`` is built by the CLI.)"""
    from fmpy.validation import validate_fmu
    from robofish.cli import main as cli_main

    if (kind, fmi) == ("me", 3):
        fmu = tmp_path / "Fish.fmu"
        assert cli_main(["export-fmu", "robofish", "--native", "--kind", "me", "--fmi", "3", "-o", str(fmu)]) == 0
    else:
        fmu = build("robofish", fmi, kind)
    assert validate_fmu(str(fmu)) == []
    exe = shutil.which("fmutool") or str(Path(sys.executable).with_name("fmutool"))
    if Path(exe).exists():  # a second validator (fmu-manipulation-toolbox)
        out = subprocess.run([exe, "-input", str(fmu), "-check"], capture_output=True, text=True, timeout=120)
        text = out.stdout + out.stderr
        assert out.returncode == 0 and f"compliant with FMI-{fmi}.0" in text, text
        assert not [ln for ln in text.splitlines() if ln.startswith(("ERROR", "WARNING"))], text
    md = read_model_description(str(fmu))
    assert (md.coSimulation is not None) == (kind == "both") and md.modelExchange is not None
    root = ET.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    faces = [root.find(tag) for tag in ("ModelExchange", "CoSimulation")][:2 if kind == "both" else 1]
    flags = ["providesDirectionalDerivative"] if fmi == 2 else ["providesDirectionalDerivatives", "providesAdjointDerivatives"]
    assert all(face.get(flag) == "true" for face in faces for flag in flags)  # (fmpy reads FMI 3's plural names not)
    layout = load_layout("robofish")
    assert md.numberOfContinuousStates == sum(s.size for b in layout.blocks.values() for s in b.states)
    assert md.numberOfEventIndicators == 0
    v = {x.name: x for x in md.modelVariables}
    # the body's outputs that are its states became the states' variables; the oscillators' states are new
    assert v["body.V[0]"].causality == "local" and v["der(body.V[0])"].derivative is v["body.V[0]"]
    assert v["der(cpg.tau[0])"].unit == "rad/s" and v["der(body.position[2])"].unit == "m/s"
    # no output feeds through from an input: they depend on states only
    assert all(not [d for d in u.dependencies if d.causality == "input"] for u in md.outputs)
    init = {u.variable.name: u for u in md.initialUnknowns}
    assert [d.name for d in init["body.position[0]"].dependencies] == ["initial.X"]
    assert {d.name for d in init["body.q[0]"].dependencies} == {"initial.roll", "initial.pitch", "initial.yaw"}
    assert "f" in {d.name for d in init["der(cpg.tau[0])"].dependencies}


def test_a_cs_fmu_gives_directional_derivatives_of_its_outputs(build):
    """A co-simulation instance (of a ``both`` FMU) answers getDirectionalDerivative too: the
    outputs' derivatives by parameters (depth-hold's depth_meas reads the pressure sensor through
    rho, g and p_atm), against central differences through setReal / getReal."""
    from fmpy.fmi2 import FMU2Slave

    fmu = build("robofish-depth-hold", 2)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)), modelIdentifier=md.coSimulation.modelIdentifier)
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.doStep(0.0, 0.5)
    outs = [vr["depth_meas"], vr["X"]]
    for known in ("pressure.rho", "pressure.p_atm"):
        p0 = s.getReal([vr[known]])[0]
        h = 1e-6 * abs(p0)
        d = np.array(s.getDirectionalDerivative(outs, [vr[known]], [1.0]))
        moved = []
        for sign in (1, -1):
            s.setReal([vr[known]], [p0 + sign * h])
            moved.append(np.array(s.getReal(outs)))
        s.setReal([vr[known]], [p0])
        fd = (moved[0] - moved[1]) / (2 * h)
        assert d[0] != 0 and abs(d[0] - fd[0]) <= 1e-6 * abs(d[0]) and d[1] == fd[1] == 0, (known, d, fd)
    with pytest.raises(FMICallException):  # a block output is no unknown of the derivatives
        s.getDirectionalDerivative([vr["hull.F[0]"]], [vr["f"]], [1.0])
    s.terminate()
    s.freeInstance()


def test_model_exchange_calls_keep_the_state_machine(build):
    me = Me(build("robofish", 2))
    f = me.f
    calls = {"fmi2NewDiscreteStates": f.newDiscreteStates, "fmi2EnterContinuousTimeMode": f.enterContinuousTimeMode,
             "fmi2ExitInitializationMode": f.exitInitializationMode,
             "hydro3.S": lambda: me.set({"hydro3.S": 0.002}),  # a parameter, in continuous-time mode
             "a continuous state": lambda: f.setReal([me.vr["body.V[0]"]], [0.1]),
             "21 values": lambda: f.setContinuousStates((ctypes.c_double * me.nx)(), me.nx - 1)}
    for text, call in calls.items():
        with pytest.raises(FMICallException):
            call()
        assert text in me.messages[-1] and len(me.messages[-1].splitlines()) == 1, (text, me.messages[-1])
    assert "in continuous-time mode" in me.messages[0] and "t = 0 s" in me.messages[0]
    x = me.x()
    x[0] = np.nan
    with pytest.raises(FMICallException):
        me.set_x(x)
    assert "not a finite number" in me.messages[-1] and "cpg.p[0]" in me.messages[-1]
    f.enterEventMode()
    with pytest.raises(FMICallException):
        f.enterEventMode()
    me.set({"hydro3.S": 0.002})  # parameters change in event mode
    assert me.update() is None  # robofish has no sampled blocks: no time events
    f.enterContinuousTimeMode()
    assert np.all(np.isfinite(me.dx()))
    f.terminate()


def test_time_events_are_the_sample_hits(build):
    """depth-hold: nextEventTime walks the sampled blocks' hits; between them the held outputs do
    not move, at an event they update as the co-simulation's sample hits do."""
    me = Me(build("robofish-depth-hold", 2))
    layout = load_layout("robofish-depth-hold")
    periods = [layout.blocks[b].sample for b in layout.discrete_blocks]
    hits = sorted({round(off + k * per, 12) for per, off in periods for k in range(1, 200) if 0 < off + k * per < 0.2})
    t, seen, updated = 0.0, [], 0
    while me.next_event is not None and me.next_event < 0.2:
        t_next = me.next_event
        held = me.get(["depth_meas"])  # the pressure sensor's, through the held reading
        me.set_x(me.x() + (t_next - t) * me.dx())  # an Euler step to the event
        me.f.setTime(t_next)
        assert me.f.completedIntegratorStep() == (False, False)
        assert me.get(["depth_meas"]) == held  # between hits the held outputs do not follow the states
        me.f.enterEventMode()
        me.next_event = me.update()
        me.f.enterContinuousTimeMode()
        updated += me.get(["depth_meas"])[0] != held[0]
        seen.append(t_next)
        t = t_next
    assert np.allclose(seen, hits) and 0 < updated < len(hits)  # only the pressure sensor's hits move it


@pytest.mark.parametrize("argv,expected", [
    (["--native", "--kind", "mx"], ["--kind", "invalid choice", "mx"]),
    (["--kind", "me"], ["--kind me needs --native", "co-simulation only"]),
    (["--kind", "both"], ["--kind both needs --native"]),
    (["--native", "--kind", "me", "--block", "depth"], ["--block depth --kind me", "co-simulation only"]),
])
def test_bad_kind_is_a_one_line_error(tmp_path, capsys, argv, expected):
    out = tmp_path / "F.fmu"
    one_line_error(capsys, ["export-fmu", "robofish-depth-hold", "-o", str(out), *argv], *expected)
    assert not out.exists()


def test_model_exchange_entry_points_refuse_null_instances_and_pointers(build):
    """Every new entry point checks its instance and pointer arguments: Error, no crash."""
    fmu = build("robofish", 2)
    me = Me(fmu)
    lib, c = me.f.dll, me.f.component
    calls = [("fmi2EnterEventMode", ()), ("fmi2EnterContinuousTimeMode", ()), ("fmi2NewDiscreteStates", (None,)),
             ("fmi2CompletedIntegratorStep", (0, None, None)), ("fmi2SetTime", (ctypes.c_double(0.0),)),
             ("fmi2SetContinuousStates", (None, ctypes.c_size_t(me.nx))), ("fmi2GetDerivatives", (None, ctypes.c_size_t(me.nx))),
             ("fmi2GetContinuousStates", (None, ctypes.c_size_t(me.nx))),
             ("fmi2GetNominalsOfContinuousStates", (None, ctypes.c_size_t(me.nx))),
             ("fmi2GetDirectionalDerivative", (None, ctypes.c_size_t(1), None, ctypes.c_size_t(1), None, None))]
    for name, args in calls:
        fn = getattr(lib, name)
        assert fn(None, *args) == 3, name  # fmi2Error for a NULL instance
        if args and None in args:
            assert fn(c, *args) == 3, name  # and for a NULL argument it needs
    assert any("is NULL" in m for m in me.messages)
    assert np.all(np.isfinite(me.dx()))  # the instance is unharmed
