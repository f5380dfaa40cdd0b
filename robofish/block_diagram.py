"""A block diagram drawn as people draw them: layered left to right (Sugiyama's method: layers,
dummy points on long edges, barycentre ordering), system inputs in declaration order on the left,
every wire labelled with its ports, feedback wires in their own lanes below the blocks, so that no
wire runs through a block.

:func:`layered_positions` is the layout alone (what a drawing that groups blocks can reuse);
:func:`draw_block_diagram` renders it with matplotlib.
"""
from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import networkx as nx


@dataclass
class Wire:
    """Every connection from one block (or system input) to another, with their port labels."""

    source: str
    dest: str
    labels: list = field(default_factory=list)
    path: list = field(default_factory=list)   # the points it passes through, source to dest
    feedback: bool = False                      # runs right to left (a state fed back)
    lane: int = -1                              # a feedback wire's lane below the diagram (0: the nearest)


@dataclass
class Placement:
    layer: dict            # node -> layer index (0: the system inputs)
    pos: dict              # node -> (x, y): x the layer, y the slot (0 at the top, growing downwards)
    wires: list            # [Wire]
    inputs: list           # the system inputs' nodes, in declaration order
    height: int = 1        # slots in the tallest layer (dummy points of long wires included)


def _ref(ref) -> str:
    return ref.port + (f"[{ref.start}]" if ref.start is not None and ref.stop == ref.start + 1 else
                       f"[{ref.start}:{ref.stop}]" if ref.start is not None else "")


def _wires(layout) -> tuple[list, list]:
    d = layout.diagram
    grouped: dict = {}
    for c in d.connections:
        src, dst = _ref(c.source), _ref(c.dest)
        grouped.setdefault((c.source.block, c.dest.block), []).append(src if src == dst else f"{src} → {dst}")
    inputs = []
    for name, si in d.inputs.items():
        node = f"[{name}]"
        inputs.append(node)
        grouped.setdefault((node, si.to.block), []).append(_ref(si.to))
    return [Wire(s, t, labels) for (s, t), labels in grouped.items()], inputs


def signal_flow(layout) -> nx.DiGraph:
    """The block graph read as signal flow, made acyclic where the diagram loops through a state:
    wires into a continuous-state block's inputs that do not feed through are cut (the fed-back
    loop of a plant, e.g. the forces into the rigid body), so sensors, estimators and controllers
    line up after the plant; if loops remain (among sampled blocks), every wire that does not feed
    through is cut (the direct-feedthrough graph, acyclic by the scheduler's check)."""
    def through(c, cut_all):
        b = layout.blocks[c.dest.block]
        if any(b.feeds_through(o.name, c.dest.port) for o in b.outputs):
            return True
        return not cut_all and not b.states

    for cut_all in (False, True):
        g = nx.DiGraph()
        g.add_nodes_from(layout.blocks)
        g.add_edges_from((c.source.block, c.dest.block) for c in layout.diagram.connections
                         if c.source.block != c.dest.block and through(c, cut_all))
        if nx.is_directed_acyclic_graph(g):
            return g
    return layout.feedthrough_graph  # pragma: no cover - the same graph as the last try


