"""The FMU's model: one robofish Simulator (batch = 1) behind the FMI co-simulation calls.

This file travels inside every exported FMU as ``<private package>/fmu_export/slave.py`` (copied as it
is: its imports of robofish are relative), so it must import nothing from the host's robofish.  The interface is read from the diagram's declarations (system inputs, output channels,
every block output, every block parameter, the rigid body's initial pose, the step size): nothing
here knows about fish.

FMI-version specifics (pythonfmu's Fmi2Slave, pythonfmu3's Fmi3Slave) live in the generated entry
script; this module only describes variables as :class:`Var` records and implements the behaviour.
"""
from __future__ import annotations

import math
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..assembly import load_layout
from ..commands import check_commands
from ..errors import RobofishError, SimulationError
from . import interface
from ..pose import apply_pose
from ..simulator import SimState, Simulator
from ..validate import MIN_DT

STATE_VERSION = 1
#: compiled layouts by (assembly file, overrides), shared by every instance in the process: instantiate
#: and reset would otherwise re-read and re-compile the assembly (about a second each)
_LAYOUTS: dict = {}


def _shared_layout(path: Path, overrides):
    key = (str(path.resolve()), tuple(overrides))
    if key not in _LAYOUTS:
        _LAYOUTS[key] = load_layout(path, list(overrides))
    return _LAYOUTS[key]


class FmuError(Exception):
    """A call the FMU refuses; the message is logged with error status and names variable and time."""


@dataclass
class Var(interface.Spec):
    """One FMI scalar variable with its accessors: an interface Spec made live."""

    getter: Callable[[], float] | None = None
    setter: Callable[[float], None] | None = None


