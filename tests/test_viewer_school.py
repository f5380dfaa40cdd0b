"""The viewer with several fish (assemblies/school.yaml): every fish drawn with its own trail, a
picker for the fish the sliders drive, reset and replay, without a browser."""
import numpy as np
import pytest

pytest.importorskip("viser")

from robofish.assembly import load_layout  # noqa: E402
from robofish.web_viewer.app import PRESETS, START_PRESET, ViewerApp  # noqa: E402
from robofish.web_viewer.scene import Replay, fish_prefixes, school_geometry  # noqa: E402

FISH = ["fish1", "fish2", "fish3", "fish4"]


@pytest.fixture(scope="module")
def school():
    a = ViewerApp(load_layout("school"), port=0)  # not started: the test drives it frame by frame
    yield a
    a.stop()


def inputs_of(app, fish):
    return {k: v[0] for k, v in app.sim.inputs().items() if k.startswith(fish + ".")}


def test_every_fish_of_a_school_is_found_with_its_fins():
    layout = load_layout("school")
    assert fish_prefixes(layout) == FISH
    assert fish_prefixes(load_layout("robofish")) == [""]  # a single fish: its blocks at the top level
    geoms = school_geometry(layout)
    assert [g.body for g in geoms] == [f"{p}.body" for p in FISH]
    for p, g in zip(FISH, geoms):
        assert [(f.name, f.kind, f.hydro) for f in g.fins] == [
            (f"{p}.fin1", "pectoral", f"{p}.hydro1"), (f"{p}.fin2", "pectoral", f"{p}.hydro2"),
            (f"{p}.fin3", "caudal", f"{p}.hydro3")]
        assert g.drag == [f"{p}.hull"] and g.prefix == p
        assert [f.zeta_channel for f in g.fins] == [f"{p}.zeta{i}" for i in (1, 2, 3)]
    # a fish's own parameter moves only its own fin
    moved = school_geometry(load_layout("school", overrides=["fish2.fin3.a=0.15"]))
    assert moved[1].fins[2].hinge[0] == pytest.approx(-0.15) and moved[0].fins[2].hinge[0] != pytest.approx(-0.15)


def test_every_fish_drawn_where_it_swims_each_with_its_trail(school):
    app, sim = school, school.sim
    assert len(app.scene.members) == 4
    # every fish starts swimming (all commands start at 0), in its own lane of the init: section
    for p in FISH:
        assert inputs_of(app, p) == {f"{p}.{k}": float(PRESETS[START_PRESET].get(k, 0.0))
                                     for k in ("f", "P1", "P2", "P3", "O1", "O2", "O3")
                                     if f"{p}.{k}" in app.layout.diagram.inputs}
    app.scene.clear_trail()
    for k in range(4):
        app._advance(0.5)
        frame = app._current_frame()
        app._publish(frame, trail=True)
    for p, nodes in zip(FISH, app.scene.members):
        pos = sim.output(f"{p}.body.position")[0]
        np.testing.assert_allclose(nodes.fish.position, pos, atol=1e-6)
        np.testing.assert_allclose(nodes.fish.wxyz, sim.output(f"{p}.body.q")[0], atol=1e-6)
        seg = np.asarray(nodes.trail.points)
        assert seg.shape == (3, 2, 3) and seg[-1, 1, 0] > seg[0, 0, 0]  # each trail follows its own fish forward
        np.testing.assert_allclose(seg[:, :, 1], pos[1], atol=0.02)
    ys = [sim.output(f"{p}.body.position")[0, 1] for p in FISH]
    assert np.all(np.diff(ys) > 0.25)  # four lanes, 0.3 m apart
    colours = {tuple(np.asarray(n.trail.colors)[-1, 0]) for n in app.scene.members}
    assert len(colours) == 4  # one trail colour per fish
    # the camera follows the picked fish (the first one to begin with)
    np.testing.assert_allclose(app.scene.world.position, -np.array([1, -1, -1]) * frame.position, atol=1e-6)
    np.testing.assert_allclose(frame.position, sim.output("fish1.body.position")[0], atol=1e-6)


