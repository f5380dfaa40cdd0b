"""The simulator: a batch of N members of one diagram, stepped by fixed-step RK4 (on a backend of
robofish.backends: C, vector C, numba or numpy) or scipy's adaptive ``solve_ivp`` between events
(sample hits, input changes).

The stepping API serves the CLI, sweeps, the FMU's do_step and the viewer alike::

    sim = Simulator(layout, batch=1, dt=1e-3)
    sim.set_inputs(f=1.0, P3=15.0)
    sim.advance_to(5.0)
    sim.channel("X"), sim.output("body.q")
    state = sim.get_state(); ...; sim.set_state(state)      # complete: states, inputs, params, t, noise
    result = sim.simulate(60.0, record_dt=0.01)               # recorded channels

Noise is counter-based (robofish.noise): a draw depends only on (member seed, block, the block's
sample index, draw index).  Member b of a batch made with ``seed=s`` uses seed s + b, so it equals
a single run with ``seed=s + b``; the noise state is just the seeds and the sample counters.
"""
from __future__ import annotations

import math
import pickle
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from .kernel_rules import check_kernel_rules
from . import backends, integrators, noise
from .errors import CommandError, RobofishError, SimulationError, StopRequested
from .layout import Layout

INTEGRATORS = ("rk4", "adaptive")
VERSION = 2  # of SimState: 2 = counter-based noise (seeds + sample counters)
#: what an exported Python FMU can carry inside (robofish.fmu_export); a simulator takes
#: robofish.backends.NAMES
BACKENDS = ("auto", "c", "simd", "numba", "compiled", "numpy")


@dataclass
class SimState:
    """Everything needed to continue a run exactly: pickles to bytes with :meth:`to_bytes`."""

    t: float
    X: np.ndarray
    U: np.ndarray
    PAR: np.ndarray
    failed: np.ndarray
    fail_time: np.ndarray
    next_hit: dict  # per sampled block: the index of its next sample (also the noise counter)
    seeds: np.ndarray  # per member: the uint64 noise seed
    version: int = VERSION
    external: dict = field(default_factory=dict)  # block -> per-member snapshots (Block.external)

    def to_bytes(self) -> bytes:
        return pickle.dumps(self.__dict__, protocol=4)

    @classmethod
    def from_bytes(cls, data: bytes) -> "SimState":
        try:
            d = pickle.loads(data)
        except Exception as e:
            raise RobofishError(f"not a robofish simulation state ({type(e).__name__}: {e})") from None
        if not isinstance(d, dict) or "version" not in d:
            raise RobofishError("not a robofish simulation state")
        if d["version"] != VERSION:
            raise RobofishError(f"simulation state version {d['version']} is not readable by this robofish "
                                f"(it reads version {VERSION}; version 1 held numpy generator states, "
                                f"version 2 holds counter-based noise seeds)")
        return cls(**d)


@dataclass
class Failure:
    member: int
    time: float
    block: str
    reason: str = ""  # set when a block asked to stop (StopRequested) rather than a divergence

    def __str__(self):
        if self.reason:
            return f"member {self.member} stopped at t = {self.time:.4f} s: {self.reason}"
        return f"member {self.member} diverged at t = {self.time:.4f} s (first non-finite value in {self.block})"


@dataclass
class Result:
    """Recorded channels: ``data[k, b, j]`` is channel ``names[j]`` of member b at ``t[k]``."""

    t: np.ndarray
    names: list
    data: np.ndarray
    failures: list = field(default_factory=list)
    units: dict = field(default_factory=dict)

    def __getitem__(self, name):
        """Channel ``name`` as (T, N)."""
        return self.data[:, :, self.names.index(name)]

    def member(self, b: int = 0) -> dict:
        out = {"t": self.t}
        for j, n in enumerate(self.names):
            out[n] = self.data[:, b, j]
        return out

    def raise_for_failures(self):
        if self.failures:
            f = self.failures[0]
            more = f" (and {len(self.failures) - 1} more members)" if len(self.failures) > 1 else ""
            raise SimulationError(str(f) + more, time=f.time, block=f.block, members=self.failures)