class FishModel:
    """Everything of the FMU except the FMI base class.  ``config`` comes from the entry script:
    assembly (path relative to the resources folder), backend, dt, seed, overrides."""

    @property
    def _backend(self) -> str:
        """The simulator's backend inside (the export's --backend; auto as everywhere)."""
        return self._config.get("backend", "auto")

    @property
    def _events_at_step_end(self) -> bool:
        return self._config.get("events_at_step_end", True)

    def _fish_init(self, resources: str | None, config: dict):
        self._config = dict(config)
        res = Path(resources) if resources else Path(__file__).resolve().parent.parent
        self._layout = _shared_layout(res / config["assembly"], config.get("overrides", ()))
        L = self._layout
        self._par = L.default_params()
        self._u = interface.input_starts(L, config.get("starts"))
        self._dt = float(config.get("dt", 1e-3))
        self._seed = int(config.get("seed", 0))
        self._t_start = 0.0
        self._failure: str | None = None
        self._refused: dict[str, str] = {}  # variable -> why its last value was refused (not applied)
        self._initialised = False
        # a numpy simulator gives the start values (no compile); the real one is made at initialisation
        self._sim = Simulator(L, batch=1, dt=self._dt, backend="numpy", seed=self._seed)
        self._sim.set_inputs(**self._u)
        self._pose_start = interface.pose_of_state(L, L.initial_state())
        self._pose = dict(self._pose_start)
        self.fish_specs = interface.specs(L, self._u, self._sim.Y[0], self._pose, self._dt, self._seed)
        self.fish_vars = self._variables()

    # --------------------------------------------------------------------------- interface
    def _variables(self) -> list[Var]:
        """The interface's variables with getters and setters on this instance's simulator."""
        L = self._layout
        keys = {off + i: (f"{b}.{p}", i) for (b, p), off in L.par_offset.items()
                for i in range(L.blocks[b].param(p).size)}
        out = []
        for v in self.fish_specs:
            k = v.index
            if v.kind == "input":
                get, put = (lambda n=v.name: self._u[n]), (lambda x, n=v.name: self._set_input(n, x))
            elif v.kind == "output":
                get, put = (lambda n=v.name: float(self._sim.channel(n)[0])), None
            elif v.kind == "param":
                cast = int if v.integer else float
                get = lambda k=k, cast=cast: cast(self._par[k])  # noqa: E731
                put = lambda x, key=keys[k], n=v.name, fixed=v.variability == "fixed": self._set_param(  # noqa: E731
                    *key, float(x), n, fixed)
            elif v.kind == "pose":
                key = interface.POSE_KEYS[k]
                get, put = (lambda key=key: self._pose[key]), (lambda x, key=key: self._set_pose(key, x))
            elif v.kind == "dt":
                get, put = (lambda: self._dt), self._set_dt
            elif v.kind == "seed":
                get, put = (lambda: self._seed), self._set_seed
            else:
                get, put = (lambda k=k: float(self._sim.Y[0, k])), None
            out.append(Var(**vars(v), getter=get, setter=put))
        return out

    # ------------------------------------------------------------------------------ setters
    def _when(self) -> str:
        return f"t = {self._t_start + self._sim.t:g} s"

    def _set_input(self, name: str, value: float):
        value = float(value)
        try:
            if self._initialised:
                self._sim.set_input(name, value)
            else:
                check_commands({name: value}, self._layout.diagram.inputs, self._sim.t)
        except RobofishError as e:
            raise FmuError(str(e)) from None
        self._u[name] = value

    def _set_param(self, key: str, i: int, value: float, vname: str, fixed: bool):
        off, decl = self._layout.param_decl(key)
        if self._initialised and fixed:
            raise FmuError(f"{vname} is a fixed parameter: set it before initialisation ({self._when()})")
        row = self._par[off:off + decl.size].copy()
        row[i] = value
        try:
            decl.check(row, f"{key.split('.')[0]}.")
        except ValueError as e:
            raise FmuError(f"parameter {vname} = {value!r} at {self._when()}: {e}") from None
        if self._initialised:
            self._sim.set_param(key, row)
        self._par[off:off + decl.size] = row

    def _set_fixed(self, vname: str, value):
        if self._initialised:
            raise FmuError(f"{vname} is a fixed parameter: set it before initialisation ({self._when()})")
        if not math.isfinite(float(value)):
            raise FmuError(f"{vname} = {value!r} is not a finite number")

    def _set_pose(self, key: str, value: float):
        self._set_fixed(f"initial.{key}", value)
        self._pose[key] = float(value)

    def _set_dt(self, value: float):
        self._set_fixed("dt", value)
        if not value >= MIN_DT:  # a smaller step would make every doStep practically endless
            raise FmuError(f"dt = {value!r} s is below {MIN_DT:g} s")
        if value > interface.MAX_DT:  # the integrator's time tolerances (1e-9 dt) would swallow whole steps
            raise FmuError(f"dt = {value!r} s is above {interface.MAX_DT:g} s (a communication step shorter "
                           "than dt is one RK4 step of its own length)")
        self._dt = float(value)

    def _set_seed(self, value: int):
        self._set_fixed("seed", value)
        self._seed = int(value)

    # ------------------------------------------------------------------------------ lifecycle
    def fish_setup(self, start_time: float):
        self._t_start = float(start_time or 0.0)

    def fish_exit_init(self):
        """Make the real simulator with the parameters, inputs and pose set so far."""
        try:
            sim = Simulator(self._layout, batch=1, dt=self._dt, backend=self._backend,
                            seed=self._seed)
            sim.PAR[0] = self._par
            sim.set_inputs(**self._u)
            changed = {k: v for k, v in self._pose.items() if v != self._pose_start.get(k)}
            if changed:  # only touch the state when asked, so the default start is the assembly's exactly
                apply_pose(sim, changed)
            if self._events_at_step_end:
                # the sample hits due at the start (Simulator.advance_to does them first): the held outputs
                # a master reads after initialisation already reflect them, as the framework's convention says
                # (a --block FMU takes them at the start of the first doStep, on the inputs set for it)
                sim.advance_to(sim.t)
        except (RobofishError, SimulationError) as e:
            self._failure = f"initialisation failed: {e}"
            raise FmuError(f"initialisation: {e}") from None
        self._sim = sim
        self._initialised = True

    # ------------------------------------------------------------------------ refusals
    def fish_accept(self, name: str):
        self._refused.pop(name, None)

    def fish_reject(self, name: str, error: Exception) -> str:
        """A refused set is not applied.  A refused *input* also makes the next doStep refuse until
        it is corrected (the host meant the step to run on that value); a refused parameter keeps
        its previous value."""
        msg = str(error) if isinstance(error, FmuError) else f"{name}: {type(error).__name__}: {error}"
        if name in self._layout.diagram.inputs:
            self._refused[name] = msg
        return msg

    def fish_fail(self, what: str, error: Exception) -> str:
        return str(error) if isinstance(error, FmuError) else f"{what}: {type(error).__name__}: {error}"

    def fish_do_step(self, current_time: float, step_size: float):
        t_sim = current_time - self._t_start
        if self._refused:
            name, why = next(iter(self._refused.items()))
            raise FmuError(f"doStep at t = {current_time:g} s refused: {name} has a refused value ({why})")
        if self._failure:
            raise FmuError(f"doStep at t = {current_time:g} s refused: the simulation already failed ({self._failure})")
        if not self._initialised:
            raise FmuError(f"doStep at t = {current_time:g} s before initialisation")
        if not (step_size > 0 and math.isfinite(step_size)):
            raise FmuError(f"doStep at t = {current_time:g} s: step size {step_size!r} must be positive")
        if abs(t_sim - self._sim.t) > 1e-9 * max(1.0, abs(t_sim)):
            raise FmuError(f"doStep at t = {current_time:g} s, but the FMU is at t = {self._when()}")
        try:
            # a block's own FMU (export-fmu --block) leaves a sample due at the step's end to the next
            # doStep, which then reads the inputs the host sets for that instant
            self._sim.advance_to(t_sim + step_size, self._events_at_step_end)
        except SimulationError as e:
            self._failure = str(e)
            raise FmuError(f"doStep from t = {current_time:g} s by {step_size:g} s: {e}") from None

    # ---------------------------------------------------------------------------------- state
    def fish_get_state(self) -> dict:
        return {"version": STATE_VERSION, "sim": self._sim.get_state().to_bytes(), "u": dict(self._u),
                "par": self._par.copy(), "pose": dict(self._pose), "dt": self._dt, "seed": self._seed,
                "t_start": self._t_start, "failure": self._failure, "initialised": self._initialised,
                "refused": dict(self._refused)}

    def fish_set_state(self, state: dict):
        if not isinstance(state, dict) or state.get("version") != STATE_VERSION:
            raise FmuError("setFMUstate: not a state of this FMU")
        if state["initialised"] and (not self._initialised or state["dt"] != self._dt):
            self._dt, self._seed = state["dt"], state["seed"]
            self._sim = Simulator(self._layout, batch=1, dt=self._dt,
                                  backend=self._backend, seed=self._seed)
        self._sim.set_state(SimState.from_bytes(state["sim"]))
        self._u, self._par, self._pose = dict(state["u"]), state["par"].copy(), dict(state["pose"])
        self._dt, self._seed, self._t_start = state["dt"], state["seed"], state["t_start"]
        self._failure, self._initialised = state["failure"], state["initialised"]
        self._refused = dict(state["refused"])

    @staticmethod
    def state_to_bytes(state: dict) -> bytes:
        return pickle.dumps(state, protocol=4)

    @staticmethod
    def state_from_bytes(data: bytes) -> dict:
        return pickle.loads(bytes(data))


