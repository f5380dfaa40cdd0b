"""What the Model Exchange interface and the derivatives add to a native FMU.

``--kind me|cs|both``: the interfaces the FMU declares.  An FMU with Model Exchange lists the
model's continuous states (the rigid body's, the oscillators', ...; a block output that *is* a
state, like ``body.V[0]``, becomes that state's variable under its own name and value reference)
and one ``der(...)`` variable per state.  Every kind carries the tangent and adjoint code of the
traced right-hand side (:mod:`robofish.codegen.derivatives`) for getDirectionalDerivative (and FMI
3's getAdjointDerivative): unknowns are state derivatives and outputs, knowns continuous states,
inputs and parameters (switches are integers, not knowns).

ModelStructure's dependencies are read off the derivative graph's structural sparsity (with the
switches at their values), the knowns of continuous-time mode being the states and the inputs;
``dependenciesKind`` is ``dependent`` throughout (the standard's general case).  Initial unknowns:
the outputs as for co-simulation, each state with the initial pose keys that set it, each derivative
with the inputs, parameters and initial pose keys its row reaches, or with no ``dependencies`` list
(every known) where it reads a sampled block's held state, which the first sample hit sets.
"""
from __future__ import annotations

from dataclasses import replace
from xml.etree.ElementTree import Element, SubElement

from ...codegen import ad
from ...codegen.trace import Expr
from .. import interface

KINDS = ("cs", "me", "both")
INTERFACES = {"cs": 1, "me": 2, "both": 3}  # bits RF_CS, RF_ME of rf_fmu.h


def _state_spec(var, description: str) -> interface.Spec:
    return interface.Spec(var.name, "local", "continuous", None, var.unit, description, "state", var.index)


def _is_state(trace, y_index: int, x_index: int) -> bool:
    node = trace.outputs.get(y_index)
    return isinstance(node, Expr) and node.op == "x" and node.args[0] == x_index


def with_states(variables: list, graph) -> tuple[list, dict]:
    """``variables`` (value-reference order) with the continuous states and their derivatives;
    returns them and {derivative's position: its state's position}.  FMI 3's time stays last."""
    tail = [v for v in variables if v.kind == "time"]
    out = [v for v in variables if v.kind != "time"]
    where = {v.name: i for i, v in enumerate(out)}
    state_at = []
    for var in graph.knowns[:graph.n_states]:
        i = where.get(var.name)
        if i is not None and out[i].kind == "local" and _is_state(graph.trace, out[i].index, var.index):
            out[i] = _state_spec(var, out[i].description or f"continuous state {var.name}")
            state_at.append(i)
            continue
        if i is not None:  # a name taken by something else: the state's own, structured name
            block, rest = var.name.split(".", 1)
            var = replace(var, name=f"{block}.state.{rest}")
        out.append(_state_spec(var, f"continuous state {var.name}"))
        state_at.append(len(out) - 1)
    derivative_of = {}
    for k, i in enumerate(state_at):
        s = out[i]
        unit = "1/s" if s.unit in ("", "1") else f"{s.unit}/s"
        derivative_of[len(out)] = i
        out.append(interface.Spec(f"der({s.name})", "local", "continuous", None, unit,
                                  f"time derivative of {s.name}", "deriv", k))
    return out + tail, derivative_of


def state_positions(variables: list, graph) -> list[int]:
    """The positions of the continuous states' variables, in the derivative graph's order (the order
    of the FMU's continuous-state vector); none without Model Exchange."""
    at = {v.index: vr for vr, v in enumerate(variables) if v.kind == "state"}
    return [at[v.index] for v in graph.knowns[:graph.n_states] if v.index in at]


def c_tables(variables: list, graph, kind: str) -> str:
    """The lines of rf_fmu_vars.c that rf_me.c reads: interfaces, continuous states and the
    derivatives' row and column of every value reference."""
    names = {v.name: vr for vr, v in enumerate(variables)}
    ns = graph.n_states
    column = [-1] * len(variables)
    row = [-1] * len(variables)
    for k, vr in enumerate(state_positions(variables, graph)):
        column[vr] = k
    for j, var in enumerate(graph.knowns[ns:], start=ns):
        if var.name in names and variables[names[var.name]].kind in ("input", "param"):
            column[names[var.name]] = j
    for vr, v in enumerate(variables):
        if v.kind == "deriv":
            row[vr] = v.index
    for i, var in enumerate(graph.unknowns[ns:], start=ns):
        if var.name in names and variables[names[var.name]].kind == "output":
            row[names[var.name]] = i
    x_index = [v.index for v in graph.knowns[:ns]]

    def ints(xs):
        return ", ".join(map(str, xs or [0]))
    state_names = ", ".join('"' + v.name.replace('"', '\\"') + '"' for v in graph.knowns[:ns]) or '""'
    return "\n".join([
        f"const int RF_INTERFACES = {INTERFACES[kind]};",
        f"const int RF_NCS = {ns};",
        f"const int RF_CS_INDEX[] = {{{ints(x_index)}}};",
        f"const char *const RF_STATE_NAME[] = {{{state_names}}};",
        f"const int RF_VAR_COLUMN[] = {{{ints(column)}}};",
        f"const int RF_VAR_ROW[] = {{{ints(row)}}};", ""])


