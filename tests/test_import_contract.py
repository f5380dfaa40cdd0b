"""The import contract (pyproject's [tool.importlinter]) holds, and no import circle is left: checked
with import-linter on the installed layout (blocks/, sims/, ... are robofish.blocks, robofish.sims, ...
only through pyproject's package-dir, so the check runs on a mirror of that layout)."""
import os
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


def test_no_import_circles(mirror):
    """Every import between robofish's modules, at the top or inside a function, read by grimp: the
    strongly connected groups of more than one module are the circles."""
    code = f"""
import sys, grimp, networkx as nx
sys.path.insert(0, {str(mirror)!r})
g = grimp.build_graph("robofish")
G = nx.DiGraph((m, i) for m in g.modules for i in g.find_modules_directly_imported_by(m))
for c in nx.strongly_connected_components(G):
    if len(c) > 1:
        print(" ".join(sorted(c)))
"""
    env = {**os.environ, "PYTHONPATH": str(mirror)}
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    circles = {frozenset(line.split()) for line in res.stdout.splitlines() if line.strip()}
    assert circles == set(), sorted(sorted(c) for c in circles)
