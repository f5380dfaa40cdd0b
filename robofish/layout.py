"""A checked diagram laid out in flat per-member vectors: where every port, state and parameter lives,
the system inputs' columns, the evaluation order (a topological sort of the feedthrough graph) and the glue source
that calls the block kernels in that order.  The backends (:mod:`robofish.backends`) run it."""
from __future__ import annotations


import numpy as np

from . import units
from .diagram import Diagram, Ref
from .errors import AlgebraicLoopError, AssemblyError
from .framework import Block, KernelError

#: the kernels' namedtuple arguments, in call order: states, inputs, parameters, outputs, derivatives
ARG_KINDS = ("x", "u", "p", "y", "dx")


def _block_order(blocks: list[str], edges) -> list[str] | None:
    """Block-level order: A before B if an output of A feeds (through B) an output of B; among the
    blocks ready at once, the first declared first (networkx's lexicographical_topological_sort with
    the declaration index as key, without importing networkx).  None if the blocks form a loop."""
    import heapq

    index = {b: i for i, b in enumerate(blocks)}
    succ: dict = {b: [] for b in blocks}
    indeg = dict.fromkeys(blocks, 0)
    for u, v in edges:
        succ[u].append(v)
        indeg[v] += 1
    ready = [(index[b], b) for b in blocks if indeg[b] == 0]
    heapq.heapify(ready)
    order = []
    while ready:
        _, b = heapq.heappop(ready)
        order.append(b)
        for v in succ[b]:
            indeg[v] -= 1
            if indeg[v] == 0:
                heapq.heappush(ready, (index[v], v))
    return order if len(order) == len(blocks) else None


