"""Closed-loop control: sampled PID autopilots that drive the CPG commands (the paper's stated future
work), a waypoint guidance law that feeds them references in 3D, and a Mux that assembles a CPG
command vector from controller outputs and system inputs.

The autopilots run like the robot's microcontroller: sampled at ``rate`` [Hz] from ``offset`` [s],
output held in between, saturated to the CPG command range, with conditional-integration
anti-windup and a low-pass filtered derivative of the measurement (no derivative kick on a
set-point step).  Signs follow the model (measured, see docs/sensors-control.md): a positive
pectoral offset O1 = O2 dives, a positive caudal offset O3 turns to positive yaw, a higher
frequency f swims faster.

The updates are kernels (robofish.framework): scalar arithmetic and ``where``, so the same source
runs batched in numpy and is traced into C; the waypoint index is chosen by a loop over every
waypoint, not by indexing.
"""
from __future__ import annotations

import numpy as np

from .sensors import Sampled, wrap_angle
from ..framework import Block, Param, Port, State, clip, register, where

DEG = np.pi / 180.0


@register
class Mux(Block):
    """Named scalar inputs stacked into one vector, e.g. a CPG offset vector built from a
    controller output (O1, O2) and a system input (O3)."""

    summary = "Mux: scalar inputs -> one vector y"

    def __init__(self, names=("a", "b"), unit="1"):
        names = [str(n) for n in names]
        if not names or len(set(names)) != len(names):
            raise ValueError(f"Mux needs distinct input names, got {names}")
        self.structure = {"names": names, "unit": str(unit)}
        self.inputs = tuple(Port(n, 1, str(unit), f"element {i} of y") for i, n in enumerate(names))
        self.outputs = (Port("y", len(names), str(unit), "the stacked vector"),)

    @staticmethod
    def output(t, x, u, p, y):
        for i in range(len(u)):
            y.y[i] = u[i]


class PIDController(Sampled):
    """Sampled PID: out = clip(trim + kp e + ki ∫e − kd d(m)/dt, out_min, out_max), e = ref − m,
    where m is the measurement after a first-order low-pass of time constant ``meas_tau`` (0: none;
    it keeps e.g. the tail-beat yaw oscillation out of the command).

    Subclasses name the ports and units and may override :meth:`measure`, :meth:`reference` and
    :meth:`feedforward` (kernel helpers: component arithmetic only)."""

    #: (name, unit, description) of the reference and measurement inputs and of the output
    ref_port = ("ref", "1", "set-point")
    meas_port = ("meas", "1", "measurement")
    out_port = ("out", "1", "command")
    angle = False  # wrap the error into [-π, π)
    defaults = dict(kp=1.0, ki=0.0, kd=0.0, meas_tau=0.0, rate_tau=0.5, trim=0.0, out_min=-1.0, out_max=1.0)

    def __init__(self, rate=20.0, offset=0.0):
        self._sampling(rate, offset)
        (rn, ru, rd), (_, mu, _), (on, ou, od) = self.ref_port, self.meas_port, self.out_port
        self.inputs = (Port(rn, 1, ru, rd), self._meas_input())
        self.outputs = (Port(on, 1, ou, od),)
        d = self.defaults
        per = f"{ou}/{mu}" if ou != mu else "1"
        self.params = (
            Param("kp", d["kp"], per, "proportional gain", (0.0, None)),
            Param("ki", d["ki"], f"{per}/s", "integral gain", (0.0, None)),
            Param("kd", d["kd"], f"{per}*s", "derivative gain (on the measurement)", (0.0, None)),
            Param("meas_tau", d.get("meas_tau", 0.0), "s", "time constant of the measurement's low-pass", (0.0, None)),
            Param("rate_tau", d["rate_tau"], "s", "time constant of the derivative's low-pass", (0.0, None)),
            Param("trim", d["trim"], ou, "output with zero error (feed-forward)"),
            Param("out_min", d["out_min"], ou, "lower output limit"),
            Param("out_max", d["out_max"], ou, "upper output limit"),
        )
        self.discrete_states = (
            State("integral", 1, f"{mu}*s", "∫e dt"),
            State("last", 1, mu, "filtered measurement"),
            State("rate", 1, f"{mu}/s", "filtered measurement rate"),
            State("primed", 1, "1", "1 after the first sample"),
            State("out", 1, ou, "held command"),
        )

    def _meas_input(self) -> Port:
        name, unit, desc = self.meas_port
        return Port(name, 1, unit, desc)

    def measure(self, u):
        return getattr(u, self.meas_port[0])

    def reference(self, u):
        return getattr(u, self.ref_port[0])

    def feedforward(self, u, p):
        """The output with zero error."""
        return p.trim

    def update(self, t, x, u, p, xn, rng):
        dt = self.sample[0]
        wrap = wrap_angle if self.angle else _unwrapped
        primed = x.primed[0] > 0.5
        # first-order low-passes (backward Euler): y += dt / (tau + dt) * (input - y)
        raw = self.measure(u)
        meas = where(primed, wrap(x.last[0] + dt / (p.meas_tau + dt) * wrap(raw - x.last[0])), raw)
        step_rate = wrap(meas - x.last[0]) / dt
        rate = where(primed, x.rate[0] + dt / (p.rate_tau + dt) * (step_rate - x.rate[0]), 0.0)
        e = wrap(self.reference(u) - meas)
        trim = self.feedforward(u, p)
        integral = x.integral[0] + e * dt
        unclipped = trim + p.kp * e + p.ki * integral - p.kd * rate
        # anti-windup: stop integrating while saturated and the error pushes further out
        wind = ((unclipped > p.out_max) & (e > 0)) | ((unclipped < p.out_min) & (e < 0))
        integral = where(wind, x.integral[0], integral)
        xn.integral[0] = integral
        xn.last[0] = meas
        xn.rate[0] = rate
        xn.primed[0] = 1.0
        xn.out[0] = clip(trim + p.kp * e + p.ki * integral - p.kd * rate, p.out_min, p.out_max)

    @staticmethod
    def output(t, x, u, p, y):
        y[0][0] = x.out[0]  # the single output port, whatever a subclass names it


