"""robofish.extras: an optional dependency is imported at robofish's own lower bound (read from its
package metadata, i.e. pyproject.toml), or one line says what to install."""
import sys
import tomllib
from pathlib import Path

import pytest

from robofish import extras
from robofish.errors import RobofishError

PYPROJECT = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text(encoding="utf-8"))


def test_the_lower_bounds_are_pyprojects_with_the_extra_that_brings_each():
    bounds = extras.lower_bounds()
    for extra, reqs in PYPROJECT["project"]["optional-dependencies"].items():
        for req in reqs:
            name, _, low = req.partition(">=")
            if low and not name.startswith("robofish"):
                assert bounds[name.lower()] == (low, extra), req
    assert bounds["numpy"][1] is None  # a core dependency: no extra


def test_an_installed_version_below_the_bound_is_one_line_naming_both_and_the_upgrade(monkeypatch):
    low, extra = extras.lower_bounds()["fmpy"]
    monkeypatch.setattr(extras.metadata, "version", lambda dist: "0.3.2" if dist == "fmpy" else "99")
    with pytest.raises(ValueError) as e:
        extras.require("fmpy", "the FMU block", error=ValueError)
    assert str(e.value) == f"the FMU block needs fmpy >= {low}, found 0.3.2 (pip install -U 'robofish[{extra}]')"
    assert extras._release("0.3.30") > extras._release("0.3.4") and extras._release("1.1.0rc1") == (1, 1, 0)


def test_a_missing_module_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "xarray", None)  # import xarray -> ImportError
    with pytest.raises(RobofishError, match=r"^Run.to_xarray needs xarray \(pip install 'robofish\[api\]'\)"):
        extras.require("xarray", "Run.to_xarray")


def test_a_recent_enough_module_is_returned():
    import numpy
    assert extras.require("numpy", "the core") is numpy


def test_an_old_gymnasium_is_named_when_the_envs_are_imported():
    """The envs need gymnasium.vector.AutoresetMode (Gymnasium 1.1): an older one is named on import,
    instead of failing on that name."""
    import subprocess
    pytest.importorskip("gymnasium")
    low, extra = extras.lower_bounds()["gymnasium"]
    code = ("import importlib.metadata as m; real = m.version\n"
            "m.version = lambda d: '1.0.0' if d == 'gymnasium' else real(d)\n"
            "import robofish.envs.vector")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines()[-1] == (f"ImportError: robofish's vector env needs gymnasium >= {low}, "
                                                    f"found 1.0.0 (pip install -U 'robofish[{extra}]')"), proc.stderr
