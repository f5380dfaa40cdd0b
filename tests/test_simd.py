"""The vector C batch (backend "simd"): same trajectories as numpy, a member alone is bit for bit the
member in a batch, divergence isolated per lane, transcendental calls really vectorised."""
import shutil
import subprocess

import numpy as np
import pytest

from robofish.assembly import load_layout
from robofish.errors import RobofishError
from robofish.simulator import Simulator
from robofish.sims.runner import run_batch

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="the simd backend needs gcc")

MEMBERS = [
    {"f": 1.0, "P3": 15.0},
    {"f": 1.5, "P1": 15.0, "P2": 15.0, "O1": -45.0, "O2": -45.0},
    {"f": 1.2, "P1": 20.0, "P2": 10.0, "P3": 25.0, "O3": 20.0, "hydro3.c_L1": 1.1},
    {"f": 0.8, "P1": 30.0, "O2": 30.0, "hull.strike_model": 0.0, "body.inertia": [0.03, 0.1, 0.12]},
    {"f": 2.0, "P3": 30.0, "O3": -25.0, "hull.strike_model": 2.0},
]


def _single(layout, member, duration, backend="simd"):
    sim = Simulator(layout, batch=1, backend=backend)
    for k, v in member.items():
        (sim.set_param if "." in k else sim.set_input)(k, v)
    return sim.simulate(duration, record_dt=0.01)


def test_simd_and_numpy_paths_give_the_same_trajectories(layout):
    fast = run_batch("robofish", MEMBERS, 1.0, record_dt=0.01, backend="simd", progress=False)
    slow = run_batch("robofish", MEMBERS, 1.0, record_dt=0.01, backend="numpy", progress=False)
    assert fast.data.shape == slow.data.shape == (101, len(MEMBERS), len(layout.channels))
    assert np.all(np.abs(fast["X"][-1]) > 1e-5) and np.abs(fast["yaw"][-1]).max() > 0.1   # it swam and turned
    for j, name in enumerate(fast.names):
        a, b = fast.data[:, :, j], slow.data[:, :, j]
        assert np.abs(a - b).max() <= 1e-9 * max(np.abs(b).max(), 1e-12), name
    assert not np.array_equal(fast.data, slow.data)     # libmvec is not libm: this is not the numpy path again


def test_a_member_alone_is_bit_for_bit_the_member_in_a_batch(layout):
    # 5 members in chunks of 3 (runner) and W lanes (C): members sit in different lanes and chunks
    res = run_batch("robofish", MEMBERS, 1.0, record_dt=0.01, backend="simd", chunk_size=3, progress=False)
    wide = run_batch("robofish", MEMBERS * 4, 1.0, record_dt=0.01, backend="simd", progress=False)
    for i, m in enumerate(MEMBERS):
        one = _single(layout, m, 1.0)
        np.testing.assert_array_equal(res.data[:, i, :], one.data[:, 0, :], err_msg=f"member {i}")
        np.testing.assert_array_equal(wide.data[:, i + 15, :], one.data[:, 0, :], err_msg=f"member {i + 15}")
    assert len({float(x) for x in res["X"][-1]}) == len(MEMBERS)


def test_eight_and_four_lane_chunks_give_the_same_bits(layout):
    from robofish.codegen.simd_batch import simd_batch

    widths = [lib.W for lib in simd_batch(layout).libs]
    if widths != [8, 4]:
        pytest.skip(f"needs AVX-512 (this CPU runs {widths} lanes)")
    members = (MEMBERS * 2)[:8]                      # one full 8-lane chunk; a single run uses 4 lanes
    res = run_batch("robofish", members, 1.0, record_dt=0.01, backend="simd", progress=False)
    for i in (0, 4, 7):
        np.testing.assert_array_equal(res.data[:, i, :], _single(layout, members[i], 1.0).data[:, 0, :])


def test_a_diverging_lane_is_reported_and_spares_its_chunk(layout):
    members = MEMBERS[:2] + [{"f": 1.0, "P3": 15.0, "hydro3.c_L1": 1e12}] + MEMBERS[2:]
    res = run_batch("robofish", members, 1.0, record_dt=0.01, backend="simd", progress=False)
    assert [f.member for f in res.failures] == [2]
    bad = res.failures[0]
    assert 0.0 <= bad.time < 1.0 and "FinHydrodynamics" in bad.block
    assert np.isnan(res.data[res.t > bad.time + 1e-9, 2, :]).all()
    assert np.isfinite(res.data[res.t <= bad.time, 2, :]).all()
    for i in (0, 1, 3, 4, 5):
        np.testing.assert_array_equal(res.data[:, i, :], _single(layout, members[i], 1.0).data[:, 0, :])


def test_recording_streams_into_a_memmap_piece_by_piece(tmp_path, monkeypatch):
    from robofish.sims import runner

    whole = run_batch("robofish", MEMBERS, 1.0, record_dt=0.01, backend="simd", progress=False)
    monkeypatch.setattr(runner, "PIECE_BYTES", 8 * 19 * 3 * 7)        # 7 rows per piece: 15 pieces
    out = np.lib.format.open_memmap(tmp_path / "rec.npy", mode="w+", shape=whole.data.shape)
    res = run_batch("robofish", MEMBERS, 1.0, record_dt=0.01, backend="simd", chunk_size=3, out=out,
                    progress=False)
    assert res.data is out
    np.testing.assert_array_equal(np.load(tmp_path / "rec.npy"), whole.data)


