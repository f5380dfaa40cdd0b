"""System inputs by name whatever their declaration order: an assembly that declares ``inputs:`` and
``outputs:`` in another order than the ports' runs the same as the unshuffled one (start values,
set_input, inputs(), batches, every backend, the Python and native FMUs in co-simulation and Model
Exchange, the viewer's reset).

The reference sets every command by name on the shipped assembly; the shuffled copies carry the same
commands as declared start values, written with ``extends:`` (one file clears the inputs and outputs,
the next declares them again in reverse order)."""
import math

import numpy as np
import pytest
import yaml

from robofish.assembly import load_layout, resolve_assembly
from robofish.simulator import Simulator

from helpers import needs_cc  # tests/helpers.py

DURATION, H = 0.4, 0.01
#: distinct values, so that a command landing in another's place shows
STARTS = {"robofish": {"f": 1.0, "P1": 10.0, "P3": 15.0, "O1": 3.0},
          "robofish-dorsal": {"f": 1.0, "P1": 10.0, "P3": 15.0, "O1": 3.0, "P4": 20.0}}


def _input_spec(si, start):
    spec = {"to": str(si.to), "unit": si.unit, "start": float(start)}
    spec.update({k: v for k, v in (("min", si.min), ("max", si.max)) if math.isfinite(v)})
    return spec


def _write(path, doc):
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return path


def variants(assembly: str, folder):
    """(plain, shuffled): the shipped assembly with STARTS as start values, its inputs and outputs
    declared in the shipped order, and the same in reverse order (so P1 comes before f)."""
    d = load_layout(assembly).diagram
    starts = STARTS[assembly]
    base = str(resolve_assembly(assembly, folder, ""))
    ins = {n: _input_spec(si, starts.get(n, si.start)) for n, si in d.inputs.items()}
    outs = {n: {"from": str(so.source), "unit": so.unit} for n, so in d.outputs.items()}
    plain = _write(folder / f"{assembly}-plain.yaml", {"extends": base, "inputs": ins})
    cleared = _write(folder / f"{assembly}-cleared.yaml", {"extends": base, "inputs": {n: None for n in ins},
                                                           "outputs": {n: None for n in outs}})
    shuffled = _write(folder / f"{assembly}-shuffled.yaml", {
        "extends": str(cleared), "inputs": dict(reversed(list(ins.items()))),
        "outputs": dict(reversed(list(outs.items())))})
    assert list(load_layout(str(shuffled)).diagram.inputs)[::-1] == list(d.inputs)
    return str(plain), str(shuffled)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("order")
    return {a: variants(a, folder) for a in STARTS}


def reference(assembly, backend="numpy", batch=1):
    """The shipped assembly with every command set by name (not through start values)."""
    sim = Simulator(load_layout(assembly), batch=batch, backend=backend)
    sim.set_inputs(**STARTS[assembly])
    return sim.simulate(DURATION, record_dt=H)


def same_channels(a, b, rtol=1e-12):
    assert sorted(a.names) == sorted(b.names)
    for n in a.names:
        x, y = a[n], b[n]
        assert np.allclose(x, y, rtol=rtol, atol=1e-12), (n, np.max(np.abs(x - y)))


@pytest.fixture(scope="module")
def ref():
    return {a: reference(a) for a in STARTS}


def test_a_command_lands_on_its_own_port(files):
    """Each start value reaches the port element its input is declared to feed, in the port's unit."""
    for assembly, paths in files.items():
        for path in paths:
            layout = load_layout(path)
            sim = Simulator(layout, backend="numpy")
            for name, si in layout.diagram.inputs.items():
                off = layout.in_source[(si.to.block, si.to.port)] + (si.to.start or 0)
                want = STARTS[assembly].get(name, 0.0) * (math.pi / 180 if si.unit == "deg" else 1.0)
                assert sim.Y[0, off] == pytest.approx(want, rel=1e-15), (path, name)
            assert {k: v[0] for k, v in sim.inputs().items()} == {
                n: STARTS[assembly].get(n, 0.0) for n in layout.diagram.inputs}


def test_inputs_reports_what_set_input_set():
    """On the dorsal variant (P4 and O4 declared after O1..O3, though P4 shares the port of P1..P3)."""
    sim = Simulator(load_layout("robofish-dorsal"), batch=2, backend="numpy")
    values = {n: 1.0 + k for k, n in enumerate(sim.input_names)}
    for n, v in values.items():
        sim.set_input(n, [v, -v if n != "f" else 2 * v])
    got = sim.inputs()
    for n, v in values.items():
        assert list(got[n]) == [v, -v if n != "f" else 2 * v], n
    state = sim.get_state()
    sim.reset()
    sim.set_state(state)
    assert {n: list(c) for n, c in sim.inputs().items()} == {n: list(c) for n, c in got.items()}


