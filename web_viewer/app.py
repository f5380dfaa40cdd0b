"""The live viewer: a viser server, a GUI built from the diagram's system inputs, and a background
thread that advances the simulation at real time (or a chosen factor) and streams poses.

Threads: viser runs its own event loop and calls GUI callbacks from its thread pool; the stepping
thread owns the simulator.  Both touch the simulator only under ``self.lock``.  Every published
frame is grouped in ``server.atomic()`` so a client never sees a fish with last frame's fins.
"""
from __future__ import annotations

import math
import os
import threading
import time
from collections import deque

import numpy as np

from ..errors import CommandError, SimulationError
from ..loops import control_loops, position_readings, sensor_channels, waypoints
from .scene import FishScene, LoopMarkers, Replay, school_frame, school_geometry

# The paper's maneuvers (Section IV).  Signs checked against the model (10 s runs from rest):
# O3 = +30° yaws the nose to starboard (ψ grows, Z-down frame) = a right turn; O1 = O2 = -45° lifts
# the fish (Z falls) = ascend.  Unlisted inputs go back to their start values.
PRESETS = {
    "Forward": {"f": 1.0, "P3": 15},
    "Backward": {"f": 1.0, "P1": 20, "P2": 20, "O1": 0, "O2": 0},
    "Turn left": {"f": 1.0, "P3": 15, "O3": -30},
    "Turn right": {"f": 1.0, "P3": 15, "O3": 30},
    "Ascend": {"f": 1.5, "P1": 15, "P2": 15, "O1": -45, "O2": -45},
    "Descend": {"f": 1.5, "P1": 15, "P2": 15, "O1": 45, "O2": 45},
    "Roll": {"f": 1.9, "P1": 25, "P2": 10, "O1": 30, "O2": 30},
    "Spiral": {"f": 1.1, "P1": 10, "P2": 10, "O1": 8, "O2": 8, "O3": 35},
    "Stop": {},
}
#: what the viewer starts with when the user gives no commands and the assembly's commands all start
#: at 0 (the fish would sit still); an assembly that sets its own start commands keeps them
START_PRESET = "Forward"
SPEEDS = ("x0.25", "x0.5", "x1", "x2", "x4", "x8")
PLOT_SECONDS = 20.0     # history shown in the live plots
SLOW_RATE = 5.0         # Hz: plots, readout and timeline (the pose streams at the full rate)
TRAIL_RATE = 10.0       # Hz: trail points


def _slider_step(lo: float, hi: float) -> float:
    """A round step giving 100-1000 positions over the range."""
    return 10.0 ** math.floor(math.log10((hi - lo) / 100.0))


