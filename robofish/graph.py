"""Diagrams: blocks wired by connections, checked and ordered with a networkx graph, and compiled
into one evaluation function.  Nothing here knows about fish.

A :class:`Diagram` holds named blocks, connections ``source -> destination`` (a source may select
elements, ``block.port[i]`` or ``block.port[i:j]``), system inputs (named, unit-carrying commands
fed to input ports) and system outputs (named channels read from output ports).  :meth:`compile`
validates it and returns a :class:`Layout`: where every port, state and parameter lives in the flat
per-member vectors, the evaluation order, and the generated glue that calls the block kernels.
"""
from __future__ import annotations

import hashlib
import importlib.util
import inspect
import math
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import networkx as nx
import numpy as np

from robofish import units
from robofish.errors import AlgebraicLoopError, AssemblyError
from robofish.framework import Block, jit_kernel


@dataclass(frozen=True)
class Ref:
    """``block.port`` with an optional element slice ``[start:stop]``."""

    block: str
    port: str
    start: int | None = None
    stop: int | None = None

    _RX = re.compile(r"^\s*([A-Za-z_]\w*)\.([A-Za-z_]\w*)\s*(?:\[\s*(-?\d+)?\s*(:)?\s*(-?\d+)?\s*\])?\s*$")

    @classmethod
    def parse(cls, text: str, where: str = "") -> "Ref":
        m = cls._RX.match(str(text))
        if not m:
            raise AssemblyError(f"{where}'{text}' is not of the form block.port or block.port[i] or block.port[i:j]")
        b, p, i, colon, j = m.groups()
        if i is None and j is None and not colon:
            return cls(b, p)
        if colon:
            return cls(b, p, int(i) if i is not None else 0, int(j) if j is not None else None)
        return cls(b, p, int(i), int(i) + 1)

    def __str__(self):
        if self.start is None:
            return f"{self.block}.{self.port}"
        if self.stop == self.start + 1:
            return f"{self.block}.{self.port}[{self.start}]"
        return f"{self.block}.{self.port}[{self.start}:{'' if self.stop is None else self.stop}]"


@dataclass
class SystemInput:
    """A named command of the whole system, fed to one block input (element range)."""

    name: str
    to: Ref
    unit: str = "1"
    start: float = 0.0
    min: float = -math.inf
    max: float = math.inf
    description: str = ""
    where: str = ""


@dataclass
class SystemOutput:
    """A named scalar channel read from one element of a block output, in ``unit``."""

    name: str
    source: Ref
    unit: str = "1"
    description: str = ""
    where: str = ""


@dataclass
class Connection:
    source: Ref
    dest: Ref
    where: str = ""  # file:line, for messages


