"""The viewer's scene without a browser: nodes, poses after N steps, fin placement from the assembly,
force arrows, trail and replays."""
import numpy as np
import pytest

pytest.importorskip("viser")

from scipy.spatial.transform import Rotation  # noqa: E402

from robofish.assembly import load_layout  # noqa: E402
from robofish.errors import RobofishError  # noqa: E402
from robofish.simulator import Simulator  # noqa: E402
from robofish.web_viewer.app import PRESETS, ViewerApp  # noqa: E402
from robofish.web_viewer.scene import Replay, fish_geometry, frame_from_sim  # noqa: E402


def rot(wxyz):
    w, x, y, z = np.asarray(wxyz, float)
    return Rotation.from_quat([x, y, z, w])


@pytest.fixture(scope="module")
def app():
    a = ViewerApp(load_layout("robofish"), port=0)  # not started: the test drives it frame by frame
    yield a
    a.stop()


def cp_local(fin, layout, sim):
    """The fin's C.P. in its hinge frame at ζ = 0 (eq. 3), from the block's own parameters."""
    g = lambda k: float(sim.get_param(f"{fin.name}.{k}")[0, 0])  # noqa: E731
    if fin.kind == "pectoral":
        return np.array([-g("r_x"), np.sign(g("side")) * g("r_y"), 0.0])
    return np.array([-g("r_c"), 0.0, 0.0])


def test_fins_found_by_type_with_their_signals():
    geom = fish_geometry(load_layout("robofish"))
    assert [(f.name, f.kind, f.zeta_channel, f.hydro) for f in geom.fins] == [
        ("fin1", "pectoral", "zeta1", "hydro1"), ("fin2", "pectoral", "zeta2", "hydro2"),
        ("fin3", "caudal", "zeta3", "hydro3")]
    assert geom.drag == ["hull"] and geom.body == "body"
    left, right, tail = geom.fins
    assert left.hinge[1] < 0 < right.hinge[1]  # fin 1 is the left (port, -y) fin
    assert tail.hinge[0] < 0 < left.hinge[0]


def test_moved_fin_is_displayed_where_the_model_puts_it():
    geom = fish_geometry(load_layout("robofish", overrides=["fin2.a=0.01", "fin2.c=0.02", "fin3.a=0.15"]))
    fins = {f.name: f for f in geom.fins}
    np.testing.assert_allclose(fins["fin2"].hinge, [0.01, 0.05, 0.02])
    np.testing.assert_allclose(fins["fin3"].hinge, [-0.15, 0.0, 0.0])
    np.testing.assert_allclose(fins["fin1"].hinge, [0.06, -0.05, 0.0])


def test_nodes_and_poses_after_steps(app):
    sim, scene = app.sim, app.scene
    app.apply_preset("Roll")  # tilts the body
    app.set_command("P3", 20.0)  # and the tail moves too
    sim.advance_to(1.5)
    app._publish(frame_from_sim(sim, app.geom), slow=True, trail=True)
    # the root turns the Z-down inertial frame onto viser's Z-up world: 180 deg about X
    np.testing.assert_allclose(rot(scene.world.wxyz).apply([0, 0, 1]), [0, 0, -1], atol=1e-12)
    # body pose = the simulation's, unchanged under the root
    np.testing.assert_allclose(scene.fish.position, sim.channel("X").tolist() + sim.channel("Y").tolist()
                               + sim.channel("Z").tolist(), atol=1e-6)
    q = sim.output("body.q")[0]
    np.testing.assert_allclose(scene.fish.wxyz, q, atol=1e-7)
    assert abs(sim.channel("roll")[0]) > 0.01
    # every fin's mesh carries its C.P. exactly where the kinematics block computes it (eq. 3)
    for fin in app.geom.fins:
        zeta = sim.output(fin.zeta_source)[0, 0]
        assert abs(zeta) > 0.02, fin.name
        handle = scene.fins[fin.name]
        np.testing.assert_allclose(handle.position, fin.hinge)
        cp = np.asarray(handle.position) + rot(handle.wxyz).apply(cp_local(fin, app.layout, sim))
        np.testing.assert_allclose(cp, sim.output(f"{fin.name}.r")[0], atol=1e-6, err_msg=fin.name)
    # in the viewer's world the fish hangs below the origin when Z > 0 (depth down)
    world_pos = rot(scene.world.wxyz).apply(scene.fish.position)
    assert np.sign(world_pos[2]) == -np.sign(sim.channel("Z")[0])
    # camera follow (on by default) shifts the world so the fish sits at the viewer's origin
    assert app.follow
    np.testing.assert_allclose(world_pos + np.asarray(scene.world.position), 0, atol=1e-6)
    app.scene.show(frame_from_sim(sim, app.geom), follow=False)
    np.testing.assert_allclose(scene.world.position, 0)