def layered_positions(layout, sweeps: int = 8) -> Placement:
    """Layers by the longest path in the signal flow (:func:`signal_flow`: left to right as the
    signals go, the evaluation order for the plant),
    dummy points where a wire spans several layers, then barycentre sweeps to reduce crossings; the
    inputs keep their declaration order."""
    wires, inputs = _wires(layout)
    layer = {n: 0 for n in inputs}
    flow = signal_flow(layout)
    for b in nx.topological_sort(flow):
        layer[b] = 1 + max((layer[p] for p in flow.predecessors(b)), default=0)
    columns: dict = defaultdict(list)
    for n in inputs:
        columns[0].append(n)
    for b in layout.blocks:  # declaration order first: a stable start for the sweeps
        columns[layer[b]].append(b)
    chains = []  # per wire: the nodes it passes, left to right
    for k, w in enumerate(wires):
        a, b = layer[w.source], layer[w.dest]
        w.feedback = b <= a
        if w.feedback:  # drawn in a lane below the blocks: no slots, and no pull on the ordering
            chains.append([w.source, w.dest])
            continue
        span = range(a + 1, b)
        dummies = [f"·{k}·{i}" for i in span]
        for i, dn in zip(span, dummies):
            layer[dn] = i
            columns[i].append(dn)
        chains.append([w.source, *dummies, w.dest])
    neighbours: dict = defaultdict(lambda: ([], []))  # node -> (left neighbours, right neighbours)
    for w, chain in zip(wires, chains):
        for u, v in zip(chain, chain[1:]):
            if not w.feedback:
                neighbours[v][0].append(u)
                neighbours[u][1].append(v)
    slot = {n: float(i) for col in columns.values() for i, n in enumerate(col)}
    order = sorted(columns)
    for sweep in range(sweeps):
        left_to_right = sweep % 2 == 0
        for i in order if left_to_right else reversed(order):
            if i == 0:
                continue  # the inputs stay in declaration order
            col = columns[i]
            side = 0 if left_to_right else 1

            def bary(n):
                ns = neighbours[n][side]
                return sum(slot[m] for m in ns) / len(ns) if ns else slot[n]
            col.sort(key=bary)
            for j, n in enumerate(col):
                slot[n] = float(j)
    height = max(len(c) for c in columns.values())
    pos = {}
    for i, col in columns.items():
        top = (height - len(col)) / 2  # centred columns
        for j, n in enumerate(col):
            pos[n] = (float(i), top + j)
    for w, chain in zip(wires, chains):
        w.path = [pos[n] for n in chain]
    # feedback lanes: the widest loop outermost, so that loops nest instead of crossing
    back = sorted((w for w in wires if w.feedback), key=lambda w: layer[w.source] - layer[w.dest])
    for k, w in enumerate(back):
        w.lane = k
    return Placement(layer={n: layer[n] for n in pos if not n.startswith("·")},
                     pos={n: p for n, p in pos.items() if not n.startswith("·")}, wires=wires, inputs=inputs,
                     height=height)


def _label(w: Wire) -> str:
    text = ", ".join(w.labels)
    return text if len(text) <= 26 else "\n".join(w.labels)


def _ends(pl: Placement, half_h: dict) -> dict:
    """Where each wire leaves its source and enters its destination: the ends spread over the box's
    right and left edges, ordered by the other end's height so that they do not cross at the box."""
    outs, ins = defaultdict(list), defaultdict(list)
    for w in pl.wires:
        outs[w.source].append(w)
        ins[w.dest].append(w)
    ends = {}
    for table, key, side in ((outs, lambda w: w.path[1][1] if len(w.path) > 1 else 0, 0),
                             (ins, lambda w: w.path[-2][1] if len(w.path) > 1 else 0, 1)):
        for node, ws in table.items():
            ws.sort(key=key)
            n, h = len(ws), half_h[node]
            for k, w in enumerate(ws):
                ends[(id(w), side)] = pl.pos[node][1] + (k - (n - 1) / 2) * (2 * h / max(n, 1)) * 0.9
    return ends


def _route(w: Wire, pl: Placement, half_w: dict, hw: float, ends: dict, bottom: float):
    """The wire as Bézier pieces with horizontal tangents: out of the source's right edge, straight
    through each dummy slot (a corridor where no block is), into the destination's left edge; a
    feedback wire turns back through its slots, right to left."""
    from matplotlib.path import Path as MPath

    (xs, _), (xd, _) = pl.pos[w.source], pl.pos[w.dest]
    ys, yd = ends[(id(w), 0)], ends[(id(w), 1)]
    start, end = (xs + half_w[w.source], ys), (xd - half_w[w.dest], yd)
    inner = w.path[1:-1]
    verts, codes = [start], [MPath.MOVETO]

    def curve(p, q, bulge=None):
        dx = bulge if bulge is not None else (q[0] - p[0]) / 2
        verts.extend([(p[0] + dx, p[1]), (q[0] - dx, q[1]), q])
        codes.extend([MPath.CURVE4] * 3)

    def line(q):
        verts.append(q)
        codes.append(MPath.LINETO)

    if not w.feedback:
        here = start
        for x, y in inner:
            curve(here, (x - hw, y))
            line((x + hw, y))
            here = (x + hw, y)
        curve(here, end)
        return verts, codes
    # feedback: down beside the source into its lane below every block, left, up beside the destination
    gap = 0.07 + 0.025 * w.lane
    lane_y = bottom + 0.3 + 0.18 * w.lane
    for p in ((start[0] + gap, ys), (start[0] + gap, lane_y), (end[0] - gap, lane_y), (end[0] - gap, yd), end):
        line(p)
    return verts, codes


