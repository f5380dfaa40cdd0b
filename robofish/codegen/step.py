"""One fixed RK4 step as one expression graph: the derivative graph at each of the four stage
states, the RK4 combination and the unit-norm renormalisation, exactly as
:func:`robofish.integrators.advance` computes them (same operations, same order).

Written as one straight-line function, a step keeps its stage states in registers instead of
storing and reloading them between four calls, the processor can start a stage's early parts (the
oscillators, which do not wait for the body) while the previous stage finishes, and the packer
(:mod:`robofish.codegen.slp`) can pack the stage updates of vector states too.  A diagram above
:data:`FUSED_STEP_MAX_NODES` is stepped by stage calls instead (:func:`fused_step`)."""
from __future__ import annotations

from dataclasses import dataclass, field

from .c_emit import ordered_nodes
from .trace import LEAVES, Expr, extending, leaf, node


#: a derivative graph of more nodes than this (one fish has about 630, two 1260) is stepped by four
#: calls of one stage function, not as one fused RK4 graph: gcc's time grows with the function it
#: allocates registers for, and for such diagrams the build is most of a first run (the school's fused
#: step: about 1.5 s of gcc; its stage: a quarter of it); the stage calls cost little of the speed
FUSED_STEP_MAX_NODES = 1000


def fused_step(trace) -> bool:
    """Whether the generators write the whole step as one graph (:func:`rk4_step`), else as four
    calls of the derivatives' function, combined as :func:`robofish.integrators.advance` does."""
    return len(ordered_nodes([v for v in trace.derivs.values() if isinstance(v, Expr)])) <= FUSED_STEP_MAX_NODES


def staged_step_c(call: str, size: str, element: str, unit_norm, lane_loop: str = "") -> str:
    """C statements of one RK4 step of h from t by four stage calls, in the operations and order of
    :func:`robofish.integrators.advance` (and of :func:`rk4_step`'s graph): ``call`` is a stage call
    formatted with ``t``, ``x`` and ``k``; arrays k1..k4, xs, xt of ``size`` doubles and x, t, h are
    in scope; the new state is left in xt, renormalised where ``unit_norm`` says, its element i
    written as ``element`` (formatted with ``i``, inside ``lane_loop``, a C loop header, if given)."""
    lines = [f"    {call.format(t='t', x='x', k='k1')};"]
    for prev, k, t, scale in (("k1", "k2", "t + 0.5 * h", "0.5 * h"), ("k2", "k3", "t + 0.5 * h", "0.5 * h"),
                              ("k3", "k4", "t + h", "h")):
        lines += [f"    for (int j = 0; j < {size}; ++j) xs[j] = x[j] + {scale} * {prev}[j];",
                  f"    {call.format(t=t, x='xs', k=k)};"]
    lines.append(f"    for (int j = 0; j < {size}; ++j) xt[j] = x[j] + (h / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);")
    e = element.format(i="i")
    for off, n in unit_norm:
        lines += [f"    {lane_loop}{{", "        double nrm = 0.0;",
                  f"        for (int i = {off}; i < {off + n}; ++i) nrm += {e} * {e};", "        nrm = sqrt(nrm);",
                  f"        for (int i = {off}; i < {off + n}; ++i) {e} /= nrm;", "    }"]
    return "\n".join(lines) + "\n"


@dataclass
class StepGraph:
    new_state: list                                   # x index -> node, after renormalisation
    stages: list = field(default_factory=list)        # per stage: old node id -> node at that stage
    stage_states: list = field(default_factory=list)  # the states of stages 2-4 and the new state


def at_state(roots: dict, state, t, memo: dict) -> dict:
    """``roots`` with the leaves x[i] replaced by ``state[i]`` and t by ``t`` (``memo``: old id -> new)."""
    def sub(a):
        if not isinstance(a, Expr):
            return a
        if a.op == "x":
            return state[a.args[0]]
        if a.op == "t":
            return t
        if a.op in LEAVES:
            return a
        return memo[a.id]

    for n in ordered_nodes(list(roots.values())):
        memo[n.id] = node(n.op, *[sub(a) for a in n.args])
    return {k: sub(v) for k, v in roots.items()}


def rk4_step(layout, trace) -> StepGraph:
    """The step from leaves x[i], t and h (see the module docstring)."""
    nx = layout.x_size
    with extending(trace):
        x = [leaf("x", i) for i in range(nx)]
        t, h = leaf("t"), leaf("h")
        half = node("mul", 0.5, h)
        g = StepGraph(new_state=[])
        memo = [{} for _ in range(4)]
        t_half, t_end = node("add", t, half), node("add", t, h)
        k1 = at_state(trace.derivs, x, t, memo[0])
        x2 = [node("add", x[i], node("mul", half, k1[i])) for i in range(nx)]
        k2 = at_state(trace.derivs, x2, t_half, memo[1])
        x3 = [node("add", x[i], node("mul", half, k2[i])) for i in range(nx)]
        k3 = at_state(trace.derivs, x3, t_half, memo[2])
        x4 = [node("add", x[i], node("mul", h, k3[i])) for i in range(nx)]
        k4 = at_state(trace.derivs, x4, t_end, memo[3])
        sixth = node("div", h, 6.0)
        xn = [node("add", x[i], node("mul", sixth, node("add", node("add", node("add", k1[i], node("mul", 2.0, k2[i])),
                                                                           node("mul", 2.0, k3[i])), k4[i])))
              for i in range(nx)]
        for off, size in layout.unit_norm:
            nrm = 0.0
            for i in range(off, off + size):
                nrm = node("add", nrm, node("mul", xn[i], xn[i]))
            nrm = node("sqrt", nrm)
            for i in range(off, off + size):
                xn[i] = node("div", xn[i], nrm)
    g.new_state, g.stages, g.stage_states = xn, memo, [x2, x3, x4, xn]
    return g