class Simulator:
    _deferred = False  # inside changing(): signals are recomputed once, at its end

    def __init__(self, layout: Layout, batch: int = 1, dt: float = 1e-3, integrator: str = "rk4",
                 backend: str = "auto", seed: int = 0, rtol: float = 1e-9, atol: float = 1e-12):
        if integrator not in INTEGRATORS:
            raise RobofishError(f"unknown integrator '{integrator}' (choose from {', '.join(INTEGRATORS)})")
        if not (dt > 0 and math.isfinite(dt)):
            raise RobofishError(f"step size dt must be positive, got {dt}")
        if batch < 1:
            raise RobofishError(f"batch must be >= 1, got {batch}")
        self.layout = layout
        self.N = int(batch)
        self.dt = float(dt)
        self.integrator = integrator
        self.seed = int(seed)
        self.rtol, self.atol = rtol, atol
        self._unit_norm = np.array(layout.unit_norm, dtype=np.int64).reshape(-1, 2)
        check_kernel_rules(layout)  # whatever the backend: a broken kernel rule is named before any build or run
        # the numpy glue serves the adaptive integrator and the divergence diagnosis on every backend
        self._np_outputs, self._np_rhs = layout.glue()
        self._backend = backends.prepare(layout, backend, self.N)
        self.backend = self._backend.name
        self._samplers = [(name, layout.blocks[name]) for name in layout.discrete_blocks]
        self._block_keys = {name: noise.block_key(name) for name, _ in self._samplers}
        self._externals = [(name, b) for name, b in layout.blocks.items() if b.external]
        self.reset()

    # ----------------------------------------------------------------------------- state
    def reset(self):
        """Back to t = 0 with the diagram's initial states, default inputs and parameters."""
        L = self.layout
        self.t = 0.0
        self.X = np.tile(L.initial_state(), (self.N, 1))
        self.PAR = np.tile(L.default_params(), (self.N, 1))
        self.U = np.tile(L.default_inputs(), (self.N, 1))
        self.Y = np.zeros((self.N, L.y_size))
        self.failed = np.zeros(self.N, dtype=bool)
        self.fail_time = np.full(self.N, np.nan)
        self._failures: list[Failure] = []
        self._stops: list[Failure] = []  # stop requests of the current instant, ended after its record
        self._next_hit = {name: 0 for name, _ in self._samplers}
        self._seeds = noise.member_seeds(self.seed, self.N)
        for name, b in self._externals:
            b.external_reset(name, self.N)
        self._refresh()

    def get_state(self) -> SimState:
        s = SimState(self.t, self.X.copy(), self.U.copy(), self.PAR.copy(), self.failed.copy(),
                     self.fail_time.copy(), dict(self._next_hit), self._seeds.copy())
        s.external = self._external_states()
        return s

    def _external_states(self) -> dict:
        return {name: [b.external_state(m) for m in range(self.N)] for name, b in self._externals}

    def _restore_external_states(self, states: dict):
        for name, b in self._externals:
            b.external_reset(name, self.N)
            for m, snap in enumerate(states.get(name, [None] * self.N)):
                b.restore_external_state(m, snap)

    def set_state(self, s: SimState):
        if (s.X.shape != self.X.shape or s.PAR.shape != self.PAR.shape or s.U.shape != self.U.shape
                or set(s.next_hit) != set(self._next_hit)):
            raise RobofishError(f"state does not fit this simulator (shapes {s.X.shape} vs {self.X.shape})")
        self.t = float(s.t)
        self.X, self.U, self.PAR = s.X.copy(), s.U.copy(), s.PAR.copy()
        self.failed, self.fail_time = s.failed.copy(), s.fail_time.copy()
        self._next_hit = dict(s.next_hit)
        self._seeds = np.asarray(s.seeds, dtype=np.uint64).copy()
        self._restore_external_states(s.external)
        self._refresh()

    @property
    def seeds(self) -> np.ndarray:
        """The members' uint64 noise seeds, live: ``sim.seeds[b] = s`` re-seeds member b (e.g. a new
        episode of one member of a batch)."""
        return self._seeds

    def revive(self, members) -> None:
        """Clear the divergence marks of ``members`` (after their states were replaced), so they
        step again and advance_to no longer reports them."""
        idx = np.asarray(members, dtype=np.int64).reshape(-1)
        self.failed[idx] = False
        self.fail_time[idx] = np.nan
        gone = set(idx.tolist())
        self._failures = [f for f in self._failures if f.member not in gone]

    # ---------------------------------------------------------------------------- inputs
    @property
    def input_names(self) -> list:
        return list(self.layout.diagram.inputs)

    def set_inputs(self, **values):
        with self.changing():  # the signals once, not once per input
            for k, v in values.items():
                self.set_input(k, v)

    def set_input(self, name: str, value):
        d = self.layout.diagram
        if name not in d.inputs:
            raise CommandError(f"unknown input '{name}' (inputs: {', '.join(d.inputs)})")
        v = np.broadcast_to(d.inputs[name].check(value, self.t), (self.N,))
        self.set_input_columns(self.layout.input_column[name], v)

    def set_input_columns(self, columns, values, outputs: bool = True):
        """Write ``values`` into the input columns ``columns`` (an index or an index array into
        ``layout.input_names``, as ``layout.input_column`` gives them) of every member: (N,) for one
        column, (N, len(columns)) for several, or anything that broadcasts.  Unchecked by design:
        the one path for callers that validated the values already (:meth:`set_input`, the RL
        environments).  The signals follow at once (inside :meth:`changing`, at its end);
        ``outputs=False`` updates only these inputs' own signals and leaves the others to the next
        advance, whose first step computes them from the state (for a caller that steps right after)."""
        self.U[:, columns] = values
        if self._deferred:
            return
        if outputs:
            self._refresh()
        else:
            L = self.layout
            self.Y[:, L.input_offset[columns]] = self.U[:, columns] * L.input_gain[columns]

    def inputs(self) -> dict:
        return {n: self.U[:, j].copy() for j, n in enumerate(self.layout.input_names)}

    def compiled_code(self):
        """The compiled library the backend runs for these members' parameters (the C backends: code
        specialised for the values they share), for tools that call it directly (robofish.envs)."""
        code_for = getattr(self._backend, "code_for", None)
        if code_for is None:
            raise RobofishError(f"backend {self._backend.name} runs no compiled library (use c or simd)")
        return code_for(self.PAR)

    # -------------------------------------------------------------------------- params
    def set_param(self, key: str, value):
        """``block.param`` = value: one value for all members, or one row per member (N, size)."""
        off, decl = self.layout.param_decl(key)
        arr = np.asarray(value, dtype=float)
        if arr.ndim <= 1 and arr.size in (1, decl.size) and not (arr.ndim == 1 and arr.size == self.N != decl.size):
            rows = decl.check(arr, f"{key.rsplit('.', 1)[0]}.")[None, :]
        else:
            arr = arr.reshape(self.N, -1)
            rows = np.stack([decl.check(r, f"{key.rsplit('.', 1)[0]}.") for r in arr])
        self.PAR[:, off:off + decl.size] = rows
        for follower, start, stop in self.layout.followers.get(key, ()):  # bound: mass: = body.mass
            self.set_param(follower, self.get_param(key)[:, start:stop])
        self._refresh()

    def get_param(self, key: str) -> np.ndarray:
        off, decl = self.layout.param_decl(key)
        return self.PAR[:, off:off + decl.size].copy()

    def set_initial(self, key: str, value):
        """Overwrite a state now (normally at t = 0), e.g. ``body.q``."""
        off, decl = self.layout.state_decl(key)
        arr = np.broadcast_to(np.asarray(value, dtype=float), (self.N, decl.size)).copy()
        if decl.unit_norm:
            arr /= np.linalg.norm(arr, axis=1, keepdims=True)
        self.X[:, off:off + decl.size] = arr
        self._refresh()

    # ------------------------------------------------------------------------- outputs
    def output(self, key: str) -> np.ndarray:
        """A block output (or element range) for every member, (N, size)."""
        return self.Y[:, self.layout.output_slice(key)].copy()

    def channel(self, name: str) -> np.ndarray:
        """A named system output in its declared unit, (N,)."""
        col, scale = self.layout.channels[name]
        return self.Y[:, col] * scale

    def channels(self) -> dict:
        return {n: self.channel(n) for n in self.layout.channels}

    def state(self, key: str) -> np.ndarray:
        off, decl = self.layout.state_decl(key)
        return self.X[:, off:off + decl.size].copy()

    @contextmanager
    def changing(self, signals: bool = True):
        """Several set_input / set_param / set_initial calls with one recomputation of the signals
        at the end instead of one per call (a batch's columns of inputs and parameters).
        ``signals=False`` updates only the inputs' own signals at the end and leaves the others to
        the next advance, which recomputes them (for a caller that steps right after)."""
        outer, self._deferred = self._deferred, True
        try:
            yield self
        finally:
            self._deferred = outer
            if not outer:
                self._refresh(inputs_only=not signals)

    def _refresh(self, inputs_only: bool = False):
        """Recompute every signal from the current state, inputs and parameters."""
        if self._deferred:
            return
        L = self.layout
        L.inputs_to_signals(self.U, self.Y)
        if inputs_only:
            return
        self._backend.all_outputs(self.t, self.X, self.Y, self.PAR)

    # ------------------------------------------------------------------------- stepping
    def advance_to(self, t_end: float, events_at_end: bool = True):
        """Integrate to ``t_end`` (events in between handled); raises on divergence of any member.

        ``events_at_end=False`` leaves sample hits due exactly at ``t_end`` to the next call, so
        they read the inputs set for that instant (an FMU's step covers [t, t + h))."""
        self._tell_horizon(float(t_end))
        self._run(float(t_end), None, events_at_end)
        if self._failures:
            Result(np.empty(0), [], np.empty((0, self.N, 0)), self._failures).raise_for_failures()

    def step(self, n: int = 1):
        self.advance_to(self.t + n * self.dt)

    def simulate(self, duration: float, record_dt: float | None = None, channels=None,
                 schedule=None, progress: bool = False, out=None) -> Result:
        """Run for ``duration`` from the current time, recording channels every ``record_dt``.

        ``schedule``: list of (time, {input: value}) applied when reached.  ``out``: an optional
        preallocated (T, N, C) array (e.g. a numpy memmap) to record into.
        """
        record_dt = self.dt * 10 if record_dt is None else float(record_dt)
        every = record_dt / self.dt
        if abs(every - round(every)) > 1e-6 or round(every) < 1:
            raise RobofishError(f"record interval {record_dt} s must be a multiple of dt = {self.dt} s")
        every = int(round(every))
        names = list(self.layout.channels) if channels is None else list(channels)
        for n in names:
            if n not in self.layout.channels:
                raise RobofishError(f"unknown output channel '{n}' (channels: {', '.join(self.layout.channels)})")
        probe = np.array([self.layout.channels[n][0] for n in names], dtype=np.int64)
        scale = np.array([self.layout.channels[n][1] for n in names])
        t0 = self.t
        k0 = int(round(t0 / self.dt))
        if abs(k0 * self.dt - t0) > 1e-9 * self.dt + 1e-12:
            raise RobofishError(f"simulate() must start on the dt grid (t = {t0})")
        n_total = int(round(duration / self.dt))
        n_rec = n_total // every + 1
        rec = out if out is not None else np.empty((n_rec, self.N, len(probe)))
        self._tell_horizon(t0 + n_total * self.dt)
        if self._samplers:
            self._sample()  # updates due now come before the first record
        rec[0] = self.Y[:, probe]
        self._end_stopped()
        sched = sorted(schedule or [], key=lambda e: e[0])
        for ts, _ in sched:
            if abs(ts / self.dt - round(ts / self.dt)) > 1e-6:
                raise RobofishError(f"schedule time {ts} s is not a multiple of dt = {self.dt} s")
        recorder = dict(rec=rec, probe=probe, every=every, k0=k0)  # records every `every` steps from t0
        t_end = t0 + n_total * self.dt
        bar = None
        if progress:
            from tqdm import tqdm
            # shown after half a second: a run that is over by then (30 s of one fish on C: 40 ms) leaves
            # no bar stuck at 0 % in a log
            bar = tqdm(total=round(t_end - t0, 6), unit=" sim s", desc="simulating", leave=False, delay=0.5)
        pending = [(ts, cmd) for ts, cmd in sched if ts <= t0 + 1e-12]
        for ts, cmd in pending:
            self.set_inputs(**cmd)
        sched = [(ts, cmd) for ts, cmd in sched if ts > t0 + 1e-12]
        # progress and schedule changes split the run; each piece is one integrator call
        chunk = max(1.0, (t_end - t0) / 50) if progress else math.inf
        while self.t < t_end - 1e-12 and not self.failed.all():
            stop = min(t_end, self.t + chunk, sched[0][0] if sched else math.inf)
            before = self.t
            self._run(stop, recorder)
            if bar is not None:
                bar.update(round(self.t - before, 6))
            while sched and sched[0][0] <= self.t + 1e-12:
                self.set_inputs(**sched.pop(0)[1])
        if bar is not None:
            bar.close()
        with np.errstate(all="ignore"):  # a diverged member's last values may overflow
            rec *= scale  # in place: a copy of a long record costs more than the run's own recording
            data = rec
        times = t0 + np.arange(n_rec) * every * self.dt
        # members that failed keep NaN after their failure
        for f in self._failures:
            data[times > f.time, f.member, :] = np.nan
        unit_of = {n: self.layout.diagram.outputs[n].unit for n in names}
        return Result(times, names, data, list(self._failures), unit_of)

    # ------------------------------------------------------------------------- internals
    def _tell_horizon(self, t_end: float):
        """Blocks with outside state learn where this run ends (an FMU steps no further)."""
        for _, b in self._externals:
            if hasattr(b, "external_horizon"):
                b.external_horizon(t_end)

    def _end_stopped(self):
        """Members whose block asked to stop at this instant end now (after its record)."""
        for f in self._stops:
            if not self.failed[f.member]:
                self.failed[f.member], self.fail_time[f.member] = True, f.time
                self._failures.append(f)
        self._stops = []

    def _next_event(self) -> float:
        nxt = math.inf
        for name, b in self._samplers:
            period, offset = b.sample
            nxt = min(nxt, offset + self._next_hit[name] * period)
        return nxt

    def _sample(self):
        """Discrete updates due at the current time (in declaration order), then refresh outputs.
        Returns whether any block was updated."""
        L = self.layout
        updated = False
        for name, b in self._samplers:
            period, offset = b.sample
            if offset + self._next_hit[name] * period <= self.t + 1e-9 * self.dt:
                updated = True
                x, u, p = L.block_views(name, {"x": self.X.T, "y": self.Y.T, "par": self.PAR.T}, ("x", "u", "p"))
                slices = [slice(L.state_offset[(name, s.name)], L.state_offset[(name, s.name)] + s.size)
                          for s in b.discrete_states]
                xn = b.discrete_type()(*[self.X[:, sl].T.copy() for sl in slices])
                rng = noise.Draws(self._seeds, self._block_keys[name], self._next_hit[name])
                with np.errstate(all="ignore"):  # a failed member's NaNs must not warn
                    try:
                        b.update(self.t, x, u, p, xn, rng)
                    except StopRequested as stop:  # ended after this instant's record (_end_stopped)
                        self._stops += [Failure(int(m), self.t, name, why) for m, why in stop.reasons.items()]
                live = ~self.failed  # failed members keep their state
                for sl, val in zip(slices, xn):
                    self.X[live, sl] = val.T[live]
                self._next_hit[name] += 1
                self._refresh()
        return updated

    def _run(self, t_end: float, recorder, events_at_end: bool = True):
        eps = 1e-9 * self.dt
        self._backend.choose(self.PAR)  # the code specialised for these members' parameters
        if self._samplers:
            self._sample()
            self._end_stopped()
        while self.t < t_end - eps:
            if self.failed.all():
                break
            t_stop = min(t_end, self._next_event())
            span = t_stop - self.t
            n = int(math.floor(span / self.dt + 1e-6))
            rem = span - n * self.dt
            if rem < 1e-6 * self.dt:
                rem = 0.0
            if n:
                self._integrate(n, self.dt, recorder)
            if rem > 0:
                self._integrate(1, rem, None)
            self.t = t_stop
            if not events_at_end and t_stop >= t_end - eps:
                break
            if self._samplers and self._sample() and recorder is not None:
                self._record_now(recorder)  # a record at a sample hit shows the updated (held) values
            self._end_stopped()

    def _record_now(self, recorder):
        k = int(round(self.t / self.dt))
        if abs(k * self.dt - self.t) <= 1e-9 * self.dt and (k - recorder["k0"]) % recorder["every"] == 0:
            slot = (k - recorder["k0"]) // recorder["every"]
            if 0 <= slot < len(recorder["rec"]):
                live = ~self.failed
                recorder["rec"][slot][live] = self.Y[live][:, recorder["probe"]]

    def _integrate(self, n: int, dt: float, recorder):
        before = self.failed.copy()
        t0 = self.t
        k0 = int(round(t0 / self.dt)) - recorder["k0"] if recorder is not None else 0  # steps since the record start
        if self.integrator == "adaptive":
            self._integrate_adaptive(n, dt, recorder, k0)
        else:
            if recorder is not None:
                rec, probe, every, base = recorder["rec"], recorder["probe"], recorder["every"], 0
            else:
                rec, probe, every, base = None, None, 0, 0
            self._backend.advance(t0, dt, n, self.X, self.Y, self.PAR, self._unit_norm, self.failed,
                                  self.fail_time, rec, probe, k0, every, base)
        self.t = t0 + n * dt
        for b in np.flatnonzero(self.failed & ~before):
            self._failures.append(Failure(int(b), float(self.fail_time[b]),
                                          self._diagnose(int(b), float(self.fail_time[b]), dt)))

    def _integrate_adaptive(self, n, dt, recorder, k0):
        from scipy.integrate import solve_ivp

        live = np.flatnonzero(~self.failed)
        if not len(live):
            return
        x0 = self.X[live].T.copy()
        y = self.Y[live].T.copy()
        par = self.PAR[live].T.copy()
        shape = x0.shape
        dx = np.zeros(shape)

        def f(t, flat):
            with np.errstate(all="ignore"):
                self._np_rhs(t, flat.reshape(shape), y, par, dx)
            return dx.ravel().copy()

        t0, t1 = self.t, self.t + n * dt
        t_eval = None
        if recorder is not None:
            every = recorder["every"]
            ks = np.arange(k0 + 1, k0 + n + 1)  # steps since the record start
            ks = ks[ks % every == 0]
            t_eval = t0 + (ks - k0) * self.dt
        sol = solve_ivp(f, (t0, t1), x0.ravel(), method="DOP853", rtol=self.rtol, atol=self.atol,
                        t_eval=None if t_eval is None else np.append(t_eval, t1) if (not len(t_eval) or t_eval[-1] < t1 - 1e-12) else t_eval)
        ok = sol.status == 0 and np.all(np.isfinite(sol.y[:, -1]))
        if not ok:
            self.failed[live] = True
            self.fail_time[live] = t0
            return
        if recorder is not None and len(t_eval):
            for j, k in enumerate(ks):
                xs = sol.y[:, j].reshape(shape).copy()
                integrators._renormalise(xs, self.layout.unit_norm)
                with np.errstate(all="ignore"):
                    self._np_outputs(t_eval[j], xs, y, par)
                recorder["rec"][k // every][live] = y[recorder["probe"]].T
        xe = sol.y[:, -1].reshape(shape).copy()
        integrators._renormalise(xe, self.layout.unit_norm)
        self.X[live] = xe.T
        self.t = t1
        self._refresh()

    def _diagnose(self, member: int, t: float, dt: float) -> str:
        """Replay the failing RK4 step for one member block by block; name the first bad block."""
        L = self.layout
        x = self.X[member][:, None].copy()
        y = self.Y[member][:, None].copy()
        par = self.PAR[member][:, None].copy()
        k = np.zeros_like(x)

        def stage(tt, xs):
            with np.errstate(all="ignore"):
                for bname in L.order:
                    b = L.blocks[bname]
                    xv, u, p, yv = L.block_views(bname, {"x": xs, "y": y, "par": par})
                    output = L.kernel(bname, "output") if b.outputs else None
                    if output is not None:
                        output(tt, xv, u, p, yv)
                        for port in b.outputs:
                            sl = L.output_slice(f"{bname}.{port.name}")
                            if not np.all(np.isfinite(y[sl])):
                                return f"{bname}.{port.name} ({type(b).__name__})"
                for bname in L.order:
                    b = L.blocks[bname]
                    derivative = L.kernel(bname, "derivative") if b.states else None
                    if derivative is not None:
                        xv, u, p, dxv = L.block_views(bname, {"x": xs, "y": y, "par": par, "dx": k},
                                                      ("x", "u", "p", "dx"))
                        derivative(tt, xv, u, p, dxv)
                        if not np.all(np.isfinite(k)):
                            return f"derivative of {bname} ({type(b).__name__})"
            return None

        # the largest state before the failing step: a blow-up shows as a huge but finite value
        j = int(np.argmax(np.abs(x[:, 0])))
        big = next((f"; before it {bn}.{sn}[{j - off}] = {x[j, 0]:.3g}" for (bn, sn), off in L.state_offset.items()
                    if off <= j < off + L.state_decl(f"{bn}.{sn}")[1].size), "")
        big = big if abs(x[j, 0]) > 1e6 else ""
        xs = x
        for c, tt in ((0.0, t), (0.5, t + 0.5 * dt), (0.5, t + 0.5 * dt), (1.0, t + dt)):
            xs = x + c * dt * k
            bad = stage(tt, xs)
            if bad:
                return bad + big
        bad_states = [key for key, off in L.state_offset.items() if not np.all(np.isfinite(xs[off]))]
        return (f"the state of {bad_states[0][0]}.{bad_states[0][1]}" if bad_states else "the integrator (state overflow)") + big
