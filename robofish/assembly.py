"""Assemblies in YAML: blocks with parameters (with units), wiring, system inputs and outputs.

Layout of a file (every section optional in a variant)::

    name: robofish
    extends: robofish.yaml          # variants state only their differences (see resolve_assembly)
    imports: [my_blocks]            # modules of block types: next to this file first, then sys.path
    blocks:
      cpg: {type: CPG, structure: {n: 3}, params: {kappa: [3 1/s, 3 1/s, 3 1/s]}}
      fin1: null                    # in a variant: remove a block (and all its wiring)
    connections:                    # destination: source   (each input is connected once)
      fin1.zeta: cpg.zeta[0]
    inputs:                         # named commands of the whole system
      f: {to: cpg.f, unit: Hz, start: 0, min: 0, max: 5}
    outputs:                        # named channels (CSV columns, FMU outputs)
      roll: {from: body.euler[0], unit: deg}
    initial:                        # initial states
      body.position: [0 m, 0 m, 0.3 m]
    parameters:                     # the assembly's own, bound with '= rho' (a component's modifiers set them)
      rho: {value: 1000 kg/m^3, min: 900, max: 1100}
    init:                           # initial poses of components (m, deg): {fish2: {Y: 0.3, yaw: 10}}

Connectors (``hydro1.fin: fin1.fin``), lists of sources that add up (``body.wrench: [a.wrench,
b.wrench]``), several names for the elements of one port (``X Y Z: {from: body.position}``) and
components (a block ``type`` naming an assembly, with ``params`` modifiers, ``replace`` of
``replaceable: true`` blocks) are described in :mod:`robofish.compose` and docs/blocks.md.

A parameter may follow another (a binding, as Modelica's ``parameter Real m = body.m``):
``imu: {params: {mass: "= body.mass"}}`` or, in block style, ``mass: = body.mass`` (quote it inside
``{...}`` when it selects elements, ``"= body.mass[0]"``).  ``extends:`` takes a path relative to the
file, a shipped assembly's name or a file in a ``ROBOFISH_PATH`` folder, searched in that order.

Parameter values are numbers, lists or "value unit" strings (``0.0056 m^2``, ``[3 1/s, 3 1/s]``,
``45 deg`` for a parameter in rad).  Every error names the file, the line and the key.
"""
from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np
import yaml

from . import schema, units
from .errors import AssemblyError
from .diagram import Diagram, Ref, SystemInput, SystemOutput

ASSEMBLY_DIR = Path(__file__).resolve().parent.parent / "assemblies"


# ------------------------------------------------------------------------- finding assemblies
def _shipped_dir() -> Path:
    try:
        from .assemblies import ASSEMBLY_DIR as shipped
    except ImportError:  # pragma: no cover
        shipped = ASSEMBLY_DIR
    return Path(shipped)


def search_folders(base: Path | None = None) -> list[Path]:
    """Where an assembly name is looked for, in order: ``base`` (the folder of the file that says
    ``extends:``, or the current directory for the CLI), the shipped assemblies, then each folder
    of ``ROBOFISH_PATH`` (separated like PATH)."""
    folders = [Path.cwd() if base is None else Path(base), _shipped_dir()]
    folders += [Path(f) for f in os.environ.get("ROBOFISH_PATH", "").split(os.pathsep) if f]
    return folders


def resolve_assembly(name, base: Path | None = None, where: str = "") -> Path:
    """The file an assembly name or path means: ``name`` or ``name.yaml`` in each of
    :func:`search_folders` (an absolute path is taken as it is)."""
    p = Path(str(name)).expanduser()
    folders = [p.parent] if p.is_absolute() else search_folders(base)
    rel = Path(p.name) if p.is_absolute() else p
    for folder in folders:
        for cand in (folder / rel, folder / rel.with_name(rel.name + ".yaml")):
            if cand.is_file():
                return cand
    looked = ", ".join(str(f) for f in folders)
    raise AssemblyError(f"{where}no such assembly '{name}' (looked for {rel} and {rel}.yaml in {looked}; "
                        f"shipped: {', '.join(list_assemblies())}; more folders: ROBOFISH_PATH)")


def find_assembly(name: str | Path) -> Path:
    """A path (relative to the current directory), a shipped name (``robofish``, ...) or a name
    found in ``ROBOFISH_PATH``; the CLI's ASSEMBLY argument."""
    return resolve_assembly(name)


