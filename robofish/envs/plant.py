"""The plant of an environment: N members of any assembly in one :class:`robofish.simulator.Simulator`
batch, stepped one control period at a time, members restarted one by one.

One clock serves the whole batch.  An episode of a member starts by placing the fish (pose, zero
velocities, the assembly's other initial states and input start values) and holding the input start
values for one control period; the observation after that period is the episode's first.  A single
environment does the same on its own one-member batch, so member b of a batch and a single
environment seeded alike see the same clock, the same sample instants and the same sensor noise
draws, bit for bit.
"""
from __future__ import annotations

import math

import numpy as np

from .spaces import EnvError
from ..errors import SimulationError


def _block_of_type(layout, type_name: str, prefix: str = "") -> str | None:
    """The first block of ``type_name`` whose name starts with ``prefix`` (a component, "follower.")."""
    return next((n for n, b in layout.blocks.items() if type(b).__name__ == type_name and n.startswith(prefix)), None)


def quaternion_from_yaw(yaw: np.ndarray) -> np.ndarray:
    """(N,) yaw [rad] -> (N, 4) unit quaternions (scalar first), level attitude."""
    q = np.zeros((len(yaw), 4))
    q[:, 0], q[:, 3] = np.cos(yaw / 2), np.sin(yaw / 2)
    return q


def _pose(rows: np.ndarray, slots: dict, position: np.ndarray, yaw: np.ndarray):
    """A body's state slots in ``rows``: at ``position``, level at ``yaw``, at rest."""
    p, q, v, w = slots["position"], slots["q"], slots["V"], slots["omega"]
    rows[:, p:p + 3] = position
    rows[:, q:q + 4] = quaternion_from_yaw(yaw)
    rows[:, v:v + 3] = 0.0
    rows[:, w:w + 3] = 0.0


