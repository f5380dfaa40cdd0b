"""The closed loops of a diagram, found from its structure: which sampled blocks are controllers,
where their set-points, measurements and commands come from, which recorded channels show them,
and the waypoints a guidance block flies.  Plots and the viewer read this; nothing here runs.

A controller is a sampled block with an input named ``*_ref`` (or ``ref``).  Its measurement is
the input a :class:`PIDController`-like block declares as ``meas_port``, else the input named like
the set-point without ``_ref``, else its only other input.  The true value is found by following
the measurement back through sensors that pass a signal of the same size and unit (pressure
sensor, camera, track filter) to the physics, else it is the channel named like the quantity
(``yaw``).  Waypoints are the ``waypoints`` parameter (n x 3, m) of any block that has one.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import units
from .diagram import Ref

#: units a plot or read-out shows instead of the internal ones
DISPLAY_UNIT = {"rad": "deg", "rad/s": "deg/s"}


@dataclass
class Signal:
    """One scalar or vector signal as shown: where it comes from and how it was recorded."""

    label: str                    # e.g. "pressure.depth", "depth_ref (input)"
    unit: str                     # display unit
    ref: str | None = None        # block output, e.g. "imu.attitude[2]" (live reading)
    input: str | None = None      # or a system input name
    channels: list = field(default_factory=list)   # recorded channel per element ([] = not recorded)
    scale: float = 1.0            # internal unit -> display unit (for ``ref``)

    @property
    def recorded(self) -> bool:
        return bool(self.channels) and all(c is not None for c in self.channels)

    def read(self, sim, member: int = 0) -> float | None:
        """The current value from a running simulator (vectors as their norm), display unit."""
        if self.input is not None:
            return float(sim.inputs()[self.input][member])
        if self.ref is None:
            return None
        v = sim.output(self.ref)[member] * self.scale
        return float(v[0] if len(v) == 1 else np.linalg.norm(v))

    def series(self, cols: dict) -> np.ndarray | None:
        """The recorded time series from a run's columns (vectors as their norm), else None."""
        if not self.recorded or any(c not in cols for c in self.channels):
            return None
        v = [np.asarray(cols[c], float) for c in self.channels]
        return v[0] if len(v) == 1 else np.sqrt(sum(x ** 2 for x in v))


@dataclass
class Loop:
    controller: str               # block name
    kind: str                     # its type, e.g. "DepthHold"
    quantity: str                 # the set-point's name without "_ref", e.g. "depth"
    setpoint: Signal
    measured: Signal
    true: Signal | None
    commands: list                # [Signal] of the controller's outputs


def _element_channels(diagram, ref: Ref) -> list:
    """The system output channel reading each element of ``ref`` (None where none does)."""
    _, _, s0, s1 = diagram._port(ref, "output", "")
    found = {}
    for name, so in diagram.outputs.items():
        if so.source.block == ref.block and so.source.port == ref.port:
            _, _, e0, _ = diagram._port(so.source, "output", "")
            found.setdefault(e0, name)
    return [found.get(e) for e in range(s0, s1)]


def _source(diagram, block: str, port: str):
    """What feeds input ``block.port``: ("input", name) or ("ref", Ref) or None."""
    for name, si in diagram.inputs.items():
        if si.to.block == block and si.to.port == port:
            return "input", name
    for c in diagram.connections:
        if c.dest.block == block and c.dest.port == port:
            return "ref", c.source
    return None


def _signal(diagram, src) -> Signal | None:
    if src is None:
        return None
    kind, what = src
    if kind == "input":
        si = diagram.inputs[what]
        return Signal(f"{what} (input)", si.unit, input=what)
    chans = _element_channels(diagram, what)
    _, port, _, _ = diagram._port(what, "output", "")
    unit = DISPLAY_UNIT.get(units.normalise(port.unit), port.unit)
    if chans and chans[0] is not None:
        unit = diagram.outputs[chans[0]].unit
    return Signal(str(what), unit, ref=str(what), channels=chans, scale=units.scale(port.unit, unit) or 1.0)


