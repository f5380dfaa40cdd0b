"""Pictures of an environment's member 0: ``rgb_array`` (top and side views of the tank drawn by
matplotlib's Agg backend into an array) and ``human`` (the viser browser viewer's scene)."""
from __future__ import annotations

import numpy as np

from .tasks import TANK_MAX, TANK_MIN


def make_renderer(mode: str, core):
    return TankPicture(core) if mode == "rgb_array" else ViserView(core)


def _goal_points(core) -> np.ndarray:
    """(k, 3) points worth drawing for member 0's goal: a target, waypoints, or none."""
    g = core.goal
    if "target" in g:
        return g["target"][:1]
    if "waypoints" in g:
        return g["waypoints"][0]
    return np.zeros((0, 3))


class _Trail:
    def __init__(self, core):
        self.core = core
        self.points: list = []

    def new_episode(self):
        self.points = []

    def record(self):
        s = self.core.readings
        if s is not None:
            self.points.append(s.position[0].copy())


class TankPicture(_Trail):
    """Top view (X right, Y down the page as starboard) and side view (X right, depth down)."""

    def __init__(self, core, size=(6.4, 4.8), dpi=80):
        super().__init__(core)
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.patches import Rectangle

        self.fig = Figure(figsize=size, dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        self.top, self.side = self.fig.subplots(2, 1, gridspec_kw={"height_ratios": [2, 0.9]})
        for ax, j, label in ((self.top, 1, "Y [m]"), (self.side, 2, "depth Z [m]")):
            ax.set_xlim(TANK_MIN[0] - 0.05, TANK_MAX[0] + 0.05)
            ax.set_ylim(TANK_MAX[j] + 0.05, TANK_MIN[j] - 0.05)   # Y to starboard and depth both downward
            ax.add_patch(Rectangle((TANK_MIN[0], TANK_MIN[j]), TANK_MAX[0] - TANK_MIN[0], TANK_MAX[j] - TANK_MIN[j],
                                   fill=False, lw=1.2, ec="0.4"))
            ax.set_ylabel(label, fontsize=8)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=7)
        self.side.set_xlabel("X [m]", fontsize=8)
        self.lines = [ax.plot([], [], "-", c="tab:blue", lw=1)[0] for ax in (self.top, self.side)]
        self.fish = [ax.plot([], [], "o", c="tab:blue", ms=5)[0] for ax in (self.top, self.side)]
        self.heading = self.top.plot([], [], "-", c="tab:blue", lw=2)[0]
        self.goals = [ax.plot([], [], "x", c="tab:red", ms=8, mew=2)[0] for ax in (self.top, self.side)]
        self.depth_ref = self.side.axhline(np.nan, c="tab:red", ls="--", lw=1)
        self.title = self.fig.suptitle("", fontsize=9)
        self.fig.tight_layout()

    def frame(self) -> np.ndarray:
        core = self.core
        pts = np.array(self.points) if self.points else np.zeros((0, 3))
        for k, (i, j) in enumerate(((0, 1), (0, 2))):
            self.lines[k].set_data(pts[:, i], pts[:, j])
            self.fish[k].set_data(pts[-1:, i], pts[-1:, j])
            g = _goal_points(core)
            self.goals[k].set_data(g[:, i], g[:, j])
        if len(pts) and core.readings is not None:
            yaw = core.readings.euler[0, 2]
            p = pts[-1]
            self.heading.set_data([p[0], p[0] + 0.15 * np.cos(yaw)], [p[1], p[1] + 0.15 * np.sin(yaw)])
        ref = core.goal.get("depth_ref")
        self.depth_ref.set_ydata([ref[0], ref[0]] if ref is not None else [np.nan, np.nan])
        self.title.set_text(f"{core.env_id}  t = {core.plant.t:.2f} s  episode step {int(core.steps[0])}")
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()

    def show(self):
        return None

    def close(self):
        self.fig.clear()


class ViserView(_Trail):
    """The fish, its trail, the tank and the goal in a viser scene (http://127.0.0.1:8080 unless
    $ROBOFISH_VIEWER_PORT says otherwise), updated every step."""

    def __init__(self, core):
        super().__init__(core)
        import os

        from ..extras import require
        from .spaces import EnvError

        viser = require("viser", "render_mode='human'", error=EnvError)
        self.server = viser.ViserServer(host="127.0.0.1", port=int(os.environ.get("ROBOFISH_VIEWER_PORT", "8080")))
        lo, hi = TANK_MIN * [1, 1, -1], TANK_MAX * [1, 1, -1]   # viser: z up
        self.server.scene.add_box("/tank", dimensions=tuple(np.abs(hi - lo)), position=tuple((lo + hi) / 2),
                                  color=(120, 160, 200), opacity=0.15)
        self.fish = self.server.scene.add_frame("/fish", axes_length=0.12, axes_radius=0.008)

    def show(self):
        s = self.core.readings
        if s is None:
            return None
        p, q = s.position[0], self.core.plant.body_output("q")[0]
        self.fish.position = (p[0], p[1], -p[2])
        self.fish.wxyz = (q[0], q[1], -q[2], -q[3])  # Z down -> z up: reflect about the X axis
        if len(self.points) > 1:
            pts = np.array(self.points) * [1, 1, -1]
            self.server.scene.add_spline_catmull_rom("/trail", points=pts, color=(30, 110, 200), thickness=2.0,
                                                     thickness_units="screen")
        g = _goal_points(self.core)
        if len(g):
            self.server.scene.add_point_cloud("/goal", points=g * [1, 1, -1], colors=(220, 40, 40), point_size=0.05)
        return None

    def close(self):
        self.server.stop()
