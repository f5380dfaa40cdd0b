"""The backend choice (robofish.backends): ``auto`` picks C where a compiler works, else numba, else
numpy, and says so in one line; forced names are kept; every shipped assembly runs the same on each."""
import functools
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from robofish import backends
from robofish.assemblies import ASSEMBLY_DIR
from robofish.assembly import load_layout
from robofish.errors import RobofishError
from robofish.sims.bench_agreement import backend_runs
from robofish.simulator import Simulator

from helpers import needs_cc  # tests/helpers.py


def test_forced_names_and_errors():
    assert backends.resolve("numpy", 5) == "numpy"
    assert backends.resolve("compiled") == "numba" == backends.canonical("compiled")
    with pytest.raises(RobofishError, match="unknown backend 'fast'.*auto, c, simd, numba, numpy"):
        backends.resolve("fast")


@needs_cc
def test_auto_is_c_for_one_member_and_simd_for_a_batch(layout):
    assert Simulator(layout).backend == "c"
    assert Simulator(layout, batch=3).backend == "simd"
    assert backends.resolve("auto", 1) == "c" and backends.resolve("auto", 2) == "simd"


def test_the_compiler_probe_follows_path_and_cc(monkeypatch, tmp_path):
    from robofish.codegen import toolchain
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("CC", raising=False)
    assert toolchain.c_compiler() is None
    assert toolchain.missing_reason() == "no C compiler found (tried cc, gcc)"
    monkeypatch.setenv("CC", "no-such-cc")
    assert toolchain.c_compiler() is None and toolchain.missing_reason() == "no C compiler found (tried no-such-cc)"


