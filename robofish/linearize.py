"""Linearisation of a diagram about an operating point, from its exact derivatives.

    ẋ ≈ ẋ₀ + A (x − x₀) + B (u − u₀),   y ≈ y₀ + C (x − x₀) + D (u − u₀)

x: the continuous states, u: the system inputs (declared units), y: the output channels (their
units), named as the FMU names them (``body.V[0]``, ``der(body.V[0])``, ``f``, ``Z``).  The matrices
are blocks of the Jacobian :class:`robofish.codegen.derivatives.Derivatives` computes from the traced
graph (forward mode, compiled), not finite differences.  Sampled (discrete) states, such as a held
autopilot command or a sensor's last reading, are held fixed at their operating-point values: A, B,
C, D describe the continuous dynamics between sample hits (``held`` lists those states).

:func:`linearize` takes the operating point as given (x) or simulates to it from the initial state
with the inputs held (x=None), as ``robofish linearize ASSEMBLY --cmd ... --at T`` does.
"""
from __future__ import annotations

import json
import weakref
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import RobofishError


@dataclass
class Linearization:
    """A, B, C, D at time ``t`` and the operating point (x₀, u₀, ẋ₀, y₀), with names and units."""

    t: float
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: list
    inputs: list
    outputs: list
    units: dict                      # every state, input, output and der(state) name -> unit
    x: np.ndarray                    # x₀ (continuous states)
    u: np.ndarray                    # u₀ (declared units)
    xdot: np.ndarray                 # ẋ₀
    y: np.ndarray                    # y₀
    held: dict = field(default_factory=dict)   # sampled state element name -> held value
    assembly: str = ""

    def __getitem__(self, key: str):
        """``lin["A"]`` as ``lin.A`` (also the names, units and operating point)."""
        return getattr(self, key)

    NOTE = "sampled (discrete) states are held fixed at their operating-point values (listed in 'held')"

    def eigenvalues(self) -> np.ndarray:
        """The eigenvalues of A [1/s], sorted by real part then imaginary part."""
        ev = np.linalg.eigvals(self.A) if self.A.size else np.zeros(0, complex)
        return ev[np.lexsort((ev.imag, ev.real))]

    def to_dict(self) -> dict:
        return {"assembly": self.assembly, "t": self.t, "note": self.NOTE,
                "states": self.states, "inputs": self.inputs, "outputs": self.outputs,
                "derivatives": [f"der({s})" for s in self.states], "units": self.units,
                "A": self.A.tolist(), "B": self.B.tolist(), "C": self.C.tolist(), "D": self.D.tolist(),
                "operating_point": {"x": dict(zip(self.states, self.x.tolist())),
                                    "u": dict(zip(self.inputs, self.u.tolist())),
                                    "xdot": dict(zip(self.states, self.xdot.tolist())),
                                    "y": dict(zip(self.outputs, self.y.tolist())), "held": self.held}}

    def save(self, path) -> Path:
        """Write ``.json`` (matrices, names, units, operating point) or ``.npz`` (the same arrays;
        names and units as arrays of strings, the operating point in ``x0``, ``u0``, ``xdot0``, ``y0``)."""
        from .io import atomic_path

        path = Path(path)
        if path.suffix not in (".json", ".npz"):
            raise RobofishError(f"{path}: write .json or .npz")
        with atomic_path(path) as tmp:  # a failed write leaves the old file as it was
            self._write(tmp)
        return path

    def _write(self, path: Path):
        if path.suffix == ".json":
            path.write_text(json.dumps(self.to_dict(), indent=1) + "\n", encoding="utf-8")
        else:
            np.savez(path, A=self.A, B=self.B, C=self.C, D=self.D, t=self.t, x0=self.x, u0=self.u,
                     xdot0=self.xdot, y0=self.y, states=np.array(self.states, dtype=str),
                     inputs=np.array(self.inputs, dtype=str), outputs=np.array(self.outputs, dtype=str),
                     state_units=np.array([self.units[s] for s in self.states], dtype=str),
                     input_units=np.array([self.units[s] for s in self.inputs], dtype=str),
                     output_units=np.array([self.units[s] for s in self.outputs], dtype=str),
                     held=np.array(list(self.held), dtype=str), held_values=np.array(list(self.held.values())),
                     note=self.NOTE)


_BUILT: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()  # layout -> {backend: Derivatives}