def list_assemblies() -> list[str]:
    return sorted(p.stem for p in _shipped_dir().glob("*.yaml"))


# ------------------------------------------------------------------------- YAML with lines
def _read(path: Path):
    """One assembly file with the line of every key, checked against the assembly schema."""
    data = schema.load(path, AssemblyError, "assembly file")
    schema.check(data, schema.ASSEMBLY, path, AssemblyError)
    return data


class _Src:
    """(file, lines) of where a value was written, carried through merges."""

    def __init__(self, path, mapping):
        self.path, self.mapping = path, mapping

    def at(self, key) -> str:
        line = getattr(self.mapping, "lines", {}).get(key, getattr(self.mapping, "line", 0))
        return f"{self.path}:{line}: "


def _merge_files(path: Path, seen=()) -> dict:
    """Resolve ``extends`` chains: returns {section: {key: (value, where)}} plus blocks' params,
    ``imports`` [(module, folder, where)] and ``removed`` {block: where it was set to null}."""
    path = path.resolve()
    if path in seen:
        raise AssemblyError(f"{path}: 'extends' loops back to itself")
    raw = _read(path)  # the shapes (sections, keys, mappings) are the schema's: checked once, there
    if "extends" in raw:
        base = resolve_assembly(raw["extends"], path.parent, f"{_Src(path, raw).at('extends')}extends: ")
        merged = _merge_files(base, seen + (path,))
    else:
        merged = {"name": (path.stem, ""), "description": ("", ""), "blocks": {}, "connections": {},
                  "inputs": {}, "outputs": {}, "initial": {}, "parameters": {}, "init": {}, "imports": [],
                  "removed": {}, "cut": {}, "files": [], "connectors": {}}
    merged["files"].append(path)
    merged["imports"] += _imports(raw, path)
    src = _Src(path, raw)
    for key in ("name", "description"):
        if key in raw:
            merged[key] = (str(raw[key]), src.at(key))
    if "extends" in raw and "name" not in raw:
        merged["name"] = (path.stem, "")
    for section in ("connections", "inputs", "outputs", "initial", "parameters", "init", "connectors"):
        if section not in raw:
            continue
        items = raw[section]
        isrc = _Src(path, items)
        for k, v in items.items():
            for name, value in _element_names(section, str(k), v, isrc.at(k)):
                if value is None and section == "connections" and name not in merged[section]:
                    merged["cut"][name] = isrc.at(k)  # one port of a connector's connection: cut it
                elif value is None:
                    merged[section].pop(name, None)
                else:
                    merged[section][name] = (value, isrc.at(k))
    if "blocks" in raw:
        blocks = raw["blocks"]
        bsrc = _Src(path, blocks)
        for name, spec in blocks.items():
            name = str(name)
            if spec is None:
                merged["blocks"].pop(name, None)
                merged["removed"][name] = bsrc.at(name)
                continue
            merged["removed"].pop(name, None)
            old = merged["blocks"].get(name)
            ssrc = _Src(path, spec)
            if old is None or ("type" in spec and spec["type"] != old["type"][0]):
                if "type" not in spec:
                    raise AssemblyError(f"{bsrc.at(name)}block '{name}' has no 'type'")
                old = {"type": (spec["type"], ssrc.at("type")), "structure": {}, "params": {}, "replace": {},
                       "where": bsrc.at(name), "folder": path.parent, "type_folder": path.parent}
            if "replaceable" in spec:
                old["replaceable"] = (bool(spec["replaceable"]), ssrc.at("replaceable"))
            for part in ("structure", "params", "replace"):
                if part in spec:
                    vals = spec[part]
                    vsrc = _Src(path, vals)
                    old["folder"] = path.parent if part == "structure" else old["folder"]
                    for k, v in vals.items():
                        old[part][str(k)] = (v, vsrc.at(k))
            merged["blocks"][name] = old
    return merged


