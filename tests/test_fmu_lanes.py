"""The native FMU's two builds of the model: lane-packed (AVX2 + FMA, the C simulator's code) where
the CPU has the features at run time, portable otherwise or when ROBOFISH_FMU_PORTABLE forces it."""
import re
import shutil
import subprocess
import zipfile

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmu_helpers import FmuInstance  # noqa: E402

from robofish.assembly import load_layout  # noqa: E402
from robofish.codegen.simd_batch import cpu_flags  # noqa: E402
from robofish.fmu_export.native.builder import libmvec_archive  # noqa: E402

if not (shutil.which("cc") or shutil.which("gcc")):
    pytest.skip("the native export needs a C compiler", allow_module_level=True)

AVX2 = {"avx2", "fma"} <= cpu_flags()
LANES = AVX2 and libmvec_archive(shutil.which("cc") or shutil.which("gcc")) is not None
RUN = dict(stop_time=1.0, output_interval=0.01, start_values={"f": 1.3, "P1": 10.0, "P3": 20.0, "O3": 20.0})


@pytest.fixture(scope="module")
def fmus(builds):
    return {fmi: builds.native_fmu("robofish", fmi=fmi) for fmi in (2, 3)}


def model_of_new_instance(fmu) -> str:
    """What the FMU logs (category logModel, with logging on) that a new instance runs."""
    inst = FmuInstance(fmu, name="probe")
    said = [m for _, m in inst.messages if m.startswith(("portable", "lane-packed"))]
    assert len(said) == 1, inst.messages
    return said[0]


@pytest.mark.parametrize("fmi", [2, 3])
def test_an_instance_picks_the_lane_packed_model_by_the_cpu_and_the_switch_forces_the_portable_one(
        fmus, fmi, monkeypatch):
    monkeypatch.delenv("ROBOFISH_FMU_PORTABLE", raising=False)
    assert model_of_new_instance(fmus[fmi]).startswith("lane-packed" if LANES else "portable")
    monkeypatch.setenv("ROBOFISH_FMU_PORTABLE", "1")
    assert model_of_new_instance(fmus[fmi]) == "portable"
    monkeypatch.setenv("ROBOFISH_FMU_PORTABLE", "0")  # "0" and "" do not force
    assert model_of_new_instance(fmus[fmi]).startswith("lane-packed" if LANES else "portable")


def _run(fmu, monkeypatch, portable: bool):
    if portable:
        monkeypatch.setenv("ROBOFISH_FMU_PORTABLE", "1")
    else:
        monkeypatch.delenv("ROBOFISH_FMU_PORTABLE", raising=False)
    return fmpy.simulate_fmu(str(fmu), **RUN)


@pytest.mark.skipif(not LANES, reason="needs AVX2 + FMA and glibc's libmvec.a")
@pytest.mark.parametrize("fmi", [2, 3])
def test_both_models_give_the_same_swim_within_1e_12_and_are_really_two(fmus, fmi, monkeypatch):
    lanes, portable = _run(fmus[fmi], monkeypatch, False), _run(fmus[fmi], monkeypatch, True)
    names = [n for n in portable.dtype.names if n != "time"]
    assert portable["X"][-1] > 5e-3 and abs(portable["yaw"][-1]) > 0.5  # it swam and turned
    channels = load_layout("robofish").channels
    for n in names:  # in SI units, relative to the channel's largest value (1 for those that stay near 0)
        a, b = (r[n] / channels[n][1] for r in (lanes, portable))  # deg -> rad, deg/s -> rad/s
        assert np.abs(a - b).max() <= 1e-12 * max(np.abs(b).max(), 1.0), n
    # libmvec's kernels round differently from libm in the last bit: the lanes really ran other code
    assert any(not np.array_equal(lanes[n], portable[n]) for n in names)


@pytest.mark.skipif(not LANES, reason="needs AVX2 + FMA and glibc's libmvec.a")
def test_the_binary_carries_libmvecs_kernels_and_needs_no_libmvec_so(fmus, tmp_path):
    lib = tmp_path / "Robofish.so"
    lib.write_bytes(zipfile.ZipFile(fmus[2]).read("binaries/linux64/Robofish.so"))
    needed = subprocess.run(["readelf", "-d", str(lib)], capture_output=True, text=True).stdout
    assert "libmvec" not in needed
    undefined = subprocess.run(["nm", "-D", "--undefined-only", str(lib)], capture_output=True, text=True).stdout
    assert "_ZGV" not in undefined
    table = subprocess.run(["objdump", "-T", str(lib)], capture_output=True, text=True).stdout
    versions = {tuple(map(int, v.split("."))) for v in re.findall(r"GLIBC_([0-9.]+)", table)}
    assert versions and max(versions) < (2, 30), versions  # no libmvec.so (2.35) nor libc-2.34 symbols


@pytest.mark.skipif(not LANES or not shutil.which("objdump"), reason="needs the lane-packed build and objdump")
def test_only_the_lane_packed_model_has_avx_instructions_so_the_pick_runs_on_any_x86_64(fmus, tmp_path):
    lib = tmp_path / "Robofish.so"
    lib.write_bytes(zipfile.ZipFile(fmus[2]).read("binaries/linux64/Robofish.so"))

    def body(fn):
        text = subprocess.run(["objdump", "-d", "--no-show-raw-insn", f"--disassemble={fn}", str(lib)],
                              capture_output=True, text=True).stdout
        return [ln.split("\t")[-1] for ln in text.splitlines() if ln.startswith(" ") and "\t" in ln]

    for fn in ("rf_model_pick", "rf_fmu_start", "rf_fmu_do_step", "fmi2Instantiate"):
        ins = body(fn)
        assert ins and not [i for i in ins if "ymm" in i or i.split()[0] in ("vzeroupper", "vmovsd", "vmovapd")], fn
    whole = subprocess.run(["objdump", "-d", "--no-show-raw-insn", str(lib)], capture_output=True, text=True).stdout
    assert "ymm" in whole and "_ZGVdN4v_sin_avx2>:" in whole  # the lane-packed model and its kernels are in