# ----------------------------------------------------------------------------- structure
def _reads_held_state(graph) -> list[bool]:
    """Per row of f: whether it reads a sampled block's (discrete) state."""
    continuous = {v.index for v in graph.knowns[:graph.n_states]}
    reach = ad.reached_leaves(dict(enumerate(graph.f)), "x")
    return [any(i not in continuous for i in reach[r]) for r in range(len(graph.f))]


def dependencies(variables: list, graph, layout) -> dict:
    """Position -> the positions it depends on (None: every known), for "outputs" and
    "derivatives" (continuous-time knowns: states and inputs) and "initial" (initialisation)."""
    ns, ni = graph.n_states, graph.n_inputs
    names = {v.name: vr for vr, v in enumerate(variables)}
    states = state_positions(variables, graph)
    col_vr = states + [names.get(v.name) for v in graph.knowns[ns:]]
    row_of = {}
    for vr, v in enumerate(variables):
        if v.kind == "deriv":
            row_of[vr] = v.index
    for i, var in enumerate(graph.unknowns[ns:], start=ns):
        if var.name in names and variables[names[var.name]].kind == "output":
            row_of[names[var.name]] = i

    def ct(r):  # continuous-time knowns: states and inputs
        return sorted(col_vr[c] for c in graph.sparsity[r] if c < ns + ni and col_vr[c] is not None)

    pose = _pose_of_states(layout, variables, states, graph)
    held = _reads_held_state(graph)
    initial = dict(interface.initial_dependencies(layout, variables))
    init_pos = {names[n]: sorted(names[d] for d in deps) for n, deps in initial.items()}
    for k, vr in enumerate(states):
        init_pos[vr] = pose[k]
    for vr, r in row_of.items():
        if variables[vr].kind != "deriv":
            continue
        if held[r]:
            init_pos[vr] = None
            continue
        deps = set()
        for c in graph.sparsity[r]:
            deps.update(pose[c] if c < ns else [col_vr[c]] if col_vr[c] is not None else [])
        init_pos[vr] = sorted(deps)
    outputs = {vr: ct(r) for vr, r in row_of.items() if variables[vr].kind == "output"}
    derivs = {vr: ct(r) for vr, r in row_of.items() if variables[vr].kind == "deriv"}
    return {"outputs": outputs, "derivatives": derivs, "initial": init_pos}


def _pose_of_states(layout, variables, states, graph) -> list[list[int]]:
    """Per continuous state: the positions of the initial pose keys that set it at initialisation."""
    body = interface.rigid_body(layout)
    where = {v.name: vr for vr, v in enumerate(variables)}
    out = []
    for var in graph.knowns[:graph.n_states]:
        keys = []
        for sname, ks in interface.POSE_STATES.items():
            if body is None or (body, sname) not in layout.state_offset:
                continue
            off = layout.state_offset[(body, sname)]
            size = 4 if sname == "q" else 3
            if off <= var.index < off + size:
                keys = list(ks) if sname == "q" else [ks[var.index - off]]
        out.append(sorted(where[f"initial.{k}"] for k in keys if f"initial.{k}" in where))
    return out


def model_structure(root: Element, fmi: int, variables: list, deps: dict, derivative_of: dict) -> Element:
    """ModelStructure of an FMU with Model Exchange: Outputs, Derivatives (FMI 3:
    ContinuousStateDerivative) and InitialUnknowns, each sorted by position."""
    ms = SubElement(root, "ModelStructure")

    def ref(vr):
        return str(vr + 1) if fmi == 2 else str(vr)  # FMI 2: 1-based index; FMI 3: value reference

    def unknown(parent, tag, vr, on, kinds=True):
        a = {("index" if fmi == 2 else "valueReference"): ref(vr)}
        if on is not None:
            a["dependencies"] = " ".join(ref(d) for d in on)
            if kinds:
                a["dependenciesKind"] = " ".join("dependent" for _ in on)
        SubElement(parent, tag, a)

    groups = [("Outputs", "Output", deps["outputs"], True), ("Derivatives", "ContinuousStateDerivative",
              deps["derivatives"], True), ("InitialUnknowns", "InitialUnknown", deps["initial"], False)]
    for tag2, tag3, table, kinds in groups:
        if not table:
            continue
        parent = SubElement(ms, tag2) if fmi == 2 else ms
        for vr in sorted(table):
            unknown(parent, "Unknown" if fmi == 2 else tag3, vr, table[vr], kinds)
    return ms
