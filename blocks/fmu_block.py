"""An FMI co-simulation unit (FMI 2 or 3, run through fmpy) as a sampled block.

    ctrl:
      type: FMU
      structure: {path: controller.fmu, step: 0.05}   # path relative to the YAML; step [s]
      params: {kp: 2.0}                               # the FMU's parameters, like any block's

Ports, units, parameters and start values come from the FMU's modelDescription.  Structured
names ``a[0] .. a[n-1]`` form one vector port or parameter ``a``; other characters that a port
name cannot hold (``.``, ``(``...) become ``_`` (``ctrl.kp`` -> parameter ``ctrl_kp``).

Timing: the block is sampled every ``step`` from ``offset`` (default 0); each sample hit t_k is
one communication step of the FMU, and the outputs are held until the next hit:

* an output whose modelDescription lists no input among its dependencies depends only on the
  FMU's state: it is read at t_k *before* the inputs are set, then the FMU steps from t_k to
  t_k + step (a co-simulation master's order, as ecos and fmpy's SSP runner do it);
* an output that depends on an input (or whose dependencies are not declared, which FMI reads
  as "all") is read *after* the step on the inputs of t_k, so the FMU acts like a sampled block's
  update: the value held from t_k reflects the inputs at t_k (``robofish export-fmu --block``
  FMUs work this way, so a block and its FMU give the same run).

The held outputs are discrete states, so the block never feeds through in continuous time and
breaks algebraic loops.  At one instant, sampled blocks update in the order the assembly declares
them: a block that feeds this FMU's inputs at the same instant must be declared before it.  The
FMU instances (one per batch member) are created at the first sample hit with that member's
parameter values; their state is saved and restored with the simulation's (FMI get/set and
serialise state).

The run's end: the simulator tells the block where the run ends (``external_horizon``); a sample
hit whose step would pass it does not call doStep (a co-simulation master never steps past its
stop time): the outputs there are read at that instant, after the inputs are set, and the step is
made first at the next hit if the run goes on.  An FMU that asks to stop (FMI 2: doStep returns
Discard and ``fmi2Terminated`` is true; FMI 3: doStep's ``terminateSimulation``) ends its member's
run at the time it names, like a divergence (:class:`robofish.errors.StopRequested`).  An input
that nothing feeds keeps the FMU's start value (:meth:`FMU.optional_inputs`).
"""
from __future__ import annotations

import atexit
import collections
import re
import shutil
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RobofishError, SimulationError, StopRequested
from ..framework import Block, Param, Port, State, register

#: FMI variable type -> the fmpy get/set suffix (FMI 2: Real, Integer, Boolean; FMI 3: the rest)
_NUMERIC = {t: t for t in ("Real", "Integer", "Boolean", "Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16",
                           "Int32", "UInt32", "Int64", "UInt64")}
_INDEXED = re.compile(r"^(.*)\[(\d+)\]$")
_EPS = 1e-9  # [s] times closer than this are the same instant


def _count(v) -> int:
    """Elements of a variable: 1, or the product of an FMI 3 array's dimensions (fmpy reads them
    from the modelDescription: a fixed ``start`` or the start value of a structural parameter)."""
    return int(np.prod(getattr(v, "shape", ()) or (1,)))


@dataclass
class _Group:
    """One port or parameter: FMU variables name[0..n-1], one FMI 3 array, or one scalar variable."""

    name: str
    variables: list  # fmpy ModelVariable, in element order
    unit: str
    vector: bool

    @property
    def size(self) -> int:
        return sum(_count(v) for v in self.variables)


def _unit(v) -> str:
    unit = getattr(v, "unit", None) or (getattr(v.declaredType, "unit", None) if v.declaredType else None)
    return str(unit) if unit else "1"


def _starts(v) -> list[float]:
    """A variable's start values, one per element (an FMI 3 array lists them separated by spaces)."""
    n = _count(v)
    words = str(v.start).split() if v.start not in (None, "") else []
    values = [1.0 if w.lower() == "true" else 0.0 if w.lower() == "false" else float(w) for w in words]
    return values * n if len(values) == 1 else values if len(values) == n else [0.0] * n


