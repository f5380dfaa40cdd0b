"""The backend choice (robofish.backends): ``auto`` picks C where a compiler works, else numba, else
numpy, and says so in one line; forced names are kept; every shipped assembly runs the same on each."""
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from robofish import backends
from robofish.assemblies import ASSEMBLY_DIR
from robofish.assembly import load_layout
from robofish.errors import RobofishError
from robofish.simulator import Simulator

HAS_CC = bool(shutil.which("cc") or shutil.which("gcc"))
needs_cc = pytest.mark.skipif(not HAS_CC, reason="needs a C compiler")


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


def _run_hidden(tmp_path, hide_numba: bool):
    bare = tmp_path / "bin"
    bare.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("CC", "PYTHONPATH")}
    env["PATH"] = str(bare)  # no compiler on it (the interpreter is called by its path)
    if hide_numba:
        site = tmp_path / "site"
        site.mkdir()
        (site / "sitecustomize.py").write_text(textwrap.dedent(_BLOCK_NUMBA), encoding="utf-8")
        env["PYTHONPATH"] = str(site)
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


def test_forcing_numba_without_it_says_how_to_get_it(monkeypatch):
    monkeypatch.setattr(backends, "has_numba", lambda: False)
    with pytest.raises(RobofishError, match=r"numba is not installed \(pip install 'robofish\[numba\]'\)"):
        backends.resolve("numba")


SHIPPED = sorted(p.stem for p in ASSEMBLY_DIR.glob("*.yaml"))


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("assembly", SHIPPED)
def test_every_shipped_assembly_runs_the_same_on_every_backend(assembly):
    layout = load_layout(assembly)
    swim = {"f": 1.0, "P1": 10.0, "P3": 15.0, "O3": 5.0}  # every fish's, in a school too (fish2.f)
    cmds = {n: swim[n.rsplit(".", 1)[-1]] for n in layout.diagram.inputs if n.rsplit(".", 1)[-1] in swim}
    runs = {}
    for name, batch in (("auto", 1), ("c", 1), ("simd", 2), ("numba", 1), ("auto", 2)):
        sim = Simulator(layout, batch=batch, backend=name)
        sim.set_inputs(**cmds)
        res = sim.simulate(0.3, record_dt=0.01)
        res.raise_for_failures()
        runs[(name, batch)] = res.data[:, 0, :]
    ref = runs[("c", 1)]
    assert np.ptp(ref, axis=0).max() > 0  # something moves
    # relative to the size of each quantity (the largest channel of the same unit: a quaternion's
    # components together, X Y Z together), as rounding in the kernels is
    size = {}
    for j, n in enumerate(res.names):
        size[res.units[n]] = max(size.get(res.units[n], 0.0), np.abs(ref[:, j]).max())
    scale = np.array([max(size[res.units[n]], 1e-300) for n in res.names])
    # auto is C for one member and the vector C for a batch: the same bits
    assert np.array_equal(runs[("auto", 1)], ref) and np.array_equal(runs[("auto", 2)], runs[("simd", 2)])
    # the backends differ only by rounding (operation order, libmvec's last ulp): measured <= 2e-11
    for key, data in runs.items():
        err = np.abs(data - ref) / scale
        assert err.max() <= 1e-10, (key, float(err.max()))


def test_auto_runs_a_diagram_with_python_blocks_off_c_and_says_why(capsys, monkeypatch):
    """A block whose update is Python (an FMU's calls: native = False) cannot be generated as C."""
    layout = load_layout("robofish")
    layout.blocks["hull"].native = False  # this instance only
    monkeypatch.setattr(backends, "_SAID", set())
    monkeypatch.setattr(backends, "has_numba", lambda: True)
    assert backends.resolve("auto", 3, layout) == "numba"
    assert backends.resolve("auto", 1, layout) == "numba"
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["robofish: block hull (BodyHydrodynamics) runs Python code that C cannot call: using numba"]
    assert backends.resolve("c", 1, layout) == "c"  # forced: the C build itself then says what fails