def draw_block_diagram(layout, path, title: str | None = None) -> None:
    """The block diagram of ``layout`` as a PNG: blocks as boxes (name and type), inputs as tags,
    wires labelled with their ports where they enter, feedback wires dashed."""
    from matplotlib.patches import FancyBboxPatch, PathPatch
    from matplotlib.path import Path as MPath

    from .plots import new_figure, save_figure

    pl = layered_positions(layout)
    n_layers = 1 + max(pl.layer.values())
    height = pl.height
    lanes = 1 + max((w.lane for w in pl.wires), default=-1)
    depth = height - 0.5 + (0.3 + 0.18 * lanes if lanes else 0)
    fig = new_figure((min(2.8 * n_layers + 0.5, 40), 1.2 * depth + 1.5))
    ax = fig.add_subplot(111)
    bw, iw, hw = 0.21, 0.17, 0.21  # half widths: block, input tag, dummy corridor (data units)
    n_in = defaultdict(int)
    n_out = defaultdict(int)
    for w in pl.wires:
        n_in[w.dest] += 1
        n_out[w.source] += 1
    half_w = {n: iw if n in pl.inputs else bw for n in pl.pos}
    half_h = {n: 0.16 if n in pl.inputs else min(0.44, max(0.27, 0.075 * max(n_in[n], n_out[n]))) for n in pl.pos}
    ends = _ends(pl, half_h)
    for w in pl.wires:
        verts, codes = _route(w, pl, half_w, hw, ends, bottom=height - 0.5)
        color = "#b5651d" if w.feedback else "#3a5a80"
        ax.add_patch(PathPatch(MPath(verts, codes), fill=False, lw=0.9, ls=(0, (4, 2)) if w.feedback else "-",
                               color=color, zorder=1))
        (x1, y1) = verts[-1]
        ax.annotate("", xy=(x1, y1), xytext=(x1 - 0.03, y1), zorder=2,
                    arrowprops=dict(arrowstyle="-|>,head_length=0.5,head_width=0.25", color=color, lw=0.9))
        ax.text(x1 - 0.035, y1 - 0.012, _label(w), fontsize=6, color=color, ha="right", va="bottom", zorder=3,
                linespacing=0.95, bbox=dict(boxstyle="square,pad=0.05", fc="white", ec="none", alpha=0.75))
    for n, (x, y) in pl.pos.items():
        h = half_h[n]
        if n in pl.inputs:
            si = layout.diagram.inputs[n[1:-1]]
            ax.add_patch(FancyBboxPatch((x - iw, y - h), 2 * iw, 2 * h, boxstyle="round,pad=0,rounding_size=0.05",
                                        fc="#fde9c8", ec="#b5651d", lw=1, zorder=4))
            ax.text(x, y, f"{n[1:-1]} [{si.unit}]", ha="center", va="center", fontsize=8, zorder=5)
        else:
            b = layout.blocks[n]
            ax.add_patch(FancyBboxPatch((x - bw, y - h), 2 * bw, 2 * h, boxstyle="round,pad=0,rounding_size=0.03",
                                        fc="#dde8f4", ec="#3a5a80", lw=1.2, zorder=4))
            ax.text(x, y - 0.07, n, ha="center", va="center", fontsize=9, weight="bold", zorder=5)
            ax.text(x, y + 0.1, type(b).__name__, ha="center", va="center", fontsize=6.5, color="0.3", zorder=5)
    ax.set_xlim(-0.45, n_layers - 0.4)
    ax.set_ylim(depth + 0.1, -0.75)  # slot 0 at the top
    ax.axis("off")
    ax.text(0, -0.6, "system inputs", fontsize=8, color="#b5651d", ha="center", va="center")
    ax.set_title(title or f"{layout.diagram.name}: signals flow left to right, wires named by port; "
                          "dashed: fed back through a state", fontsize=10)
    save_figure(fig, path, dpi=100)