def _start(v) -> float:
    return _starts(v)[0]


def _groups(variables, what: str, file: str) -> list[_Group]:
    """Variables -> ports/parameters: name[i] with i = 0..n-1 grouped, names made identifiers."""
    by_name: dict[str, dict[int, object]] = {}
    plain: dict[str, object] = {}
    for v in variables:
        m = _INDEXED.match(v.name)
        if m:
            by_name.setdefault(m.group(1), {})[int(m.group(2))] = v
        else:
            plain[v.name] = v
    out, seen = [], {}
    for base, elements in by_name.items():
        if sorted(elements) != list(range(len(elements))) or base in plain:
            plain.update({e.name: e for e in elements.values()})  # not a 0-based vector: keep scalars
            continue
        out.append(_Group(base, [elements[i] for i in range(len(elements))], _unit(elements[0]), True))
    out += [_Group(name, [v], _unit(v), bool(getattr(v, "shape", ()))) for name, v in plain.items()]
    order = {id(v): i for i, v in enumerate(variables)}
    out.sort(key=lambda g: order[id(g.variables[0])])  # the FMU's own order
    for g in out:
        ident = re.sub(r"\W", "_", g.name)
        ident = ident if ident and not ident[0].isdigit() else f"_{ident}"
        if ident in seen:
            raise ValueError(f"{file}: FMU {what}s '{seen[ident]}' and '{g.name}' both become '{ident}'")
        seen[ident] = g.name
        g.name = ident
    return out


_LIVE: "weakref.WeakSet[_Instance]" = weakref.WeakSet()


@atexit.register
def _free_all():
    """Free the instances while the interpreter is whole (freed at teardown, pythonfmu's crash)."""
    for inst in list(_LIVE):
        inst.free()


def _extract(path: Path) -> str:
    from fmpy import extract

    folder = extract(str(path))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return folder


def open_slave(md, unzipped: str, instance_name: str, log):
    """An instantiated fmpy co-simulation slave (FMU2Slave or FMU3Slave, by ``md.fmiVersion``) of the FMU
    extracted at ``unzipped``, with logging on: each message goes to ``log(status, text)``."""
    def text(message):
        return message.decode(errors="replace") if message else ""
    kw = dict(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
              instanceName=instance_name)
    if not md.fmiVersion.startswith("2"):
        from fmpy.fmi3 import FMU3Slave

        slave = FMU3Slave(**{**kw, "guid": md.instantiationToken})
        slave.instantiate(loggingOn=True,
                          logMessage=lambda env, status, category, message: log(status, text(message)))
        return slave
    from fmpy import calloc, free
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(lambda env, instance, status, category, message: log(status, text(message)))
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    slave = FMU2Slave(**kw)
    slave.robofish_callbacks = cb  # the C side keeps pointers to these
    slave.instantiate(loggingOn=True, callbacks=cb)
    return slave


