"""The diagram model: named blocks wired by connections, system inputs and outputs, parameter and
initial-value overrides, each with the file:line it came from (for messages).  Nothing here knows
about fish; :mod:`robofish.layout` checks a diagram and lays it out.

A :class:`Diagram` holds named blocks, connections ``source -> destination`` (a source may select
elements, ``block.port[i]`` or ``block.port[i:j]``), system inputs (named, unit-carrying commands
fed to input ports) and system outputs (named channels read from output ports).  :meth:`compile`
validates it and returns a :class:`~robofish.layout.Layout`.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from .errors import AssemblyError, CommandError
from .framework import Block

@dataclass(frozen=True)
class Ref:
    """``block.port`` with an optional element slice ``[start:stop]``.  A block inside a component
    has a dotted name (``fish2.hydro3``): the last segment is always the port (or parameter, or
    state), everything before it the block."""

    block: str
    port: str
    start: int | None = None
    stop: int | None = None

    _RX = re.compile(r"^\s*([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)\.([A-Za-z_]\w*)\s*(?:\[\s*(-?\d+)?\s*(:)?\s*(-?\d+)?\s*\])?\s*$")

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

    def check(self, values, t: float = 0.0, where: str = "", word: str = "input") -> np.ndarray:
        """``values`` (a number or one per member) as floats, or a CommandError naming the input, the
        value and the time: the one range rule of commands, schedules, set_input and FMU inputs."""
        v = np.asarray(values, dtype=float)
        flat = v.reshape(-1)
        bad = flat[~np.isfinite(flat)]
        if len(bad):
            raise CommandError(f"{where}{word} {self.name} = {bad[0]} at t = {t:g} s is not a finite number")
        out = flat[(flat < self.min) | (flat > self.max)]
        if len(out):
            raise CommandError(f"{where}{word} {self.name} = {out[0]:g} {self.unit} at t = {t:g} s is outside "
                               f"[{self.min:g}, {self.max:g}] {self.unit}")
        return v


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

    def graph(self) -> "nx.DiGraph":  # noqa: F821
        """Port-level dependency graph: output -> connected input -> outputs it feeds through to."""
        import networkx as nx  # here: importing it costs ~0.2 s, and only naming a loop needs it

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
        """Shorthand for ``robofish.layout.Layout(diagram)`` (imported when called: the model itself
        does not depend on its layout)."""
        from .layout import Layout
        return Layout(self)
