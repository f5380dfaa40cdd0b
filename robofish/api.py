"""The Python API: the CLI's names and units from a script or a notebook.

    import robofish
    model = robofish.load("robofish", set={"hydro3.c_L1": 0.9})     # a name or a path, like the CLI
    run = model.simulate(30, cmd={"f": 1.0, "P3": 15}, init={"Z": 0.3, "roll": 20})
    run.to_pandas()                                                  # time-indexed, one column a channel
    runs = model.simulate(10, members=[{"f": 1.0, "P3": p} for p in (10, 20, 30)])
    runs.to_xarray()                                                 # member x time, one variable a channel

One run goes through :class:`robofish.simulator.Simulator`, members through
:func:`robofish.batch.run_batch` (chunks, threads, optionally dask); the pose keys of ``init``
through :mod:`robofish.pose`, schedules through :mod:`robofish.commands`.  pandas and xarray are
optional (``pip install 'robofish[api]'``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import RobofishError


def load(assembly, set=None) -> "Model":
    """An assembly by shipped name, path, or name in ROBOFISH_PATH, with parameter values ``set``:
    {"block.param": value} in the YAML value syntax (``0.9``, ``"60 cm^2"``, ``[3, 6, 6]``,
    ``"body.mass[0]": 3``)."""
    from .assembly import find_assembly

    return Model(find_assembly(assembly).resolve(), _override_strings(set or {}))


#: how an item of ``set=`` is named in messages and in params()' "source"
_SET_ORIGIN = "set['{key}'] = {text}"


def _override_strings(values: dict) -> tuple:
    """{"hydro3.S": "60 cm^2", "body.mass": [3, 6, 6]} -> ('hydro3.S=60 cm^2', 'body.mass=[3, 6, 6]')."""
    if not isinstance(values, dict):
        raise RobofishError(f"set= takes a dict of 'block.param': value, got {type(values).__name__}")
    out = []
    for key, v in values.items():
        try:
            if isinstance(v, (list, tuple, np.ndarray)):
                v = "[" + ", ".join(str(x) if isinstance(x, str) else repr(float(x)) for x in v) + "]"
            elif not isinstance(v, str):
                v = repr(float(v))
        except (TypeError, ValueError):
            raise RobofishError(f"set['{key}'] = {v!r}: expected a number, a list or a string with a unit "
                                f"(e.g. 0.9, [3, 6, 6], \"60 cm^2\")") from None
        out.append(f"{key}={v}")
    return tuple(out)


class Model:
    """A loaded assembly with its parameter values; :meth:`simulate` runs it."""

    def __init__(self, path: Path, overrides: tuple = ()):
        from .assembly import load_layout

        self.path = Path(path)
        self.overrides = tuple(overrides)
        # bad names fail here, in one line, in the API's words: set['hydro3.S'] = 60 cm^2: ...
        self.layout = load_layout(self.path, list(self.overrides), origin=_SET_ORIGIN)
        from .kernel_rules import check_kernel_rules

        check_kernel_rules(self.layout)  # a kernel outside the rules is named at load, whatever the backend

    @property
    def name(self) -> str:
        return self.layout.diagram.name

    @property
    def inputs(self) -> dict:
        """Command name -> (unit, min, max, start)."""
        return {n: (si.unit, si.min, si.max, si.start) for n, si in self.layout.diagram.inputs.items()}

    @property
    def channels(self) -> dict:
        """Output channel name -> unit."""
        return {n: so.unit for n, so in self.layout.diagram.outputs.items()}

    def params(self) -> list[dict]:
        """Every parameter as ``robofish params`` lists it (value, unit, bounds, description, source)."""
        from .layout import parameter_table

        return parameter_table(self.layout)

    def with_params(self, set: dict) -> "Model":
        """A copy with more parameter values (the later value of a key wins)."""
        return Model(self.path, self.overrides + _override_strings(set))

    def __repr__(self):
        return f"robofish.Model({self.name!r}, {len(self.layout.blocks)} blocks, inputs {list(self.inputs)})"

    def linearize(self, t: float, x=None, u=None, **kw):
        """A, B, C, D about the run at time ``t`` [s] (``x=None``: simulated from the initial state
        with the commands ``u`` held, {"f": 1.0, "P3": 15}), from the exact derivatives of the traced
        graph; sampled states held fixed.  See :func:`robofish.linearize.linearize`."""
        from .linearize import linearize

        return linearize(self.layout, t, x, u, **kw)

    def jacobian_sparsity(self) -> dict:
        """Which derivative and output depends on which state and input (boolean A, B, C, D), read
        from the graph.  See :func:`robofish.linearize.jacobian_sparsity`."""
        from .linearize import jacobian_sparsity

        return jacobian_sparsity(self.layout)

    def simulate(self, duration: float, cmd: dict | None = None, init: dict | None = None,
                 schedule: list | None = None, members: list | None = None, *, dt: float = 1e-3,
                 record_dt: float = 0.01, channels=None, integrator: str = "rk4", backend: str = "auto",
                 seed: int = 0, progress: bool = False) -> "Run":
        """Simulate ``duration`` seconds from the assembly's initial state.

        ``cmd``: commands held from t = 0 ({"f": 1.0, "P3": 15}, in the inputs' units: Hz, deg);
        ``init``: initial pose (X Y Z [m], roll pitch yaw [deg], Vx Vy Vz [m/s], wx wy wz [deg/s])
        and/or block states ({"cpg.p": [...]}); ``schedule``: a list like a schedule file,
        [{"t": 0, "f": 1}, {"t": 10, "O3": 30}]; ``members``: a list of dicts of commands and
        ``block.param`` values, one batch member each (``cmd`` applies to all of them)."""
        from .commands import check_commands, parse_schedule

        d = self.layout.diagram
        cmd = _numbers(cmd, "cmd")
        check_commands(cmd, d.inputs)
        sched = parse_schedule(list(schedule), d.inputs, "schedule", duration, dt) if schedule is not None else []
        if members is None:
            return self._single(duration, cmd, init or {}, sched, dt, record_dt, channels, integrator, backend,
                                seed, progress)
        from .batch import run_batch

        if not isinstance(members, (list, tuple)) or not members:
            raise RobofishError("members= takes a non-empty list of dicts")
        full = [{**cmd, **self._member_values(i, m)} for i, m in enumerate(members)]
        result = run_batch(str(self.path), full, duration, dt=dt, record_dt=record_dt, channels=channels,
                           schedule=sched or None, init=self._initial_states(init or {}, dt),
                           overrides=self.overrides, backend=backend, progress=progress, seed=seed,
                           integrator=integrator)
        result.raise_for_failures()
        return Run(result, self, [dict(m) for m in members], cmd, sched, values=full)

    def _single(self, duration, cmd, init, sched, dt, record_dt, channels, integrator, backend, seed, progress):
        from .simulator import Simulator

        sim = Simulator(self.layout, dt=dt, integrator=integrator, backend=backend, seed=seed)
        _apply_init(sim, init)
        sim.set_inputs(**cmd)
        result = sim.simulate(duration, record_dt=record_dt, channels=channels, schedule=sched, progress=progress)
        result.raise_for_failures()
        return Run(result, self, None, cmd, sched)

    def _initial_states(self, init: dict, dt: float) -> dict | None:
        """``init`` as {block.state: value} for run_batch (the pose keys through robofish.pose)."""
        if not init:
            return None
        from .simulator import Simulator

        sim = Simulator(self.layout, dt=dt, backend="numpy")
        _apply_init(sim, init)
        return {f"{b}.{s}": sim.state(f"{b}.{s}")[0] for (b, s) in self.layout.state_offset}

    def value(self, key: str):
        """The model's own value of a command (its start) or of ``block.param`` / ``block.param[i]``."""
        d = self.layout.diagram
        if key in d.inputs:
            return float(d.inputs[key].start)
        name, _, index = key.partition("[")
        off, decl = self.layout.param_decl(name)
        v = self.layout.default_params()[off:off + decl.size]
        return float(v[int(index.rstrip("]"))]) if index else (float(v[0]) if decl.size == 1 else v.copy())

    def _member_values(self, i: int, member) -> dict:
        """A member's values as numbers; ``block.param`` values may carry units ("60 cm^2")."""
        from .assembly import _value

        if not isinstance(member, dict):
            raise RobofishError(f"member {i} must be a dict of commands and block.param values, "
                                f"got {type(member).__name__}")
        out = {}
        for k, v in member.items():
            if "." in k and (isinstance(v, str) or isinstance(v, (list, tuple)) and any(isinstance(x, str) for x in v)):
                _, decl = self.layout.param_decl(k)
                v = _value(v, decl.unit, f"member {i}: ", k)
            out[k] = v
        return out


def _numbers(values, what: str) -> dict:
    """{name: number} from ``cmd=`` / ``init=``, a bad entry named in the API's words."""
    if values is None:
        return {}
    if not isinstance(values, dict):
        raise RobofishError(f"{what}= takes a dict of name: number, got {type(values).__name__}")
    out = {}
    for k, v in values.items():
        try:
            out[k] = float(v)
        except (TypeError, ValueError):
            raise RobofishError(f"{what}['{k}'] = {v!r} is not a number") from None
    return out


def _apply_init(sim, init: dict) -> None:
    from .pose import POSE_KEYS, apply_pose

    if not isinstance(init, dict):
        raise RobofishError(f"init= takes a dict (pose keys {', '.join(POSE_KEYS)} or block.state), "
                            f"got {type(init).__name__}")

    def pose(k):  # "Y", or "fish2.Y" for one fish of several (the last segment names the key)
        return k.rpartition(".")[2] in POSE_KEYS

    apply_pose(sim, _numbers({k: v for k, v in init.items() if pose(k)}, "init"))
    for k, v in init.items():
        if not pose(k):
            sim.set_initial(k, v)


class Run:
    """Recorded channels of one run or of a batch: ``run["X"]`` is (T,) for one run, (T, N) for a batch."""

    def __init__(self, result, model: Model, members: list | None, cmd: dict | None = None,
                 schedule: list | None = None, values: list | None = None):
        self.result = result
        self.model = model
        self.assembly = model.name
        self.members = members
        self.cmd = dict(cmd or {})
        self.schedule = list(schedule or [])
        self._values = values if values is not None else [dict(m) for m in members or []]
        self.t = result.t
        self.channels = list(result.names)
        self.units = dict(result.units)

    def __len__(self):
        return 1 if self.members is None else len(self.members)

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self.channels:
            raise KeyError(f"no channel '{name}' (channels: {', '.join(self.channels)})")
        v = self.result[name]
        return v[:, 0] if self.members is None else v

    def __repr__(self):
        what = "one run" if self.members is None else f"{len(self.members)} members"
        return (f"robofish.Run({self.assembly!r}, {what}, t = 0..{self.t[-1]:g} s, "
                f"{len(self.t)} records, channels {self.channels})")

    def _member(self, member, what: str) -> int:
        if member is None:
            if self.members is not None:
                raise RobofishError(f"Run.{what}: this run has {len(self)} members; give member=0..{len(self) - 1}")
            return 0
        if isinstance(member, bool) or not isinstance(member, (int, np.integer)) or not 0 <= member < len(self):
            raise RobofishError(f"Run.{what}: member={member!r} is not a member index (0..{len(self) - 1})")
        return int(member)

    def to_csv(self, path, member: int | None = None) -> Path:
        """Write one run (or batch member ``member``) as the CSV ``robofish simulate --out`` writes:
        ``t``, the paper's channels in their order, then the rest; atomically."""
        from .run_csv import write_run_csv

        write_run_csv(path, self.result, self._member(member, "to_csv"))
        return Path(path)

    def plot(self, path, member: int | None = None) -> Path:
        """Save the figure ``robofish simulate --plot`` draws (trajectory, attitude, speeds, fins, loops),
        titled with the assembly, the commands (this member's, for a batch) and the schedule."""
        from .plots import plot_run

        i = self._member(member, "plot")
        commands = self.cmd if self.members is None else {
            k: v for k, v in self._values[i].items() if k in self.model.inputs}
        plot_run(self.result, path, layout=self.model.layout, assembly=self.assembly, commands=commands,
                 schedule=self.schedule, member=i)
        return Path(path)

    def to_pandas(self):
        """One run: a DataFrame indexed by time ``t`` [s], one column per channel.  A batch: the same
        with a (member, t) MultiIndex.  Units are in ``df.attrs["units"]``."""
        from .extras import require

        pd = require("pandas", "Run.to_pandas")
        n = len(self)
        data = self.result.data  # (T, N, C)
        if self.members is None:
            df = pd.DataFrame(data[:, 0, :], index=pd.Index(self.t, name="t"), columns=self.channels)
        else:
            index = pd.MultiIndex.from_product([range(n), self.t], names=["member", "t"])
            df = pd.DataFrame(data.transpose(1, 0, 2).reshape(n * len(self.t), -1), index=index,
                              columns=self.channels)
        df.attrs["units"] = dict(self.units)
        df.attrs["assembly"] = self.assembly
        return df

    def to_xarray(self):
        """An xarray Dataset: one variable per channel over (member, time), its unit in
        ``attrs["units"]``; every command or parameter any member sets is a coordinate along ``member``
        (e.g. ``P3``), in the model's units, with the model's value where a member does not set it.
        ``ds.to_array("channel")`` gives the member x time x channel array."""
        from .extras import require

        xr = require("xarray", "Run.to_xarray")
        values = self._values if self.members is not None else [{}]
        coords = {"member": np.arange(len(values)), "time": ("time", self.t, {"units": "s"})}
        for k in dict.fromkeys(k for m in values for k in m):
            vals = [m[k] if k in m else self.model.value(k) for m in values]
            if all(np.ndim(v) == 0 and not isinstance(v, str) for v in vals):
                coords[k] = ("member", np.asarray(vals, dtype=float), {"units": self._unit(k)})
        data = self.result.data.transpose(1, 0, 2)  # (N, T, C)
        variables = {c: (("member", "time"), data[:, :, j], {"units": self.units.get(c, "1")})
                     for j, c in enumerate(self.channels)}
        return xr.Dataset(variables, coords=coords, attrs={"assembly": self.assembly})

    def _unit(self, key: str) -> str:
        if key in self.model.inputs:
            return self.model.inputs[key][0]
        return self.model.layout.param_decl(key.partition("[")[0])[1].unit