class FmiFace(FishModel):
    """What the FMI 2 and FMI 3 faces share: refused calls never raise (a Python exception is fatal
    to the instance in pythonfmu and pythonfmu3); each face supplies ``_refuse(msg)``, which logs it."""

    def _describe(self, cfg: dict, default_experiment_cls):
        self.description = cfg.get("description", "")
        self.author = "robofish export-fmu"
        self.default_experiment = default_experiment_cls(0.0, cfg.get("stop_time", 10.0), cfg.get("step_size", 0.01))
        self.fish_status = 0

    def _take_status(self):
        """fmu_status: read (and cleared) by the status shim after each call that can be refused."""
        status, self.fish_status = self.fish_status, 0
        return status

    def _check_backend(self):
        """The host's log hears what the simulator inside will run on when it is slower than C: no C
        compiler in the host (auto falls back to numba, compiling ~20-60 s once, or to numpy, ~300x
        slower), or numba asked for and missing."""
        import importlib.util

        from ..codegen.toolchain import c_compiler, missing_reason

        backend = self._backend
        numba = importlib.util.find_spec("numba") is not None
        if backend == "auto" and c_compiler() is None:
            self._warn(f"{missing_reason()} in the host: this FMU runs on "
                       + ("numba (its first instantiation compiles the model, ~20-60 s)" if numba else
                          "the numpy backend, about 300x slower (install a C compiler or numba, see "
                          "resources/requirements.txt)"))
        elif backend in ("compiled", "numba") and not numba:
            self._warn("numba is not installed in the host's Python: this FMU runs on the numpy backend, about "
                       "300x slower (pip install numba, see resources/requirements.txt)")

    def _guard(self, name, setter):
        def set_(value):
            try:
                setter(value)
                self.fish_accept(name)
            except Exception as e:  # an exception reaching the C layer is fatal to the instance
                self._refuse(self.fish_reject(name, e))
        return set_

    def _fix_description(self, root, fmi: int):
        """What pythonfmu / pythonfmu3 write wrongly or leave out of modelDescription.xml: outputs are
        calculated (no start), bounds on every type, a variable communication step, and the true
        ModelStructure (output dependencies and initial unknowns from the feedthrough graph)."""
        root.find("CoSimulation").set("canHandleVariableCommunicationStepSize", "true")
        root.set("variableNamingConvention", "structured")  # fish2.X, fish2.hydro3.S, body.mass[0]
        specs = {v.name: v for v in self.fish_specs}
        variables = root.find("ModelVariables")
        for el in variables:
            v = specs.get(el.get("name"))
            if el.get("causality") == "independent":
                el.set("description", "simulation time")
                el.set("unit", "s")
            if v is None:
                continue
            typed = el[0] if fmi == 2 else el
            if v.causality in ("output", "local"):
                el.set("initial", "calculated")
                typed.attrib.pop("start", None)
            for key in ("min", "max"):
                bound = getattr(v, key)
                if bound is not None and key not in typed.attrib:
                    typed.set(key, str(int(bound)) if v.integer else f"{bound:.16g}")
        late = not self._events_at_step_end  # samples read inputs set after a step
        deps = {"outputs": interface.output_dependencies(self._layout, through_samplers=late),
                "initial": interface.initial_dependencies(self._layout, self.fish_specs)}
        interface.model_structure(root, fmi, [el.get("name") for el in variables], deps)
        return root

    def _units(self) -> list:
        """The distinct units of the Real variables (for the unit definitions)."""
        return sorted({v.unit for v in self.fish_vars if v.unit not in ("", "1") and not v.integer})

    def _stepped(self, t: float):
        """Hook after a successful step (FMI 3 keeps its independent variable)."""

    def exit_initialization_mode(self):
        try:
            self.fish_exit_init()
        except Exception as e:
            self._refuse(self.fish_fail("initialisation", e))

    def do_step(self, current_time, step_size):
        try:
            self.fish_do_step(current_time, step_size)
            self._stepped(current_time + step_size)
            return True
        except Exception as e:
            self._refuse(self.fish_fail(f"doStep at t = {current_time:g} s", e))
            return False  # fmi2Discard from pythonfmu (fmi2Error through the status shim)

    def _get_fmu_state(self):
        return self.fish_get_state()

    def _set_fmu_state(self, state):
        try:
            self.fish_set_state(state)
        except Exception as e:
            self._refuse(self.fish_fail("setFMUstate", e))

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return FishModel.state_to_bytes(state)

    @staticmethod
    def _fmu_state_from_bytes(data) -> dict:
        try:
            return FishModel.state_from_bytes(data)
        except Exception as e:  # not a state of ours: setFMUstate refuses it with a message
            return {"version": None, "error": f"{type(e).__name__}: {e}"}


#: the accessors of pythonfmu (FMI 2) and pythonfmu3 (FMI 3).  A host call with an unknown value
#: reference, or a set of a variable that has no setter, raises inside them, which their C layer
#: turns into a fatal status and a freed instance (the next call crashes the host): refuse it instead.
_ACCESSORS = {"get_real": math.nan, "get_integer": 0, "get_boolean": False, "get_string": "",
              "get_float64": math.nan, "get_int32": 0, "get_int64": 0, "get_uint64": 0}
_ACCESSORS.update({f"set{n[3:]}": None for n in list(_ACCESSORS)})


def _guarded_accessor(name: str, missing):
    def call(self, vrs, *values):
        try:
            return getattr(super(FmiFace, self), name)(vrs, *values)
        except Exception as e:
            self._refuse(f"{name} of value references {list(vrs)}: {type(e).__name__}: {e}")
            return None if values else [missing] * len(vrs)
    call.__name__ = name
    return call


for _name, _missing in _ACCESSORS.items():
    setattr(FmiFace, _name, _guarded_accessor(_name, _missing))
