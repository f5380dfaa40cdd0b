"""Fuzz the exported FMU: random FMI calls (out of order, NaN and out-of-bounds values, zero, negative
and non-finite steps, saved and garbage states) and 1000 reset / re-instantiate cycles never crash the
host, never end in a fatal status, and do not grow its memory.

The host runs in a subprocess (tests/fmu_fuzz_host.py), so a crash is a dead process.  The harness
takes any FMI 2 FMU: the Python-backed one, and the native C one once ``export-fmu --native`` exists.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pythonfmu")
pytest.importorskip("fmpy")

pytestmark = [pytest.mark.fmu, pytest.mark.slow]

HOST = Path(__file__).resolve().parent / "fmu_fuzz_host.py"
CALLS, CYCLES = 800, 1000
RSS_GROWTH_MIB = 25  # over ~900 measured cycles: a leak of ~30 kB per cycle would show


def _has_native_export() -> bool:
    from robofish.fmu_export import cli
    from robofish.validate import Parser

    p = Parser(prog="robofish export-fmu")
    cli.add_arguments(p)
    return any("--native" in a.option_strings for a in p._actions)


@pytest.fixture(scope="module", params=["python", "native"])
def fuzz_fmu(request, builds):
    """An FMI 2 FMU of the tail-only fish (numpy backend: nothing compiles in the host)."""
    if request.param == "native":
        if not _has_native_export():
            pytest.skip("export-fmu --native is not available on this branch")
        from robofish.cli import main

        def export(out):
            assert main(["export-fmu", "robofish-tail-only", "--native", "-o", str(out)]) == 0
        return builds.file("Tail.fmu", export, "cli native", "robofish-tail-only")
    return builds.python_fmu("robofish-tail-only", backend="numpy")


def run_host(fmu: Path, seed: int, calls: int, cycles: int) -> dict:
    r = subprocess.run([sys.executable, str(HOST), str(fmu), str(seed), str(calls), str(cycles)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"the host died (exit status {r.returncode}): {r.stderr[-2000:]}"
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_random_fmi_calls_and_1000_cycles(fuzz_fmu):
    report = run_host(fuzz_fmu, seed=7, calls=CALLS, cycles=CYCLES)
    out = report["outcomes"]
    print(json.dumps(report, indent=1))
    assert report["fatal"] == [], f"fatal status after {report['fatal']}"
    # the random calls reached every state: refused steps and steps that ran, saved and restored states
    assert out.get("step: ok", 0) > 0 and out.get("step: status 3", 0) > 0
    # garbage bytes: taken by deSerializeFMUstate and refused at setFMUstate (Python-backed), or refused
    # by deSerializeFMUstate already (native: size, magic and GUID hash checked): never fatal either way
    assert out.get("restore: ok", 0) > 0 and out.get("garbage: ok", 0) + out.get("garbage: status 3", 0) > 0
    # every cycle ran its step (a reset or a new instance always gives a working FMU)
    assert out.get("cycle step: ok", 0) == CYCLES
    growth = report["rss_end_mib"] - report["rss_after_warmup_mib"]
    assert growth < RSS_GROWTH_MIB, f"resident memory grew {growth:.1f} MiB over {report['cycles']} cycles"
