"""Figures a researcher can read, asserted on the figure objects (matplotlib Agg, no files looked at):
depth drawn downward, closed-loop panels and waypoints, sweeps that skip constant metrics and keep
an outlier from flattening the scale, titles with the assembly and the commands."""
import math

import numpy as np
import pytest

from robofish.assembly import load_layout
from robofish.plots import command_text, informative, robust_range, run_figure
from robofish.simulator import Simulator

ASCEND = {"f": 1.5, "P1": 15, "P2": 15, "O1": -45, "O2": -45}


def panel(fig, text):
    found = [ax for ax in fig.axes if text in ax.get_title()]
    assert found, f"no panel titled '{text}' in {[ax.get_title() for ax in fig.axes]}"
    return found[0]


@pytest.fixture(scope="module")
def ascent():
    layout = load_layout("robofish")
    sim = Simulator(layout)
    sim.set_inputs(**ASCEND)
    return layout, sim.simulate(6.0, record_dt=0.02)


def test_side_view_draws_an_ascent_going_up(ascent):
    layout, res = ascent
    z = res["Z"][:, 0]
    assert z[-1] < z[0] - 1e-3  # the Fig. 9a command climbs (Z is depth, down positive)
    fig = run_figure(res, layout, commands=ASCEND)
    side = panel(fig, "side view")
    assert side.yaxis_inverted() and "depth" in side.get_ylabel()
    path = next(line for line in side.get_lines() if line.get_label() == "path")
    x, zz = path.get_xdata(), path.get_ydata()
    fig.canvas.draw()
    start, end = side.transData.transform([(x[0], zz[0]), (x[-1], zz[-1])])
    assert end[1] > start[1]  # on the page the end of the climb is above its start
    top = panel(fig, "top view")
    assert top.yaxis_inverted() and "starboard" in top.get_ylabel()  # seen from above
    assert not [ax for ax in fig.axes if "set-point" in ax.get_title()]  # open loop: no loop panels


def test_title_says_assembly_and_commands(ascent):
    layout, res = ascent
    title = run_figure(res, layout, commands=ASCEND)._suptitle.get_text()
    assert title.startswith("robofish:")
    for part in ("f = 1.5 Hz", "P1 = 15°", "O2 = -45°", "(other commands 0)"):
        assert part in title.replace("\n", " "), title
    sched = command_text({"f": 1.0}, layout.diagram.inputs, [(10.0, {"O3": 30.0})])
    assert sched == "f = 1 Hz (other commands 0); schedule t = 10 s: O3 = 30°"


def test_closed_loop_panels_and_waypoints():
    layout = load_layout("robofish-waypoints")
    sim = Simulator(layout, seed=3)  # the default backend: the figure is the subject, not numpy (10 CPU-s)
    res = sim.simulate(2.0, record_dt=0.02)
    fig = run_figure(res, layout)
    depth = panel(fig, "DepthHold 'depth'")
    labels = [line.get_label() for line in depth.get_lines()]
    assert labels == ["measured: pressure.depth", "true: Z", "set-point: guidance.depth_ref"]
    assert depth.yaxis_inverted()
    sp = depth.get_lines()[2].get_ydata()
    np.testing.assert_allclose(sp, res["depth_ref"][:, 0])
    assert sp[0] == pytest.approx(0.3)  # the first waypoint's depth
    heading = panel(fig, "HeadingHold 'heading'")
    assert [line.get_label() for line in heading.get_lines()] == [
        "measured: kalman.course", "true: yaw", "set-point: guidance.yaw_ref"]
    speed = panel(fig, "SpeedHold 'speed'")
    meas = speed.get_lines()[0].get_ydata()  # |kalman.v|, the speed loop's measurement
    np.testing.assert_allclose(meas, np.hypot(res["kf_VX"][:, 0], res["kf_VY"][:, 0]))
    cmds = panel(fig, "controller commands")
    names = [h.get_label().split()[0] for h in cmds.get_legend().legend_handles]
    assert names == ["O_pect", "O_tail", "f_cmd"]
    wp = np.asarray(layout.diagram.param_values[("guidance", "waypoints")]).reshape(-1, 3)
    top, side = panel(fig, "top view"), panel(fig, "side view")
    marks = next(line for line in top.get_lines() if line.get_label().startswith("waypoints"))
    np.testing.assert_allclose(np.c_[marks.get_xdata(), marks.get_ydata()], wp[:, :2])
    circles = [p for p in top.patches if hasattr(p, "radius")]
    assert len(circles) == 3 and all(c.radius == pytest.approx(0.25) for c in circles)
    side_marks = next(line for line in side.get_lines() if line.get_label() == "waypoints")
    np.testing.assert_allclose(side_marks.get_ydata(), wp[:, 2])


