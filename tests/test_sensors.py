"""Sensors and the camera-track Kalman filter: noise statistics, sample-and-hold timing, the filter
against filterpy and against the true path, reproducibility across state save/restore and across
batch members (member b of a batch seeded s is the single run seeded s + b)."""
import numpy as np
import pytest

from robofish.assembly import load_layout
from robofish.blocks.math import Constant
from robofish.blocks.quaternion import euler_from_q
from robofish.blocks.sensors import IMU, OverheadCamera, PressureSensor, TrackKalman
from robofish.errors import AssemblyError
from robofish.framework import Block, Param, Port, State
from robofish.diagram import Diagram, Ref, SystemOutput
from robofish.layout import Layout
from robofish.pose import euler_to_quaternion
from robofish.simulator import SimState, Simulator

DEG = np.pi / 180


class Ramp(Block):
    """y = y0 + slope * t, a continuous state (a clock for sampling tests)."""
    def __init__(self, size=1, unit="1"):
        self.structure = {"size": size}
        self.outputs = (Port("y", size, unit),)
        self.states = (State("x", size, unit),)
        self.params = (Param("slope", [1.0] * size, unit + "/s"),)
    feedthrough = {}

    @staticmethod
    def output(t, x, u, p, y):
        for i in range(y.y.shape[0]):
            y.y[i] = x.x[i]

    @staticmethod
    def derivative(t, x, u, p, dx):
        for i in range(dx.x.shape[0]):
            dx.x[i] = p.slope[i] + 0.0 * x.x[i]


def constant(d, name, value, unit):
    value = np.atleast_1d(np.asarray(value, dtype=float))
    d.add(name, Constant(size=len(value), unit=unit))
    d.set_param(name, "value", value)


def channels(d, block, port, n):
    unit = d.blocks[block].port("output", port).unit
    for i in range(n):
        name = f"{block}.{port}{i}"
        d.outputs[name] = SystemOutput(name, Ref.parse(f"{block}.{port}[{i}]"), unit)


def read(sim, block, port, n):
    return np.stack([sim.channel(f"{block}.{port}{i}") for i in range(n)], axis=1)  # (N, n)


# ----------------------------------------------------------------------------------- the IMU
def imu_layout(q, omega, V, F):
    d = Diagram(name="imu-test")
    for name, val, unit in (("q", q, "1"), ("w", omega, "rad/s"), ("V", V, "m/s"), ("F", F, "N")):
        constant(d, name, val, unit)
    d.add("imu", IMU(rate=50))
    d.connect("q.y", "imu.q"), d.connect("w.y", "imu.omega"), d.connect("V.y", "imu.V"), d.connect("F.y", "imu.F")
    for port in ("attitude", "rate", "accel"):
        channels(d, "imu", port, 3)
    return Layout(d)


def test_imu_noise_mean_and_std_match_the_parameters():
    q = euler_to_quaternion(10.0, -5.0, 30.0)
    omega, V, F = np.array([0.1, -0.2, 0.3]), np.array([0.05, 0.01, -0.02]), np.array([0.3, -0.1, 0.2])
    sim = Simulator(imu_layout(q, omega, V, F), batch=4000, backend="numpy", seed=3)
    bias = np.array([0.5, -1.0, 2.0]) * DEG
    sim.set_param("imu.attitude_bias", bias)
    sim.set_param("imu.rate_std", [0.5 * DEG, 1 * DEG, 2 * DEG])
    sim.set_param("imu.accel_bias", [0.0, 0.1, 0.0])
    sim.advance_to(0.0)  # the sample at t = 0
    m = np.array([2.517, 6.257, 6.257])
    # specific force by hand: V' from eq. 18, plus ω×V, minus gravity in body axes
    vdot = (F - np.cross(omega, m * V)) / m
    R = np.array([[q[0]**2 + q[1]**2 - q[2]**2 - q[3]**2, 2*(q[1]*q[2] - q[0]*q[3]), 2*(q[1]*q[3] + q[0]*q[2])],
                  [2*(q[1]*q[2] + q[0]*q[3]), q[0]**2 - q[1]**2 + q[2]**2 - q[3]**2, 2*(q[2]*q[3] - q[0]*q[1])],
                  [2*(q[1]*q[3] - q[0]*q[2]), 2*(q[0]*q[1] + q[2]*q[3]), q[0]**2 - q[1]**2 - q[2]**2 + q[3]**2]])
    specific = vdot + np.cross(omega, V) - R.T @ [0, 0, 9.8]
    cases = [("attitude", np.radians([10.0, -5.0, 30.0]) + bias, np.array([1, 1, 2]) * DEG),
             ("rate", omega, np.array([0.5, 1, 2]) * DEG),
             ("accel", specific + [0, 0.1, 0], np.full(3, 0.02))]
    for port, mean, std in cases:
        r = read(sim, "imu", port, 3)
        se = std / np.sqrt(len(r))
        assert np.all(np.abs(r.mean(0) - mean) < 4 * se), (port, r.mean(0), mean)
        np.testing.assert_allclose(r.std(0), std, rtol=0.05, err_msg=port)