@dataclass
class Diagram:
    """Blocks plus wiring.  Build it in code or with :func:`robofish.assembly.load_assembly`."""

    name: str = "diagram"
    blocks: dict[str, Block] = field(default_factory=dict)
    connections: list[Connection] = field(default_factory=list)
    inputs: dict[str, SystemInput] = field(default_factory=dict)
    outputs: dict[str, SystemOutput] = field(default_factory=dict)
    #: (block, param) -> value overriding the declared default
    param_values: dict[tuple[str, str], np.ndarray] = field(default_factory=dict)
    #: (block, state) -> initial value overriding the declared start
    initial_values: dict[tuple[str, str], np.ndarray] = field(default_factory=dict)
    source: str = ""  # the file it came from, if any
    where: dict[str, str] = field(default_factory=dict)  # "block" or "block.param" -> file:line
    #: (block, param) -> (Ref of the parameter it follows, where): ``mass: = body.mass`` in YAML
    bindings: dict[tuple[str, str], tuple] = field(default_factory=dict)
    files: list = field(default_factory=list)    # the files of the extends chain, the base first
    imports: list = field(default_factory=list)  # (module, folder, where) of the files' ``imports:``

    # ------------------------------------------------------------------------------- building
    def add(self, name: str, block: Block) -> Block:
        if name in self.blocks:
            raise AssemblyError(f"{self.where.get(name, '')}block '{name}' is defined twice")
        self.blocks[name] = block
        return block

    def connect(self, source: str | Ref, dest: str | Ref, where: str = "") -> None:
        src = source if isinstance(source, Ref) else Ref.parse(source, where)
        dst = dest if isinstance(dest, Ref) else Ref.parse(dest, where)
        self.connections.append(Connection(src, dst, where))

    def set_param(self, block: str, name: str, value, where: str = "") -> None:
        b = self._block(block, where)
        decl = b.param(name)
        if decl is None:
            raise AssemblyError(f"{where}{block}: unknown parameter '{name}' "
                                f"(has {', '.join(p.name for p in b.params) or 'none'})")
        try:
            self.param_values[(block, name)] = decl.check(value, f"{block}.")
        except ValueError as e:
            raise AssemblyError(f"{where}{e}") from None

    def set_initial(self, block: str, name: str, value, where: str = "") -> None:
        b = self._block(block, where)
        decl = {s.name: s for s in tuple(b.states) + tuple(b.discrete_states)}.get(name)
        if decl is None:
            raise AssemblyError(f"{where}{block}: unknown state '{name}'")
        arr = np.broadcast_to(np.asarray(value, dtype=float), (decl.size,)).copy()
        if decl.unit_norm:
            norm = np.linalg.norm(arr)
            if not norm > 0:
                raise AssemblyError(f"{where}{block}.{name}: a unit-norm state cannot be zero")
            arr = arr / norm
        self.initial_values[(block, name)] = arr

    def _block(self, name: str, where: str = "") -> Block:
        if name not in self.blocks:
            raise AssemblyError(f"{where}unknown block '{name}' (blocks: {', '.join(self.blocks)})")
        return self.blocks[name]

    # ------------------------------------------------------------------------------ checking
    def _port(self, ref: Ref, kind: str, where: str):
        block = self._block(ref.block, where)
        port = block.port(kind, ref.port)
        if port is None:
            names = [p.name for p in (block.inputs if kind == "input" else block.outputs)]
            raise AssemblyError(f"{where}{ref.block} ({type(block).__name__}) has no {kind} port "
                                f"'{ref.port}' ({kind}s: {', '.join(names) or 'none'})")
        start = 0 if ref.start is None else ref.start
        stop = port.size if ref.stop is None else ref.stop
        if start < 0:
            start += port.size
        if stop < 0:
            stop += port.size
        if not (0 <= start < stop <= port.size):
            raise AssemblyError(f"{where}{ref}: element range is outside the port's size {port.size}")
        return block, port, start, stop

    def graph(self) -> nx.DiGraph:
        """Port-level dependency graph: output -> connected input -> outputs it feeds through to."""
        g = nx.DiGraph()
        for name, b in self.blocks.items():
            for p in b.outputs:
                g.add_node(f"{name}.{p.name}", kind="output", block=name)
            for p in b.inputs:
                g.add_node(f"{name}.{p.name}", kind="input", block=name)
                for o in b.outputs:
                    if b.feeds_through(o.name, p.name):
                        g.add_edge(f"{name}.{p.name}", f"{name}.{o.name}", kind="feedthrough")
        for c in self.connections:
            g.add_edge(f"{c.source.block}.{c.source.port}", f"{c.dest.block}.{c.dest.port}", kind="wire")
        return g

    def compile(self) -> "Layout":
        return Layout(self)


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
        self._wire()
        self.order = self._order()
        self.source = self._glue_source()
        self._numpy_glue = None
        self._compiled_glue = None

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

    def _order(self) -> list[str]:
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
        # block-level order: A before B if an output of A feeds (through B) an output of B
        bg = nx.DiGraph()
        bg.add_nodes_from(self.blocks)
        for c in self.diagram.connections:
            dst = self.blocks[c.dest.block]
            if any(dst.feeds_through(o.name, c.dest.port) for o in dst.outputs):
                bg.add_edge(c.source.block, c.dest.block)
        self.feedthrough_graph = bg
        try:
            return list(nx.lexicographical_topological_sort(bg, key=list(self.blocks).index))
        except nx.NetworkXUnfeasible:
            cycle = nx.find_cycle(bg)
            raise AlgebraicLoopError("algebraic loop between blocks (split the block's outputs): "
                                     + " -> ".join([u for u, v in cycle] + [cycle[0][0]])) from None

    # -------------------------------------------------------------------------------- glue
    def _views(self, bname: str):
        """Source text of the namedtuple arguments (x, u, p, y, dx) for one block's kernel call."""
        b = self.blocks[bname]
        X, U, P, Y, DX = b.tuple_types()
        def vec(arr, off, size, scalar=False):
            return f"{arr}[{off}]" if scalar else f"{arr}[{off}:{off + size}]"
        states = tuple(b.states) + tuple(b.discrete_states)
        x = ", ".join(vec("x", self.state_offset[(bname, s.name)], s.size) for s in states)
        u = ", ".join(vec("y", self.in_source[(bname, p.name)], p.size, p.scalar) for p in b.inputs)
        p = ", ".join(vec("par", self.par_offset[(bname, q.name)], q.size, q.scalar) for q in b.params)
        y = ", ".join(vec("y", self.out_offset[(bname, q.name)], q.size) for q in b.outputs)
        dx = ", ".join(vec("dx", self.state_offset[(bname, s.name)], s.size) for s in b.states)
        t = self._tname
        return (f"{t(bname, 'x')}({x or '0.0'})", f"{t(bname, 'u')}({u or '0.0'})", f"{t(bname, 'p')}({p or '0.0'})",
                f"{t(bname, 'y')}({y or '0.0'})", f"{t(bname, 'dx')}({dx or '0.0'})")

    @staticmethod
    def _tname(bname: str, kind: str) -> str:
        return f"_{bname}_{kind}"

    def _glue_source(self) -> str:
        out, der = [], []
        for i, bname in enumerate(self.order):
            b = self.blocks[bname]
            x, u, p, y, dx = self._views(bname)
            if b.outputs and type(b).output is not Block.output:
                out.append(f"    {self._kname(bname, 'output')}(t, {x}, {u}, {p}, {y})  # {bname}")
            if b.states and type(b).derivative is not Block.derivative:
                der.append(f"    {self._kname(bname, 'derivative')}(t, {x}, {u}, {p}, {dx})  # {bname}")
        zero = [f"    for i in range({o}, {o + s.size}):\n        dx[i] = 0.0 * x[i]  # discrete: held"
                for bname, b in self.blocks.items() for s in b.discrete_states
                for o in [self.state_offset[(bname, s.name)]]]
        return ("# generated by robofish.graph: the evaluation order of diagram "
                f"{self.diagram.name!r}\n"
                "def outputs(t, x, y, par):\n" + ("\n".join(out) or "    pass") + "\n\n\n"
                "def rhs(t, x, y, par, dx):\n    outputs(t, x, y, par)\n"
                + ("\n".join(der + zero) or "    pass") + "\n")

    def _kname(self, bname: str, kind: str) -> str:
        return f"_{kind}_{type(self.blocks[bname]).__name__}"

    def _namespace(self, compiled: bool) -> dict:
        ns = {}
        for bname, b in self.blocks.items():
            for kind_, t in zip(("x", "u", "p", "y", "dx"), b.tuple_types()):
                ns[self._tname(bname, kind_)] = t
            for kind in ("output", "derivative"):
                fn = getattr(type(b), kind)
                ns[self._kname(bname, kind)] = jit_kernel(fn) if compiled else fn
        return ns

    def glue(self, compiled: bool = False):
        """numpy: (outputs, rhs) on batched, transposed arrays.  compiled: (outputs, rhs, advance,
        all_outputs) from numba, per member, with the RK4 loop over the batch."""
        if not compiled:
            if self._numpy_glue is None:
                ns = self._namespace(False)
                exec(compile(self.source, f"<glue {self.diagram.name}>", "exec"), ns)
                self._numpy_glue = (ns["outputs"], ns["rhs"])
            return self._numpy_glue
        if self._compiled_glue is None:
            self._compiled_glue = _compiled_glue(self)
        return self._compiled_glue

    # ------------------------------------------------------------------------- defaults
    def default_params(self) -> np.ndarray:
        par = np.zeros(self.par_size)
        for (bname, pname), off in self.par_offset.items():
            decl = self.blocks[bname].param(pname)
            val = self.diagram.param_values.get((bname, pname), decl.default)
            par[off:off + decl.size] = val
        return par

    def initial_state(self) -> np.ndarray:
        x = np.zeros(self.x_size)
        for (bname, sname), off in self.state_offset.items():
            b = self.blocks[bname]
            decl = next(s for s in tuple(b.states) + tuple(b.discrete_states) if s.name == sname)
            x[off:off + decl.size] = self.diagram.initial_values.get((bname, sname), decl.start_vector())
        return x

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
        bname, pname = key.split(".", 1)
        b = self.diagram._block(bname)
        decl = b.param(pname)
        if decl is None:
            raise AssemblyError(f"{bname}: unknown parameter '{pname}' "
                                f"(has {', '.join(p.name for p in b.params) or 'none'})")
        return self.par_offset[(bname, pname)], decl

    def state_decl(self, key: str):
        bname, sname = key.split(".", 1) if "." in key else (key, "")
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

    def block_views(self, bname: str, X, Y, PAR):
        """Namedtuples (x, u, p, y) of one block over a batch (arrays transposed: (size, N))."""
        b = self.blocks[bname]
        XT, UT, PT, YT, _ = b.tuple_types()
        def v(arr, off, size, scalar=False):
            return arr[off] if scalar else arr[off:off + size]
        states = tuple(b.states) + tuple(b.discrete_states)
        x = XT(*[v(X, self.state_offset[(bname, s.name)], s.size) for s in states]) if states else XT(0.0)
        u = UT(*[v(Y, self.in_source[(bname, p.name)], p.size, p.scalar) for p in b.inputs]) if b.inputs else UT(0.0)
        p = PT(*[v(PAR, self.par_offset[(bname, q.name)], q.size, q.scalar) for q in b.params]) if b.params else PT(0.0)
        y = YT(*[v(Y, self.out_offset[(bname, q.name)], q.size) for q in b.outputs]) if b.outputs else YT(0.0)
        return x, u, p, y