def _unwrapped(a):
    return a


@register
class Pursuit(Block):
    """Pure pursuit: the heading set-point that points from one's own planar position towards a
    target's, ψ_ref = atan2(Y_t − Y, X_t − X) (inertial frame, yaw positive from X towards Y)."""

    summary = "Pursuit: heading set-point towards another's position (a follower of a leader)"
    inputs = (Port("target", 2, "m", "target's inertial X, Y (e.g. the leader's body.position[0:2])"),
              Port("own", 2, "m", "own inertial X, Y"))
    outputs = (Port("yaw_ref", 1, "rad", "heading from own position towards the target"),)

    @staticmethod
    def output(t, x, u, p, y):
        y.yaw_ref[0] = np.arctan2(u.target[1] - u.own[1], u.target[0] - u.own[0])


@register
class DepthHold(PIDController):
    """Depth autopilot through the pectoral offsets: connect ``offset`` to both O1 and O2 (the
    pectorals must flap, f > 0 and P1 = P2 > 0, for the offset to act)."""

    summary = "Depth hold: PID depth -> pectoral offset O1 = O2 (sampled, saturated)"
    ref_port = ("depth_ref", "m", "depth set-point")
    meas_port = ("depth", "m", "measured depth (e.g. pressure.depth)")
    out_port = ("offset", "rad", "pectoral offset command O1 = O2")
    defaults = dict(kp=1500 * DEG, ki=1 * DEG, kd=300 * DEG, rate_tau=1.0, trim=0.0,
                    out_min=-90 * DEG, out_max=90 * DEG)


@register
class HeadingHold(PIDController):
    """Heading autopilot through the caudal offset O3 (the tail must beat, f > 0 and P3 > 0)."""

    summary = "Heading hold: PID yaw -> caudal offset O3 (sampled, saturated, wrapped)"
    ref_port = ("yaw_ref", "rad", "heading set-point")
    meas_port = ("yaw", "rad", "measured yaw (e.g. imu.attitude[2])")
    out_port = ("offset", "rad", "caudal offset command O3")
    angle = True
    defaults = dict(kp=2.0, ki=1.0, kd=0.0, meas_tau=0.5, rate_tau=1.0, trim=0.0,
                    out_min=-90 * DEG, out_max=90 * DEG)


