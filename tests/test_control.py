"""Controllers: the PID core (saturation, anti-windup, no derivative kick, wrapped angles), the Mux,
waypoint guidance, and the closed-loop assemblies on the real model with sensor noise on."""
import numpy as np
import pytest

from robofish.assembly import load_layout
from robofish.blocks.control import DepthHold, HeadingHold, Mux, WaypointGuidance
from robofish.blocks.math import Constant
from robofish.diagram import Diagram, Ref, SystemInput, SystemOutput
from robofish.layout import Layout
from robofish.simulator import Simulator

DEG = np.pi / 180


def pid_layout(block, ref_name, meas_name, out_name, meas_unit, ref_unit):
    d = Diagram(name=f"pid-{type(block).__name__}")
    d.add("meas", Constant(size=1, unit=meas_unit))
    d.add("pid", block)
    d.connect("meas.y", f"pid.{meas_name}")
    d.inputs["ref"] = SystemInput("ref", Ref.parse(f"pid.{ref_name}"), ref_unit)
    d.outputs["out"] = SystemOutput("out", Ref.parse(f"pid.{out_name}[0]"), block.port("output", out_name).unit)
    return Layout(d)


def test_pid_saturates_and_stops_integrating_while_saturated():
    sim = Simulator(pid_layout(DepthHold(rate=10), "depth_ref", "depth", "offset", "m", "m"), batch=2, backend="numpy")
    sim.set_param("meas.value", 0.2)
    sim.set_inputs(ref=[0.5, 0.21])
    sim.set_param("pid.ki", 1.0)
    sim.advance_to(5.0)
    out = sim.channel("out")
    assert out[0] == pytest.approx(90 * DEG)  # 0.3 m error: saturated
    assert sim.state("pid.integral")[0, 0] == pytest.approx(0.0)  # no wind-up while saturated
    # 1 cm error, unsaturated: kp e + ki ∫e with ∫e = 0.01 m * 5.1 s (51 samples of 0.1 s)
    kp = 1500 * DEG
    assert out[1] == pytest.approx(kp * 0.01 + 1.0 * 0.01 * 5.1, rel=1e-9)
    sim.set_inputs(ref=[-0.5, 0.21])
    sim.advance_to(5.1)
    assert sim.channel("out")[0] == pytest.approx(-90 * DEG)  # released at once: no integral to unwind


def test_pid_has_no_derivative_kick_and_damps_on_the_measurement():
    sim = Simulator(pid_layout(DepthHold(rate=10), "depth_ref", "depth", "offset", "m", "m"), backend="numpy")
    sim.set_param("pid.ki", 0.0)
    sim.set_param("meas.value", 0.3)
    sim.set_inputs(ref=0.3)
    sim.advance_to(1.0)
    assert sim.channel("out")[0] == pytest.approx(0.0)
    sim.set_inputs(ref=0.31)  # a set-point step: only the proportional term answers
    sim.advance_to(1.1)
    assert sim.channel("out")[0] == pytest.approx(1500 * DEG * 0.01)
    sim.set_param("meas.value", 0.305)  # the measurement moves: the derivative opposes the motion
    sim.advance_to(1.2)
    p_only = 1500 * DEG * 0.005
    assert sim.channel("out")[0] < p_only


def test_heading_error_is_wrapped_the_short_way_round():
    sim = Simulator(pid_layout(HeadingHold(rate=10), "yaw_ref", "yaw", "offset", "rad", "deg"), backend="numpy")
    sim.set_param("pid.ki", 0.0)
    sim.set_param("meas.value", 175 * DEG)
    sim.set_inputs(ref=-175.0)  # 10° to the right across ±180°, not 350° to the left
    sim.advance_to(0.0)
    assert sim.channel("out")[0] == pytest.approx(2.0 * 10 * DEG)