def derivatives(layout, backend: str = "auto"):
    """The layout's :class:`~robofish.codegen.derivatives.Derivatives` (built once per layout; kept
    beside it, not on it, so a layout still pickles for a batch).  ``auto``: compiled C where a C
    compiler is found, else the same derivative graph evaluated in numpy (one line says so)."""
    from .codegen.derivatives import Derivatives

    if backend == "auto":
        from .backends import say_once
        from .codegen.toolchain import c_compiler, missing_reason
        backend = "c" if c_compiler() is not None else "numpy"
        if backend == "numpy":  # one line, unless the run said it
            say_once(f"{missing_reason()}: the derivatives run in numpy", unless=missing_reason())
    cache = _BUILT.setdefault(layout, {})
    if backend not in cache:
        cache[backend] = Derivatives(layout, backend)
    return cache[backend]


def operating_point(layout, t: float, x=None, u=None, dt: float = 1e-3, seed: int = 0):
    """(x, u, p): the whole state vector at ``t``, the inputs (declared units) and the parameters.
    ``x=None``: simulated from the initial state to ``t`` with the inputs ``u`` held; ``x`` may also
    be the whole state vector or {block.state: value} over the initial state.  ``u``: a dict of
    commands over the inputs' start values, or one value per input."""
    from .commands import check_commands
    from .simulator import Simulator

    d = layout.diagram
    names = list(d.inputs)
    if u is None or isinstance(u, dict):
        cmd = {k: float(v) for k, v in (u or {}).items()}
        check_commands(cmd, d.inputs)
        uu = np.array([cmd.get(n, d.inputs[n].start) for n in names], dtype=float)
    else:
        uu = np.asarray(u, dtype=float).reshape(-1)
        if uu.shape != (len(names),):
            raise RobofishError(f"u: expected {len(names)} values ({', '.join(names)}), got {uu.size}")
    if not (np.isfinite(t) and t >= 0):
        raise RobofishError(f"linearize: the time must be >= 0 s, got {t}")
    sim = Simulator(layout, dt=dt, seed=seed)
    sim.set_inputs(**dict(zip(names, uu)))
    if isinstance(x, dict):
        for k, v in x.items():
            sim.set_initial(k, v)
        xx = sim.X[0].copy()
    elif x is None:
        if t > 0:
            sim.advance_to(float(t))
        xx = sim.X[0].copy()
    else:
        xx = np.asarray(x, dtype=float).reshape(-1)
        if xx.shape != (layout.x_size,):
            raise RobofishError(f"x: expected the whole state vector ({layout.x_size} values), got {xx.size}")
    return xx, uu, sim.PAR[0].copy()


def linearize(layout, t: float, x=None, u=None, dt: float = 1e-3, seed: int = 0) -> Linearization:
    """A, B, C, D of ``layout`` at time ``t`` (see the module docstring and :func:`operating_point`)."""
    xx, uu, p = operating_point(layout, t, x, u, dt, seed)
    der = derivatives(layout)
    g = der.graph
    ns, ni = g.n_states, g.n_inputs
    J = der.jacobian(float(t), xx, uu, p, columns=range(ns + ni))  # the parameters' columns are not asked
    f = der.f(float(t), xx, uu, p)
    states = [v.name for v in g.knowns[:ns]]
    inputs = [v.name for v in g.knowns[ns:ns + ni]]
    outputs = [v.name for v in g.unknowns[ns:]]
    units = {v.name: v.unit for v in g.knowns[:ns + ni] + g.unknowns}
    continuous = {v.index for v in g.knowns[:ns]}
    held = {}
    for (bname, sname), off in layout.state_offset.items():
        _, decl = layout.state_decl(f"{bname}.{sname}")
        if off in continuous:
            continue
        for i in range(decl.size):
            held[f"{bname}.{sname}" + ("" if decl.size == 1 else f"[{i}]")] = float(xx[off + i])
    return Linearization(float(t), J[:ns, :ns], J[:ns, ns:ns + ni], J[ns:, :ns], J[ns:, ns:ns + ni],
                         states, inputs, outputs, units, xx[[v.index for v in g.knowns[:ns]]], uu,
                         f[:ns], f[ns:], held, layout.diagram.name)


def jacobian_sparsity(layout) -> dict:
    """The structural sparsity of A, B, C, D (boolean arrays): which derivative and output depends
    on which state and input, read from the graph (what the derivatives can be non-zero for)."""
    D = derivatives(layout)
    S = D.sparsity
    ns, ni = D.graph.n_states, D.graph.n_inputs
    return {"A": S[:ns, :ns], "B": S[:ns, ns:ns + ni], "C": S[ns:, :ns], "D": S[ns:, ns:ns + ni],
            "states": [v.name for v in D.knowns[:ns]], "inputs": [v.name for v in D.knowns[ns:ns + ni]],
            "outputs": [v.name for v in D.unknowns[ns:]]}
