"""Start-up: what a command does not need is not imported, and what does not change is not redone
(the C library found by a key of its inputs, libyaml's parser, the block order without networkx)."""
import json
import os
import random
import shutil
import subprocess
import sys

import networkx as nx
import numpy as np
import pytest

from robofish import schema
from robofish.assembly import load_layout
from robofish.codegen import c
from robofish.codegen import source_key as sk
from robofish.layout import _block_order

from helpers import needs_cc  # tests/helpers.py

HEAVY = ("numba", "scipy", "networkx", "matplotlib", "pandas")


def _imported_after(code: str) -> list:
    out = subprocess.run([sys.executable, "-c", code + f"\nimport json, sys; print(json.dumps([m for m in {HEAVY!r} "
                          "if m in sys.modules]))"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_cli_and_a_simulate_run_import_none_of_the_heavy_libraries(tmp_path):
    backend = "c" if shutil.which("cc") or shutil.which("gcc") else "numpy"
    code = ("import robofish.cli\n"
            f"assert robofish.cli.main(['simulate', 'robofish', '--duration', '0.05', '--out', {str(tmp_path / 'o.csv')!r},"
            f" '--backend', {backend!r}, '--cmd', 'f=1', 'P3=15']) == 0\n")
    assert _imported_after(code) == []
    assert (tmp_path / "o.csv").stat().st_size > 0
    assert _imported_after("import robofish.cli\nrobofish.cli.build_parser([]).format_help()\n"
                           "import sys\nassert 'importlib.metadata' not in sys.modules  # --version's, when asked") == []


@needs_cc
def test_a_batch_on_the_c_backends_imports_none_of_the_heavy_libraries():
    code = ("from robofish.batch import run_batch\n"
            "for b in ('simd', 'c'):\n"
            "    r = run_batch('robofish', [{'f': 1.0, 'P3': 15.0}, {'f': 1.5}], 0.05, backend=b, progress=False)\n"
            "    assert r.data.shape[1] == 2\n")
    assert _imported_after(code) == []


def test_the_numba_path_still_compiles_kernel_helpers_made_before_numba_was_imported():
    pytest.importorskip("numba")
    code = ("from robofish.assembly import load_layout\nfrom robofish.simulator import Simulator\n"
            "import sys; assert 'numba' not in sys.modules\n"
            "s = Simulator(load_layout('robofish'), backend='compiled'); s.set_inputs(f=1.0, P3=15.0)\n"
            "s.advance_to(0.05); assert s.channels()['Vx'][0] != 0.0\n")
    assert "numba" in _imported_after(code)


def test_block_order_is_networkx_lexicographic_topological_order_and_none_on_a_loop():
    rng = random.Random(3)
    for _ in range(200):
        n = rng.randint(1, 12)
        names = [f"b{i}" for i in rng.sample(range(50), n)]
        rank = {b: i for i, b in enumerate(rng.sample(names, n))}  # a hidden order that makes a DAG
        edges = [(u, v) for u in names for v in names if rank[u] < rank[v] and rng.random() < 0.3]
        edges += edges[:2]  # repeated wires
        g = nx.DiGraph()
        g.add_nodes_from(names)
        g.add_edges_from(edges)
        assert _block_order(names, edges) == list(nx.lexicographical_topological_sort(g, key=names.index))
    assert _block_order(["a", "b", "c"], [("a", "b"), ("b", "c"), ("c", "b")]) is None


def test_the_source_key_is_stable_across_processes_and_changes_with_what_the_c_embeds():
    code = "from robofish.assembly import load_layout\nfrom robofish.codegen.source_key import source_key\n" \
           "print(source_key(load_layout('robofish'), 'batch'))"
    keys = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           env={**os.environ, "PYTHONHASHSEED": str(seed)}).stdout.strip() for seed in range(4)}
    here = sk.source_key(load_layout("robofish"), "batch")
    assert keys == {here}
    assert sk.source_key(load_layout("robofish"), "batch", ["-O3"]) != here
    assert sk.source_key(load_layout("robofish", ["hull.C_D=0.5"]), "batch") != here
    assert sk.source_key(load_layout("robofish-dorsal"), "batch") != here


@needs_cc
def test_diagrams_that_differ_only_in_values_and_name_share_one_batch_library(monkeypatch, tmp_path):
    """The batch library takes its members' states, parameters and inputs at run time: a --set, a
    variant that only sets values, or another name is no new build; another structure, or a switch
    or zero the code is specialised for, is."""
    from robofish.codegen import c_library, toolchain
    from robofish.simulator import Simulator

    monkeypatch.setenv("ROBOFISH_CACHE", str(tmp_path))
    built = []
    real = toolchain.compile_shared
    monkeypatch.setattr(c_library, "compile_shared", lambda files, **kw: built.append(kw["tag"]) or real(files, **kw))

    def run(layout, backend):
        sim = Simulator(layout, backend=backend)
        sim.set_inputs(f=1.0, P3=15.0)
        return sim.simulate(0.3, record_dt=0.1)["Vx"]

    base = load_layout("robofish")
    run(base, "c")
    assert built == ["batch"]
    src = c.model_sources(base, batch=True)["rf_model.c"]
    assert "RF_PAR0" not in src and "RF_X0" not in src and "rf_init" not in src and "'robofish'" not in src
    assert all("'robofish'" not in text for text in c.model_sources(base, batch=True, split=True).values())
    other = load_layout("robofish", ["hull.C_D=1.3", "body.mass=1.1"])
    other.diagram.name = "renamed"
    assert np.allclose(run(other, "c"), run(other, "numpy"), rtol=1e-9, atol=1e-15)
    assert not np.allclose(run(other, "c"), run(base, "c"))  # its own values
    assert built == ["batch"]  # no second build
    run(load_layout("robofish-dorsal"), "c")
    assert built == ["batch", "batch"]