@register
class FMU(Block):
    """An FMI 2.0 or 3.0 co-simulation FMU, stepped every ``step`` seconds (module docstring)."""

    summary = "FMU: an FMI co-simulation unit stepped every `step` s, outputs held"
    native = False  # its update calls the FMU through fmpy: no C code generator can translate it (its
    # output kernel, y = the held x, is plain: the batch C backends compile it, the update runs in Python)
    external = True  # the FMU instances' state lives outside the state vector
    structure_folder = True  # the loader passes the YAML's folder: `path` is relative to it
    feedthrough = {}  # held outputs: no continuous-time feedthrough

    def __init__(self, path, step, offset=0.0, folder="."):
        from ..extras import require

        fmpy = require("fmpy", "the FMU block", error=ValueError)  # the 'fmu' extra, at robofish's lower bound
        from fmpy import read_model_description, supported_platforms
        step, offset = float(step), float(offset)
        if not step > 0:
            raise ValueError(f"step must be a positive communication step [s], got {step}")
        if offset < 0:
            raise ValueError(f"offset must be >= 0 s, got {offset}")
        file = (Path(folder) / str(path)).resolve()
        if not file.is_file():
            raise ValueError(f"no such FMU file {file}")
        try:
            md = read_model_description(str(file), validate=False)
        except Exception as e:  # a zip without (or with a broken) modelDescription.xml
            raise ValueError(f"{path} is not a readable FMU ({type(e).__name__}: {e})") from None
        if md.fmiVersion not in ("2.0", "3.0") and not str(md.fmiVersion).startswith("3."):
            raise ValueError(f"{path} is an FMI {md.fmiVersion} FMU; the FMU block runs FMI 2.0 and 3.0")
        clocks = [v.name for v in md.modelVariables if v.type == "Clock"]
        if md.coSimulation is None and getattr(md, "scheduledExecution", None) is not None:
            raise ValueError(f"{path} is a Scheduled Execution FMU (FMI 3: its clocked model partitions are "
                             f"activated by the host); the FMU block runs co-simulation FMUs without clocks")
        if md.coSimulation is None:
            raise ValueError(f"{path} is a model-exchange FMU; the FMU block runs co-simulation FMUs")
        if clocks:
            raise ValueError(f"{path} is a clocked FMU (clocks {', '.join(clocks)}); the FMU block runs "
                             f"co-simulation FMUs without clocks")
        fmi3 = not md.fmiVersion.startswith("2")
        here = fmpy.platform  # supported_platforms names FMI 3 folders (x86_64-linux) the FMI 2 way too
        platforms = supported_platforms(str(file))
        if here not in platforms:
            raise ValueError(f"{path} has no binary for this platform ({here}; it has "
                             f"{', '.join(p for p in platforms if p not in ('c-code',)) or 'none'})")
        self.file, self.fmi3, self.md = file, fmi3, md
        self.sample = (step, offset)
        self.structure = {"path": str(path), "step": step, "offset": offset, "folder": str(folder)}
        self.summary = f"FMU {file.name}: {md.modelName} (FMI {md.fmiVersion}), stepped every {step:g} s"
        numeric = [v for v in md.modelVariables if v.type in _NUMERIC]
        self._in = _groups([v for v in numeric if v.causality == "input"], "input", file.name)
        self._out = _groups([v for v in numeric if v.causality == "output"], "output", file.name)
        self._par = _groups([v for v in numeric if v.causality == "parameter"
                             and v.variability in ("fixed", "tunable")], "parameter", file.name)
        self.inputs = tuple(Port(g.name, g.size, g.unit, g.variables[0].description or "", g.vector)
                            for g in self._in)
        self.outputs = tuple(Port(g.name, g.size, g.unit, g.variables[0].description or "") for g in self._out)
        self.discrete_states = tuple(State(g.name, g.size, g.unit, "held FMU output",
                                           [s for v in g.variables for s in _starts(v)]) for g in self._out)
        self.params = tuple(Param(g.name, [s for v in g.variables for s in _starts(v)] if g.vector
                                  else _start(g.variables[0]),
                                  g.unit, g.variables[0].description or "",
                                  tunable=g.variables[0].variability == "tunable") for g in self._par)
        # an output with an input among its dependencies (None: not declared, i.e. all) is read after the step
        deps = {u.variable.name: u.dependencies for u in md.outputs}

        def feeds(v, g_in):
            return deps.get(v.name) is None or any(d.name in {w.name for w in g_in.variables} for d in deps[v.name])
        #: output -> the inputs its value at a sample hit depends on (ordering at one instant, module doc)
        self.sample_feedthrough = {g.name: [gi.name for gi in self._in if any(feeds(v, gi) for v in g.variables)]
                                   for g in self._out}
        self._after = [g.name for g in self._out if self.sample_feedthrough[g.name]]
        self._unzipped = None
        self._name, self._instances = "fmu", []
        self._horizon = float("inf")
        #: inputs nothing feeds: port -> the start values they keep (set by the layout)
        self.unconnected: dict[str, list[float]] = {}

    def fmu_names(self, kind: str, name: str) -> list[str]:
        """The FMU's own variable names behind port or parameter ``name`` (kind: input, output, param);
        an FMI 3 array's elements are ``A[0] .. A[n-1]``."""
        groups = {"input": self._in, "output": self._out, "param": self._par}[kind]
        return [v.name if not getattr(v, "shape", ()) else f"{v.name}[{i}]"
                for v in next(g for g in groups if g.name == name).variables for i in range(_count(v))]

    def optional_inputs(self) -> dict[str, list[float]]:
        """Inputs that may stay unconnected, with the value they keep: every FMU input has a start value
        (the FMU keeps it: the block never sets an input that nothing feeds)."""
        return {g.name: [s for v in g.variables for s in _starts(v)] for g in self._in}

    def leave_unconnected(self, names):
        """The layout found ``names`` fed by nothing: they stop being ports and keep their start values."""
        starts = self.optional_inputs()
        self.unconnected.update({n: starts[n] for n in names})
        self._in = [g for g in self._in if g.name not in self.unconnected]
        self.inputs = tuple(p for p in self.inputs if p.name not in self.unconnected)
        self.sample_feedthrough = {o: [i for i in ins if i not in self.unconnected]
                                   for o, ins in self.sample_feedthrough.items()}
        self.__dict__.pop("_tuples", None)  # the kernels' namedtuples follow the new ports

    # ------------------------------------------------------------------------------ kernels
    @staticmethod
    def output(t, x, u, p, y):
        for i in range(len(y)):  # every output port is the held state of the same name and size
            for k in range(len(y[i])):
                y[i][k] = x[i][k]

    def update(self, t, x, u, p, xn, rng):
        """One communication step per member, into the held outputs ``xn`` (each (size, N)).

        Python, not a kernel: it calls the FMU (so ``native`` is False)."""
        N = len(self._instances)
        uin = [np.broadcast_to(np.asarray(getattr(u, g.name), dtype=float).reshape(g.size, -1), (g.size, N))
               for g in self._in]
        par = [np.broadcast_to(np.asarray(getattr(p, g.name), dtype=float).reshape(g.size, -1), (g.size, N))
               for g in self._par]
        h = self.sample[0]
        last = t + h > self._horizon + _EPS  # this step would pass the run's end: none is made
        stops = {}
        for m in range(N):
            if not all(np.all(np.isfinite(a[:, m])) for a in uin):
                continue  # a diverged member: the simulator keeps it frozen
            inst = self._instance(m, t, [a[:, m] for a in par])
            if inst.stopped:
                continue  # its run ended at its request: the FMU is called no more
            if inst.pending is not None:  # the step held back at the previous run's end
                inst.step(inst.pending, t - inst.pending)
            stopping = inst.stop_time is not None and inst.stop_time <= t + _EPS  # (FMI 3: asked in the last step)
            if not stopping:
                inst.apply_params([a[:, m] for a in par], t)
            for g in self._out:  # the outputs that depend on the FMU's state only: valid at t
                if g.name not in self._after:
                    getattr(xn, g.name)[:, m] = inst.get(g.variables, t)
            if stopping:
                stops[m], inst.stopped = inst.stop_reason, True
                continue
            for g, a in zip(self._in, uin):
                inst.set(g.variables, a[:, m], t)
            if last:
                inst.pending = t
            else:
                inst.step(t, h)
            refused = inst.stop_time is not None and inst.stop_time <= t + _EPS  # FMI 2: a stop at t
            stepped = not last and not refused
            for g in self._out:  # after the step; without one (run's end, a stop at t) at t, on the inputs set
                if g.name in self._after:
                    getattr(xn, g.name)[:, m] = inst.get(g.variables, t + h if stepped else t)
            if refused:
                stops[m], inst.stopped = inst.stop_reason, True
        if stops:
            raise StopRequested(stops)

    # ------------------------------------------------------------------------ instances
    def _instance(self, m: int, t: float, params) -> "_Instance":
        if self._instances[m] is None:
            if self._unzipped is None:
                self._unzipped = _extract(self.file)
            self._instances[m] = _Instance(self, f"{self._name}[{m}]", t, params)
        return self._instances[m]

    def external_horizon(self, t_end: float):
        self._horizon = float(t_end)

    def external_reset(self, name: str, batch: int):
        for inst in self._instances:
            if inst is not None:
                inst.free()
        self._name, self._instances = name, [None] * int(batch)

    def external_state(self, member: int):
        inst = self._instances[member]
        return None if inst is None else inst.snapshot()

    def restore_external_state(self, member: int, state):
        if self._instances[member] is not None:
            self._instances[member].free()
            self._instances[member] = None
        if state is not None:
            self._instance(member, state["t0"], state["params"]).restore(state)

    def where(self) -> str:
        return f"block '{self._name}' (FMU {self.file.name})"