def test_a_closed_loop_with_noisy_sensors_follows_the_numpy_path():
    from robofish.assembly import load_layout

    L = load_layout("robofish-depth-hold")
    res = {}
    for backend in ("numpy", "simd"):
        sim = Simulator(L, batch=2, backend=backend, seed=3)
        sim.set_inputs(f=2.0, P1=30.0, P2=30.0)
        sim.set_input("depth_ref", [0.3, 0.5])
        res[backend] = sim.simulate(1.0, record_dt=0.01)
    a, b = res["simd"].data, res["numpy"].data
    scale = np.maximum(np.abs(b).max(axis=(0, 1)), 1e-12)
    assert (np.abs(a - b) / scale).max() <= 1e-9
    assert not np.array_equal(a[:, 0], a[:, 1])          # the set-points (and the noise) differ per member


def test_quaternion_stays_unit_and_the_rest_state_stays_at_rest(layout):
    sim = Simulator(layout, batch=3, backend="simd")
    sim.set_input("f", [0.0, 1.0, 1.5])
    sim.set_input("P3", [0.0, 15.0, 25.0])
    res = sim.simulate(2.0, record_dt=0.01)
    q = np.stack([res[n] for n in ("q0", "q1", "q2", "q3")], axis=-1)
    assert np.abs(np.linalg.norm(q, axis=-1) - 1.0).max() < 1e-13
    assert np.abs(res.data[:, 0, :]).max() < 1e-12 + np.abs(res.data[0, 0, :]).max()   # no drive: nothing moves
    assert res["X"][-1, 2] > res["X"][-1, 1] > 1e-4                                      # more drive, farther


def test_the_library_calls_only_vector_forms_of_libm(layout):
    from robofish.codegen.simd_batch import simd_batch

    lib = simd_batch(layout)
    if shutil.which("nm") is None:
        pytest.skip("needs nm (binutils)")
    undefined = subprocess.run(["nm", "-D", "--undefined-only", str(lib.path)], capture_output=True,
                               text=True, check=True).stdout.split()
    names = {u.split("@")[0] for u in undefined}
    assert {"sin", "cos", "sincos", "asin", "atan2", "sqrt"}.isdisjoint(names), names
    assert any(n.startswith(f"_ZGV") and n.endswith("_sin") for n in names), names
    assert f"N{lib.W}v_sin" in " ".join(names)


def test_a_width_the_cpu_lacks_is_one_clear_error(monkeypatch):
    from robofish.codegen import simd_batch

    monkeypatch.setattr(simd_batch, "cpu_flags", lambda: {"sse2"})
    with pytest.raises(RobofishError, match=r"SIMD width 8 needs AVX-512, which this CPU does not have"):
        simd_batch.vector_isa(8)
    with pytest.raises(RobofishError, match="must be 2, 4 or 8 lanes, got 3"):
        simd_batch.vector_isa(3)


def test_the_ceiling_adds_each_operation_at_its_throughput(layout):
    from collections import Counter

    from robofish.codegen.simd_ceiling import ceiling, op_counts

    counts = {"derivs": Counter(simple=10, div=2), "outputs": Counter(simple=10)}
    ns = {"simple": 1.0, "div": 5.0, "sin": 0.0, "cos": 0.0, "atan2": 0.0, "sqrt": 0.0}
    c = ceiling(counts, ns, nx=1, record_every=10, cores=2)
    # 4 stages x (10 + 2 x 5) + one output evaluation (10) per 10 steps + the RK4 combination (12 x nx)
    assert c["ns_per_fish_step"] == pytest.approx(4 * 20 + 1 + 12)
    assert c["fish_s_per_s"] == pytest.approx(2e9 / (1000 * 93))
    assert c["share"]["div"] == pytest.approx(40 / 93)
    real = op_counts(layout)["derivs"]
    # the model's graph: the fins' sin/cos, asin written as atan2 of a sqrt, hundreds of plain operations
    assert real["sin"] >= 3 and real["cos"] >= 3 and real["atan2"] >= 3 and real["sqrt"] >= real["atan2"]
    assert real["simple"] > 10 * real["div"] > 0


@pytest.mark.skipif(shutil.which("objdump") is None, reason="needs objdump (binutils)")
def test_no_build_fuses_multiply_adds():
    """Issue 21: gcc 12's SLP vectoriser fused a quaternion product's a*b - c*d, a*b + c*d into
    vfmaddsub despite -ffp-contract=off (other bits than numba's); the AVX2 builds have no FMA."""
    from robofish.codegen.c_library import batch_library
    from robofish.codegen.simd_batch import simd_batch

    two_fish = load_layout("leader-follower")  # where the fused quaternion products showed
    libs = [batch_library(two_fish).path]
    if simd_batch(two_fish).W == 4:
        libs.append(simd_batch(two_fish).path)
    for path in libs:
        code = subprocess.run(["objdump", "-d", "--no-show-raw-insn", str(path)], capture_output=True, text=True,
                              check=True).stdout
        fused = [line.strip() for line in code.splitlines() if "\tvfm" in line or "\tvfnm" in line]
        assert not fused, (path.name, fused[:3])
