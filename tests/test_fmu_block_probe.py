"""The FMU block with FMUs of the tests' own (tests/c_fmus.py: C sources compiled here), as an FMI
host would treat them: no doStep past the run's end, a requested stop honoured like a divergence,
Integer/Boolean ports, an unconnected input keeping its start value, dimensionless units, FMI 3
arrays, clocked FMUs refused by name, and the C backends compiling the blocks around an FMU."""
import zipfile

import numpy as np
import pytest

pytest.importorskip("fmpy")

from c_fmus import MD3, build_probe  # noqa: E402  (tests/c_fmus.py)
from robofish.assembly import load_layout  # noqa: E402
from robofish.cli import main as cli_main  # noqa: E402
from robofish.io import read_csv  # noqa: E402
from robofish.simulator import Simulator  # noqa: E402
from helpers import one_line_error  # noqa: E402  (tests/helpers.py)

pytestmark = pytest.mark.fmu

YAML = """\
name: probe-run
blocks:
  level: {{type: Constant, structure: {{size: 1}}, params: {{value: [3]}}}}
{extra}  ft: {{type: FMU, structure: {{path: {fmu}, step: 0.1}}{params}}}
connections:
  ft.level: "level.y"
{wires}outputs:
  y: {{from: "ft.y[0]"}}
  counter: {{from: "ft.counter[0]"}}
  now: {{from: "ft.now[0]", unit: s}}
"""


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("probe")
    return folder, {fmi: build_probe(folder / f"Probe{fmi}.fmu", fmi) for fmi in (2, 3)}


def assembly(folder, fmi, name="a.yaml", extra="", wires="", params=""):
    path = folder / name
    path.write_text(YAML.format(fmu=f"Probe{fmi}.fmu", extra=extra, wires=wires,
                                params=f", params: {{{params}}}" if params else ""), encoding="utf-8")
    return path


def steps(log):
    """The doStep calls the FMU logged: [(t, h)]."""
    return [tuple(map(float, line.split()[1:])) for line in log.read_text(encoding="utf-8").splitlines()] if log.exists() else []


# --------------------------------------------------------------------------------- the run's end
@pytest.mark.parametrize("fmi", [2, 3])
def test_no_dostep_past_the_end_of_the_run_and_a_continued_run_makes_the_held_back_step(fmus, fmi, tmp_path,
                                                                                       monkeypatch):
    folder, _ = fmus
    log = tmp_path / "steps.log"
    monkeypatch.setenv("PROBE_LOG", str(log))
    sim = Simulator(load_layout(assembly(folder, fmi)), batch=1)
    res = sim.simulate(1.0, record_dt=0.1)
    res.raise_for_failures()
    calls = steps(log)
    assert len(calls) == 10 and max(t + h for t, h in calls) <= 1.0 + 1e-12  # the last one is doStep(0.9, 0.1)
    # the outputs at t = 1 s are read there without a step: the FMU's own time and step count
    assert res["now"][-1, 0] == pytest.approx(1.0) and res["counter"][-1, 0] == 10
    res2 = sim.simulate(1.0, record_dt=0.1)
    calls = steps(log)
    assert calls[10] == pytest.approx((1.0, 0.1)) and len(calls) == 20  # held back, then made first
    assert max(t + h for t, h in calls) <= 2.0 + 1e-12
    np.testing.assert_allclose(res2["now"][:, 0], np.linspace(1.0, 2.0, 11), atol=1e-12)
    assert res2["counter"][-1, 0] == 20


# ------------------------------------------------------------------------------ a requested stop
@pytest.mark.parametrize("fmi,stop", [(2, 0.5), (3, 0.6)])
def test_an_fmus_request_to_stop_ends_the_run_there_like_a_divergence_with_the_csv_written(fmus, fmi, stop, tmp_path,
                                                                                         capsys, monkeypatch):
    from fmpy import simulate_fmu

    folder, fmu = fmus
    log = tmp_path / "steps.log"
    monkeypatch.setenv("PROBE_LOG", str(log))
    out = tmp_path / "run.csv"
    one_line_error(capsys, ["simulate", str(assembly(folder, fmi)), "--duration", "2", "--record-dt", "0.1",
                            "--set", "ft.stop_at=0.55", "--out", str(out)],
                   f"block 'ft' (FMU Probe{fmi}.fmu) asked to stop the simulation at t = {stop:g} s",
                   f"Probe asks to stop at t = {stop:g} s", f"wrote {out} up to t = {stop:g} s")
    csv = read_csv(out)
    # FMI 2: the step from 0.5 s is discarded, the FMU stays at 0.5 s; FMI 3: the step to 0.6 s was made
    assert csv["t"][-1] == pytest.approx(stop) and csv["now"][-1] == pytest.approx(stop)
    assert np.all(np.isfinite(csv["y"])) and csv["counter"][-1] == round(stop / 0.1)
    assert len(steps(log)) == 6  # nothing after the refused (FMI 2) or the last (FMI 3) step
    ref = simulate_fmu(str(fmu[fmi]), stop_time=2.0, output_interval=0.1, start_values={"stop_at": 0.55})
    assert ref["time"][-1] == pytest.approx(stop)  # where fmpy's own master stops