def test_caudal_fin_swings_to_starboard_for_positive_zeta(app):
    tail = next(f for f in app.geom.fins if f.kind == "caudal")
    q = app.scene.fin_quaternion(tail, np.radians(20))
    tip = rot(q).apply([-0.14, 0, 0])
    assert tip[1] > 0.04  # +y = starboard, as eq. 3 says (C.P. to +y)


def test_force_arrows_and_trail(app):
    sim = app.sim
    sim.reset()
    app.scene.clear_trail()
    sim.set_inputs(f=1.0, P3=15.0)
    for k in range(4):
        sim.advance_to(0.5 * (k + 1))
        frame = frame_from_sim(sim, app.geom)
        app.scene.show(frame, forces=True)
        app.scene.add_trail_point(frame.position)
    app.scene.draw_trail()
    pts = np.asarray(app.scene.arrows.points)
    assert pts.shape == (4, 2, 3)  # three fins and the body drag
    F3 = sim.output("hydro3.F")[0]
    np.testing.assert_allclose(pts[2, 0], sim.output("fin3.r")[0], atol=1e-6)
    np.testing.assert_allclose(pts[2, 1] - pts[2, 0], app.scene.force_scale * F3, atol=1e-6)
    assert np.linalg.norm(F3) > 1e-3
    seg = np.asarray(app.scene.trail.points)
    assert seg.shape == (3, 2, 3) and seg[-1, 1, 0] > seg[0, 0, 0]  # it swam forward
    colors = np.asarray(app.scene.trail.colors).astype(int)
    assert np.abs(colors[0, 0] - app.scene.TRAIL_FADED).sum() < np.abs(colors[-1, 0] - app.scene.TRAIL_FADED).sum()


def test_gui_from_system_inputs_and_presets(app):
    inputs = app.layout.diagram.inputs
    assert list(app.sliders) == list(inputs)
    for name, handle in app.sliders.items():
        assert (handle.min, handle.max) == (inputs[name].min, inputs[name].max)
    app.set_command("P3", 22.0)  # the same callback a browser slider fires
    assert app.sim.inputs()["P3"][0] == 22.0
    app.apply_preset("Spiral")
    got = {k: v[0] for k, v in app.sim.inputs().items()}
    assert got == {k: float(PRESETS["Spiral"].get(k, 0.0)) for k in inputs}
    assert app.sliders["O3"].value == 35.0


def test_replay_reads_simulate_csv(tmp_path):
    from robofish.cli import main
    out = tmp_path / "run.csv"
    assert main(["simulate", "robofish", "--cmd", "f=1", "P3=15", "O3=30", "--duration", "2",
                 "--quiet", "--out", str(out)]) == 0
    layout = load_layout("robofish")
    rep = Replay(out, fish_geometry(layout))
    sim = Simulator(layout)
    sim.set_inputs(f=1, P3=15, O3=30)
    sim.advance_to(1.5)
    fr = rep.frame_at(1.5)
    np.testing.assert_allclose(fr.position, sim.output("body.position")[0], atol=1e-6)
    np.testing.assert_allclose(fr.q, sim.output("body.q")[0], atol=1e-6)
    np.testing.assert_allclose(fr.zeta["fin3"], sim.output("cpg.zeta")[0, 2], atol=1e-6)
    mid = rep.frame_at(1.505)  # between two rows: interpolated
    assert min(rep.frame_at(1.5).position[1], rep.frame_at(1.51).position[1]) <= mid.position[1] <= \
        max(rep.frame_at(1.5).position[1], rep.frame_at(1.51).position[1])
    bad = tmp_path / "bad.csv"
    bad.write_text("t,X,Y\n0,0,0\n1,0,0\n", encoding="utf-8")
    with pytest.raises(RobofishError, match="bad.csv: replay needs a 'Z' column"):
        Replay(bad, fish_geometry(layout))