def _element_names(section: str, key: str, value, where: str):
    """``X Y Z: {from: body.position, ...}``: one input or output per element of the port, in
    order (``X`` is ``body.position[0]``); any other key is itself."""
    names = key.split()
    if section not in ("inputs", "outputs") or len(names) < 2:
        return [(key, value)]
    if value is None:
        return [(n, None) for n in names]
    ref = value.get("to" if section == "inputs" else "from") if isinstance(value, dict) else None
    if not isinstance(ref, str) or "[" in ref:
        raise AssemblyError(f"{where}'{key}': several names take one whole port, one element each "
                            f"({'to' if section == 'inputs' else 'from'}: block.port, no [i])")
    field = "to" if section == "inputs" else "from"
    desc = value.get("description", "")
    if isinstance(desc, list) and len(desc) != len(names):
        raise AssemblyError(f"{where}'{key}': {len(names)} names but {len(desc)} descriptions")
    return [(n, dict(value, **{field: f"{ref.strip()}[{i}]"},
                     **({"description": desc[i]} if isinstance(desc, list) else {})))
            for i, n in enumerate(names)]


def _imports(raw, path: Path) -> list:
    """The ``imports:`` list of one file: [(module name, the file's folder, where)]."""
    if "imports" not in raw:
        return []
    items, where = raw["imports"], _Src(path, raw).at("imports")
    if isinstance(items, str):
        items = [items]
    if not isinstance(items, list) or not all(isinstance(i, str) and _MODULE.match(i) for i in items):
        raise AssemblyError(f"{where}imports: expected a list of Python module names like [my_blocks, lab.fins]")
    return [(i, path.parent, where) for i in items]


_MODULE = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")


def _value(text, decl_unit: str, where: str, key: str):
    """Parse a parameter value: number, list, or 'value unit'; convert deg<->rad."""
    unit = None
    if isinstance(text, list) and any(isinstance(v, str) for v in text):
        return np.array([float(_value(v, decl_unit, where, f"{key}[{i}]")) for i, v in enumerate(text)])
    if isinstance(text, str):
        body, _, unit = text.strip().rpartition(" ")
        if not body:
            body, unit = unit, None
        try:
            value = float(body)
        except ValueError:
            try:
                value = yaml.safe_load(body)
            except yaml.YAMLError:
                value = None
        if not isinstance(value, (int, float, list)):
            raise AssemblyError(f"{where}{key}: cannot read '{text}' as a number or list with a unit")
    else:
        value = text
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise AssemblyError(f"{where}{key}: '{text}' is not a number or a list of numbers") from None
    if unit is not None:
        s = units.scale(unit, decl_unit)
        if s is None:
            raise AssemblyError(f"{where}{key}: unit '{unit}' does not match the declared unit '{decl_unit}'")
        arr = arr * s
    return arr