@register
class SpeedHold(PIDController):
    """Speed autopilot through the beat frequency f, on the planar speed |v| of the track filter;
    ``trim`` is unused, the feed-forward is ``ff`` · speed_ref."""

    summary = "Speed hold: PI planar speed -> beat frequency f (sampled, saturated to [0, 5] Hz)"
    ref_port = ("speed_ref", "m/s", "speed set-point")
    meas_port = ("v", "m/s", "planar velocity (e.g. kalman.v)")
    out_port = ("f", "Hz", "beat frequency command")
    defaults = dict(kp=20.0, ki=5.0, kd=0.0, rate_tau=1.0, trim=0.0, out_min=0.0, out_max=5.0)

    def __init__(self, rate=5.0, offset=0.0):
        super().__init__(rate, offset)
        self.params = self.params + (
            Param("ff", 34.0, "Hz*s/m", "feed-forward f per unit speed (the model: ~0.029 m/s per Hz)", (0.0, None)),)

    def _meas_input(self) -> Port:
        return Port("v", 2, "m/s", "planar velocity (e.g. kalman.v)")

    def measure(self, u):
        return np.hypot(u.v[0], u.v[1])

    def feedforward(self, u, p):
        return p.ff * u.speed_ref


def _waypoint(waypoints, idx, n):
    """(X, Y, Z) of waypoint min(idx, n - 1) from the flattened list: one where() per candidate,
    since idx is a value (it differs per member)."""
    last = 3 * (n - 1)
    X, Y, Z = waypoints[last], waypoints[last + 1], waypoints[last + 2]
    for k in range(n - 1):
        X = where(idx == k, waypoints[3 * k], X)
        Y = where(idx == k, waypoints[3 * k + 1], Y)
        Z = where(idx == k, waypoints[3 * k + 2], Z)
    return X, Y, Z


def _distance(a, b):
    """|a - b| of two 3-vectors given by components."""
    d0, d1, d2 = a[0] - b[0], a[1] - b[1], a[2] - b[2]
    return np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@register
class WaypointGuidance(Sampled):
    """Line-of-sight guidance through a list of 3D waypoints: heads for the current waypoint
    (yaw_ref = atan2(ΔY, ΔX)), asks for its depth and for the cruise speed, and moves to the next
    one once within ``radius`` (3D distance).  After the last it holds the last depth and heading
    and asks for speed 0."""

    summary = "Waypoint guidance: X, Y, depth -> yaw_ref, depth_ref, speed_ref (sampled)"
    inputs = (
        Port("xy", 2, "m", "estimated X, Y (e.g. kalman.xy)"),
        Port("depth", 1, "m", "measured depth (e.g. pressure.depth)"),
    )
    outputs = (
        Port("yaw_ref", 1, "rad", "heading to the current waypoint"),
        Port("depth_ref", 1, "m", "depth of the current waypoint"),
        Port("speed_ref", 1, "m/s", "speed set-point"),
        Port("index", 1, "1", "current waypoint (0-based); = n when the mission is done"),
        Port("distance", 1, "m", "3D distance to the current waypoint"),
    )

    def __init__(self, n=2, rate=5.0, offset=0.0):
        n = int(n)
        if n < 1:
            raise ValueError(f"WaypointGuidance needs n >= 1 waypoints, got {n}")
        self._sampling(rate, offset, n=n)
        self.params = (
            Param("waypoints", [0.0] * (3 * n), "m", "X, Y, Z of each waypoint, flattened [X0, Y0, Z0, X1, ...]"),
            Param("radius", 0.15, "m", "acceptance radius (3D)", (1e-6, None)),
            Param("speed", 0.05, "m/s", "cruise speed", (0.0, None)),
        )
        self.discrete_states = tuple(State(name, 1, unit, desc) for name, unit, desc in (
            ("index", "1", "current waypoint"), ("yaw_ref", "rad", "held heading reference"),
            ("depth_ref", "m", "held depth reference"), ("speed_ref", "m/s", "held speed reference"),
            ("distance", "m", "held distance")))

    def update(self, t, x, u, p, xn, rng):
        n = self.structure["n"]
        here = (u.xy[0], u.xy[1], u.depth)
        idx = x.index[0]  # an integer held as a float
        reached = (idx < n) & (_distance(_waypoint(p.waypoints, idx, n), here) < p.radius)
        idx = where(reached, idx + 1.0, idx)
        goal = _waypoint(p.waypoints, idx, n)
        active = idx < n
        xn.index[0] = idx
        xn.yaw_ref[0] = where(active, np.arctan2(goal[1] - here[1], goal[0] - here[0]), x.yaw_ref[0])
        xn.depth_ref[0] = goal[2]
        xn.speed_ref[0] = where(active, p.speed, 0.0)
        xn.distance[0] = _distance(goal, here)

    @staticmethod
    def output(t, x, u, p, y):
        y.yaw_ref[0] = x.yaw_ref[0]
        y.depth_ref[0] = x.depth_ref[0]
        y.speed_ref[0] = x.speed_ref[0]
        y.index[0] = x.index[0]
        y.distance[0] = x.distance[0]