class Layout:
    """A checked diagram laid out in flat per-member vectors, with its evaluation order and glue.

    Per batch member: ``y`` (signals: system inputs first, then every block output), ``x`` (all
    states; discrete states have zero derivative), ``par`` (all parameters).  Batched arrays are
    (N, size) with the batch axis leading.
    """

    def __init__(self, diagram: Diagram):
        self.diagram = d = diagram
        self.blocks = d.blocks
        self.unconnected = self._leave_unconnected()
        # ---- signals: system inputs (grouped by the port they feed), then block outputs
        self.y_size = 0
        self.input_index: dict[str, int] = {}
        self.input_scale: dict[str, float] = {}
        self._input_ports: dict[tuple[str, str], int] = {}  # port fed by system inputs -> y offset
        for name, si in d.inputs.items():
            block, port, start, stop = d._port(si.to, "input", si.where)
            if stop - start != 1:
                raise AssemblyError(f"{si.where}system input '{name}' is a scalar; {si.to} has {stop - start} elements")
            s = units.scale(si.unit, port.unit)
            if s is None:
                raise AssemblyError(f"{si.where}system input '{name}' [{si.unit}] cannot feed "
                                    f"{si.to.block}.{si.to.port} [{port.unit}]: unit mismatch")
            key = (si.to.block, si.to.port)
            if key not in self._input_ports:
                self._input_ports[key] = self.y_size
                self.y_size += port.size
            self.input_index[name] = self._input_ports[key] + start
            self.input_scale[name] = s
        # the one column-to-offset map: column j of a simulator's inputs U is system input
        # input_names[j] (declaration order), and it feeds signal y[input_offset[j]] * input_gain[j]
        self.input_names: list[str] = list(d.inputs)
        self.input_column: dict[str, int] = {n: j for j, n in enumerate(self.input_names)}
        self.input_offset = np.array([self.input_index[n] for n in self.input_names], dtype=np.int64)
        self.input_gain = np.array([self.input_scale[n] for n in self.input_names], dtype=float)
        self.out_offset: dict[tuple[str, str], int] = {}
        for bname, b in d.blocks.items():
            for p in b.outputs:
                self.out_offset[(bname, p.name)] = self.y_size
                self.y_size += p.size
        # ---- states and parameters
        self.x_size = 0
        self.state_offset: dict[tuple[str, str], int] = {}
        self.continuous = []  # (offset, size)
        self.unit_norm = []
        self.discrete_blocks = []
        for bname, b in d.blocks.items():
            for s in b.states:
                self.state_offset[(bname, s.name)] = self.x_size
                self.continuous.append((self.x_size, s.size))
                if s.unit_norm:
                    self.unit_norm.append((self.x_size, s.size))
                self.x_size += s.size
            for s in b.discrete_states:
                self.state_offset[(bname, s.name)] = self.x_size
                self.x_size += s.size
            if b.sample is not None:
                self.discrete_blocks.append(bname)
        self.par_size = 0
        self.par_offset: dict[tuple[str, str], int] = {}
        for bname, b in d.blocks.items():
            for p in b.params:
                self.par_offset[(bname, p.name)] = self.par_size
                self.par_size += p.size
        #: the parameter indices of every switch (a parameter with ``choices``: fixed during a run)
        self.switch_index = np.array([self.par_offset[(bname, p.name)] + i for bname, b in d.blocks.items()
                                      for p in b.params if p.choices for i in range(p.size)], dtype=np.int64)
        #: 'block.param' -> the parameters bound to it [('block.param', start, stop)], resolved once
        self.followers: dict[str, list] = {}
        for (bname, pname), (ref, _) in d.bindings.items():
            self.followers.setdefault(f"{ref.block}.{ref.port}", []).append((f"{bname}.{pname}", ref.start, ref.stop))
        self._wire()
        self.order = self._order()
        self.source = self._glue_source()
        self._numpy_glue = None

    # ----------------------------------------------------------------------------- wiring
    def _leave_unconnected(self) -> dict:
        """Inputs a block lets stay unconnected (``optional_inputs``) that nothing feeds stop being
        ports (``leave_unconnected``); returns {(block, input): the value it keeps}."""
        d = self.diagram
        fed = {(c.dest.block, c.dest.port) for c in d.connections} | {(si.to.block, si.to.port)
                                                                       for si in d.inputs.values()}
        for bname, b in d.blocks.items():
            optional = b.optional_inputs() if hasattr(b, "optional_inputs") else {}
            loose = [n for n in optional if (bname, n) not in fed and b.port("input", n) is not None]
            if loose:
                b.leave_unconnected(loose)
        return {(bname, n): v for bname, b in d.blocks.items() for n, v in getattr(b, "unconnected", {}).items()}

    def _wire(self):
        d = self.diagram
        # input (block, port) -> (y offset of the source, where)
        self.in_source: dict[tuple[str, str], int] = {}
        fed: dict[tuple[str, str], str] = {}
        by_element: dict[int, str] = {}
        for name, si in d.inputs.items():
            i = self.input_index[name]
            if i in by_element:
                raise AssemblyError(f"{si.where}input {si.to} is fed twice (system inputs "
                                    f"'{by_element[i]}' and '{name}')")
            by_element[i] = name
        for key, off in self._input_ports.items():
            size = self.blocks[key[0]].port("input", key[1]).size
            missing = [e for e in range(size) if off + e not in by_element]
            if missing:
                raise AssemblyError(f"input {key[0]}.{key[1]}[{missing[0]}] is not fed by any system input "
                                    f"(a port fed by system inputs needs all its elements)")
            fed[key] = "system inputs " + ", ".join(by_element[off + e] for e in range(size))
            self.in_source[key] = off
        for c in d.connections:
            sb, sp, s0, s1 = d._port(c.source, "output", c.where)
            db, dp, d0, d1 = d._port(c.dest, "input", c.where)
            if c.dest.start is not None and (d0, d1) != (0, dp.size):
                raise AssemblyError(f"{c.where}{c.dest}: connect whole input ports (select elements on the source)")
            if s1 - s0 != dp.size:
                raise AssemblyError(f"{c.where}size mismatch: {c.source} has {s1 - s0} element(s), "
                                    f"{c.dest.block}.{c.dest.port} needs {dp.size}")
            if not units.interchangeable(sp.unit, dp.unit):
                raise AssemblyError(f"{c.where}unit mismatch: {c.source} is [{sp.unit}], "
                                    f"{c.dest.block}.{c.dest.port} is [{dp.unit}]")
            key = (c.dest.block, c.dest.port)
            if key in fed:
                raise AssemblyError(f"{c.where}input {c.dest.block}.{c.dest.port} is connected twice "
                                    f"(also from {fed[key]})")
            fed[key] = f"{c.source} {c.where}".strip()
            self.in_source[key] = self.out_offset[(c.source.block, c.source.port)] + s0
        for bname, b in d.blocks.items():
            for p in b.inputs:
                if (bname, p.name) not in self.in_source:
                    w = d.where.get(bname, "")
                    raise AssemblyError(f"{w}input {bname}.{p.name} is not connected")
        self.channels: dict[str, tuple[int, float]] = {}
        for name, so in d.outputs.items():
            b, port, s0, s1 = d._port(so.source, "output", so.where)
            if s1 - s0 != 1:
                raise AssemblyError(f"{so.where}output channel '{name}' must select one element of {so.source}")
            sc = units.scale(port.unit, so.unit)
            if sc is None:
                raise AssemblyError(f"{so.where}output channel '{name}' [{so.unit}] cannot show "
                                    f"{so.source} [{port.unit}]: unit mismatch")
            self.channels[name] = (self.out_offset[(so.source.block, so.source.port)] + s0, sc)

    @property
    def feedthrough_graph(self) -> "nx.DiGraph":  # noqa: F821
        """Block-level direct-feedthrough graph: A -> B where an output of A feeds an output of B."""
        import networkx as nx

        bg = nx.DiGraph()
        bg.add_nodes_from(self.blocks)
        bg.add_edges_from(self._feedthrough_edges())
        return bg

    def _feedthrough_edges(self) -> list[tuple[str, str]]:
        edges = []
        for c in self.diagram.connections:
            dst = self.blocks[c.dest.block]
            if any(dst.feeds_through(o.name, c.dest.port) for o in dst.outputs):
                edges.append((c.source.block, c.dest.block))
        return edges

    def _order(self) -> list[str]:
        order = _block_order(list(self.blocks), self._feedthrough_edges())
        if order is not None:  # no loop between blocks, so none between ports either
            return order
        import networkx as nx  # only to find and name the loop

        g = self.diagram.graph()
        try:
            cycle = nx.find_cycle(g)
        except nx.NetworkXNoCycle:
            cycle = None
        if cycle:
            path = [u for u, v in cycle] + [cycle[0][0]]
            wheres = [c.where for c in self.diagram.connections
                      if f"{c.source.block}.{c.source.port}" in path and f"{c.dest.block}.{c.dest.port}" in path]
            at = f"{wheres[0]}" if wheres else ""
            raise AlgebraicLoopError(f"{at}algebraic loop: {' -> '.join(path)}")
        bg = self.feedthrough_graph
        try:
            return list(nx.lexicographical_topological_sort(bg, key=list(self.blocks).index))
        except nx.NetworkXUnfeasible:
            cycle = nx.find_cycle(bg)
            raise AlgebraicLoopError("algebraic loop between blocks (split the block's outputs): "
                                     + " -> ".join([u for u, v in cycle] + [cycle[0][0]])) from None

    # ------------------------------------------------------------------- kernel arguments
    def kernel_fields(self, bname: str) -> dict:
        """Per kernel argument kind (:data:`ARG_KINDS`): its fields as (name, array, offset, size, scalar),
        ``array`` one of ``x``, ``y``, ``par``, ``dx`` (the per-member vectors)."""
        cache = self.__dict__.setdefault("_kernel_fields", {})  # offsets are fixed once laid out
        if bname not in cache:
            cache[bname] = self._kernel_fields_of(bname)
        return cache[bname]

    def _kernel_fields_of(self, bname: str) -> dict:
        b = self.blocks[bname]
        so, po = self.state_offset, self.par_offset
        return {
            "x": [(s.name, "x", so[(bname, s.name)], s.size, False) for s in tuple(b.states) + tuple(b.discrete_states)],
            "u": [(q.name, "y", self.in_source[(bname, q.name)], q.size, q.scalar) for q in b.inputs],
            "p": [(q.name, "par", po[(bname, q.name)], q.size, q.scalar) for q in b.params],
            "y": [(q.name, "y", self.out_offset[(bname, q.name)], q.size, False) for q in b.outputs],
            "dx": [(s.name, "dx", so[(bname, s.name)], s.size, False) for s in b.states],
        }

    def kernel_args(self, bname: str, view, kinds=ARG_KINDS) -> tuple:
        """The one builder of a block's kernel arguments: the namedtuples of ``kinds``, each field
        ``view(array, offset, size, scalar, name)`` -- source text for the glue, array views for the
        numpy path and the simulator, symbolic vectors for the tracer.  An argument without fields is
        the namedtuple of one placeholder 0.0 (numba needs a value)."""
        types = dict(zip(ARG_KINDS, self.blocks[bname].tuple_types()))
        fields = self.kernel_fields(bname)
        return tuple(types[k](*[view(arr, off, size, scalar, name) for name, arr, off, size, scalar in fields[k]])
                     if fields[k] else types[k](0.0) for k in kinds)

    def block_views(self, bname: str, arrays: dict, kinds=("x", "u", "p", "y")) -> tuple:
        """A block's kernel arguments over a batch: ``arrays`` {"x", "y", "par", "dx"} transposed,
        (size, N); a scalar field is one row."""
        return self.kernel_args(bname, lambda arr, off, size, scalar, name: arrays[arr][off] if scalar
                                else arrays[arr][off:off + size], kinds)

    # -------------------------------------------------------------------------------- glue
    def _call_text(self, bname: str) -> tuple:
        """Source text of the namedtuple arguments (x, u, p, y, dx) of one block's kernel call."""
        def text(arr, off, size, scalar, name):
            return f"{arr}[{off}]" if scalar else f"{arr}[{off}:{off + size}]"
        args = self.kernel_args(bname, text)
        return tuple(f"{self._tname(bname, k)}({', '.join(map(str, a))})" for k, a in zip(ARG_KINDS, args))

    @staticmethod
    def _tname(bname: str, kind: str) -> str:
        return f"_{bname.replace('.', '__')}_{kind}"  # a component's blocks: fish2.body -> fish2__body

    def _glue_source(self) -> str:
        out, der = [], []
        for bname in self.order:
            b = self.blocks[bname]
            x, u, p, y, dx = self._call_text(bname)
            if b.outputs and self.kernel(bname, "output") is not None:
                out.append(f"    {self.kernel_name(bname, 'output')}(t, {x}, {u}, {p}, {y})  # {bname}")
            if b.states and self.kernel(bname, "derivative") is not None:
                der.append(f"    {self.kernel_name(bname, 'derivative')}(t, {x}, {u}, {p}, {dx})  # {bname}")
        zero = [f"    for i in range({o}, {o + s.size}):\n        dx[i] = 0.0 * x[i]  # discrete: held"
                for bname, b in self.blocks.items() for s in b.discrete_states
                for o in [self.state_offset[(bname, s.name)]]]
        return ("# generated by robofish.layout: the evaluation order of diagram "
                f"{self.diagram.name!r}\n"
                "def outputs(t, x, y, par):\n" + ("\n".join(out) or "    pass") + "\n\n\n"
                "def rhs(t, x, y, par, dx):\n    outputs(t, x, y, par)\n"
                + ("\n".join(der + zero) or "    pass") + "\n")

    def kernel(self, bname: str, kind: str):
        """Block ``bname``'s ``output`` / ``derivative`` / ``update`` kernel as every backend runs it
        (:meth:`Block.kernel`), None when it has none; what cannot be lowered is an AssemblyError
        naming the block and the kernel."""
        try:
            return self.blocks[bname].kernel(kind)
        except KernelError as e:
            raise AssemblyError(f"block {bname} ({type(self.blocks[bname]).__name__}), kernel {kind}: {e}") from None

    def kernel_name(self, bname: str, kind: str) -> str:
        """The glue's name of a block type's ``output`` / ``derivative`` kernel (with the state output
        ports it copies: they may differ between two structures of one type)."""
        b = self.blocks[bname]
        copies = b.state_outputs() if kind == "output" else ()
        return f"_{kind}_{type(b).__name__}" + "".join(f"__{q}" if q == s_ else f"__{q}_{s_}" for q, s_ in copies)

    def glue_namespace(self, wrap=lambda fn: fn) -> dict:
        """What the glue source refers to: the namedtuple types and the kernels (each ``wrap(fn)``)."""
        ns = {}
        for bname, b in self.blocks.items():
            for kind_, t in zip(ARG_KINDS, b.tuple_types()):
                ns[self._tname(bname, kind_)] = t
            for kind in ("output", "derivative"):
                fn = self.kernel(bname, kind)
                if fn is not None:
                    ns[self.kernel_name(bname, kind)] = wrap(fn)
        return ns

    def glue(self):
        """(outputs, rhs): the glue as Python over batched, transposed arrays (the numpy path; the
        numba backend compiles the same source, robofish.backends.numba_glue)."""
        if self._numpy_glue is None:
            ns = self.glue_namespace()
            exec(compile(self.source, f"<glue {self.diagram.name}>", "exec"), ns)
            self._numpy_glue = (ns["outputs"], ns["rhs"])
        return self._numpy_glue

    # ------------------------------------------------------------------------- defaults
    def _remembered(self, what: str, values: dict, build) -> np.ndarray:
        """A copy of ``build()``, rebuilt only when the diagram's ``values`` bind other objects (every
        Simulator and reset asks; the default vectors cost more than a short run's own setup)."""
        key = tuple((k, id(v)) for k, v in values.items())
        memo = self.__dict__.setdefault("_defaults", {})
        hit = memo.get(what)
        if hit is None or hit[0] != key:
            # the values are kept with their ids, so that no new value can take a cached one's id
            hit = memo[what] = (key, build(), tuple(values.values()))
        return hit[1].copy()

    def default_params(self) -> np.ndarray:
        def build():
            par = np.zeros(self.par_size)
            for (bname, pname), off in self.par_offset.items():
                decl = self.blocks[bname].param(pname)
                par[off:off + decl.size] = self.diagram.param_values.get((bname, pname), decl.default)
            return par
        return self._remembered("par", self.diagram.param_values, build)

    def initial_state(self) -> np.ndarray:
        def build():
            x = np.zeros(self.x_size)
            for (bname, sname), off in self.state_offset.items():
                b = self.blocks[bname]
                decl = next(s for s in tuple(b.states) + tuple(b.discrete_states) if s.name == sname)
                x[off:off + decl.size] = self.diagram.initial_values.get((bname, sname), decl.start_vector())
            return x
        return self._remembered("x", self.diagram.initial_values, build)

    def default_inputs(self) -> np.ndarray:
        """The declared start of every system input, by column (:attr:`input_names`)."""
        return np.array([self.diagram.inputs[n].start for n in self.input_names], dtype=float)

    def inputs_to_signals(self, U: np.ndarray, Y: np.ndarray) -> None:
        """Write the system inputs U (N, columns) into their signals of Y (N, y_size), in port units."""
        Y[:, self.input_offset] = U * self.input_gain

    def param_decl(self, key: str):
        """'block.param' -> (offset, Param), raising a message that names the key."""
        if "." not in key:
            raise AssemblyError(f"parameter '{key}' must be written block.param")
        bname, pname = key.rsplit(".", 1)
        b = self.diagram._block(bname)
        decl = b.param(pname)
        if decl is None:
            raise AssemblyError(f"{bname}: unknown parameter '{pname}' "
                                f"(has {', '.join(p.name for p in b.params) or 'none'})")
        return self.par_offset[(bname, pname)], decl

    def state_decl(self, key: str):
        bname, sname = key.rsplit(".", 1) if "." in key else (key, "")
        b = self.diagram._block(bname)
        for s in tuple(b.states) + tuple(b.discrete_states):
            if s.name == sname:
                return self.state_offset[(bname, sname)], s
        raise AssemblyError(f"{bname}: unknown state '{sname}'")

    def output_slice(self, key: str) -> slice:
        ref = Ref.parse(key)
        b, port, s0, s1 = self.diagram._port(ref, "output", "")
        off = self.out_offset[(ref.block, ref.port)]
        return slice(off + s0, off + s1)