def test_mux_stacks_named_inputs():
    d = Diagram(name="mux")
    d.add("mux", Mux(names=["a", "b", "c"], unit="rad"))
    for n, v in zip("abc", (1.0, 2.0, 3.0)):
        d.inputs[n] = SystemInput(n, Ref.parse(f"mux.{n}"), "deg", start=v)
    for i in range(3):
        d.outputs[f"y{i}"] = SystemOutput(f"y{i}", Ref.parse(f"mux.y[{i}]"), "deg")
    sim = Simulator(Layout(d), backend="numpy")
    assert [sim.channel(f"y{i}")[0] for i in range(3)] == pytest.approx([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="distinct"):
        Mux(names=["a", "a"])


def test_guidance_switches_waypoints_and_points_at_the_next():
    d = Diagram(name="guidance")
    d.add("xy", Constant(size=2, unit="m"))
    d.add("z", Constant(size=1, unit="m"))
    d.add("g", WaypointGuidance(n=2, rate=5))
    d.connect("xy.y", "g.xy"), d.connect("z.y", "g.depth")
    for port, unit in (("yaw_ref", "deg"), ("depth_ref", "m"), ("speed_ref", "m/s"), ("index", "1")):
        d.outputs[port] = SystemOutput(port, Ref.parse(f"g.{port}[0]"), unit)
    sim = Simulator(Layout(d), backend="numpy")
    sim.set_param("g.waypoints", [1.0, 0.0, 0.3, 1.0, 1.0, 0.5])
    sim.set_param("z.value", 0.3)
    sim.advance_to(0.0)
    assert (sim.channel("index")[0], sim.channel("yaw_ref")[0], sim.channel("depth_ref")[0]) == pytest.approx((0, 0, 0.3))
    sim.set_param("xy.value", [0.95, 0.0])  # inside the radius of waypoint 0: head for waypoint 1
    sim.advance_to(0.2)
    assert sim.channel("index")[0] == 1
    assert sim.channel("yaw_ref")[0] == pytest.approx(np.degrees(np.arctan2(1.0, 0.05)))
    assert sim.channel("depth_ref")[0] == pytest.approx(0.5)
    sim.set_param("xy.value", [1.0, 1.0])
    sim.set_param("z.value", 0.5)
    sim.advance_to(0.4)
    assert sim.channel("index")[0] == 2 and sim.channel("speed_ref")[0] == 0.0  # done: stop


# ----------------------------------------------------------------- closed loop on the real model
def settling(t, z, target, band):
    """First time after which |z - target| stays within band (inf if it never does)."""
    out = np.flatnonzero(np.abs(z - target) > band)
    if not len(out):
        return 0.0
    return t[out[-1] + 1] if out[-1] + 1 < len(t) else np.inf


DEPTH_SETTLE_S, DEPTH_OVERSHOOT_M = 35.0, 0.010  # stated bounds (docs/sensors-control.md)


def test_depth_step_settles_with_sensor_noise_on():
    sim = Simulator(load_layout("robofish-depth-hold"), batch=2, seed=4)  # 2 noise realisations
    assert sim.channel("Z") == pytest.approx(0.2)
    res = sim.simulate(45.0, record_dt=0.05, channels=["Z", "O_pect", "depth_meas"],
                       schedule=[(0.0, {"depth_ref": 0.5})])
    t, Z = res.t, res["Z"]
    for b in range(2):
        ts = settling(t, Z[:, b], 0.5, 0.015)
        over = Z[:, b].max() - 0.5
        print(f"member {b}: 5 % settling {ts:.1f} s, overshoot {over * 1000:.1f} mm, "
              f"mean error over the last 5 s {abs(Z[-100:, b].mean() - 0.5) * 1000:.1f} mm")
        assert ts < DEPTH_SETTLE_S and over < DEPTH_OVERSHOOT_M
        assert abs(Z[-100:, b].mean() - 0.5) < 0.004  # 40-45 s
    assert np.std(res["depth_meas"][-200:] - Z[-200:]) == pytest.approx(20 / 9800, rel=0.2)  # noise was on
    assert np.all(np.abs(res["O_pect"]) <= 90 + 1e-9)


HEADING_BOUND_DEG = 6.0  # |yaw - yaw_ref| after 25 s, tail beat (±3°) and IMU noise included


def test_heading_hold_keeps_the_error_within_its_bound():
    sim = Simulator(load_layout("robofish-heading-hold"), batch=2, seed=6)
    refs = np.array([30.0, -30.0])  # a right and a left turn
    sim.set_inputs(yaw_ref=refs)
    res = sim.simulate(45.0, record_dt=0.05, channels=["yaw", "O_tail"])
    late = res.t >= 25.0
    err = res["yaw"][late] - refs
    print(f"heading error after 25 s: max {np.abs(err).max():.2f} deg, mean {np.abs(err).mean():.2f} deg")
    assert np.abs(err).max() < HEADING_BOUND_DEG
    assert np.all(np.abs(err.mean(axis=0)) < 2.0)  # the integral removes eq. 16's drift
    assert np.all(np.abs(res["O_tail"]) <= 90 + 1e-9)


MISSION_S = 70.0


def test_waypoint_mission_reaches_its_waypoints():
    L = load_layout("robofish-waypoints")
    sim = Simulator(L, batch=2, seed=8)
    res = sim.simulate(MISSION_S, record_dt=0.1, channels=["X", "Y", "Z", "waypoint", "f_cmd"])
    wp = np.asarray(L.diagram.param_values[("guidance", "waypoints")]).reshape(-1, 3)
    for b in range(2):
        idx = res["waypoint"][:, b]
        assert idx[-1] == len(wp), f"member {b} stopped at waypoint {idx[-1]:.0f}"
        for k in range(len(wp)):
            hit = np.flatnonzero(idx > k)[0]  # the sample at which waypoint k was passed
            pos = np.array([res["X"][hit, b], res["Y"][hit, b], res["Z"][hit, b]])
            print(f"member {b}: waypoint {k} {wp[k]} reached at t = {res.t[hit]:.1f} s, "
                  f"true miss {np.linalg.norm(pos - wp[k]) * 100:.1f} cm")
            assert np.linalg.norm(pos - wp[k]) < 0.30  # 25 cm radius on the estimates, plus their error
    f = res["f_cmd"]
    assert f.min() >= 0 and f.max() <= 5


def test_speed_hold_feeds_forward_and_saturates_to_the_frequency_range():
    from robofish.blocks.control import SpeedHold
    d = Diagram(name="speed")
    d.add("v", Constant(size=2, unit="m/s"))
    d.add("pid", SpeedHold(rate=5))
    d.connect("v.y", "pid.v")
    d.inputs["ref"] = SystemInput("ref", Ref.parse("pid.speed_ref"), "m/s")
    d.outputs["f"] = SystemOutput("f", Ref.parse("pid.f[0]"), "Hz")
    sim = Simulator(Layout(d), batch=3, backend="numpy")
    sim.set_param("pid.ki", 0.0)
    sim.set_param("v.value", [0.03, 0.04])  # |v| = 0.05 m/s
    sim.set_inputs(ref=[0.05, 0.06, 1.0])
    sim.advance_to(0.0)
    f = sim.channel("f")
    assert f[0] == pytest.approx(34.0 * 0.05)  # on speed: feed-forward only
    assert f[1] == pytest.approx(34.0 * 0.06 + 20.0 * 0.01)
    assert f[2] == 5.0  # saturated at the CPG's upper frequency
    sim.set_inputs(ref=0.0)
    sim.advance_to(0.2)
    assert np.all(sim.channel("f") == 0.0)  # too fast, asks to slow down: clipped at 0 Hz