@needs_cc
@pytest.mark.parametrize("damage", [b"\xff\xfe not text", b"../../elsewhere.so", b"batch_gone.so", b""])
def test_a_damaged_library_pointer_is_a_new_build_not_an_error(monkeypatch, tmp_path, damage):
    from robofish.codegen import c_library
    from robofish.simulator import Simulator

    monkeypatch.setenv("ROBOFISH_CACHE", str(tmp_path))

    def vx():
        c_library._LIBS.clear()
        sim = Simulator(load_layout("robofish"), backend="c")
        sim.set_inputs(f=1.0, P3=15.0)
        return sim.simulate(0.2, record_dt=0.1)["Vx"]

    first = vx()
    (pointer,) = (tmp_path / "c").glob("batch_*.key")
    pointer.write_bytes(damage)
    assert np.array_equal(vx(), first)
    assert pointer.read_text(encoding="utf-8").startswith("batch_")  # pointing at a library again


_RUN_VX = """
import sys
from robofish.assembly import load_layout
layout = load_layout("robofish")
if sys.argv[1] == "model":
    from robofish.codegen.c_library import ModelLibrary
    m = ModelLibrary(layout)
    s = m.new()
    m.set_input(s, "f", 1.0)
    m.set_input(s, "P3", 15.0)
    m.advance_to(s, 0.2)
    print(repr(m.channel(s, "Vx")))
else:
    from robofish.simulator import Simulator
    sim = Simulator(layout, backend=sys.argv[1])
    sim.set_inputs(f=1.0, P3=15.0)
    print(repr(float(sim.simulate(0.2, record_dt=0.1)["Vx"][-1, 0])))
"""


@needs_cc
@pytest.mark.parametrize("backend", ["c", "simd", "model"])
def test_a_damaged_compiled_library_is_compiled_again_not_an_error(tmp_path, backend):
    """A library in the cache that does not load (truncated, overwritten) is removed and built again
    by the next process that wants it."""
    env = {**os.environ, "ROBOFISH_CACHE": str(tmp_path)}

    def run():
        out = subprocess.run([sys.executable, "-c", _RUN_VX, backend], capture_output=True, text=True, env=env,
                             timeout=300)
        assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr[-2000:]
        return float(out.stdout.strip().splitlines()[-1])

    first = run()
    libs = list((tmp_path / "c").glob("*.so"))
    assert libs and first != 0.0
    for lib in libs:
        lib.write_bytes(b"\x7fELF truncated")
    assert run() == first
    assert all(lib.stat().st_size > 1000 for lib in (tmp_path / "c").glob("*.so"))


def test_a_warm_c_backend_finds_its_library_without_generating_the_c_again(monkeypatch, tmp_path):
    from robofish.codegen import c as c_backend, c_library
    from robofish.simulator import Simulator

    monkeypatch.setenv("ROBOFISH_CACHE", str(tmp_path))
    cold = Simulator(load_layout("robofish"), backend="c")
    cold.set_inputs(f=1.0, P3=15.0)
    cold.advance_to(0.1)

    def no(*a, **k):
        raise AssertionError("the C was generated again")
    monkeypatch.setattr(c_backend, "model_sources", no)
    c_library._LIBS.clear()
    warm = Simulator(load_layout("robofish"), backend="c")
    warm.set_inputs(f=1.0, P3=15.0)
    warm.advance_to(0.1)
    assert warm.channels() == cold.channels() and cold.channels()["Vx"][0] != 0.0


def test_libyaml_parses_as_the_python_parser_and_a_bad_file_gets_the_python_parsers_message(tmp_path):
    if schema._FastLoader is None:
        pytest.skip("PyYAML without libyaml")
    good = tmp_path / "a.yaml"
    good.write_text("blocks:\n  a: {type: X}\n  b:\n    - 1\n    - [2, 3]\nc: &x {k: 1}\nd: *x\n", encoding="utf-8")
    for base in (schema._FastLoader, schema._Loader):
        data = schema._parse(good.read_text(encoding="utf-8"), good, schema.RobofishError, base)
        assert data == {"blocks": {"a": {"type": "X"}, "b": [1, [2, 3]]}, "c": {"k": 1}, "d": {"k": 1}}
        assert data.lines == {"blocks": 1, "c": 6, "d": 7} and data["blocks"]["b"].lines == {0: 4, 1: 5}
    bad = tmp_path / "b.yaml"
    bad.write_text("a: 1\nb: [1, 2\nc: 3\n", encoding="utf-8")
    with pytest.raises(schema.RobofishError) as fast:
        schema.load(bad)
    monkeypatch = pytest.MonkeyPatch()
    monkeypatch.setattr(schema, "_FastLoader", None)
    with pytest.raises(schema.RobofishError) as slow:
        schema.load(bad)
    monkeypatch.undo()
    assert str(fast.value) == str(slow.value) and str(fast.value).startswith(f"{bad}:")


def test_the_key_sees_a_kernels_closure_constants_and_its_inherited_kernels():
    def make(gain):
        class Amp:
            def output(t, x, u, p, y):
                y.v[0] = gain * u.v
        return Amp

    assert sk._kernels(make(2.0)) != sk._kernels(make(3.0))
    assert sk._kernels(make(2.0)) == sk._kernels(make(2.0))  # and no memory address in it

    class Base:
        def output(t, x, u, p, y):
            y.v[0] = u.v

    class Child(Base):
        pass
    assert Base in Child.__mro__ and "output" in sk._kernels(Base) and "output" not in sk._kernels(Child)