@pytest.mark.parametrize("fmi", [2, 3])
def test_an_fmu_that_returns_an_error_names_the_block_time_and_its_own_message(fmus, fmi, tmp_path, capsys):
    folder, _ = fmus
    out = tmp_path / "run.csv"
    out.write_text("kept\n", encoding="utf-8")
    one_line_error(capsys, ["simulate", str(assembly(folder, fmi)), "--duration", "2", "--out", str(out),
                            "--set", "ft.fail_at=0.3"],
                   f"block 'ft' (FMU Probe{fmi}.fmu): doStep from t = 0.3 s by 0.1 s failed at t = 0.3 s",
                   "the FMU says: Probe: deliberate error at t = 0.3 s")
    assert out.read_text(encoding="utf-8") == "kept\n"  # an error, not a stop: nothing already written is lost


def test_a_stop_ends_only_the_member_that_asked(fmus):
    folder, _ = fmus
    sim = Simulator(load_layout(assembly(folder, 3)), batch=2)
    sim.set_param("ft.stop_at", [[0.35], [1e9]])
    res = sim.simulate(1.0, record_dt=0.1)
    (f,) = res.failures
    assert (f.member, f.time, f.block) == (0, pytest.approx(0.4), "ft") and "asked to stop" in f.reason
    assert str(f).startswith("member 0 stopped at t = 0.4000 s: block 'ft'")
    assert np.all(np.isnan(res["now"][res.t > 0.4 + 1e-9, 0])) and res["now"][4, 0] == pytest.approx(0.4)
    assert res["now"][-1, 1] == pytest.approx(1.0)  # the other member ran to the end
    with pytest.raises(Exception, match="member 0 stopped at t = 0.4000 s"):
        res.raise_for_failures()


# ------------------------------------------------------------- ports: types, unconnected, units
@pytest.mark.parametrize("fmi", [2, 3])
def test_integer_and_boolean_ports_and_an_unconnected_input_keeps_its_start_value(fmus, fmi, capsys):
    folder, _ = fmus
    path = assembly(folder, fmi)  # x and flag are fed by nothing; level (Integer) by a constant 3
    layout = load_layout(path)
    ft = layout.blocks["ft"]
    assert [p.name for p in ft.inputs] == ["level"]  # (FMI 3: the array A is unconnected too)
    assert layout.unconnected[("ft", "x")] == [2.5] and layout.unconnected[("ft", "flag")] == [0.0]
    res = Simulator(layout).simulate(0.3, record_dt=0.1)
    assert np.all(res["y"][1:, 0] == 2.5 + 3)  # y = x + level + 100 flag: x kept its start value 2.5
    assert cli_main(["graph", str(path)]) == 0
    out = capsys.readouterr().out
    assert "unconnected inputs (each keeps its start value):" in out and "ft.x = 2.5" in out and "ft.flag = 0" in out
    # a Boolean and an Integer set from real signals (3.4 rounds to 3; 1 is true)
    wired = assembly(folder, fmi, "b.yaml", extra="  one: {type: Constant, structure: {size: 1}, params: {value: [1]}}\n",
                     wires='  ft.flag: "one.y"\n')
    sim = Simulator(load_layout(wired))
    sim.set_param("level.value", [3.4])
    res = sim.simulate(0.3, record_dt=0.1)
    assert np.all(res["y"][1:, 0] == 2.5 + 3 + 100)


def test_dimensionless_units_match_each_other_and_real_mismatches_are_refused(fmus, capsys, tmp_path):
    folder, _ = fmus
    for unit in ("rad", "1", "dimensionless"):  # x has no unit: an angle in rad is the same number
        path = assembly(folder, 2, f"u-{unit}.yaml", wires='  ft.x: "ang.y"\n',
                        extra=f"  ang: {{type: Constant, structure: {{size: 1, unit: {unit}}}, params: {{value: [0.25]}}}}\n")
        res = Simulator(load_layout(path)).simulate(0.2, record_dt=0.1)
        assert res["y"][-1, 0] == 0.25 + 3, unit
    for unit in ("m", "deg"):  # a length, and an angle whose number differs (pi/180)
        path = assembly(folder, 2, f"u-{unit}.yaml", wires='  ft.x: "ang.y"\n',
                        extra=f"  ang: {{type: Constant, structure: {{size: 1, unit: {unit}}}, params: {{value: [0.25]}}}}\n")
        one_line_error(capsys, ["simulate", str(path), "--out", str(tmp_path / "x.csv")],
                       f"unit mismatch: ang.y is [{unit}], ft.x is [1]")