class ViewerApp:
    """``ViewerApp(layout).start()`` serves the scene; ``stop()`` ends the thread and the server."""

    def __init__(self, layout, *, host: str = "127.0.0.1", port: int = 8080, replay: str | None = None,
                 fps: float = 30.0, dt: float = 1e-3, backend: str = "auto", verbose: bool = False,
                 forces: bool = False, axes: bool = False, commands: dict | None = None):
        import viser  # imported here so `robofish --help` stays fast

        self.layout = layout
        self.fps = float(fps)
        self.lock = threading.RLock()
        self.playing = True
        self.speed = 1.0
        self.show_forces = bool(forces)
        self.show_axes = bool(axes)
        self.follow = True  # a swimming fish leaves a fixed view within a minute
        self.error: str | None = None
        self.frames_published = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.geoms = school_geometry(layout)  # one fish, or every fish of a school
        self.replay = Replay(replay, self.geoms) if replay else None
        self.sim = None
        if self.replay is None:
            from ..simulator import Simulator
            self.sim = Simulator(layout, batch=1, dt=dt, backend=backend)
            self.geoms = school_geometry(layout, self.sim.PAR[0])
        self.geom = self.geoms[0]
        self.picked = 0  # the fish the sliders drive, the camera follows and the read-out shows
        self.replay_t = 0.0
        self.server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self.server.gui.configure_theme(control_width="medium")
        self.server.initial_camera.position = (-0.35, -0.5, 0.12)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.0)
        self.scene = FishScene(self.server, self.geoms, force_scale=0.3)
        d = layout.diagram
        self.loops = control_loops(d)
        self.sensor_channels = sensor_channels(d)
        self.markers = None
        if self.loops or self.sensor_channels:
            live = self.sim is not None  # a replay draws the waypoints only: set-points are not in its CSV
            self.markers = LoopMarkers(self.server, self.loops if live else [],
                                       waypoints(layout, self.sim.PAR[0] if live else None),
                                       position_readings(d) if live else ())
        self.history = deque(maxlen=int(PLOT_SECONDS * SLOW_RATE) + 1)
        self.sliders = {}
        self.preset_buttons = {}
        self.picker = None
        self._build_gui()
        if self.sim is not None:
            self.start_commands(commands)
            self.sim.advance_to(self.sim.t)  # the samples due at t = 0: held set-points and readings are valid
        self.frame = self._current_frame()
        with self.server.atomic():
            self.scene.show(self.frame, follow=self.follow)

    # ------------------------------------------------------------------------------- GUI
    def _build_gui(self):
        gui = self.server.gui
        title = f"robofish: {self.layout.diagram.name}" + (f" (replay of {os.path.basename(self.replay.path)})"
                                                             if self.replay else "")
        gui.add_markdown(f"**{title}**")
        with gui.add_folder("Run"):
            self.play_button = gui.add_button("Pause", icon=None)
            self.play_button.on_click(lambda _: self.set_playing(not self.playing))
            row = gui.add_button_group("Control", ("Reset", "Step"))
            row.on_click(lambda e: self.reset() if e.target.value == "Reset" else self.single_step())
            self.speed_menu = gui.add_dropdown("Speed", SPEEDS, initial_value="x1")
            self.speed_menu.on_update(lambda _: self.set_speed(float(self.speed_menu.value[1:])))
            if self.replay is not None:
                self.timeline = gui.add_slider("Time [s]", 0.0, self.replay.duration, 0.01, 0.0)

                @self.timeline.on_update
                def _(event):
                    if event.client is not None:  # the user scrubbed (our own updates carry no client)
                        with self.lock:
                            self.replay_t = float(self.timeline.value)
        if len(self.geoms) > 1:
            self.picker = gui.add_dropdown(
                "Fish", self.fish_names, initial_value=self.fish_names[0],
                hint="the fish the commands drive, the camera follows and the read-out shows")
            self.picker.on_update(lambda _: self.pick(self.picker.value))
        if self.sim is not None:
            self._build_command_gui(gui)
        with gui.add_folder("Display"):
            follow = gui.add_checkbox("Camera follows fish", True)
            follow.on_update(lambda _: setattr(self, "follow", follow.value))
            self.scene.set_visible("axes", self.show_axes)
            axes = gui.add_checkbox("Body axes", self.show_axes)
            axes.on_update(lambda _: self.scene.set_visible("axes", axes.value))
            trail = gui.add_checkbox("Trail" if len(self.geoms) == 1 else "Trails", True)
            trail.on_update(lambda _: self.scene.set_visible("trail", trail.value))
            if self.sim is not None:
                forces = gui.add_checkbox("Force arrows (fins green, drag magenta)", self.show_forces)
                forces.on_update(lambda _: setattr(self, "show_forces", forces.value))
                scale = gui.add_slider("Arrow scale [m/N]", 0.05, 2.0, 0.05, 0.3)
                scale.on_update(lambda _: self._set_force_scale(scale.value))
        with gui.add_folder("Plots"):
            from viser import uplot
            empty = (np.zeros(2),) * 2
            seconds = {"scales": {"x": uplot.Scale(time=False)}, "aspect": 2.0}  # x is simulated time, not a date
            self.plot_speed = gui.add_uplot(empty, (uplot.Series(label="t [s]"),
                                            uplot.Series(label="speed [m/s]", stroke="#d9480f", width=2)),
                                            title="speed", **seconds)
            depth = [uplot.Series(label="t [s]"), uplot.Series(label="depth Z [m]", stroke="#1971c2", width=2)]
            self.depth_setpoint = self.sim is not None and self.markers is not None and self.markers.depth_loop is not None
            if self.depth_setpoint:
                depth.append(uplot.Series(label="set-point [m]", stroke="#212529", width=1, dash=(6, 4)))
            # depth grows downward (dir -1), as in every robofish figure: an ascent goes up
            self.plot_depth = gui.add_uplot((np.zeros(2),) * len(depth), tuple(depth), title="depth (down)",
                                            scales={"x": uplot.Scale(time=False), "y": uplot.Scale(dir=-1)}, aspect=2.0)
            self.plot_att = gui.add_uplot((np.zeros(2),) * 4, (
                uplot.Series(label="t [s]"), uplot.Series(label="roll", stroke="#c92a2a", width=2),
                uplot.Series(label="pitch", stroke="#2f9e44", width=2),
                uplot.Series(label="yaw", stroke="#1864ab", width=2)), title="attitude [deg]", **seconds)
        self.readout = gui.add_markdown("")
        self.loop_readout = None
        if self.loops or self.sensor_channels:
            with gui.add_folder("Closed loop and sensors"):
                self.loop_readout = gui.add_markdown("")

    def _set_force_scale(self, value):
        """A client's slider value, if it is one (a client can send anything, NaN included)."""
        try:
            value = float(value)
        except (TypeError, ValueError):
            return
        if math.isfinite(value) and value >= 0:
            self.scene.force_scale = value

    def _build_command_gui(self, gui):
        inputs = self.layout.diagram.inputs
        with gui.add_folder("Commands"):
            for name, si in inputs.items():
                lo, hi = si.min, si.max
                if not (math.isfinite(lo) and math.isfinite(hi)):
                    handle = gui.add_number(f"{name} [{si.unit}]", float(si.start), hint=si.description or None)
                else:
                    handle = gui.add_slider(f"{name} [{si.unit}]", float(lo), float(hi), _slider_step(lo, hi),
                                            float(si.start), hint=si.description or None)
                handle.on_update(self._command_callback(name, handle))
                handle.visible = self.fish_of(name) in (None, self.picked)
                self.sliders[name] = handle
        with gui.add_folder("Maneuvers (the paper's)"):
            for label, cmds in PRESETS.items():
                missing = self._missing(label)
                b = gui.add_button(label, disabled=bool(missing), hint=self._preset_hint(label, missing))
                b.on_click(lambda _, lbl=label: self.apply_preset(lbl))
                self.preset_buttons[label] = b

    # ------------------------------------------------------------------------------ several fish
    @property
    def fish_names(self) -> list[str]:
        return [g.prefix for g in self.geoms]

    @property
    def prefix(self) -> str:
        """The picked fish's component ("" for a single fish): its inputs and channels are prefix.name."""
        return self.geoms[self.picked].prefix

    def key(self, name: str) -> str:
        """``f`` -> ``fish2.f`` for the picked fish of a school (unchanged for a single fish)."""
        return f"{self.prefix}.{name}" if self.prefix else name

    def fish_of(self, name: str) -> int | None:
        """The index of the fish whose input (or channel) ``name`` is; None if it is no fish's."""
        if len(self.geoms) == 1:
            return 0
        return next((i for i, g in enumerate(self.geoms) if name.startswith(g.prefix + ".")), None)

    def pick(self, name: str) -> None:
        """Drive, follow and read out fish ``name`` (a component of the school, e.g. ``fish3``)."""
        if name not in self.fish_names:  # a client may send anything
            self._notify("No such fish", f"{name}: this assembly's fish are {', '.join(self.fish_names)}")
            return
        with self.lock:
            self.picked = self.fish_names.index(name)
            self.history.clear()  # the plots show the picked fish
        for n, handle in self.sliders.items():
            handle.visible = self.fish_of(n) in (None, self.picked)
        for label, b in self.preset_buttons.items():
            missing = self._missing(label)
            b.disabled, b.hint = bool(missing), self._preset_hint(label, missing)
        if self.picker is not None and self.picker.value != name:
            self.picker.value = name

    def _missing(self, label: str) -> list[str]:
        return self._missing_for(label, self.picked)

    def _preset_hint(self, label: str, missing) -> str:
        cmds = PRESETS[label]
        what = ", ".join(f"{self.key(k)}={v:g}" for k, v in cmds.items()) or "all commands at start"
        return what + (f" (this assembly has no {', '.join(self.key(k) for k in missing)})" if missing else "")

    def _command_callback(self, name, handle):
        def cb(_):
            try:
                with self.lock:
                    self.sim.set_input(name, float(handle.value))
            except CommandError as e:
                self._notify("Command rejected", str(e))
        return cb

    # ------------------------------------------------------------------------------ actions
    def start_commands(self, commands: dict | None) -> None:
        """The user's commands; without any, the forward swim when every command starts at 0 (and the
        assembly has the preset's commands)."""
        if commands:
            for k, v in commands.items():
                self.set_command(k, v)
            return
        inputs = self.layout.diagram.inputs
        if all(si.start == 0 for si in inputs.values()):
            for fish in range(len(self.geoms)):  # every fish of a school swims
                if not self._missing_for(START_PRESET, fish):
                    self.apply_preset(START_PRESET, fish)

    def _missing_for(self, label: str, fish: int) -> list[str]:
        p = self.geoms[fish].prefix
        return [k for k in PRESETS[label] if (f"{p}.{k}" if p else k) not in self.layout.diagram.inputs]

    def apply_preset(self, label: str, fish: int | None = None) -> None:
        """The fish's inputs (the picked fish's; a single fish's are all inputs) back to their start
        values, then the preset's commands (sliders follow)."""
        fish = self.picked if fish is None else fish
        p = self.geoms[fish].prefix
        missing = self._missing_for(label, fish)
        if missing:  # its button is disabled, but a client may still send the click
            self._notify("Maneuver not available", f"{label}: this assembly has no "
                         f"{', '.join(f'{p}.{k}' if p else k for k in missing)}")
            return
        # a single fish's inputs are all inputs; in a school another fish's commands stay
        cmds = {n: si.start for n, si in self.layout.diagram.inputs.items() if self.fish_of(n) == fish}
        cmds.update({f"{p}.{k}" if p else k: v for k, v in PRESETS[label].items()})
        with self.lock:
            self.sim.set_inputs(**cmds)
        for name, v in cmds.items():
            if name in self.sliders:
                self.sliders[name].value = float(v)

    def set_command(self, name: str, value: float) -> None:
        self.sliders[name].value = float(value)  # fires the same callback a browser change does

    def set_playing(self, playing: bool) -> None:
        with self.lock:
            self.playing = bool(playing)
            if self.playing:
                self.error = None
                if self.replay is not None and self.replay_t >= self.replay.duration:
                    self.replay_t = 0.0  # play at the end starts the replay again
                    self.history.clear()
                    self.scene.clear_trail()
        self.play_button.label = "Pause" if self.playing else "Play"

    def set_speed(self, factor: float) -> None:
        with self.lock:
            self.speed = float(factor)

    def reset(self) -> None:
        with self.lock:
            if self.sim is not None:
                keep = self.sim.inputs()
                self.sim.reset()
                self.sim.set_inputs(**{k: v[0] for k, v in keep.items()})  # keep the commands
                self.sim.advance_to(0.0)  # the samples due at t = 0
            self.replay_t = 0.0
            self.error = None
            self.history.clear()
            self.scene.clear_trail()
            self.frame = self._current_frame()
        self._publish(self.frame, slow=True)

    def single_step(self) -> None:
        """Pause and advance one frame period (of simulated time)."""
        self.set_playing(False)
        with self.lock:
            self._advance(1.0 / self.fps)
            self.frame = self._current_frame()
        self._publish(self.frame, slow=True)

    # ----------------------------------------------------------------------------- stepping
    def _advance(self, sim_seconds: float) -> None:
        if self.sim is None:
            self.replay_t = min(self.replay_t + sim_seconds, self.replay.duration)
            if self.replay_t >= self.replay.duration:
                self.playing = False
            return
        dt = self.sim.dt
        target = round((self.sim.t + sim_seconds) / dt) * dt  # stay on the dt grid
        try:
            self.sim.advance_to(target)
        except SimulationError as e:
            self.playing = False
            self.error = str(e)
            self._notify("Simulation stopped", str(e))

    def _current_frame(self):
        if self.sim is None:
            return self.replay.frame_at(self.replay_t, self.picked)
        frame = school_frame(self.sim, self.geoms, self.picked)
        frame.loops = self._loop_values()
        return frame

    def _loop_values(self) -> dict:
        """Set-points, measurements, true values and commands of every loop, the current waypoint
        and the position readings, read from the simulator (display units)."""
        if self.markers is None:
            return {}
        out = {}
        for lp in self.loops:
            row = {"setpoint": lp.setpoint.read(self.sim), "measured": lp.measured.read(self.sim),
                   "true": lp.true.read(self.sim) if lp.true is not None else None,
                   "commands": [(c.channels[0] or c.label if c.channels else c.label, c.read(self.sim), c.unit)
                                for c in lp.commands]}
            out[lp.controller] = row
            if lp is self.markers.depth_loop:
                out["depth_ref"] = row["setpoint"]
            if lp is self.markers.heading_loop:
                out["yaw_ref"] = row["setpoint"]
        for w in self.markers.waypoints:
            if w.index:
                out["index"] = float(self.sim.output(w.index)[0, 0])
        for ref in self.markers.readings:
            out[ref] = self.sim.output(ref)[0]
        return out

    def _loop(self):
        period = 1.0 / self.fps
        last = tick = time.perf_counter()
        next_slow = next_trail = 0.0
        while not self._stop.is_set():
            now = time.perf_counter()
            wall, last = min(now - last, 0.1), now  # a stall (e.g. compile) never becomes a jump
            with self.lock:
                if self.playing:
                    self._advance(wall * self.speed)
                self.frame = self._current_frame()
                frame = self.frame
            slow = now >= next_slow
            if slow:
                next_slow = now + 1.0 / SLOW_RATE
            trail = now >= next_trail
            if trail:
                next_trail = now + 1.0 / TRAIL_RATE
            self._publish(frame, slow=slow, trail=trail)
            # fixed deadlines hold the mean rate at fps despite jitter; after a stall, start afresh
            tick = max(tick + period, time.perf_counter() - period)
            self._stop.wait(max(0.0, tick - time.perf_counter()))

    def _publish(self, frame, slow=False, trail=False):
        try:
            with self.server.atomic():
                self.scene.show(frame, forces=self.show_forces, follow=self.follow)
                if trail:
                    self.scene.add_trail_point(frame)
                    self.scene.draw_trail()
            if slow:
                if self.markers is not None:
                    with self.server.atomic():
                        self.markers.show(frame.position, frame.loops)
                self._slow_update(frame)
            self.frames_published += 1
        except Exception as e:  # a client vanishing mid-send must not kill the stepping thread
            if self._stop.is_set():
                return
            print(f"robofish view: frame at t = {frame.t:.3f} s not sent ({type(e).__name__}: {e})")

    def _slow_update(self, frame):
        c = self._fish_channels(frame.channels)
        speed = math.sqrt(sum(c.get(k, 0.0) ** 2 for k in ("Vx", "Vy", "Vz")))
        if self.replay is not None and all(k not in c for k in ("Vx", "Vy", "Vz")) and len(self.history):
            t0, p0 = self.history[-1][0], self.history[-1][5]
            speed = float(np.linalg.norm(frame.position - p0) / max(frame.t - t0, 1e-9))
        if self.history and frame.t < self.history[-1][0]:
            self.history.clear()  # scrubbed backwards (or reset): the old path no longer leads here
            self.scene.clear_trail()
        self.history.append((frame.t, speed, float(frame.position[2]), c.get("roll", 0.0),
                             c.get("pitch", 0.0), frame.position.copy(), c.get("yaw", 0.0),
                             frame.loops.get("depth_ref", math.nan)))
        h = self.history
        if len(h) >= 2:
            t = np.array([r[0] for r in h])
            col = lambda i: np.array([r[i] for r in h])  # noqa: E731
            self.plot_speed.data = (t, col(1))
            self.plot_depth.data = (t, col(2), col(7)) if self.depth_setpoint else (t, col(2))
            self.plot_att.data = (t, col(3), col(4), col(6))
        if self.replay is not None:
            self.timeline.value = round(frame.t, 2)
        label = "Pause" if self.playing else "Play"  # also after a stop the GUI did not ask for
        if self.play_button.label != label:
            self.play_button.label = label
        self.readout.content = self.readout_text(frame, speed)
        if self.loop_readout is not None:
            self.loop_readout.content = self.loop_text(frame)

    def _fish_channels(self, channels: dict) -> dict:
        """The picked fish's channels by their short names (``fish2.X`` -> ``X``); all of a single fish's."""
        if not self.prefix:
            return channels
        n = len(self.prefix) + 1
        return {k[n:]: v for k, v in channels.items() if k.startswith(self.prefix + ".")}

    def readout_text(self, frame, speed) -> str:
        c = self._fish_channels(frame.channels)
        g = lambda k, f="+.3f": format(c[k], f) if k in c else "–"  # noqa: E731
        lines = [f"**t = {frame.t:.2f} s**" + ("" if self.playing else " (paused)") + f" &nbsp; speed ×{self.speed:g}"
                 + (f" &nbsp; **{self.prefix}**" if self.prefix else ""),
                 f"X {g('X')} &nbsp; Y {g('Y')} &nbsp; Z {g('Z')} m",
                 f"roll {g('roll', '+.1f')} &nbsp; pitch {g('pitch', '+.1f')} &nbsp; yaw {g('yaw', '+.1f')} °",
                 f"V {g('Vx')} {g('Vy')} {g('Vz')} m/s &nbsp; |V| {speed:.4f} m/s",
                 f"ω {g('wx', '+.1f')} {g('wy', '+.1f')} {g('wz', '+.1f')} °/s"]
        inputs = {k: v for k, v in frame.inputs.items() if self.fish_of(k) in (None, self.picked)}
        if inputs:
            lines.append("commands: " + " ".join(f"{k}={v:g}" for k, v in inputs.items()))
        if self.error:
            lines.append(f"**stopped:** {self.error}")
        return "  \n".join(lines)

    def loop_text(self, frame) -> str:
        """Per controller: set-point, measured, true and its commands; then the sensor readings."""
        lines = []
        num = lambda v, u: "–" if v is None else f"{v:.3f} {u}" if u not in ("deg", "deg/s") else f"{v:+.1f} {u}"  # noqa: E731
        for lp in self.loops:
            row = frame.loops.get(lp.controller)
            if row is None:  # a replay: only what the CSV recorded
                continue
            u = lp.measured.unit
            cmds = ", ".join(f"{n} {num(v, cu)}" for n, v, cu in row["commands"])
            lines.append(f"**{lp.quantity}** ({lp.kind} `{lp.controller}`): set-point {num(row['setpoint'], u)}, "
                         f"measured {num(row['measured'], u)}, true {num(row['true'], u)} → {cmds}")
        if "index" in frame.loops and self.markers.waypoints:
            n = len(self.markers.waypoints[0].points)
            i = int(round(frame.loops["index"]))
            lines.append(f"waypoint {i + 1} of {n}" if i < n else f"all {n} waypoints reached")
        c = frame.channels
        outs = self.layout.diagram.outputs
        shown = [f"{k} {c[k]:+.4g}{'' if outs[k].unit == '1' else ' ' + outs[k].unit}" for k in self.sensor_channels if k in c]
        if shown:
            lines.append("sensors: " + " &nbsp; ".join(shown))
        return "  \n".join(lines)

    def _notify(self, title, body):
        for client in list(self.server.get_clients().values()):
            try:
                client.add_notification(title, body, color="red")
            except Exception:  # noqa: BLE001 - a client that just left
                pass

    # ---------------------------------------------------------------------------- lifecycle
    def start(self) -> "ViewerApp":
        self._thread = threading.Thread(target=self._loop, name="robofish-view", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.server.stop()

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