def describe(layout: Layout) -> str:
    """Human-readable summary: blocks, connections, evaluation order."""
    d = layout.diagram
    lines = [f"diagram {d.name}" + (f" ({d.source})" if d.source else ""), "", "blocks:"]
    for name, b in d.blocks.items():
        lines.append(f"  {name:<12} {type(b).__name__:<18} {b.summary}")
        for p in b.inputs:
            lines.append(f"      in  {p.name:<10} [{p.size}] {p.unit:<8} {p.description}")
        for p in b.outputs:
            lines.append(f"      out {p.name:<10} [{p.size}] {p.unit:<8} {p.description}")
    lines += ["", "system inputs:"]
    for name, si in d.inputs.items():
        lines.append(f"  {name:<6} [{si.unit}] -> {si.to}   range [{si.min}, {si.max}], start {si.start}")
    lines += ["", "connections:"]
    for c in d.connections:
        lines.append(f"  {str(c.source):<22} -> {c.dest}")
    if layout.unconnected:
        lines += ["", "unconnected inputs (each keeps its start value):"]
        for (bname, port), value in layout.unconnected.items():
            shown = " ".join(f"{v:g}" for v in np.atleast_1d(value))
            lines.append(f"  {bname}.{port} = {shown}")
    lines += ["", "evaluation order (direct-feedthrough topological sort):",
              "  " + " -> ".join(layout.order)]
    lines += ["", f"sizes: {layout.x_size} states, {layout.y_size} signals, {layout.par_size} parameters"]
    return "\n".join(lines)