# --------------------------------------------------------------------------------- FMI 3 arrays
def test_fmi3_arrays_are_vector_ports_of_their_size(fmus, tmp_path):
    folder, _ = fmus
    path = assembly(folder, 3, "arr.yaml", wires='  ft.A: "vec.y"\n',
                    extra="  vec: {type: Constant, structure: {size: 3}, params: {value: [0.5, -2, 4]}}\n")
    path.write_text(path.read_text(encoding="utf-8") + '  B2: {from: "ft.B[2]"}\n  B1: {from: "ft.B[1]"}\n',
                    encoding="utf-8")
    layout = load_layout(path)
    ft = layout.blocks["ft"]
    assert (ft.port("input", "A").size, ft.port("output", "B").size) == (3, 3)
    assert ft.fmu_names("output", "B") == ["B[0]", "B[1]", "B[2]"]
    res = Simulator(layout).simulate(0.2, record_dt=0.1)
    assert res["B1"][-1, 0] == 0.5 - 2 and res["B2"][-1, 0] == 0.5 - 2 + 4  # B[i] = A[0] + ... + A[i]
    unwired = path.read_text(encoding="utf-8").replace('  ft.A: "vec.y"\n', "")
    (folder / "arr2.yaml").write_text(unwired, encoding="utf-8")
    layout = load_layout(folder / "arr2.yaml")  # A unconnected: it keeps its start 1 2 3
    assert layout.unconnected[("ft", "A")] == [1.0, 2.0, 3.0]
    res = Simulator(layout).simulate(0.2, record_dt=0.1)
    assert res["B1"][-1, 0] == 1 + 2 and res["B2"][-1, 0] == 1 + 2 + 3
    # the size comes from the model description: a structural parameter's start, or a fixed dimension
    small = tmp_path / "Small.fmu"
    md = (MD3.replace('causality="structuralParameter" variability="fixed" start="3"',
                      'causality="structuralParameter" variability="fixed" start="2"')
          .replace('start="1 2 3"><Dimension valueReference="7"/>', 'start="1 2"><Dimension valueReference="7"/>')
          .replace('<Float64 name="B" valueReference="9" causality="output"><Dimension valueReference="7"/>',
                   '<Float64 name="B" valueReference="9" causality="output"><Dimension start="5"/>'))
    _rezip(fmus[1][3], small, md)
    from robofish.blocks.fmu_block import FMU
    b = FMU("Small.fmu", 0.1, folder=str(tmp_path))
    assert (b.port("input", "A").size, b.port("output", "B").size) == (2, 5)
    assert b.optional_inputs()["A"] == [1.0, 2.0]


def _rezip(src, dest, md: str):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, md if item.filename == "modelDescription.xml" else zin.read(item))


def test_clocked_and_scheduled_execution_fmus_are_named_and_refused(fmus, tmp_path, capsys):
    folder, fmu = fmus
    scheduled = MD3.replace("<CoSimulation ", "<ScheduledExecution ")
    clocked = MD3.replace('<Float64 name="x"', '<Clock name="tick" valueReference="50" causality="input" '
                          'intervalVariability="constant" intervalDecimal="0.1"/>\n    <Float64 name="x"')
    for name, md, text in (("Sched.fmu", scheduled, "is a Scheduled Execution FMU"),
                           ("Clocked.fmu", clocked, "is a clocked FMU (clocks tick)")):
        _rezip(fmu[3], tmp_path / name, md)
        path = tmp_path / f"{name}.yaml"
        path.write_text(assembly(folder, 3).read_text(encoding="utf-8").replace("Probe3.fmu", name), encoding="utf-8")
        err = one_line_error(capsys, ["simulate", str(path), "--out", str(tmp_path / "x.csv")],
                             "block 'ft' (FMU)", text, "the FMU block runs co-simulation FMUs without clocks")
        assert "model-exchange" not in err


# ----------------------------------------------------------------------------------- C backends
@pytest.mark.parametrize("backend", ["c", "simd"])
def test_the_c_backends_compile_the_blocks_around_an_fmu_block(fmus, backend):
    folder, _ = fmus
    layout = load_layout(assembly(folder, 3))
    ref = Simulator(layout, backend="numpy").simulate(1.0, record_dt=0.1)
    res = Simulator(load_layout(assembly(folder, 3)), backend=backend).simulate(1.0, record_dt=0.1)
    for name in ("y", "counter", "now"):
        assert np.array_equal(res[name], ref[name]), name