# ------------------------------------------------------------------------ compiled glue cache


def _kernel_fingerprint(layout: Layout) -> str:
    h = hashlib.sha256(layout.source.encode())
    for mod in sorted({sys.modules[type(b).__module__].__file__ for b in layout.blocks.values()}
                      | {sys.modules[m].__file__ for m in ("robofish.framework", "robofish.integrators", __name__)}):
        h.update(Path(mod).read_bytes())
    return h.hexdigest()[:20]


def _compiled_glue(layout: Layout):
    """Write the glue and RK4 entry points to a file (so numba caches their machine code) and njit them.

    Returns (outputs, rhs, advance, all_outputs), all compiled."""
    import numba
    from robofish import integrators
    from robofish.io import cache_dir

    ns = layout._namespace(True)
    key = _kernel_fingerprint(layout)
    path = cache_dir("glue") / f"glue_{key}.py"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(layout.source + integrators.compiled_entry_points())
        os.replace(tmp, path)
    modname = f"robofish_glue_{key}"
    if modname in sys.modules:
        mod = sys.modules[modname]
        return mod.outputs, mod.rhs, mod.advance, mod.all_outputs
    spec = importlib.util.spec_from_file_location(modname, path)
    mod = importlib.util.module_from_spec(spec)
    mod.__dict__.update(ns)
    sys.modules[modname] = mod  # numba's cache re-imports the module of a cached function
    spec.loader.exec_module(mod)
    # error_model="numpy": a division by zero gives inf/nan (caught as a divergence, as on the numpy
    # path) instead of raising inside compiled code, and drops a check from every division
    for name in ("outputs", "rhs", "all_outputs"):  # callees first: callers see them compiled
        setattr(mod, name, numba.njit(cache=True, error_model="numpy")(getattr(mod, name)))
    mod.advance = numba.njit(cache=True, parallel=True, error_model="numpy")(mod.advance)
    return mod.outputs, mod.rhs, mod.advance, mod.all_outputs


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


def kernel_source(block: Block) -> str:
    return inspect.getsource(type(block))