def _sensed(diagram, ref: Ref) -> Ref | None:
    """Follow a measurement back through sampled blocks that pass a signal of the same size and
    unit to the first non-sampled source (the physics): pressure.depth -> body.position[2]."""
    for _ in range(len(diagram.blocks)):
        block = diagram.blocks[ref.block]
        if block.sample is None:
            return ref
        _, port, s0, s1 = diagram._port(ref, "output", "")
        same = [p for p in block.inputs if p.size == port.size and units.normalise(p.unit) == units.normalise(port.unit)]
        if len(same) != 1:
            return None
        src = _source(diagram, ref.block, same[0].name)
        if src is None or src[0] != "ref":
            return None
        up = src[1]
        _, _, u0, _ = diagram._port(up, "output", "")
        ref = Ref(up.block, up.port, u0 + s0, u0 + s1)
    return None


def control_loops(diagram) -> list[Loop]:
    """Every controller of the diagram with its set-point, measurement, true value and commands."""
    loops = []
    for name, block in diagram.blocks.items():
        if block.sample is None:
            continue
        refs = [p for p in block.inputs if p.name == "ref" or p.name.endswith("_ref")]
        if len(refs) != 1:
            continue
        ref_port = refs[0]
        quantity = ref_port.name[:-4] if ref_port.name.endswith("_ref") else ref_port.name
        others = [p for p in block.inputs if p is not ref_port]
        meas_name = getattr(block, "meas_port", (None,))[0]
        meas = next((p for p in others if p.name == meas_name), None) or \
            next((p for p in others if p.name == quantity), None) or (others[0] if len(others) == 1 else None)
        if meas is None:
            continue
        setpoint = _signal(diagram, _source(diagram, name, ref_port.name))
        src = _source(diagram, name, meas.name)
        measured = _signal(diagram, src)
        if setpoint is None or measured is None:
            continue
        true = None
        if src[0] == "ref":
            phys = _sensed(diagram, src[1])
            if phys is not None and str(phys) != str(src[1]):
                true = _signal(diagram, ("ref", phys))
        if (true is None or not true.recorded) and quantity in diagram.outputs:
            so = diagram.outputs[quantity]
            true = Signal(quantity, so.unit, ref=str(so.source), channels=[quantity],
                          scale=units.scale(diagram._port(so.source, "output", "")[1].unit, so.unit) or 1.0)
        commands = [_signal(diagram, ("ref", Ref(name, p.name))) for p in block.outputs]
        loops.append(Loop(name, type(block).__name__, quantity, setpoint, measured, true, commands))
    return loops


@dataclass
class Waypoints:
    block: str
    points: np.ndarray            # (n, 3) inertial [m], Z down
    radius: float                 # acceptance radius [m] (0 if the block has none)
    index: str | None             # output that says which waypoint is current, e.g. "guidance.index"
    channel: str | None           # the recorded channel of that output


def waypoints(layout, params=None) -> list[Waypoints]:
    """The waypoints of every block with a ``waypoints`` parameter (values of member ``params``)."""
    params = layout.default_params() if params is None else np.asarray(params)
    d = layout.diagram
    out = []
    for name, block in d.blocks.items():
        decl = block.param("waypoints")
        if decl is None or decl.size % 3:
            continue
        off, _ = layout.param_decl(f"{name}.waypoints")
        pts = np.asarray(params[off:off + decl.size], float).reshape(-1, 3)
        radius = 0.0
        if block.param("radius") is not None:
            roff, _ = layout.param_decl(f"{name}.radius")
            radius = float(params[roff])
        index = f"{name}.index" if block.port("output", "index") is not None else None
        chan = _element_channels(d, Ref(name, "index"))[0] if index else None
        out.append(Waypoints(name, pts, radius, index, chan))
    return out


def _controllers(diagram) -> set:
    return {lp.controller for lp in control_loops(diagram)}


def sensor_channels(diagram) -> list[str]:
    """Output channels read from sampled blocks that are not controllers (sensor readings, filters)."""
    ctrl = _controllers(diagram)
    return [n for n, so in diagram.outputs.items()
            if diagram.blocks[so.source.block].sample is not None and so.source.block not in ctrl
            and diagram.blocks[so.source.block].param("waypoints") is None]


def position_readings(diagram) -> list[tuple[str, str]]:
    """(label, block output) of sampled non-controller blocks that report a planar position
    (an output of 2 elements in m: the overhead camera, the track filter)."""
    ctrl = _controllers(diagram)
    out = []
    for name, block in diagram.blocks.items():
        if block.sample is None or name in ctrl or block.param("waypoints") is not None:
            continue
        for p in block.outputs:
            if p.size == 2 and units.normalise(p.unit) == units.normalise("m"):
                out.append((f"{name}.{p.name}", f"{name}.{p.name}"))
    return out