def test_replay_app_timeline_and_controls(tmp_path):
    from robofish.cli import main
    out = tmp_path / "run.csv"
    assert main(["simulate", "robofish", "--cmd", "f=1", "P3=15", "--duration", "1", "--quiet", "--out", str(out)]) == 0
    app = ViewerApp(load_layout("robofish"), port=0, replay=str(out))
    try:
        assert app.sim is None and not app.sliders  # no command sliders when replaying
        app.single_step()
        assert not app.playing and abs(app.frame.t - 1 / 30) < 1e-9
        app.set_playing(True)
        app._advance(5.0)  # past the end: stops there
        assert app.replay_t == 1.0 and not app.playing
        app._publish(app._current_frame(), slow=True)
        assert app.timeline.value == 1.0
        app.set_playing(True)  # play at the end starts again
        assert app.replay_t == 0.0
    finally:
        app.stop()


def test_live_reset_keeps_commands_and_single_step(app):
    app.apply_preset("Forward")
    app.sim.advance_to(app.sim.t + 0.5)
    app.reset()
    assert app.sim.t == 0.0 and app.sim.inputs()["P3"][0] == 15.0
    app.single_step()
    assert not app.playing and abs(app.sim.t - 1 / 30) < 1.5e-3  # one frame, on the dt grid


def test_variants_with_removed_and_added_fins():
    tail_only = fish_geometry(load_layout("robofish-tail-only"))
    assert [(f.name, f.kind, f.zeta_source) for f in tail_only.fins] == [("fin3", "caudal", "cpg.zeta[0]")]
    dorsal = fish_geometry(load_layout("robofish-dorsal"))
    assert [f.name for f in dorsal.fins] == ["fin1", "fin2", "fin3", "fin4"]
    fin4 = dorsal.fins[3]
    assert fin4.zeta_channel == "zeta4" and fin4.hinge[2] < 0  # above the body (z down)


def test_tank_from_the_assembly_or_the_paper():
    from robofish.web_viewer.scene import TANK_X, TANK_Y, TANK_Z
    assert fish_geometry(load_layout("robofish")).tank == (TANK_X, TANK_Y, TANK_Z)
    assert (TANK_X[1] - TANK_X[0], TANK_Y[1] - TANK_Y[0], TANK_Z[1] - TANK_Z[0]) == (4.0, 2.0, 0.9)
    moved = fish_geometry(load_layout("robofish-sensors", overrides=["camera.tank_min=[-1,-0.5]"]))
    assert moved.tank[:2] == ((-1.0, 2.0), (-0.5, 1.0))