def load_assembly(name: str | Path) -> Diagram:
    """Read an assembly file (resolving ``extends`` and ``imports``) into a :class:`Diagram`
    (checked on compile); parameter bindings (``mass: = body.mass``) are applied."""
    from .plugins import block_type, import_modules

    from . import compose

    path = find_assembly(name)
    m = compose.flatten(path)
    d = Diagram(name=m["name"][0], source=str(path))
    d.files = list(m["files"])
    d.component_files = list(m["component_files"])  # the assemblies its components are made of
    d.imports = list(m["imports"])
    removed = m["removed"]
    lost = _inputs_losing_their_source(m)
    for bname, spec in m["blocks"].items():
        tname, twhere = spec["type"]
        cls = block_type(str(tname), f"{twhere}block '{bname}': ")
        structure = {k: v for k, (v, _) in spec["structure"].items()}
        if getattr(cls, "structure_folder", False):  # its structure names files relative to the YAML
            structure["folder"] = str(spec["folder"])
        try:
            block = cls(**structure)
        except (TypeError, ValueError) as e:
            w = next(iter(spec["structure"].values()), (None, spec["where"]))[1]
            raise AssemblyError(f"{w}block '{bname}' ({tname}): bad structure {structure}: {e}") from None
        block = _drop_inputs_of_removed(bname, block, lost.get(bname, []))
        if "constraint" in spec:
            compose.check_replacement(block, spec)
        d.where[bname] = spec["where"]
        d.add(bname, block)
        elements = []
        for key, (raw, where) in spec["params"].items():
            pname, _, index = key.partition("[")
            pname = pname.strip()
            decl = block.param(pname)
            if decl is None:
                raise AssemblyError(f"{where}{bname}: unknown parameter '{pname}' "
                                    f"(has {', '.join(p.name for p in block.params) or 'none'})")
            if index:
                elements.append((pname, index, raw, where, decl))
                continue
            if is_binding(raw):
                d.bindings[(bname, pname)] = (_binding_ref(raw, where), where)
                continue
            d.set_param(bname, pname, _value(raw, decl.unit, where, f"{bname}.{pname}"), where)
            d.where[f"{bname}.{pname}"] = where
        for pname, index, raw, where, decl in elements:  # body.mass[0]: 3 kg, after the whole values
            _set_element(d, bname, pname, index, raw, where, decl)

    # a component connector with a member a variant removed goes with it, like that block's wiring
    dead = {k for k, (members, _) in m["connectors"].items() if any(Ref.parse(x).block in removed for x in members)}
    groups = {k: v for k, v in m["connectors"].items() if k not in dead}
    compose.check_connectors(d, groups)

    def alive(ref_text, where):
        ref = Ref.parse(ref_text, where)
        return ref.block in d.blocks or f"{ref.block}.{ref.port}" in groups, ref

    deferred = []
    for dest, (src, where) in m["connections"].items():
        sources = src if isinstance(src, list) else [src]
        ok_d, _ = alive(dest, where)
        ok_s = [alive(str(s), where)[0] for s in sources]
        # wiring of removed blocks disappears with them; truly unknown names are errors
        missing = [r for r, ok in [(dest, ok_d)] + list(zip(map(str, sources), ok_s)) if not ok]
        for r in missing:
            if Ref.parse(r).block not in removed and str(Ref.parse(r)).split("[")[0] not in dead:
                d._block(Ref.parse(r).block, where)
        if not ok_d:
            continue
        sources = [s for s, ok in zip(sources, ok_s) if ok]
        if not sources:
            if isinstance(src, list):
                raise AssemblyError(f"{where}{dest}: every source in the list was removed "
                                    f"({', '.join(map(str, src))}); give it another source")
            continue
        if not compose.connect(d, dest, sources if isinstance(src, list) else sources[0], where, m["cut"], groups):
            deferred.append((dest, sources if isinstance(src, list) else sources[0], where, m["cut"], groups))
    while deferred:  # sources that are inputs, read once what feeds them is wired
        left = [c for c in deferred if not compose.connect(d, *c)]
        if len(left) == len(deferred):
            dest, src, where = left[0][:3]
            raise AssemblyError(f"{where}{dest}: {src} is an input that no connection feeds (an input used as "
                                f"a source reads the signal wired to it)")
        deferred = left
    for iname, (spec, where) in m["inputs"].items():  # shapes and keys: checked by the schema
        ok, ref = alive(spec["to"], where)
        if not ok:
            if ref.block in removed:
                continue
            d._block(ref.block, where)
        d.inputs[iname] = SystemInput(iname, ref, str(spec.get("unit", "1")), float(spec.get("start", 0.0)),
                                      float(spec.get("min", -math.inf)), float(spec.get("max", math.inf)),
                                      str(spec.get("description", "")), where)
        if not d.inputs[iname].min <= d.inputs[iname].start <= d.inputs[iname].max:
            raise AssemblyError(f"{where}input '{iname}': start is outside [min, max]")
    for oname, (spec, where) in m["outputs"].items():
        ok, ref = alive(spec["from"], where)
        if not ok:
            if ref.block in removed:
                continue
            d._block(ref.block, where)
        d.outputs[oname] = SystemOutput(oname, ref, str(spec.get("unit", "1")), str(spec.get("description", "")), where)
    for key, (raw, where) in m["initial"].items():
        if "." not in key:
            raise AssemblyError(f"{where}initial '{key}' must be written block.state")
        bname, sname = key.rsplit(".", 1)
        if bname in removed and bname not in d.blocks:
            continue
        b = d._block(bname, where)
        decl = {s.name: s for s in tuple(b.states) + tuple(b.discrete_states)}.get(sname)
        if decl is None:
            raise AssemblyError(f"{where}{bname}: unknown state '{sname}'")
        d.set_initial(bname, sname, _value(raw, decl.unit, where, key), where)
    for prefix, pose in m["poses"].items():
        from .pose import pose_initial_values
        pose_initial_values(d, prefix, pose)
    d.strict_bindings = dict(m["strict"])
    for (bname, pname), (ref, where) in d.bindings.items():
        if ref.block in removed and ref.block not in d.blocks:
            raise AssemblyError(f"{where}{bname}.{pname} is bound to {ref} but block '{ref.block}' was removed "
                                f"({removed[ref.block].rstrip(': ')}): give {bname}.{pname} a value instead")
    apply_bindings(d)
    return d