@pytest.mark.parametrize("assembly", list(STARTS))
def test_numpy_runs_by_name_and_the_fish_swims(files, ref, assembly):
    for path in files[assembly]:
        res = Simulator(load_layout(path), backend="numpy").simulate(DURATION, record_dt=H)
        same_channels(res, ref[assembly])
    # the commands do move the fins and the fish (from rest, where every command at 0 leaves it)
    assert ref[assembly]["Vx"][-1, 0] > 1e-4 and abs(ref[assembly]["zeta3"]).max() > 5.0


@needs_cc
@pytest.mark.parametrize("backend,batch", [("c", 1), ("simd", 3), ("compiled", 1)])
def test_every_backend_runs_the_shuffled_assembly_by_name(files, ref, backend, batch):
    assembly = "robofish-dorsal"
    res = Simulator(load_layout(files[assembly][1]), batch=batch, backend=backend).simulate(DURATION, record_dt=H)
    for b in range(batch):
        for n in res.names:
            assert np.allclose(res[n][:, b], ref[assembly][n][:, 0], rtol=1e-11, atol=1e-12), (backend, n)


def test_batches_keep_other_members_commands(files, ref):
    """A batch column for one input keeps every other input at its start value."""
    from robofish.batch import run_batch
    path = files["robofish-dorsal"][1]
    res = run_batch(path, [{"P4": 20.0}, {"O1": 3.0}], DURATION, record_dt=H, backend="numpy", progress=False)
    r = ref["robofish-dorsal"]
    for n in r.names:
        assert np.allclose(res[n][:, 0], r[n][:, 0], rtol=1e-12, atol=1e-12), n
        assert np.allclose(res[n][:, 1], r[n][:, 0], rtol=1e-12, atol=1e-12), n


def test_viewer_reset_keeps_each_command_on_its_input(files, ref):
    pytest.importorskip("viser")
    from robofish.web_viewer.app import ViewerApp
    app = ViewerApp(load_layout(files["robofish-dorsal"][1]), port=0, backend="numpy")
    try:
        assert {k: v[0] for k, v in app.sim.inputs().items()} == {
            n: STARTS["robofish-dorsal"].get(n, 0.0) for n in app.layout.diagram.inputs}
        app.sim.advance_to(0.2)
        app.reset()
        assert {k: v[0] for k, v in app.sim.inputs().items()} == {
            n: STARTS["robofish-dorsal"].get(n, 0.0) for n in app.layout.diagram.inputs}
        res = app.sim.simulate(DURATION, record_dt=H)
        same_channels(res, ref["robofish-dorsal"])
    finally:
        app.stop()


def _fmu_rows(fmu, names):
    from fmu_helpers import FmuInstance
    inst = FmuInstance(fmu, inputs={})
    try:
        rows = inst.run(DURATION)
        return {n: rows[:, inst.outputs.index(n)] for n in names}
    finally:
        inst.free()


@pytest.mark.fmu
@needs_cc
@pytest.mark.parametrize("kind", ["python", "native"])
def test_fmus_start_each_command_on_its_input(files, ref, tmp_path, kind):
    pytest.importorskip("fmpy")
    path = files["robofish-dorsal"][1]
    if kind == "native":
        from robofish.fmu_export.native.builder import build_native_fmu
        fmu = build_native_fmu(path, tmp_path / "Shuffled.fmu", starts={})
    else:
        from robofish.fmu_export.builder import build_fmu
        fmu = build_fmu(path, tmp_path / "Shuffled.fmu", backend="numpy", starts={})
    r = ref["robofish-dorsal"]
    got = _fmu_rows(fmu, r.names)
    for n in r.names:
        assert np.allclose(got[n], r[n][1:, 0], rtol=1e-10, atol=1e-10), (kind, n)


@pytest.mark.fmu
@needs_cc
@pytest.mark.parametrize("fmi", [2, 3])
def test_model_exchange_fmus_start_each_command_on_its_input(files, ref, tmp_path, fmi):
    """The native Model Exchange FMU of the shuffled assembly, integrated by fmpy's CVode, follows the
    reference run (RK4, dt = 1 ms) to the integrators' agreement (1e-5 in deg, deg/s, m/s: RK4's
    error); a swapped command would move the fins by degrees."""
    fmpy = pytest.importorskip("fmpy")
    from robofish.fmu_export.native.builder import build_native_fmu
    fmu = build_native_fmu(files["robofish-dorsal"][1], tmp_path / "Shuffled.fmu", fmi=fmi, kind="me", starts={})
    r = ref["robofish-dorsal"]
    got = fmpy.simulate_fmu(str(fmu), fmi_type="ModelExchange", stop_time=DURATION, output_interval=H,
                            output=list(r.names), solver="CVode", relative_tolerance=1e-10, record_events=False)
    assert np.allclose(got["time"], np.arange(len(got)) * H)
    for n in r.names:
        assert np.allclose(got[n], r[n][:, 0], rtol=1e-5, atol=1e-5), (fmi, n, np.max(np.abs(got[n] - r[n][:, 0])))
