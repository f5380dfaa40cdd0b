"""Issue 19: components, connectors, modifiers, replaceable parts, the flow-sum rule, several fish.

The shipped assemblies were rewritten in this style; ``tests/fixtures/assemblies_before`` keeps
them as they were (flat wiring, WrenchSum), and every one must still give the same trajectories."""
from pathlib import Path
import shutil
import subprocess
import sys

import numpy as np
import pytest

from robofish.assembly import ASSEMBLY_DIR, load_layout
from robofish.errors import AssemblyError
from robofish.simulator import Simulator

BEFORE = Path(__file__).parent / "fixtures" / "assemblies_before"
CMD = {"f": 1.5, "P1": 20.0, "P2": -15.0, "P3": 30.0, "O1": 5.0, "O3": -10.0, "P4": 25.0, "yaw_ref": 20.0}


def _run(layout, backend="numpy", duration=0.6, cmd=CMD, prefix=""):
    sim = Simulator(layout, batch=1, backend=backend)
    for k, v in cmd.items():
        if prefix + k in layout.diagram.inputs:
            sim.set_input(prefix + k, v)
    res = sim.simulate(duration, record_dt=0.02)
    return {n: res.data[:, 0, j] for j, n in enumerate(res.names)}


def _same(a: dict, b: dict, rel=1e-12, names=None):
    for n in names or b:
        x, y = a[n], b[n]
        assert np.abs(x - y).max() <= rel * max(np.abs(y).max(), 1e-300), n


def _write(folder: Path, name: str, text: str) -> Path:
    p = folder / name
    p.write_text(text)
    return p


# ------------------------------------------------------------------ shipped assemblies unchanged
@pytest.mark.parametrize("name", sorted(p.stem for p in BEFORE.glob("*.yaml")))
def test_rewritten_assembly_gives_the_trajectories_of_the_flat_one(name):
    new, old = load_layout(name), load_layout(BEFORE / f"{name}.yaml")
    assert list(new.channels) == list(old.channels) and list(new.diagram.inputs) == list(old.diagram.inputs)
    for section in ("inputs", "outputs"):  # the same names, units, ranges and descriptions
        for k, v in getattr(old.diagram, section).items():
            w = getattr(new.diagram, section)[k]
            assert (str(w.to if section == "inputs" else w.source), w.unit, w.description) == \
                (str(v.to if section == "inputs" else v.source), v.unit, v.description), k
    assert not any(type(b).__name__ == "WrenchSum" for b in new.blocks.values())
    a, b = _run(new), _run(old)
    assert np.abs(b["X"]).max() > 1e-4          # it swam
    _same(a, b, rel=0.0)                         # bit for bit on the numpy path


@pytest.mark.parametrize("backend", ["compiled", "c", "simd"])
@pytest.mark.parametrize("name", ["robofish", pytest.param("robofish-tail-only", marks=pytest.mark.slow),
                                  pytest.param("robofish-sensors", marks=pytest.mark.slow)])
def test_rewritten_assembly_is_unchanged_on_every_backend(name, backend):
    if backend in ("c", "simd") and shutil.which("gcc") is None:
        pytest.skip("needs gcc")
    _same(_run(load_layout(name), backend), _run(load_layout(BEFORE / f"{name}.yaml"), backend))


def test_robofish_yaml_is_short_and_has_no_wrench_sum():
    text = (ASSEMBLY_DIR / "robofish.yaml").read_text()
    assert len(text.splitlines()) <= 40 and "WrenchSum" not in text and "body.wrench: [" in text