def test_imu_at_rest_reads_minus_gravity_and_quantises():
    sim = Simulator(imu_layout([1, 0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]), batch=200, backend="numpy")
    for k in ("attitude_std", "rate_std", "accel_std"):
        sim.set_param(f"imu.{k}", [0.0, 0.0, 0.0])
    sim.advance_to(0.0)
    np.testing.assert_allclose(read(sim, "imu", "accel", 3), np.tile([0, 0, -9.8], (200, 1)), atol=1e-12)
    sim.set_param("imu.rate_std", [0.01] * 3)
    sim.set_param("imu.rate_quantum", 0.004)
    sim.advance_to(0.03)  # the sample at 0.02 s
    r = read(sim, "imu", "rate", 3)
    np.testing.assert_allclose(r / 0.004, np.round(r / 0.004), atol=1e-9)
    assert len(np.unique(r)) > 3  # quantised noise, not a constant


def test_imu_yaw_is_wrapped_near_180_degrees():
    sim = Simulator(imu_layout(euler_to_quaternion(0, 0, 179.0), [0, 0, 0], [0, 0, 0], [0, 0, 0]),
                    batch=2000, backend="numpy")
    sim.advance_to(0.0)
    yaw = read(sim, "imu", "attitude", 3)[:, 2]
    assert np.all((yaw >= -np.pi) & (yaw < np.pi))
    assert np.mean(yaw < 0) == pytest.approx(0.31, abs=0.05)  # P(179° + N(0, 2°) > 180°)


# ------------------------------------------------------------------------------ the pressure sensor
def ramp_pressure_layout(rate, offset):
    d = Diagram(name="pressure-test")
    d.add("clock", Ramp(unit="m"))
    d.add("pressure", PressureSensor(rate=rate, offset=offset))
    d.connect("clock.y", "pressure.depth")
    channels(d, "pressure", "pressure", 1)
    channels(d, "pressure", "depth", 1)
    d.outputs["true"] = SystemOutput("true", Ref.parse("clock.y[0]"), "m")
    return Layout(d)


def test_pressure_follows_eq_25_with_the_stated_noise():
    sim = Simulator(ramp_pressure_layout(50, 0), batch=5000, backend="numpy", seed=11)
    sim.set_param("clock.slope", 0.0)
    sim.set_initial("clock.x", 0.3)
    sim.set_param("pressure.bias", 5.0)
    sim.advance_to(0.0)
    p, h = sim.channel("pressure.pressure0"), sim.channel("pressure.depth0")
    se = 20.0 / np.sqrt(len(p))
    assert abs(p.mean() - (101325 + 1000 * 9.8 * 0.3 + 5.0)) < 4 * se
    assert p.std() == pytest.approx(20.0, rel=0.05)
    assert h.mean() == pytest.approx(0.3 + 5 / 9800, abs=4 * se / 9800)
    assert h.std() == pytest.approx(20 / 9800, rel=0.05)