def test_viewer_opens_with_the_fish_swimming():
    from robofish.web_viewer.app import START_PRESET
    app = ViewerApp(load_layout("robofish"), port=0)  # no commands given: the forward swim
    try:
        want = {k: float(PRESETS[START_PRESET].get(k, 0.0)) for k in app.layout.diagram.inputs}
        assert {k: v[0] for k, v in app.sim.inputs().items()} == want and want["f"] > 0 and want["P3"] > 0
        assert app.sliders["P3"].value == want["P3"]  # the GUI shows it
        x0 = app.sim.channel("X")[0]
        app._advance(4.0)  # what the stepping thread does, 4 s of simulated time
        assert app.sim.channel("X")[0] - x0 > 0.02  # it swims forward (mean Vx ~0.02 m/s after the start)
    finally:
        app.stop()
    tail = ViewerApp(load_layout("robofish-tail-only"), port=0, backend="numpy")
    try:  # a variant with other commands gets the preset's where it has them
        assert {k: v[0] for k, v in tail.sim.inputs().items()} == {"f": 1.0, "P3": 15.0, "O3": 0.0}
    finally:
        tail.stop()
    given = ViewerApp(load_layout("robofish"), port=0, commands={"f": 2.0})
    try:  # the user's commands replace the preset entirely
        assert given.sim.inputs()["f"][0] == 2.0 and given.sim.inputs()["P3"][0] == 0.0
    finally:
        given.stop()


def test_closed_loop_markers_and_readout():
    from robofish.web_viewer.scene import LoopMarkers
    layout = load_layout("robofish-waypoints")
    app = ViewerApp(layout, port=0, backend="numpy")
    try:
        # an assembly with its own start commands keeps them (the controllers drive f and the offsets)
        assert {k: v[0] for k, v in app.sim.inputs().items()} == {"P1": 30.0, "P2": 30.0, "P3": 15.0}
        assert app._current_frame().loops["depth_ref"] == pytest.approx(0.3)  # sampled at t = 0 already
        app._advance(1.0)
        frame = app._current_frame()
        app._publish(frame, slow=True)
        m = app.markers
        wp = np.asarray(layout.diagram.param_values[("guidance", "waypoints")]).reshape(-1, 3)
        np.testing.assert_allclose([s.position for s in m.spheres], wp)
        assert [s.radius for s in m.spheres] == [0.25] * 3
        assert [s.color for s in m.spheres] == [LoopMarkers.CURRENT, LoopMarkers.WAYPOINT, LoopMarkers.WAYPOINT]
        z_ref = app.sim.output("guidance.depth_ref")[0, 0]
        np.testing.assert_allclose(m.depth_plane.position, [*frame.position[:2], z_ref])
        assert z_ref == pytest.approx(wp[0, 2])
        (tail, head), = np.asarray(m.heading.points)
        psi = app.sim.output("guidance.yaw_ref")[0, 0]
        np.testing.assert_allclose(tail, frame.position, atol=1e-6)  # viser keeps float32
        np.testing.assert_allclose(np.arctan2(*(head - tail)[[1, 0]]), psi, atol=1e-5)  # along the heading set-point
        np.testing.assert_allclose(m.readings["kalman.xy"].position[:2], app.sim.output("kalman.xy")[0])
        text = app.loop_readout.content
        assert f"set-point {z_ref:.3f} m" in text and f"measured {app.sim.channel('depth_meas')[0]:.3f} m" in text
        assert "HeadingHold" in text and "SpeedHold" in text and "waypoint 1 of 3" in text
        assert "depth_meas" in text and "imu_yaw" in text  # the sensor readings
        app._advance(0.2)
        app._publish(app._current_frame(), slow=True)
        t, z, ref = app.plot_depth.data  # the live depth plot carries the set-point too, depth drawn downward
        assert len(t) >= 2 and ref[-1] == pytest.approx(app.sim.output("guidance.depth_ref")[0, 0])
        assert app.plot_depth.scales["y"]["dir"] == -1
    finally:
        app.stop()


def test_replay_of_a_closed_loop_draws_waypoints_only(tmp_path):
    from robofish.cli import main
    out = tmp_path / "mission.csv"
    assert main(["simulate", "robofish-waypoints", "--duration", "0.3", "--backend", "numpy", "--quiet",
                 "--out", str(out)]) == 0
    app = ViewerApp(load_layout("robofish-waypoints"), port=0, replay=str(out))
    try:
        assert len(app.markers.spheres) == 3 and app.markers.depth_plane is None and app.markers.heading is None
        app._publish(app._current_frame(), slow=True)
        assert "depth_meas" in app.loop_readout.content  # the recorded sensor channels
    finally:
        app.stop()