class Plant:
    """``n`` members of ``layout``; ``dt`` the integrator step, ``period`` the control period [s];
    ``fish`` the component whose body, CPG and sensors the env reads ("" the first of each), and
    ``leader`` another fish's component ("leader.") placed and read beside it, or None."""

    def __init__(self, layout, n: int, period: float, dt: float, backend: str = "simd", fish: str = "",
                 leader: str | None = None):
        from ..simulator import Simulator

        steps = period / dt
        if not (period > 0 and math.isfinite(period)) or abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise EnvError(f"control_period = {period!r} s must be a positive multiple of dt = {dt:g} s")
        self.layout, self.N, self.period, self.dt = layout, int(n), float(period), float(dt)
        self.body = _block_of_type(layout, "RigidBody", fish)
        if self.body is None:
            where = f" in component '{fish.rstrip('.')}'" if fish else ""
            raise EnvError(f"assembly '{layout.diagram.name}' has no RigidBody block{where}: an environment "
                           f"needs the fish's body (position, attitude, velocities)")
        self.leader = None if leader is None else _block_of_type(layout, "RigidBody", leader)
        if leader is not None and self.leader is None:
            raise EnvError(f"assembly '{layout.diagram.name}' has no RigidBody block in component "
                           f"'{leader.rstrip('.')}': this task needs a leader fish (e.g. assembly 'schooling')")
        self.cpg = _block_of_type(layout, "CPG", fish)
        self.imu = _block_of_type(layout, "IMU", fish)
        self.pressure = _block_of_type(layout, "PressureSensor", fish)
        self.sim = Simulator(layout, batch=self.N, dt=self.dt, backend=backend)
        self.inputs = layout.diagram.inputs
        self.start_inputs = {name: float(si.start) for name, si in self.inputs.items()}
        self._x0 = layout.initial_state()
        self._slots = self._body_slots(self.body)
        self._leader_slots = None if self.leader is None else self._body_slots(self.leader)
        self._outputs: dict = {}
        self.k = 0  # control periods since t = 0
        from .one_call import one_call_advance
        self._one_call = one_call_advance(self.sim, round(steps))   # None: periods through advance_to

    def _body_slots(self, body: str) -> dict:
        return {k: self.layout.state_decl(f"{body}.{k}")[0] for k in ("position", "q", "V", "omega")}

    @property
    def t(self) -> float:
        return self.k * self.period

    def restart_clock(self):
        """Everything back to t = 0 (a seeded reset of the whole batch)."""
        self.sim.reset()
        self.k = 0

    def place(self, members: np.ndarray, position: np.ndarray, yaw: np.ndarray, seeds: np.ndarray,
              leader: tuple | None = None):
        """New episodes for ``members``: the assembly's initial states at ``position`` (m, 3 each),
        level at ``yaw`` [rad], at rest, with noise seeds ``seeds``; the leader (if any) likewise at
        ``leader`` = (positions, yaws)."""
        sim = self.sim
        rows = self._x0[None, :].repeat(len(members), axis=0)
        _pose(rows, self._slots, position, yaw)
        if self._leader_slots is not None:
            _pose(rows, self._leader_slots, *leader)
        sim.X[members] = rows
        sim.seeds[members] = np.asarray(seeds, dtype=np.uint64)
        sim.revive(members)

    def advance(self):
        """One control period for every member; a member that diverges in it is marked in
        ``sim.failed`` (the others go on)."""
        self.k += 1
        if self._one_call is not None:
            self._one_call(self.k * self.period)
            return
        try:
            # sample hits due exactly at the period's end are left to the next period, so they read
            # the state as it is then (after a member's restart)
            self.sim.advance_to(self.k * self.period, events_at_end=False)
        except SimulationError:
            pass  # marked per member in sim.failed; the others went on

    # ------------------------------------------------------------------------- readings
    def output(self, key: str) -> np.ndarray:
        """A block output of every member, (N, size) (the slice looked up once per key)."""
        sl = self._outputs.get(key)
        if sl is None:
            sl = self._outputs[key] = self.layout.output_slice(key)
        return self.sim.Y[:, sl].copy()

    def body_output(self, port: str) -> np.ndarray:
        return self.output(f"{self.body}.{port}")

    def body_outputs(self, ports: tuple) -> list:
        """Several outputs of the fish's body, (N, size) each: views into one copy of the span of
        signals that holds them (one copy a step instead of one a port)."""
        span, parts = self.body_span(ports)
        block = self.sim.Y[:, span].copy()
        return [block[:, part] for part in parts]

    def body_span(self, ports: tuple) -> tuple:
        """(the span of signal columns holding the body's ``ports``, each port's slice within it),
        looked up once."""
        key = ("body",) + tuple(ports)
        cached = self._outputs.get(key)
        if cached is None:
            slices = [self.layout.output_slice(f"{self.body}.{port}") for port in ports]
            lo, hi = min(s.start for s in slices), max(s.stop for s in slices)
            cached = self._outputs[key] = (slice(lo, hi), [slice(s.start - lo, s.stop - lo) for s in slices])
        return cached

    def rotation(self, q: np.ndarray | None = None) -> np.ndarray:
        """(N, 3, 3) body -> inertial rotation matrices from the body quaternions ``q`` (eq. 23;
        default the body's output)."""
        q = self.body_output("q") if q is None else q
        if len(q) == 1:  # one member: the same arithmetic on Python floats (the same bits, a tenth of the time)
            q0, q1, q2, q3 = q[0].tolist()
            return np.array([[[1 - 2 * (q2 * q2 + q3 * q3), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
                              [2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1 * q1 + q3 * q3), 2 * (q2 * q3 - q0 * q1)],
                              [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2)]]])
        q0, q1, q2, q3 = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        R = np.empty((len(q), 3, 3))
        R[:, 0, 0] = 1 - 2 * (q2 * q2 + q3 * q3)
        R[:, 0, 1] = 2 * (q1 * q2 - q0 * q3)
        R[:, 0, 2] = 2 * (q1 * q3 + q0 * q2)
        R[:, 1, 0] = 2 * (q1 * q2 + q0 * q3)
        R[:, 1, 1] = 1 - 2 * (q1 * q1 + q3 * q3)
        R[:, 1, 2] = 2 * (q2 * q3 - q0 * q1)
        R[:, 2, 0] = 2 * (q1 * q3 - q0 * q2)
        R[:, 2, 1] = 2 * (q2 * q3 + q0 * q1)
        R[:, 2, 2] = 1 - 2 * (q1 * q1 + q2 * q2)
        return R