def test_one_member_reads_white_noise_over_time():
    # the draw depends on the sample index: consecutive readings are independent, with the stated std
    sim = Simulator(ramp_pressure_layout(50, 0), dt=0.02, backend="numpy", seed=12)
    sim.set_param("clock.slope", 0.0)
    p = sim.simulate(20.0, record_dt=0.02)["pressure.pressure0"][:, 0] - 101325.0
    n = len(p)
    assert n == 1001 and len(np.unique(p)) == n
    assert abs(p.mean()) < 4 * 20.0 / np.sqrt(n)
    assert p.std() == pytest.approx(20.0, rel=0.1)
    assert abs(np.corrcoef(p[1:], p[:-1])[0, 1]) < 4 / np.sqrt(n)


def test_sample_and_hold_is_exact_at_the_sample_hits():
    # numpy path here; the compiled path holds the same discrete states (the closed-loop tests run it)
    rate, offset, dt = 20.0, 0.013, 1e-3
    sim = Simulator(ramp_pressure_layout(rate, offset), dt=dt, backend="numpy")
    sim.set_param("pressure.std", 0.0)
    sim.set_param("pressure.p_atm", 0.0)
    res = sim.simulate(0.5, record_dt=dt)
    t, held = res.t, res["pressure.depth0"][:, 0]
    k = np.floor(np.round((t - offset) * rate, 9))
    after = k >= 0  # before the first hit the sensor shows its start state
    assert np.all(held[~after] == held[0])
    np.testing.assert_allclose(held[after], offset + k[after] / rate, atol=1e-9)  # true depth (= t) at the last hit
    hits = np.flatnonzero(np.isclose((t - offset) * rate, np.round((t - offset) * rate)) & (t >= offset))
    assert len(hits) == 10 and np.allclose(held[hits], t[hits], atol=1e-9)  # fresh at the hit itself