@needs_cc
def test_processes_wanting_one_library_at_once_compile_it_once(monkeypatch, tmp_path):
    """The build lock: whoever comes second waits for the first compile and takes its library."""
    import threading
    import time
    from robofish.codegen import toolchain
    monkeypatch.setenv("ROBOFISH_CACHE", str(tmp_path))
    real, compiles = subprocess.run, []

    def slow_compile(cmd, **kw):  # slow enough that, unlocked, both would start their own
        if any(str(a).endswith("m.c") for a in cmd):  # not the compiler's probe
            compiles.append(cmd)
            time.sleep(0.5)
        return real(cmd, **kw)
    monkeypatch.setattr(toolchain.subprocess, "run", slow_compile)
    files = {"m.c": "double rf_answer(void) { return 42.0; }\n"}
    start, paths = threading.Barrier(2), []

    def build():
        start.wait()
        paths.append(toolchain.compile_shared(files, tag="lock"))
    threads = [threading.Thread(target=build) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(compiles) == 1 and len(paths) == 2 and paths[0] == paths[1] and paths[0].exists()


_SCRIPT = """
import sys
from robofish.cli import main
from robofish.batch import run_batch
code = main(["simulate", "robofish", "--duration", "0.05", "--cmd", "f=1", "P3=15", "--out", sys.argv[1]])
res = run_batch("robofish", [{"f": 1.0}, {"f": 2.0}], 0.05, record_dt=0.01, progress=False)
print("exit", code, "members", res.data.shape[1], "numba" in sys.modules)
"""

_BLOCK_NUMBA = """
import sys
class _NoNumba:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("numba", "llvmlite"):
            raise ModuleNotFoundError(f"No module named {name!r} (hidden by the test)")
sys.meta_path.insert(0, _NoNumba())
"""


def _without_compiler(tmp_path, hide_numba: bool = False) -> dict:
    """The environment of a process that finds no C compiler (PATH is an empty folder; the interpreter
    is called by its path) and, with ``hide_numba``, cannot import numba either."""
    env = {k: v for k, v in os.environ.items() if k not in ("CC", "PYTHONPATH")}
    (tmp_path / "bin").mkdir()
    env["PATH"] = str(tmp_path / "bin")
    if hide_numba:
        site = tmp_path / "site"
        site.mkdir()
        (site / "sitecustomize.py").write_text(textwrap.dedent(_BLOCK_NUMBA), encoding="utf-8")
        env["PYTHONPATH"] = str(site)
    return env


def _run_hidden(tmp_path, hide_numba: bool):
    env = _without_compiler(tmp_path, hide_numba)
    out = tmp_path / "o.csv"
    res = subprocess.run([sys.executable, "-c", _SCRIPT, str(out)], env=env, capture_output=True, text=True,
                         timeout=400)
    assert res.returncode == 0, res.stderr[-2000:]
    assert out.exists() and len(out.read_text(encoding="utf-8").splitlines()) == 7  # header + 6 rows
    return res


@pytest.mark.slow
def test_without_a_compiler_every_run_falls_back_to_numba_in_one_line(tmp_path):
    res = _run_hidden(tmp_path, hide_numba=False)
    lines = [l for l in res.stderr.splitlines() if "C compiler" in l]
    assert lines == ["robofish: no C compiler found (tried cc, gcc): using numba"], res.stderr
    assert "exit 0 members 2 True" in res.stdout, res.stdout


def test_without_a_compiler_or_numba_it_runs_on_numpy_in_one_line(tmp_path):
    res = _run_hidden(tmp_path, hide_numba=True)
    lines = [l for l in res.stderr.splitlines() if "C compiler" in l]
    assert lines == ["robofish: no C compiler found (tried cc, gcc) and numba is not installed: using numpy"], res.stderr
    assert "exit 0 members 2 False" in res.stdout, res.stdout


_COMMANDS = {  # more commands than simulate: each in its own process, each says it once
    "sweep": ["sweep", "robofish", "f=0.5,1", "--duration", "0.05", "--out", "{tmp}/sweep.csv", "--quiet"],
    "scenario": ["scenario", "forward", "--duration", "0.05", "--out", "{tmp}/scenario", "--quiet"],
    "linearize": ["linearize", "robofish", "--cmd", "f=1", "P3=15", "--at", "0.02", "--out", "{tmp}/lin.json"],
}


@pytest.mark.parametrize("command", sorted(_COMMANDS))
def test_without_a_compiler_or_numba_the_other_commands_run_on_numpy_in_one_line(tmp_path, command):
    env = _without_compiler(tmp_path, hide_numba=True)
    argv = [a.replace("{tmp}", str(tmp_path)) for a in _COMMANDS[command]]
    res = subprocess.run([sys.executable, "-m", "robofish.cli", *argv], env=env, capture_output=True, text=True,
                         timeout=400, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    lines = [l for l in res.stderr.splitlines() if "C compiler" in l]
    assert lines == ["robofish: no C compiler found (tried cc, gcc) and numba is not installed: using numpy"], res.stderr
    assert "numba" not in res.stderr.replace("numba is not installed", "")


def test_without_a_compiler_the_python_fmu_export_says_what_it_lacks_in_one_line(tmp_path):
    """The Python-backed FMU builds without a compiler (no status shim): one warning line, no Python
    warning with its file and source line."""
    pytest.importorskip("pythonfmu")
    env = _without_compiler(tmp_path)
    out = tmp_path / "t.fmu"
    res = subprocess.run([sys.executable, "-m", "robofish.cli", "export-fmu", "robofish-tail-only", "-o", str(out)],
                         env=env, capture_output=True, text=True, timeout=400, cwd=tmp_path)
    assert res.returncode == 0 and out.exists(), res.stderr[-2000:]
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("robofish: warning: no C compiler: the FMU reports refused calls"), lines


def test_forcing_numba_without_it_says_how_to_get_it(monkeypatch):
    monkeypatch.setattr(backends, "has_numba", lambda: False)
    with pytest.raises(RobofishError, match=r"numba is not installed \(pip install 'robofish\[numba\]'\)"):
        backends.resolve("numba")


SHIPPED = sorted(p.stem for p in ASSEMBLY_DIR.glob("*.yaml"))
#: the agreement every shipped assembly holds on every backend but numpy, in
#: robofish.backends.agreement.channel_difference (max |a - b| over the channel's range)
BOUND = 1e-12


@functools.lru_cache(maxsize=None)
def _block_types(name: str) -> tuple:
    """(block type names, number of blocks) of a shipped assembly, loaded once."""
    blocks = load_layout(name).blocks.values()
    return frozenset(type(b).__name__ for b in blocks), len(blocks)


@functools.lru_cache(maxsize=None)
def _numba_cover(names: tuple) -> frozenset:
    """The fewest assemblies that between them use every block type the shipped ones use (greedy:
    the most new types, then the fewest blocks).  numba compiles each assembly's glue for 15-80 s of
    CPU, the block kernels one by one; `robofish bench` checks all of them on numba in its agreement
    line, the suite the kernels and the glue generator on this cover."""
    left, cover = set().union(*(_block_types(n)[0] for n in names)), set()
    while left:
        best = max(sorted(names), key=lambda n: (len(_block_types(n)[0] & left), -_block_types(n)[1]))
        cover.add(best)
        left -= _block_types(best)[0]
    return frozenset(cover)


def _same_maths_everywhere() -> bool:
    """The C backends and numba call libmvec's 4-lane forms (an AVX2 machine with libmvec): every
    backend then computes the same operations on the same functions, to the bit."""
    from robofish.backends import numba_math
    from robofish.codegen.simd_batch import vector_isa
    return numba_math.available() and vector_isa()[0] == 4


def test_the_agreement_measure_is_relative_to_each_channels_range():
    from robofish.backends.agreement import channel_difference
    b = np.array([[0.200, 1.0, 5.0], [0.201, -1.0, 5.0]])  # depth, an oscillation, a constant
    a = b.copy()
    a[0, 0] += 1e-15  # 1e-12 of the 1 mm the depth moves (5e-15 of its value)
    assert channel_difference(a, b) == pytest.approx(1e-12, rel=1e-3)
    a = b.copy()
    a[1, 1] += 1e-12  # the oscillation: against its peak 1, not its range 2 (never looser)
    assert channel_difference(a, b) == pytest.approx(1e-12, rel=1e-3)
    a = b.copy()
    a[0, 2] = np.nextafter(5.0, 6.0)  # a constant channel must agree to the bit
    assert channel_difference(a, b) > 1e200
    assert channel_difference(b, b) == 0.0 and channel_difference(np.full((2, 1), np.nan), np.full((2, 1), np.nan)) == 0.0
    assert channel_difference(np.array([[np.nan]]), np.array([[1.0]])) == np.inf


@needs_cc
def test_one_fish_runs_the_same_on_c_simd_and_auto():
    """Lean (no numba build): one swimming fish for 2 s on the one-member C and the vector batch."""
    from robofish.backends.agreement import channel_difference
    runs = backend_runs(load_layout("robofish"), (("c", 1), ("simd", 1), ("simd", 3), ("auto", 1)), 2.0)
    ref = runs[("c", 1)]
    for key, data in runs.items():
        assert channel_difference(data, ref) <= BOUND, key
        if _same_maths_everywhere():  # no libm here and libmvec there, no FMA, the block's own sin α
            assert np.array_equal(data, ref), key


def test_the_numba_cover_uses_every_block_type_of_the_shipped_assemblies():
    cover = _numba_cover(tuple(SHIPPED))
    used = {type(b).__name__ for n in SHIPPED for b in load_layout(n).blocks.values()}
    assert {type(b).__name__ for n in cover for b in load_layout(n).blocks.values()} == used
    assert len(cover) < len(SHIPPED)


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("assembly", SHIPPED)
def test_every_shipped_assembly_runs_the_same_on_every_backend(assembly):
    """auto, c and simd on every one; numba (the fallback) on the cover of every block type."""
    from robofish.backends.agreement import channel_difference
    layout = load_layout(assembly)
    configs = [("auto", 1), ("c", 1), ("simd", 2), ("auto", 2)]
    if backends.has_numba() and assembly in _numba_cover(tuple(SHIPPED)):
        configs.append(("numba", 1))
    runs = backend_runs(layout, configs, 1.0)
    ref = runs[("c", 1)]
    assert np.ptp(ref, axis=0).max() > 0  # something moves
    # auto is C for one member and the vector C for a batch: the same bits
    assert np.array_equal(runs[("auto", 1)], ref) and np.array_equal(runs[("auto", 2)], runs[("simd", 2)])
    for key, data in runs.items():
        err = channel_difference(data, ref)
        assert err <= BOUND, (key, err)
        if _same_maths_everywhere():
            assert np.array_equal(data, ref), (key, err)


@needs_cc
def test_auto_keeps_c_for_a_diagram_whose_sampled_update_is_python(capsys, monkeypatch):
    """A block whose update is Python (an FMU's calls: native = False) runs that update at its sample
    hits in the simulator on every backend; its kernels are C like any other: auto stays on C, says
    nothing, and gives the numpy run."""
    from robofish.backends.agreement import channel_difference
    layout = load_layout("robofish-depth-hold")
    layout.blocks["depth"].native = False  # this instance only
    monkeypatch.setattr(backends, "_SAID", set())
    runs = backend_runs(layout, (("auto", 1), ("numpy", 1)), 0.3)
    assert backends.prepare(layout, "auto", 1).name == "c" and backends.prepare(layout, "auto", 3).name == "simd"
    assert capsys.readouterr().err == ""
    assert channel_difference(runs[("auto", 1)], runs[("numpy", 1)]) <= 1e-9


@needs_cc
def test_a_cache_on_a_file_system_without_locks_still_compiles(monkeypatch, tmp_path):
    import fcntl
    from robofish.codegen import toolchain
    monkeypatch.setenv("ROBOFISH_CACHE", str(tmp_path))

    def no_locks(*a):
        raise OSError(37, "No locks available")
    monkeypatch.setattr(fcntl, "flock", no_locks)
    path = toolchain.compile_shared({"m.c": "double rf_answer(void) { return 41.0; }\n"}, tag="nolock")
    assert path.exists()


def test_threads_asking_for_a_new_cache_folder_at_once_all_get_it(monkeypatch, tmp_path):
    """cache_dir's write probe is each caller's own file: two threads of one process probing at once
    sent one of them to the temporary fallback (it unlinked the other's probe)."""
    import threading
    from robofish.cache import cache_dir
    monkeypatch.setenv("ROBOFISH_CACHE", str(tmp_path))
    got, start = [], threading.Barrier(8)

    def ask():
        start.wait()
        got.extend(cache_dir(f"sub{k}") for k in range(30))
    threads = [threading.Thread(target=ask) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 240 and all(p.parent == tmp_path for p in got), {p.parent for p in got}


@needs_cc
def test_units_compile_side_by_side_and_a_broken_one_is_named_in_one_line(monkeypatch, tmp_path):
    import ctypes
    from robofish.codegen import toolchain
    monkeypatch.setenv("ROBOFISH_CACHE", str(tmp_path))
    real, units, waited = subprocess.Popen, [], []

    class Watched(real):
        def __init__(self, cmd, **kw):
            if "-c" in cmd:
                units.append(len(waited))  # how many units were waited for when this one started
            super().__init__(cmd, **kw)

        def communicate(self, *a, **kw):
            waited.append(self.args)
            return super().communicate(*a, **kw)
    monkeypatch.setattr(toolchain.subprocess, "Popen", Watched)
    files = {"a.c": "double rf_half(void);\ndouble rf_answer(void) { return 2.0 * rf_half(); }\n",
             "b.c": "double rf_half(void) { return 20.5; }\n"}
    lib = ctypes.CDLL(str(toolchain.compile_shared(files, tag="units")))
    lib.rf_answer.restype = ctypes.c_double
    assert lib.rf_answer() == 41.0 and len(units) == 2 and units[0] == units[1]  # both started before either was waited for
    with pytest.raises(toolchain.ToolchainError) as err:
        toolchain.compile_shared({**files, "b.c": "double rf_half(void) { return 20.5 }\n"}, tag="units")
    assert "does not compile" in str(err.value) and "b.c" in str(err.value) and "\n" not in str(err.value)

    class Gone(real):  # the compiler removed after the probe: the second unit's compiler fails to start
        def __init__(self, cmd, **kw):
            if "-c" in cmd and cmd[-1].endswith("b.c"):
                raise FileNotFoundError(2, "No such file or directory")
            super().__init__(cmd, **kw)
    monkeypatch.setattr(toolchain.subprocess, "Popen", Gone)
    with pytest.raises(toolchain.ToolchainError, match="could not be started: No such file or directory"):
        toolchain.compile_shared({**files, "a.c": files["a.c"] + "/* another build */\n"}, tag="units")


@needs_cc
def test_the_model_split_in_two_units_steps_to_the_same_bits():
    """The batch library compiles rf_rk4_step as a unit of its own beside the rest: the same code."""
    from robofish.codegen.c_library import ModelLibrary
    layout = load_layout(ASSEMBLY_DIR / "robofish-depth-hold.yaml")
    runs = []
    for split in (False, True):
        m = ModelLibrary(layout, split=split)
        s = m.new(dt=0.002)
        m.set_input(s, "f", 1.5)
        assert m.advance_to(s, 1.3) == 0
        runs.append((np.array(s.x), np.array(s.y)))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    assert np.ptp(runs[0][0]) > 0


@needs_cc
def test_a_large_diagram_steps_by_stage_calls_to_the_same_bits_as_the_fused_step(monkeypatch):
    """Above FUSED_STEP_MAX_NODES derivative nodes, rf_rk4_step calls one stage function four times
    (a quarter of the C for gcc): the same operations in the same order as the fused graph."""
    from robofish.codegen import c, step
    from robofish.codegen.c_library import ModelLibrary
    from robofish.codegen.trace import trace_layout
    assert step.fused_step(trace_layout(load_layout("robofish"))) and not step.fused_step(trace_layout(load_layout("school")))
    layout = load_layout(ASSEMBLY_DIR / "robofish-depth-hold.yaml")
    runs, limits = [], (step.FUSED_STEP_MAX_NODES, 0)
    for limit in limits:
        monkeypatch.setattr(step, "FUSED_STEP_MAX_NODES", limit)
        assert ("rf_stage(" in c.model_sources(layout)["rf_model.c"]) == (limit == 0)
        m = ModelLibrary(layout, split=True)
        s = m.new(dt=0.002)
        m.set_input(s, "f", 1.5)
        m.set_input(s, "O3", 20.0)
        assert m.advance_to(s, 1.7) == 0
        runs.append((np.array(s.x), np.array(s.y)))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    assert np.ptp(runs[0][0]) > 0
    batches = []  # the vector batch's step_chunk as four stage_chunk calls: the same bits as its fused step
    for limit in limits:
        monkeypatch.setattr(step, "FUSED_STEP_MAX_NODES", limit)
        sim = Simulator(load_layout(ASSEMBLY_DIR / "robofish-depth-hold.yaml"), batch=5, backend="simd")
        sim.set_input("f", np.linspace(0.5, 2.0, 5))
        sim.set_input("O3", np.linspace(-20.0, 20.0, 5))
        sim.advance_to(1.7)
        batches.append(sim.X.copy())
    assert np.array_equal(batches[0], batches[1]) and np.ptp(batches[0][:, 9:12]) > 0


@needs_cc
def test_the_c_batch_has_no_c_diagnosis_and_the_simulator_still_names_the_failing_block():
    """The batch library leaves a failure's diagnosis to the Simulator (a third of its compile):
    the same block and time as the numpy path's."""
    from robofish.codegen.c import model_sources
    layout = load_layout("robofish")
    src = model_sources(layout, batch=True, split=True, diagnosis=False)
    assert "rf_diagnose_stage" not in "".join(src.values()) and "#define RF_NO_DIAGNOSIS" in src["rf_model.c"]
    fails = {}
    for backend in ("c", "numpy"):
        sim = Simulator(layout, batch=1, backend=backend)
        sim.set_inputs(f=3.0, P3=80.0)
        sim.set_param("hydro3.c_L1", 1e12)
        with np.errstate(all="ignore"):
            fails[backend] = sim.simulate(2.0, record_dt=0.1).failures[0]
    assert fails["c"].time == fails["numpy"].time
    assert fails["c"].block.split(";")[0] == fails["numpy"].block.split(";")[0] != ""


def test_a_damaged_numba_glue_file_is_written_again(monkeypatch, tmp_path):
    """numba's glue lives in the cache as a module keyed by the diagram; one that is not what the key
    says (a damaged cache) is written again instead of failing to import."""
    if not backends.has_numba():
        pytest.skip("needs numba")
    monkeypatch.setenv("ROBOFISH_CACHE", str(tmp_path))
    path = tmp_path / "one-cpg.yaml"
    path.write_text("name: one-cpg\nblocks:\n  cpg: {type: CPG}\ninputs:\n  f: {to: cpg.f, unit: Hz, start: 1}\n"
                    "  P1 P2 P3: {to: cpg.P, unit: deg, start: 15}\n  O1 O2 O3: {to: cpg.O, unit: deg, start: 0}\n"
                    "outputs:\n  zeta1 zeta2 zeta3: {from: cpg.zeta}\n", encoding="utf-8")

    def run():
        for name in [m for m in sys.modules if m.startswith("robofish_glue_")]:
            monkeypatch.delitem(sys.modules, name)  # as in a new process
        return Simulator(load_layout(path), backend="numba").simulate(0.5, record_dt=0.1).data

    first = run()
    (glue,) = (tmp_path / "glue").glob("glue_*.py")
    glue.write_bytes(b"\xff\xfe def (((")
    assert np.array_equal(run(), first) and np.ptp(first, axis=0).max() > 0
    assert glue.read_text(encoding="utf-8").startswith("# generated by robofish.layout")