def test_set_point_from_an_input_follows_the_schedule():
    layout = load_layout("robofish-depth-hold")
    sim = Simulator(layout, seed=1)
    sched = [(0.5, {"depth_ref": 0.4})]
    res = sim.simulate(1.0, record_dt=0.05, schedule=sched)
    fig = run_figure(res, layout, schedule=sched)
    depth = panel(fig, "DepthHold 'depth'")
    sp = next(line for line in depth.get_lines() if line.get_label().startswith("set-point"))
    t, y = sp.get_xdata(), sp.get_ydata()
    assert np.all(y[t < 0.5 - 1e-9] == 0.2) and np.all(y[t >= 0.5 - 1e-9] == 0.4)  # start value, then the step
    title = fig._suptitle.get_text().replace("\n", " ")
    assert title.startswith("robofish-depth-hold:") and "schedule t = 0.5 s: depth_ref = 0.4 m" in title
    assert "f = 2 Hz" in title  # the assembly's own start command, not commanded here


# --------------------------------------------------------------------------------- sweeps
def sweep_result(vx, vz):
    from robofish.sims.sweep import Part, PartResult

    part = Part("grid", "test grid", {"f": [0.5, 1.0, 1.5], "P3": [10.0, 20.0, 30.0]}, {"O3": 5.0}, ["Vx", "Vz"])
    rows = part.grid()
    table = {"f": np.array([r["f"] for r in rows]), "P3": np.array([r["P3"] for r in rows]),
             "Vx": np.asarray(vx, float), "Vz": np.asarray(vz, float), "t_steady": np.full(9, 5.0),
             "failed": np.zeros(9)}
    return PartResult(part, rows, table)


def test_sweep_skips_constant_metrics_and_clips_an_outlier(tmp_path):
    from robofish.sims.sweep import part_figure, write_part

    vx = 0.01 * np.arange(1, 10)
    vx[4] = 5.0  # one diverging member must not flatten the other eight
    pr = sweep_result(vx, np.zeros(9))
    files = write_part(pr, tmp_path, assembly="robofish")
    assert [f.name for f in files] == ["grid.csv", "grid-Vx.png"] and pr.skipped == ["Vz"]
    fig = part_figure(pr, "Vx", assembly="robofish")
    lines, heat = fig.axes[0], fig.axes[1]
    assert lines.get_ylim()[1] < 1.0  # the outlier sits at the edge, not at the top of the scale
    assert any(line.get_marker() == "^" for line in lines.get_lines())
    mesh = heat.collections[0]
    lo, hi = mesh.get_clim()
    assert lo == pytest.approx(0.01) and hi < 1.0
    bar = fig.axes[2]
    assert "clipped" in bar.get_ylabel() and "5" in bar.get_ylabel()
    title = fig._suptitle.get_text()
    assert "robofish" in title and "O3 = 5" in title


def test_sweep_without_outliers_uses_the_data_range():
    from robofish.sims.sweep import part_figure

    vx = 0.01 * np.arange(1, 10)
    fig = part_figure(sweep_result(vx, vx), "Vx")
    assert fig.axes[1].collections[0].get_clim() == pytest.approx((0.01, 0.09))
    assert "clipped" not in fig.axes[2].get_ylabel()


def test_robust_helpers():
    assert not informative([0, 0, 0]) and not informative([0.3] * 4) and not informative([math.nan, math.nan])
    assert informative([0, 0, 1e-4])
    assert robust_range([1, 2, 3, 4]) == (1, 4, False)
    lo, hi, clipped = robust_range([1, 2, 3, 4, 5, 6, 7, 8, 1000])
    assert clipped and lo == 1 and hi < 100


# ------------------------------------------------------------------------------ scenarios
def test_scenario_figure_depth_down_and_title(ascent):
    from robofish.sims.scenarios import Run, load_scenario, scenario_figure

    layout, res = ascent
    sc = load_scenario("ascending")
    run = Run(sc, "printed", res.member(0), {}, [], 0.0, assembly="robofish")
    fig = scenario_figure([run])
    assert panel(fig, "side view").yaxis_inverted()
    title = fig._suptitle.get_text().replace("\n", " ")
    assert title.startswith("robofish (printed)") and "Fig. 9 (a)" in title and "f = 1.5 Hz" in title


