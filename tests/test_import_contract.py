"""The import contract (pyproject's [tool.importlinter]) holds, and no import circle is left: checked
with import-linter on the installed layout (blocks/, sims/, ... are robofish.blocks, robofish.sims, ...
only through pyproject's package-dir, so the check runs on a mirror of that layout)."""
import itertools
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

pytest.importorskip("importlinter")
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def mirror(tmp_path_factory):
    """A folder holding ``robofish`` laid out as installed (symlinks to the working tree)."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    dirs = cfg["tool"]["setuptools"]["package-dir"]
    top = tmp_path_factory.mktemp("layout")
    pkg = top / "robofish"
    pkg.mkdir()
    for entry in (ROOT / dirs["robofish"]).iterdir():
        if entry.name != "__pycache__":
            (pkg / entry.name).symlink_to(entry)
    for name, folder in dirs.items():
        if name != "robofish":
            (pkg / name.split(".", 1)[1]).symlink_to(ROOT / folder)
    return top


def test_the_import_contract_holds(mirror):
    env = {**os.environ, "PYTHONPATH": str(mirror)}
    lint = Path(sys.executable).with_name("lint-imports")
    res = subprocess.run([str(lint), "--no-cache", str(ROOT / "pyproject.toml")], cwd=mirror, env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
    assert "BROKEN" not in res.stdout and "KEPT" in res.stdout


def test_no_import_circles_among_the_modules_that_had_them(mirror):
    """(Diagram.compile() is Layout(diagram), imported when called: the one call back, kept as the
    shorthand every test and user script writes.)"""
    code = f"""
import sys, itertools, grimp
sys.path.insert(0, {str(mirror)!r})
g = grimp.build_graph("robofish")
groups = [["robofish.codegen.c", "robofish.codegen.c_library", "robofish.codegen.simd_batch",
           "robofish.codegen.toolchain", "robofish.codegen.c_emit", "robofish.codegen.trace"],
          ["robofish.io", "robofish.plots"],
          ["robofish.simulator", "robofish.backends", "robofish.backends.numba_glue"]]
for mods in groups:
    for a, b in itertools.combinations(mods, 2):
        if g.find_shortest_chain(a, b) and g.find_shortest_chain(b, a):
            print("circle", a, b)
"""
    env = {**os.environ, "PYTHONPATH": str(mirror)}
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "circle" not in res.stdout, res.stdout