def _as_written(v) -> float:
    """A value as it was written: 9 mm is 0.009, not the unit conversion's 0.009000000000000001 (the
    15 significant digits a float64 holds exactly; the simulation keeps the full value)."""
    return float(f"{float(v):.15g}")


def parameter_table(layout) -> list[dict]:
    """One record per parameter, in block order: name, block type, value (list), unit, bounds,
    description, source ("file:line", "file:line (= body.mass)", "--set ...", or "default") and
    drives: the parameters bound to it (a component parameter ``fish1.rho`` -> ``fish1.hull.rho``, ...)."""
    d = layout.diagram
    drives: dict = {}
    for (bname, pname), (ref, _) in d.bindings.items():
        drives.setdefault(f"{ref.block}.{ref.port}", []).append(f"{bname}.{pname}")
    par = layout.default_params()
    rows = []
    for bname, b in d.blocks.items():
        for decl in b.params:
            off = layout.par_offset[(bname, decl.name)]
            value = par[off:off + decl.size]
            rows.append({
                "name": f"{bname}.{decl.name}", "block_type": type(b).__name__,
                "value": [_as_written(v) for v in value] if not decl.scalar else _as_written(value[0]),
                "unit": decl.unit, "min": decl.bounds[0], "max": decl.bounds[1],
                "description": decl.description,
                "source": d.where.get(f"{bname}.{decl.name}", "default").rstrip(": ") or "default",
                "drives": drives.get(f"{bname}.{decl.name}", []),
            })
    return rows