def _set_element(d: Diagram, bname: str, pname: str, index: str, raw, where: str, decl) -> None:
    """``mass[0]: 3 kg``: one element of a vector parameter (a component's modifier)."""
    key = f"{bname}.{pname}[{index}"
    try:
        i = int(index.rstrip().rstrip("]"))
    except ValueError:
        raise AssemblyError(f"{where}{key}: expected {bname}.{pname}[i] with an integer i") from None
    if not -decl.size <= i < decl.size:
        raise AssemblyError(f"{where}{key}: {bname}.{pname} has {decl.size} element(s) "
                            f"({bname}.{pname}[0]..[{decl.size - 1}])")
    if (bname, pname) in d.bindings:
        ref = d.bindings[(bname, pname)][0]
        raise AssemblyError(f"{where}{key}: {bname}.{pname} is bound (= {ref}): set what it follows instead")
    value = _value(raw, decl.unit, where, key)
    if value.size != 1:
        raise AssemblyError(f"{where}{key} takes one number, got {value.size}")
    full = np.asarray(d.param_values.get((bname, pname), decl.default), dtype=float).reshape(-1).copy()
    full[i] = float(value.reshape(-1)[0])
    d.set_param(bname, pname, full, where)
    d.where[f"{bname}.{pname}"] = where


# ---------------------------------------------------------------- removing blocks (set to null)
def _inputs_losing_their_source(m) -> dict:
    """{block: [(input port, removed source block, where it was removed)]} for the inputs of live
    blocks that were wired to a block the variant removed."""
    lost: dict = {}
    for dest, (src, where) in m["connections"].items():
        try:
            s, t = Ref.parse(str(src)), Ref.parse(dest)
        except AssemblyError:
            continue  # reported with its line when the connection is made
        if s.block in m["removed"] and t.block in m["blocks"]:
            lost.setdefault(t.block, []).append((t.port, s.block, m["removed"][s.block]))
    return lost


def _drop_inputs_of_removed(bname: str, block, lost: list):
    """The block without the inputs whose source was removed, if its type knows how to drop them
    (``drop_inputs(ports) -> structure``, e.g. WrenchSum drops a term); otherwise a message that names
    the line of the removal and what else to change."""
    lost = [(n, s, w) for p, s, w in lost for n in (block.connectors.get(p, ()) or [p])]  # a connector: its ports
    ports = [item for item in lost if block.port("input", item[0]) is not None]
    if not ports:
        return block
    drop = getattr(block, "drop_inputs", None)
    structure = drop([p for p, _, _ in ports]) if drop is not None else None
    if structure is None:
        port, source, where = ports[0]
        raise AssemblyError(f"{where}removing block '{source}' leaves input {bname}.{port} "
                            f"({type(block).__name__}) unconnected: connect {bname}.{port} to another "
                            f"source in this file, or remove or restructure '{bname}' too")
    return type(block)(**structure)


# ------------------------------------------------------------------------- parameter bindings
_BINDING = re.compile(r"^\s*=\s*(?P<ref>\S.*?)\s*$")


def is_binding(raw) -> bool:
    """``= body.mass`` (Modelica's ``parameter Real m = body.m``): a parameter that follows another."""
    return isinstance(raw, str) and raw.lstrip().startswith("=")


def _binding_ref(raw: str, where: str) -> Ref:
    m = _BINDING.match(raw)
    if not m:
        raise AssemblyError(f"{where}'{raw}': a binding is written '= block.param' or '= block.param[i]'")
    return Ref.parse(m["ref"], where)


