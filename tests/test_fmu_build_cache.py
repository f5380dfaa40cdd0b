"""The native FMU build's cache: objects keyed by the compiler's identity, the flags, the source and
the local headers it includes; the binary by its objects and the link's flags.  A test counts the
compiles through a compiler wrapper that logs each call (no timing)."""
import hashlib
import os
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

CC = shutil.which("gcc") or shutil.which("cc")
if not CC:
    pytest.skip("the native export needs a C compiler", allow_module_level=True)

from robofish.fmu_export.native.builder import build_native_fmu, compile_objects  # noqa: E402


def wrapper(folder: Path, tag: str = "") -> Path:
    """A ``cc`` that logs the source of each compile (``-c x.c``) to ``folder/log`` and runs the real one."""
    folder.mkdir(parents=True, exist_ok=True)
    cc = folder / "cc"
    cc.write_text(f'#!/bin/sh\n# {tag}\nfor a in "$@"; do case "$a" in *.c) echo "${{a##*/}}" >> "{folder}/log";; esac; done\n'
                  f'exec {CC} "$@"\n', encoding="utf-8")
    cc.chmod(0o755)
    return cc


def compiled(folder: Path) -> list:
    log = folder / "log"
    names = sorted(log.read_text(encoding="utf-8").split()) if log.exists() else []
    log.unlink(missing_ok=True)
    return names


def sources(folder: Path, files: dict) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (folder / name).write_text(text, encoding="utf-8")
    return folder


FILES = {"a.h": "#define A 1\n", "a.c": '#include "a.h"\nint a(void) { return A; }\n',
         "b.c": "int b(void) { return 2; }\n"}
FLAGS = ["-O1", "-fPIC"]


@pytest.mark.parametrize("damage", [b"junk\n", b""])
def test_a_damaged_cached_object_is_compiled_again_never_taken(tmp_path, damage):
    cache, bin1 = tmp_path / "cache", tmp_path / "bin1"
    cache.mkdir()
    cc = str(wrapper(bin1))
    objs, _ = compile_objects(cc, sources(tmp_path / "s1", FILES), {"a.c": FLAGS, "b.c": FLAGS}, cache)
    first = {k: Path(o).read_bytes() for o, k in objs.items()}
    compiled(bin1)
    (cache / objs[str(tmp_path / "s1" / "a.o")]).write_bytes(damage)  # a.o damaged, b.o whole
    again, _ = compile_objects(cc, sources(tmp_path / "s2", FILES), {"a.c": FLAGS, "b.c": FLAGS}, cache)
    assert compiled(bin1) == ["a.c"]
    assert {k: Path(o).read_bytes() for o, k in again.items()} == first
    assert all((cache / k).read_bytes() == first[k] for k in first)  # the cache is whole again


def test_an_object_is_compiled_again_only_when_its_source_a_header_it_includes_its_flags_or_the_compiler_change(tmp_path):
    cache, bin1 = tmp_path / "cache", tmp_path / "bin1"
    cache.mkdir()
    cc = str(wrapper(bin1))
    objs, failed = compile_objects(cc, sources(tmp_path / "s1", FILES), {"a.c": FLAGS, "b.c": FLAGS}, cache)
    assert failed is None and compiled(bin1) == ["a.c", "b.c"]
    assert all(Path(o).is_file() for o in objs) and len(set(objs.values())) == 2
    again, _ = compile_objects(cc, sources(tmp_path / "s2", FILES), {"a.c": FLAGS, "b.c": FLAGS}, cache)
    assert compiled(bin1) == [] and sorted(again.values()) == sorted(objs.values())
    assert all(Path(o).read_bytes() == (cache / k).read_bytes() for o, k in again.items())

    header = sources(tmp_path / "s3", {**FILES, "a.h": "#define A 3\n"})  # a.c's text is the same
    compile_objects(cc, header, {"a.c": FLAGS, "b.c": FLAGS}, cache)
    assert compiled(bin1) == ["a.c"]
    compile_objects(cc, sources(tmp_path / "s4", FILES), {"a.c": FLAGS, "b.c": ["-O2", "-fPIC"]}, cache)
    assert compiled(bin1) == ["b.c"]
    bin2 = tmp_path / "bin2"
    other = str(wrapper(bin2, tag="another compiler"))
    compile_objects(other, sources(tmp_path / "s5", FILES), {"a.c": FLAGS, "b.c": FLAGS}, cache)
    assert compiled(bin2) == ["a.c", "b.c"]


def test_a_failed_compile_is_reported_and_leaves_nothing_in_the_cache(tmp_path):
    cache, bins = tmp_path / "cache", tmp_path / "bin"
    cache.mkdir()
    cc = str(wrapper(bins))
    bad = sources(tmp_path / "s", {**FILES, "b.c": "int b(void) { return 2 }\n"})
    objs, failed = compile_objects(cc, bad, {"a.c": FLAGS, "b.c": FLAGS}, cache)
    assert objs is None and failed.returncode != 0 and "error" in failed.stderr
    assert not list(cache.glob("b-*"))
    compile_objects(cc, bad, {"a.c": FLAGS, "b.c": FLAGS}, cache)
    assert "b.c" in compiled(bins)  # tried again, not remembered as built


@pytest.mark.fmu
def test_fmi_2_and_3_fmus_of_one_model_compile_its_code_once_and_a_rebuild_compiles_nothing(tmp_path, monkeypatch):
    bins = tmp_path / "bin"
    wrapper(bins)
    monkeypatch.setenv("PATH", f"{bins}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv("ROBOFISH_CACHE", str(tmp_path / "cache"))
    first = build_native_fmu("robofish-depth-hold", tmp_path / "a2.fmu", fmi=2)
    built = compiled(bins)
    assert {"rf_model.c", "rf_model_lanes.c", "rf_deriv.c", "fmi2.c", "rf_fmu_vars.c"} <= set(built)
    build_native_fmu("robofish-depth-hold", tmp_path / "a3.fmu", fmi=3)
    assert compiled(bins) == ["fmi3.c", "rf_fmu_vars.c"]  # the model, its lanes and derivatives: as for FMI 2
    (tmp_path / "again").mkdir()
    again = build_native_fmu("robofish-depth-hold", tmp_path / "again" / "a2.fmu", fmi=2)
    assert compiled(bins) == []  # the same FMU: objects and binary from the cache

    def binary(fmu):
        with zipfile.ZipFile(fmu) as z:
            return hashlib.sha256(z.read(next(n for n in z.namelist() if n.endswith(".so")))).hexdigest()
    assert binary(first) == binary(again)

    # the FMU linked from cached objects swims as the simulator does (the same RK4)
    from fmpy import simulate_fmu

    from robofish.assembly import load_layout
    from robofish.fmu_export.interface import input_starts
    from robofish.simulator import Simulator

    fmu = simulate_fmu(str(tmp_path / "a3.fmu"), stop_time=2.0, output_interval=0.01, output=["X", "Z"])
    layout = load_layout("robofish-depth-hold")
    sim = Simulator(layout, batch=1, dt=1e-3)
    sim.set_inputs(**input_starts(layout))
    res = sim.simulate(2.0, record_dt=0.01)
    for name in ("X", "Z"):
        assert np.max(np.abs(fmu[name] - res[name][:, 0])) < 1e-9, name
    assert np.ptp(fmu["X"]) > 0.005  # it moved (9 mm in its first 2 s)