def test_block_diagram_layout_reads_left_to_right(tmp_path):
    """graph --draw: inputs in declaration order on the left, layers along the signal flow, every wire
    named by its ports, only wires through a state drawn as feedback, no two nodes in one slot."""
    from robofish.block_diagram import layered_positions

    base = load_layout("robofish")
    order = ["O3", "f", "P2", "O1", "P1", "O2", "P3"]  # a declaration order other than the shipped one
    si = base.diagram.inputs
    variant = tmp_path / "reordered.yaml"
    variant.write_text("extends: " + str(base.diagram.source) + "\ninputs:\n" + "".join(f"  {n}: null\n" for n in si)
                       + "".join(f"  {n}_: {{to: \"{si[n].to.block}.{si[n].to.port}"
                                 f"{'' if si[n].to.start is None else f'[{si[n].to.start}]'}\", unit: {si[n].unit}, "
                                 f"start: {si[n].start}, min: {si[n].min}, max: {si[n].max}}}\n" for n in order), encoding="utf-8")
    layout = load_layout(variant)
    assert list(layout.diagram.inputs) == [n + "_" for n in order]
    pl = layered_positions(layout)
    inputs_y = [pl.pos[f"[{n}]"][1] for n in layout.diagram.inputs]
    assert pl.inputs == [f"[{n}]" for n in layout.diagram.inputs] and inputs_y == sorted(inputs_y)
    assert all(pl.layer[n] == 0 for n in pl.inputs) and all(pl.layer[b] >= 1 for b in layout.blocks)
    slots = [(round(x), round(y, 6)) for x, y in pl.pos.values()]
    assert len(slots) == len(set(slots))
    feedback = {(w.source, w.dest) for w in pl.wires if w.feedback}
    # the forces into the rigid body (its wrench, a list of sources summed per port): the loop through its state
    assert feedback == {("body_F_sum", "body"), ("body_M_sum", "body")}
    for w in pl.wires:
        if not w.feedback:
            assert pl.layer[w.dest] > pl.layer[w.source]
            xs = [x for x, _ in w.path]
            assert xs == sorted(xs) and len(xs) == pl.layer[w.dest] - pl.layer[w.source] + 1  # a point a layer
    labels = {(w.source, w.dest): w.labels for w in pl.wires}
    assert labels[("body", "hull")] == ["V", "omega"] and labels[("[P3_]", "cpg")] == ["P[2]"]
    assert "zeta[0] → zeta" in labels[("cpg", "fin1")] and "F → u3" in labels[("hull", "body_F_sum")]
    from robofish.cli_graph import draw

    draw(layout, tmp_path / "g.png")
    assert (tmp_path / "g.png").stat().st_size > 20_000


def test_sweep_heat_map_has_categorical_axes_and_units():
    """A listed, unevenly spaced axis (tau = 0.1, 0.5, 1) is one cell per value, labelled with it; every
    axis says its unit, the parameter's from the assembly."""
    from robofish.sims.sweep import Part, PartResult, axis_units, part_figure

    axes = {"hydro3.c_L1": [0.1, 0.5, 1.0], "f": [0.5, 1.0]}
    part = Part("grid", "listed values", axes, {}, ["Vx"])
    rows = part.grid()
    table = {k: np.array([r[k] for r in rows]) for k in axes}
    table.update(Vx=0.01 * np.arange(1, 7), t_steady=np.full(6, 5.0), failed=np.zeros(6))
    pr = PartResult(part, rows, table, units=axis_units("robofish", (), axes))
    fig = part_figure(pr, "Vx")
    heat = fig.axes[1]
    assert [t.get_text() for t in heat.get_xticklabels()] == ["0.1", "0.5", "1"]
    assert [t.get_text() for t in heat.get_yticklabels()] == ["0.5", "1"]
    assert heat.get_xlim() == pytest.approx((-0.5, 2.5))  # cells, not a continuous -0.1 .. 1.2
    assert heat.get_xlabel() == "hydro3.c_L1 [1]" and heat.get_ylabel() == "f [Hz]"
    assert fig.axes[0].get_xlabel() == "hydro3.c_L1 [1]" and fig.axes[0].get_ylabel() == "Vx [m/s]"


def test_a_tall_genuine_peak_is_drawn_not_clipped():
    """The report's pitching sweep: one curve's peak (0.122) far above the rest stays on the scale."""
    from robofish.sims.sweep import part_figure

    vx = np.array([0.01, 0.012, 0.015, 0.02, 0.03, 0.05, 0.08, 0.122, 0.09])
    lo, hi, clipped = robust_range(vx)
    assert not clipped and hi == pytest.approx(0.122)
    fig = part_figure([sweep_result(vx, vx), sweep_result(vx / 50, vx / 50)], "Vx", labels=["calibrated", "printed"])
    assert fig.axes[0].get_ylim()[1] >= 0.122 and fig.axes[1].get_ylim()[1] < 0.01  # each result its own scale


def test_scenario_title_names_the_assembly_not_its_file(tmp_path, monkeypatch):
    import robofish.batch as runner
    from robofish.sims.scenarios import load_scenario, run_scenario, scenario_figure

    batch = runner.run_batch  # on numpy: a new diagram's numba compile is not what this test is about
    monkeypatch.setattr(runner, "run_batch", lambda *a, **k: batch(*a, **{**k, "backend": "numpy"}))

    variant = tmp_path / "thruster-fish.yaml"
    variant.write_text(f"extends: {load_layout('robofish').diagram.source}\nname: my-fish\n", encoding='utf-8')
    run = run_scenario(load_scenario("forward"), str(variant), duration=0.2)
    title = scenario_figure([run])._suptitle.get_text()
    assert "my-fish" in title and "thruster-fish" not in title and "f = 1 Hz" in title.replace("f = 1.0 Hz", "f = 1 Hz")