def apply_bindings(d: Diagram) -> None:
    """Give every bound parameter its source's current value, sources first (a chain a = b = c
    works; a cycle is an error naming it)."""
    from graphlib import CycleError, TopologicalSorter  # (stdlib: networkx costs ~0.2 s to import)

    sources: dict = {}
    for (bname, pname), (ref, _) in d.bindings.items():
        sources.setdefault(f"{bname}.{pname}", set()).add(f"{ref.block}.{ref.port}")
    try:
        order = list(TopologicalSorter(sources).static_order())
    except CycleError:
        import networkx as nx  # to name the cycle as before

        g = nx.DiGraph((src, dst) for dst, srcs in sources.items() for src in srcs)
        cycle = [u for u, _ in nx.find_cycle(g)]
        where = d.bindings[tuple(cycle[0].rsplit(".", 1))][1]
        raise AssemblyError(f"{where}parameter bindings form a cycle: {' = '.join(cycle + cycle[:1])}") from None
    for key in order:
        target = tuple(key.rsplit(".", 1))
        if target not in d.bindings:
            continue
        ref, where = d.bindings[target]
        value = bound_value(d, ref, where)
        d.set_param(*target, value, where)
        d.where[key] = f"{where.rstrip(': ')} (= {ref})"


def bound_value(d: Diagram, ref: Ref, where: str = "") -> np.ndarray:
    """The current value of a binding's source ``block.param[i:j]``."""
    b = d._block(ref.block, where)
    decl = b.param(ref.port)
    if decl is None:
        raise AssemblyError(f"{where}binding = {ref}: {ref.block} has no parameter '{ref.port}' "
                            f"(has {', '.join(p.name for p in b.params) or 'none'})")
    value = np.asarray(d.param_values.get((ref.block, ref.port), decl.default), dtype=float).reshape(-1)
    if ref.start is not None:
        value = value[ref.start:ref.stop]
        if value.size == 0:
            raise AssemblyError(f"{where}binding = {ref}: element range is outside the parameter's size {decl.size}")
    return value


# ------------------------------------------------------------------------------- overrides
def apply_overrides(d: Diagram, overrides=(), origin: str = "--set {item}") -> None:
    """``--set`` items ``block.param=VALUE`` in the YAML value syntax (``0.9``, ``60 cm^2``,
    ``[3 kg, 6 kg, 6 kg]``) or FMU element names ``block.param[i]=VALUE``.  Setting a bound
    parameter replaces its binding; bound parameters follow their sources afterwards.  ``origin``
    names an item in messages and in ``params``' "set at" (``{item}``, ``{key}``, ``{text}``): the
    CLI's words by default, the API's from :func:`robofish.load`."""
    for item in overrides:
        key, sep, text = str(item).partition("=")
        here = origin.format(item=item, key=key, text=text)
        where = f"{here}: "
        ref = Ref.parse(key, where) if sep and "." in key else None
        if ref is None or (ref.start is not None and ref.stop != ref.start + 1):
            raise AssemblyError(f"{where}expected block.param=VALUE or block.param[i]=VALUE")
        b = d._block(ref.block, where)
        decl = b.param(ref.port)
        if decl is None:
            raise AssemblyError(f"{where}{ref.block} has no parameter '{ref.port}' "
                                f"(has {', '.join(p.name for p in b.params) or 'none'})")
        try:
            raw = yaml.safe_load(text) if text.strip() else None
        except yaml.YAMLError:
            raw = text
        if raw is None:
            raise AssemblyError(f"{where}no value after '='")
        value = _value(raw, decl.unit, where, str(ref))
        if ref.start is not None:
            if value.size != 1:
                raise AssemblyError(f"{where}{ref} takes one number, got {value.size}")
            if not -decl.size <= ref.start < decl.size:
                raise AssemblyError(f"{where}{ref}: {ref.block}.{ref.port} has {decl.size} element(s) "
                                    f"({ref.block}.{ref.port}[0]..[{decl.size - 1}])")
            full = bound_value(d, Ref(ref.block, ref.port), where).copy()
            full[ref.start] = float(value.reshape(-1)[0])
            value = full
        strict = getattr(d, "strict_bindings", {}).get(f"{ref.block}.{ref.port}")
        if strict is not None and (ref.block, ref.port) in d.bindings:
            raise AssemblyError(f"{where}{ref.block}.{ref.port} follows the component parameter {strict} "
                                f"(= {strict.rsplit('.', 1)[1]}): set {strict} instead")
        d.bindings.pop((ref.block, ref.port), None)
        d.set_param(ref.block, ref.port, value, where)
        d.where[f"{ref.block}.{ref.port}"] = here
    apply_bindings(d)


def load_layout(name: str | Path, overrides=(), origin: str = "--set {item}"):
    """Load and compile; ``overrides`` are ``--set`` strings (see :func:`apply_overrides`)."""
    d = load_assembly(name)
    apply_overrides(d, overrides, origin)
    return d.compile()