def test_bad_sampling_structure_is_a_one_line_error(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("extends: " + str(load_layout("robofish").diagram.source) + "\n"
                 "blocks:\n  imu: {type: IMU, structure: {rate: 0}}\n", encoding="utf-8")
    with pytest.raises(AssemblyError, match=r"bad.yaml:3: block 'imu' \(IMU\).*rate must be positive"):
        load_layout(f)


# ------------------------------------------------------------------------- camera and Kalman filter
def camera_layout(v):
    """A fish-free track: X, Y move at constant velocity v from (-1.9, 0)."""
    d = Diagram(name="camera-test")
    d.add("track", Ramp(size=2, unit="m"))
    d.set_param("track", "slope", v)
    d.set_initial("track", "x", [-1.9, 0.0])
    d.add("camera", OverheadCamera(rate=25))
    d.add("kalman", TrackKalman(rate=25))
    d.connect("track.y", "camera.xy")
    d.connect("camera.xy", "kalman.xy"), d.connect("camera.visible", "kalman.visible")
    channels(d, "track", "y", 2), channels(d, "camera", "xy", 2), channels(d, "camera", "visible", 1)
    channels(d, "kalman", "xy", 2), channels(d, "kalman", "v", 2)
    return Layout(d)


def test_camera_noise_pixels_and_tank_limits():
    sim = Simulator(camera_layout([0.0, 0.0]), batch=4000, backend="numpy", seed=5)
    sim.set_param("camera.quantum", 0.0)
    sim.set_param("camera.bias", [0.01, 0.0])
    sim.advance_to(0.0)
    xy = read(sim, "camera", "xy", 2)
    np.testing.assert_allclose(xy.mean(0), [-1.89, 0.0], atol=4 * 0.01 / np.sqrt(4000))
    np.testing.assert_allclose(xy.std(0), [0.01, 0.01], rtol=0.05)
    # pixels: readings are multiples of the pixel size
    sim = Simulator(camera_layout([-1.0, 0.0]), batch=3, backend="numpy", seed=5)
    sim.advance_to(0.0)
    q = 4.0 / 1280
    np.testing.assert_allclose(read(sim, "camera", "xy", 2) / q, np.round(read(sim, "camera", "xy", 2) / q), atol=1e-9)
    # leaving the tank at X = -2 m (after 0.1 s): the reading freezes and visible drops to 0
    sim.advance_to(0.08)
    assert np.all(sim.channel("camera.visible0") == 1)
    last = read(sim, "camera", "xy", 2)
    sim.advance_to(0.2)
    assert np.all(sim.channel("camera.visible0") == 0)
    np.testing.assert_array_equal(read(sim, "camera", "xy", 2), last)


def test_kalman_filter_matches_filterpy_step_for_step():
    filterpy = pytest.importorskip("filterpy.kalman")
    from filterpy.common import Q_discrete_white_noise
    from scipy.linalg import block_diag
    sim = Simulator(camera_layout([0.05, 0.02]), backend="numpy", seed=2)
    sim.set_param("kalman.accel_std", 0.05)
    res = sim.simulate(1.0, record_dt=0.04)
    z = np.stack([res["camera.xy0"][:, 0], res["camera.xy1"][:, 0]], axis=1)
    ours = np.stack([res[k][:, 0] for k in ("kalman.xy0", "kalman.v0", "kalman.xy1", "kalman.v1")], axis=1)
    kf = filterpy.KalmanFilter(dim_x=4, dim_z=2)
    dt = 0.04
    kf.F = block_diag([[1, dt], [0, 1]], [[1, dt], [0, 1]])
    kf.H = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    kf.R = np.eye(2) * 0.01**2
    kf.Q = block_diag(Q_discrete_white_noise(2, dt, 0.05**2), Q_discrete_white_noise(2, dt, 0.05**2))
    kf.x = np.array([z[0, 0], 0.0, z[0, 1], 0.0])
    kf.P = np.diag([0.01**2, 0.1**2, 0.01**2, 0.1**2])
    np.testing.assert_allclose(ours[0], kf.x, atol=1e-12)
    for k in range(1, len(z)):
        kf.predict()
        kf.update(z[k])
        np.testing.assert_allclose(ours[k], kf.x, atol=1e-10, err_msg=f"frame {k}")


def test_kalman_filter_predicts_through_frames_outside_the_tank():
    sim = Simulator(camera_layout([-0.5, 0.0]), backend="numpy", seed=2)
    res = sim.simulate(0.6, record_dt=0.04)   # leaves the view at t = 0.2 s
    vis, x_kf = res["camera.visible0"][:, 0], res["kalman.xy0"][:, 0]
    gone = vis == 0
    assert gone.sum() >= 8
    assert np.all(np.diff(x_kf[gone]) < 0)  # keeps moving on its velocity estimate
    assert np.all(np.diff(res["camera.xy0"][gone, 0]) == 0)


# ------------------------------------------------------------------------- on the swimming fish
@pytest.fixture(scope="module")
def depth_layout():
    return load_layout("robofish-depth-hold")


def test_kalman_reduces_the_camera_tracking_error_on_a_swim(depth_layout):
    sim = Simulator(depth_layout, batch=4, seed=21)
    sim.set_inputs(P3=15.0)
    res = sim.simulate(30.0, record_dt=0.04, channels=["X", "Y", "cam_X", "cam_Y", "kf_X", "kf_Y"])
    late = res.t >= 5.0
    err = lambda a, b: np.sqrt(np.mean((res[a][late] - res[b][late]) ** 2 + 0.0))
    cam = np.hypot(err("cam_X", "X"), err("cam_Y", "Y"))
    kf = np.hypot(err("kf_X", "X"), err("kf_Y", "Y"))
    print(f"track RMS error: camera {cam * 1000:.2f} mm, Kalman {kf * 1000:.2f} mm")
    assert cam == pytest.approx(np.sqrt(2) * 0.01, rel=0.1)  # 1 cm per axis, plus sub-mm pixels
    assert kf < 0.6 * cam


def test_same_seed_same_sensor_trace_also_across_save_and_restore(depth_layout):
    names = ["imu_yaw", "imu_wz", "imu_ax", "pressure", "cam_X", "kf_X", "O_pect"]
    a = Simulator(depth_layout, seed=9)
    a.set_inputs(depth_ref=0.3)
    a.advance_to(1.0)
    blob = a.get_state().to_bytes()
    first = a.simulate(1.0, record_dt=0.01, channels=names).data
    b = Simulator(depth_layout, seed=9)
    b.set_inputs(depth_ref=0.3)
    b.advance_to(1.0)
    np.testing.assert_array_equal(b.simulate(1.0, record_dt=0.01, channels=names).data, first)
    c = Simulator(depth_layout, seed=1234)  # other seed, then restored: the restored seeds win
    c.set_state(SimState.from_bytes(blob))
    np.testing.assert_array_equal(c.simulate(1.0, record_dt=0.01, channels=names).data, first)
    d = Simulator(depth_layout, seed=10)
    d.set_inputs(depth_ref=0.3)
    d.advance_to(1.0)
    assert not np.array_equal(d.simulate(1.0, record_dt=0.01, channels=names).data, first)


def test_batch_member_b_is_the_single_run_with_seed_s_plus_b(depth_layout):
    names = ["imu_yaw", "imu_ax", "pressure", "cam_X", "kf_X", "O_pect", "Z"]
    # one backend for both (auto runs a batch and one member on different C code, equal to rounding);
    # the vector C gives a member the same instructions whatever its lane and the batch's size
    batch = Simulator(depth_layout, batch=3, seed=20, backend="simd")
    batch.set_inputs(depth_ref=0.3)
    together = batch.simulate(1.0, record_dt=0.01, channels=names).data
    for b in range(3):
        one = Simulator(depth_layout, seed=20 + b, backend="simd")
        one.set_inputs(depth_ref=0.3)
        np.testing.assert_array_equal(one.simulate(1.0, record_dt=0.01, channels=names).data[:, 0], together[:, b])
    assert not np.array_equal(together[:, 0], together[:, 1])


def test_the_generated_c_model_draws_the_same_noise_per_member(depth_layout):
    """The one-member C model (codegen, what a native FMU runs) traces the same update kernels and
    draws from the same generator: member b of a batch seeded s equals the C model seeded s + b."""
    codegen = pytest.importorskip("robofish.codegen.c_library")
    names = ["imu_yaw", "imu_wz", "imu_ax", "pressure", "cam_X", "kf_X", "O_pect", "Z"]
    model = codegen.ModelLibrary(depth_layout)
    sim = Simulator(depth_layout, batch=2, seed=8, backend="simd")  # the batch's own generated code
    sim.set_inputs(depth_ref=0.3)
    members = [model.new(seed=8 + b) for b in range(2)]
    for m in members:
        model.set_input(m, "depth_ref", 0.3)
    worst = 0.0
    for t in np.arange(1, 101) * 0.02:
        sim.advance_to(t)
        for b, m in enumerate(members):
            assert model.advance_to(m, t) == 0
            for n in names:
                ref = sim.channel(n)[b]
                worst = max(worst, abs(model.channel(m, n) - ref) / max(abs(ref), 1e-6))
    print(f"C model vs simulator, noisy depth hold, 2 s: largest relative difference {worst:.1e}")
    assert worst < 1e-9
    assert model.channel(members[0], "imu_yaw") != model.channel(members[1], "imu_yaw")


def test_a_state_from_the_numpy_generator_era_is_refused_clearly():
    import pickle
    from robofish.errors import RobofishError
    old = pickle.dumps({"version": 1, "t": 0.0, "rng": {}}, protocol=4)
    with pytest.raises(RobofishError, match="state version 1 is not readable.*reads version 2"):
        SimState.from_bytes(old)
    with pytest.raises(RobofishError, match="not a robofish simulation state"):
        SimState.from_bytes(b"garbage")


def test_euler_from_q_matches_the_body_block():
    q = euler_to_quaternion(20.0, -30.0, 150.0)
    np.testing.assert_allclose(np.degrees(euler_from_q(q)), [20.0, -30.0, 150.0], atol=1e-9)