class _Instance:
    """One fmpy co-simulation instance with the FMU's log messages kept for error reports."""

    def __init__(self, block: FMU, instance_name: str, t0: float, params):
        self.block, self.t0 = block, float(t0)
        self.messages = collections.deque(maxlen=20)  # the latest (status, line) logged, for error reports
        self.fmu = None
        self.pending = None  # the time of a step held back at a run's end (made at the next hit)
        self.stop_time, self.stop_reason = None, ""  # the FMU asked to stop at stop_time
        self.stopped = False  # ... and its member's run ended there
        try:
            self.fmu = open_slave(block.md, block._unzipped, instance_name,
                                  lambda status, text: self.messages.append((status, text)))
        except Exception as e:
            raise self._error("instantiate", self.t0, e) from None
        _LIVE.add(self)
        self.params = [np.array(a, dtype=float) for a in params]
        try:
            if block.fmi3:
                self._set_params(self.params)
                self.fmu.enterInitializationMode(startTime=self.t0)
            else:
                self.fmu.setupExperiment(startTime=self.t0)
                self._set_params(self.params)
                self.fmu.enterInitializationMode()
            self.fmu.exitInitializationMode()
        except Exception as e:
            raise self._error("initialisation", self.t0, e) from None

    def _error(self, call: str, t: float, e: Exception) -> RobofishError:
        lines = [(status, m.strip()) for status, m in self.messages if m.strip()]
        # the latest error (discard, error, fatal) it logged, else its latest line
        said = next((m for status, m in reversed(lines) if status >= 2), lines[-1][1] if lines else "")
        why = f"the FMU says: {' '.join(said.split())}" if said else f"{e} (the FMU logged nothing)"  # one line
        return SimulationError(f"{self.block.where()}: {call} failed at t = {t:g} s: {why}", time=t,
                               block=self.block._name)

    # ------------------------------------------------------------------------ values
    def _call(self, call: str, t: float, fn, *args):
        try:
            return fn(*args)
        except Exception as e:
            raise self._error(call, t, e) from None

    def get(self, variables, t: float) -> np.ndarray:
        out = []
        for v in variables:
            getter = getattr(self.fmu, "get" + _NUMERIC[v.type])
            args = ([v.valueReference], _count(v)) if self.block.fmi3 else ([v.valueReference],)
            out += [float(x) for x in self._call(f"get {v.name}", t, getter, *args)[:_count(v)]]
        return np.array(out)

    def set(self, variables, values, t: float):
        k = 0
        for v in variables:
            kind, n = _NUMERIC[v.type], _count(v)
            vals = values[k:k + n]
            k += n
            vals = [bool(x) if kind == "Boolean" else int(round(x)) if "Int" in kind else float(x) for x in vals]
            shown = " ".join(f"{x:g}" for x in vals)
            self._call(f"set {v.name} = {shown}", t, getattr(self.fmu, "set" + kind), [v.valueReference], vals)

    def _set_params(self, params, t=None):
        for g, row in zip(self.block._par, params):
            self.set(g.variables, row, self.t0 if t is None else t)

    def apply_params(self, params, t: float):
        """Parameters changed since the last step (per member): tunable ones are set, fixed refused."""
        for i, (g, row) in enumerate(zip(self.block._par, params)):
            if np.array_equal(row, self.params[i]):
                continue
            if g.variables[0].variability != "tunable":
                raise SimulationError(f"{self.block.where()}: parameter {g.name} is fixed in the FMU and cannot "
                                      f"change during a run (t = {t:g} s)", time=t, block=self.block._name)
            self.set(g.variables, row, t)
            self.params[i] = np.array(row, dtype=float)

    def step(self, t: float, h: float):
        """One doStep; a request to stop is kept in ``stop_time`` (the time the FMU reached)."""
        self.pending = None
        call = f"doStep from t = {t:g} s by {h:g} s"
        if self.block.fmi3:
            _, terminate, early, reached = self._call(call, t, self.fmu.doStep, t, h)
            if terminate:
                self._stopped(reached if early else t + h)
            return
        from fmpy.fmi1 import FMICallException
        from fmpy.fmi2 import fmi2Discard, fmi2LastSuccessfulTime, fmi2Terminated

        try:
            self.fmu.doStep(t, h)
        except FMICallException as e:
            asked = False
            if e.status == fmi2Discard:
                try:
                    asked = self.fmu.getBooleanStatus(fmi2Terminated)
                except Exception:  # an FMU without the status calls: a plain discard, an error below
                    pass
            if not asked:
                raise self._error(call, t, e) from None
            try:
                reached = float(self.fmu.getRealStatus(fmi2LastSuccessfulTime))
            except Exception:
                reached = t
            self._stopped(reached if np.isfinite(reached) and t - _EPS <= reached <= t + h + _EPS else t)

    def _stopped(self, at: float):
        lines = [m.strip() for _, m in self.messages if m.strip()]
        said = f" (it says: {' '.join(lines[-1].split())})" if lines else ""
        self.stop_time = at
        self.stop_reason = f"{self.block.where()} asked to stop the simulation at t = {at:g} s{said}"

    # ------------------------------------------------------------------------ state
    def _can_save(self) -> bool:
        cs = self.block.md.coSimulation
        if self.block.fmi3:
            return bool(cs.canGetAndSetFMUState and cs.canSerializeFMUState)
        return bool(cs.canGetAndSetFMUstate and cs.canSerializeFMUstate)

    def snapshot(self) -> dict:
        if not self._can_save():
            raise RobofishError(f"{self.block.where()}: the FMU cannot save its state "
                                f"(its modelDescription does not declare canGetAndSetFMUstate and canSerializeFMUstate)")
        if self.block.fmi3:
            s = self._call("getFMUState", self.t0, self.fmu.getFMUState)
            data = bytes(self._call("serializeFMUState", self.t0, self.fmu.serializeFMUState, s))
            self.fmu.freeFMUState(s)
        else:
            s = self._call("getFMUstate", self.t0, self.fmu.getFMUstate)
            data = bytes(self._call("serializeFMUstate", self.t0, self.fmu.serializeFMUstate, s))
            self.fmu.freeFMUstate(s)
        return {"t0": self.t0, "params": [a.copy() for a in self.params], "fmu": data, "pending": self.pending}

    def restore(self, state: dict):
        if self.block.fmi3:
            s = self._call("deserializeFMUState", self.t0, self.fmu.deserializeFMUState, state["fmu"])
            self._call("setFMUState", self.t0, self.fmu.setFMUState, s)
            self.fmu.freeFMUState(s)
        else:
            s = self._call("deSerializeFMUstate", self.t0, self.fmu.deSerializeFMUstate, state["fmu"])
            self._call("setFMUstate", self.t0, self.fmu.setFMUstate, s)
            self.fmu.freeFMUstate(s)
        self.pending = state.get("pending")

    def free(self):
        _LIVE.discard(self)
        fmu, self.fmu = self.fmu, None
        if fmu is None:
            return
        try:
            fmu.terminate()
        except Exception:  # an instance that already failed cannot terminate; it is still freed
            pass
        try:
            fmu.freeInstance()
        except Exception:
            pass