def test_picker_chooses_the_fish_the_sliders_drive(school):
    app = school
    visible = lambda: sorted(n for n, h in app.sliders.items() if h.visible)  # noqa: E731
    assert set(app.sliders) == set(app.layout.diagram.inputs)
    assert visible() == sorted(n for n in app.sliders if n.startswith("fish1."))
    before = {p: inputs_of(app, p) for p in FISH}
    app.picker.value = "fish3"  # what the dropdown sends
    assert app.prefix == "fish3" and visible() == sorted(n for n in app.sliders if n.startswith("fish3."))
    app.set_command("fish3.P3", 40.0)
    app.apply_preset("Turn left")  # a maneuver drives the picked fish only
    assert inputs_of(app, "fish3")["fish3.O3"] == -30.0 and app.sliders["fish3.O3"].value == -30.0
    assert inputs_of(app, "fish3")["fish3.P3"] == 15.0  # the preset's, over the slider's
    for p in ("fish1", "fish2", "fish4"):
        assert inputs_of(app, p) == before[p], p
    # the camera, plots and read-out follow the picked fish
    app._advance(0.2)
    frame = app._current_frame()
    app._publish(frame, slow=True)
    np.testing.assert_allclose(frame.position, app.sim.output("fish3.body.position")[0], atol=1e-9)
    np.testing.assert_allclose(app.scene.world.position, -np.array([1, -1, -1]) * frame.position, atol=1e-6)
    text = app.readout.content
    assert "fish3" in text and f"Y {frame.channels['fish3.Y']:+.3f}" in text and "fish3.O3=-30" in text
    assert "fish1.f" not in text
    app.pick("shark")  # a client may send anything: nothing changes
    assert app.prefix == "fish3"
    app.pick("fish1")
    assert app.picker.value == "fish1" and visible() == sorted(n for n in app.sliders if n.startswith("fish1."))


def test_reset_brings_every_fish_back_keeping_its_commands(school):
    app = school
    app.pick("fish2")
    app.set_command("fish2.O3", 20.0)
    app._advance(0.5)
    cmds = {k: v[0] for k, v in app.sim.inputs().items()}
    app.reset()
    assert app.sim.t == 0.0 and {k: v[0] for k, v in app.sim.inputs().items()} == cmds
    for p, y in zip(FISH, (-0.45, -0.15, 0.15, 0.45)):  # the init: section of school.yaml
        np.testing.assert_allclose(app.sim.output(f"{p}.body.position")[0], [0, y, 0], atol=1e-12)
    assert all(len(n.trail_xyz) == 0 for n in app.scene.members)
    app.pick("fish1")


def test_replay_of_a_school(tmp_path):
    from robofish.cli import main
    out = tmp_path / "school.csv"
    assert main(["simulate", "school", "--cmd", "fish1.f=1", "fish1.P3=15", "fish3.f=1", "fish3.P3=15",
                 "fish3.O3=30", "--duration", "1", "--quiet", "--out", str(out)]) == 0
    app = ViewerApp(load_layout("school"), port=0, replay=str(out))
    try:
        assert app.sim is None and not app.sliders and len(app.scene.members) == 4
        app.replay_t = 1.0
        frame = app._current_frame()
        app._publish(frame, trail=True)
        rows = app.replay.cols
        for p, nodes, own in zip(FISH, app.scene.members, frame.fish):
            np.testing.assert_allclose(own.position, [rows[f"{p}.{k}"][-1] for k in "XYZ"], atol=1e-9)
            np.testing.assert_allclose(nodes.fish.position, own.position, atol=1e-6)
        x = [own.position[0] for own in frame.fish]
        assert x[0] > 1e-3 and x[2] > 1e-3 and abs(x[1]) < 1e-9 and abs(x[3]) < 1e-9  # only 1 and 3 swam
        c = frame.channels  # fish3 turns right (O3 = +30: yaw grows), fish1 swims on
        assert c["fish3.yaw"] - c["fish1.yaw"] > 0.5, (c["fish3.yaw"], c["fish1.yaw"])
        np.testing.assert_allclose(frame.fish[2].q, [rows[f"fish3.q{i}"][-1] for i in range(4)], atol=1e-6)
        assert any(abs(z) > 1e-3 for z in frame.fish[2].zeta.values())  # its fins from the CSV
        app.pick("fish3")
        np.testing.assert_allclose(app._current_frame().position, frame.fish[2].position)
    finally:
        app.stop()
    bad = tmp_path / "bad.csv"
    bad.write_text("t,fish1.X,fish1.Y\n0,0,0\n1,0,0\n", encoding="utf-8")
    from robofish.errors import RobofishError
    with pytest.raises(RobofishError, match="bad.csv: replay needs a 'fish1.Z' column"):
        Replay(bad, school_geometry(load_layout("school")))


def test_a_single_fish_keeps_its_scene_and_gui():
    app = ViewerApp(load_layout("robofish-tail-only"), port=0, backend="numpy")
    try:
        (nodes,) = app.scene.members
        assert nodes.root == "/world/fish" and nodes.label is None and app.picker is None
        assert app.prefix == "" and app.key("P3") == "P3" and all(h.visible for h in app.sliders.values())
        assert app.scene.fish is nodes.fish and app.scene.trail is nodes.trail
        assert app._current_frame().fish == []  # one fish: the frame is its own
    finally:
        app.stop()
