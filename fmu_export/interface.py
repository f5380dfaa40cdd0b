"""The FMU's interface read from a Layout, shared by both FMU kinds (Python-backed and native C).

One :class:`Spec` per FMI scalar variable, independent of the FMI version and of the FMU kind:
system inputs, output channels, every block parameter element, the rigid body's initial pose, the
internal step, the noise seed and every block output as a local.  ``kind`` and ``index`` say where
the value lives (an input number, a signal index, a parameter element, a pose key); the Python
slave attaches getters and setters to them, the native builder writes them as C tables.

The dependencies a master is told (ModelStructure) are read from the diagram's feedthrough graph:
which system inputs an output channel feeds through from (the co-simulation ``Outputs``), and which
knowns (inputs, parameters, initial pose) it depends on after initialisation (``InitialUnknowns``).
Travels inside the Python-backed FMU with slave.py; imports nothing from robofish but its core.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from xml.etree.ElementTree import Element, SubElement

import numpy as np

from ..errors import RobofishError
from ..pose import POSE_KEYS, with_role
from ..validate import MIN_DT

#: what FMI's modelIdentifier (and a C file name) may be
C_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class FmuBuildError(RobofishError):
    """The FMU cannot be built (bad name, pythonfmu missing, build failure)."""


def model_identifier(text: str) -> str:
    """'robofish-tail-only' -> 'RobofishTailOnly' (a C identifier, as FMI's modelIdentifier must be)."""
    parts = [p for p in re.split(r"[^A-Za-z0-9]+", text) if p]
    ident = "".join(p[:1].upper() + p[1:] for p in parts) or "Robofish"
    return ident if not ident[0].isdigit() else f"Fmu{ident}"


#: longest internal step [s]: beyond it the integrator's time tolerances (1e-9 dt) swallow whole
#: communication steps; a communication step shorter than dt is integrated as one RK4 step of its length
MAX_DT = 1.0
#: the rigid body's pose keys (robofish.pose), their units and the state each one sets
POSE_UNITS = {"X": "m", "Y": "m", "Z": "m", "roll": "deg", "pitch": "deg", "yaw": "deg",
              "Vx": "m/s", "Vy": "m/s", "Vz": "m/s", "wx": "deg/s", "wy": "deg/s", "wz": "deg/s"}
POSE_STATES = {"position": ("X", "Y", "Z"), "q": ("roll", "pitch", "yaw"), "V": ("Vx", "Vy", "Vz"),
               "omega": ("wx", "wy", "wz")}
#: commands the default experiment starts with (only those the assembly has): the forward swim
SWIM_STARTS = {"f": 1.0, "P3": 15.0}


@dataclass
class Spec:
    """One FMI scalar variable."""

    name: str
    causality: str  # input | output | parameter | local
    variability: str  # continuous | tunable | fixed
    start: float | None
    unit: str
    description: str
    kind: str  # input | output | param | pose | dt | seed | local
    index: int = 0  # input number | signal index | parameter element | pose key number
    scale: float = 1.0  # output: channel value = y[index] * scale
    min: float | None = None
    max: float | None = None
    integer: bool = False
    choices: tuple = ()


def element_names(key: str, size: int, scalar: bool) -> list[str]:
    """``body.mass`` of size 3 -> ``body.mass[0..2]``: FMI structured names, 0-based like assemblies."""
    return [key] if scalar else [f"{key}[{i}]" for i in range(size)]


def _num(x):
    return None if x is None or not math.isfinite(x) else float(x)


def rigid_body(layout) -> str | None:
    """The block with the role ``body`` (robofish.pose), if there is exactly one."""
    names = with_role(layout, "body")
    return names[0] if len(names) == 1 else None


def pose_of_state(layout, x: np.ndarray) -> dict:
    """The pose keys (deg, deg/s) of the rigid body in state vector ``x``; {} without one body."""
    from ..blocks.quaternion import euler_from_q  # the model's own eqs. (20)-(22), not scipy's (0.3 s to import)

    b = rigid_body(layout)
    if b is None:
        return {}
    part = {s: x[layout.state_offset[(b, s)]:][:n] for s, n in (("position", 3), ("q", 4), ("V", 3), ("omega", 3))}
    q = np.asarray(part["q"], dtype=float)
    roll, pitch, yaw = np.degrees(euler_from_q(q / np.linalg.norm(q)))
    vals = list(part["position"]) + [roll, pitch, yaw] + list(part["V"]) + list(np.degrees(part["omega"]))
    return {k: float(v) for k, v in zip(POSE_KEYS, vals)}


def input_starts(layout, starts: dict | None = None) -> dict:
    """Start value of every system input: the declared start, overridden by ``starts`` (default:
    :data:`SWIM_STARTS` for the inputs the assembly has, so the default experiment swims)."""
    d = layout.diagram
    chosen = SWIM_STARTS if starts is None else starts
    out = {n: float(si.start) for n, si in d.inputs.items()}
    for k, v in chosen.items():
        if k in out:
            out[k] = float(v)
    return out


def specs(layout, u_start: dict, y0: np.ndarray, pose: dict, dt: float, seed: int) -> list[Spec]:
    """Every variable of the FMU, in value-reference order.  ``y0``: the signals after
    initialisation with the default start values (the start of output channels and locals)."""
    d = layout.diagram
    par = layout.default_params()
    out: list[Spec] = []
    for name in layout.input_names:  # the input number is the layout's input column
        si, k = d.inputs[name], layout.input_column[name]
        desc = si.description or f"system input {name}"
        out.append(Spec(name, "input", "continuous", u_start[name], si.unit,
                        f"{desc} [{si.min:g}, {si.max:g}] {si.unit}", "input", k, 1.0, _num(si.min), _num(si.max)))
    for name, so in d.outputs.items():
        col, sc = layout.channels[name]
        out.append(Spec(name, "output", "continuous", float(y0[col] * sc), so.unit,
                        so.description or f"{so.source}", "output", col, sc))
    for (bname, pname), off in layout.par_offset.items():
        decl = layout.blocks[bname].param(pname)
        lo, hi = decl.bounds
        rng = f" [{-math.inf if lo is None else lo:g}, {math.inf if hi is None else hi:g}]" if (lo, hi) != (None, None) else ""
        desc = f"{decl.description}{rng} ({type(layout.blocks[bname]).__name__} {bname})"
        choices = tuple(getattr(decl, "choices", None) or ())
        fixed = not decl.tunable or bool(choices)
        for i, vname in enumerate(element_names(f"{bname}.{pname}", decl.size, decl.scalar)):
            start = float(par[off + i])
            out.append(Spec(vname, "parameter", "fixed" if fixed else "tunable", int(start) if choices else start,
                            decl.unit, desc, "param", off + i, 1.0, _num(lo), _num(hi), bool(choices), choices))
    body = rigid_body(layout)
    for k, key in enumerate(POSE_KEYS if pose else ()):
        out.append(Spec(f"initial.{key}", "parameter", "fixed", pose[key], POSE_UNITS[key],
                        f"initial {key} of {body} (set before initialisation)", "pose", k))
    out.append(Spec("dt", "parameter", "fixed", float(dt), "s",
                    "internal integration step (fixed-step RK4); a communication step runs as many as needed",
                    "dt", 0, 1.0, MIN_DT, MAX_DT))
    out.append(Spec("seed", "parameter", "fixed", int(seed), "", "seed of the blocks' random generators",
                    "seed", 0, integer=True, min=0))
    seen = {v.name for v in out}
    for (bname, port), off in layout.out_offset.items():
        decl = layout.blocks[bname].port("output", port)
        for i, vname in enumerate(element_names(f"{bname}.{port}", decl.size, decl.size == 1)):
            if vname not in seen:
                out.append(Spec(vname, "local", "continuous", None, decl.unit, decl.description, "local", off + i))
    return out


#: value reference 0 of both FMU kinds: 3 after a refused call (read and cleared by the Python FMU's status shim)
STATUS = Spec("fmu_status", "local", "discrete", None, "", "3 after a refused call (reading it clears it), else 0",
              "status", integer=True)
TIME = Spec("time", "independent", "continuous", None, "s", "simulation time", "time")


def numbered(variables: list[Spec], fmi: int) -> list[Spec]:
    """The variables in value-reference order, one numbering for both FMU kinds (so a host's
    configuration works with either): fmu_status is 0, the interface's variables follow from 1 in
    :func:`specs` order, FMI 3's independent time comes last."""
    return [STATUS, *variables, *([TIME] if fmi == 3 else [])]


# ------------------------------------------------------------------------------ dependencies
def _upstream(layout, bname: str, port: str, through_samplers: bool = False):
    """Blocks and system inputs the output ``bname.port`` depends on at the same instant
    (feedthrough chains), including ``bname`` itself.  ``through_samplers``: a sampled block's held
    outputs also depend on every input of its update (at initialisation its first sample hit runs)."""
    inputs_at = {}  # y offset of a port fed by system inputs -> system input names
    for name, i in layout.input_index.items():
        inputs_at.setdefault(i, []).append(name)
    owner = {off: key for key, off in layout.out_offset.items()}
    blocks, sys_inputs, todo, done = set(), set(), [(bname, port)], set()
    while todo:
        b, p = todo.pop()
        if (b, p) in done:
            continue
        done.add((b, p))
        blocks.add(b)
        block = layout.blocks[b]
        sampled = through_samplers and block.sample is not None
        for inp in block.inputs:
            if not (sampled or block.feeds_through(p, inp.name)):
                continue
            src = layout.in_source[(b, inp.name)]
            size = inp.size
            fed = [n for i in range(src, src + size) for n in inputs_at.get(i, [])]
            if fed:
                sys_inputs.update(fed)
                continue
            for off, key in owner.items():  # the block output this input is wired from
                osize = layout.blocks[key[0]].port("output", key[1]).size
                if off <= src < off + osize:
                    todo.append(key)
                    break
        if sampled:  # the update reads the block's inputs whatever its outputs' feedthrough
            todo += [(b, q.name) for q in block.outputs]
    return blocks, sys_inputs


def output_dependencies(layout, through_samplers: bool = False) -> dict[str, list[str]]:
    """Channel -> the system inputs it feeds through from (empty: it depends only on states).
    ``through_samplers``: also the inputs a sampled block's update reads, for an FMU that takes a
    sample due at the end of a step at the start of the next doStep, on the inputs set for it."""
    d = layout.diagram
    out = {}
    for name, so in d.outputs.items():
        _, fed = _upstream(layout, so.source.block, so.source.port, through_samplers)
        out[name] = [n for n in d.inputs if n in fed]
    return out


def initial_dependencies(layout, variables: list[Spec]) -> dict[str, list[str]]:
    """Channel -> the knowns of initialisation mode it depends on: the inputs it feeds through
    from, the parameters of every block on its feedthrough chain (through the inputs of sampled
    blocks, whose first sample hit runs at initialisation), the initial pose when the rigid body's
    states are read on that chain, and the seed when a noisy sampled block is on it."""
    d = layout.diagram
    body = rigid_body(layout)
    by_block: dict[str, list[str]] = {}
    for v in variables:
        if v.kind == "param":
            by_block.setdefault(v.name.split(".", 1)[0], []).append(v.name)
    pose = [v.name for v in variables if v.kind == "pose"]
    out = {}
    for name, so in d.outputs.items():
        blocks, fed = _upstream(layout, so.source.block, so.source.port, through_samplers=True)
        deps = set(fed)
        for b in blocks:
            deps.update(by_block.get(b, ()))
            if b == body:
                deps.update(pose)
            if getattr(layout.blocks[b], "uses_rng", False):
                deps.add("seed")
        out[name] = [v.name for v in variables if v.name in deps]
    return out


def model_structure(root: Element, fmi: int, names: list[str], deps: dict) -> Element:
    """(Re)write ModelStructure: every output channel with the inputs it feeds through from (none:
    ``dependencies=""``), and as an initial unknown with the knowns it depends on.  ``names`` is
    the variables' order (FMI 2 refers to them by 1-based index; FMI 3 by value reference, which
    is the position for native FMUs and is looked up in ``root`` for Python-backed ones)."""
    old = root.find("ModelStructure")
    if old is not None:
        root.remove(old)
    ms = SubElement(root, "ModelStructure")
    if fmi == 2:
        ref = {n: str(i + 1) for i, n in enumerate(names)}
    else:
        ref = {el.get("name"): el.get("valueReference") for el in root.find("ModelVariables")}

    def refs(items):
        return " ".join(sorted((ref[n] for n in items), key=int))

    outputs = [n for n in names if n in deps["outputs"]]
    if fmi == 2:
        outs = SubElement(ms, "Outputs")
        for n in outputs:
            SubElement(outs, "Unknown", {"index": ref[n], "dependencies": refs(deps["outputs"][n])})
        init = SubElement(ms, "InitialUnknowns")
        for n in outputs:
            SubElement(init, "Unknown", {"index": ref[n], "dependencies": refs(deps["initial"][n])})
    else:
        for n in outputs:
            SubElement(ms, "Output", {"valueReference": ref[n], "dependencies": refs(deps["outputs"][n])})
        for n in outputs:
            SubElement(ms, "InitialUnknown", {"valueReference": ref[n], "dependencies": refs(deps["initial"][n])})
    return ms
