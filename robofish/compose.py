"""Components: an assembly used as a block type inside another, flattened before scheduling.

``fish2: {type: robofish, params: {hydro3.S: 60 cm^2}, replace: {hydro3: {type: MyFin}}}`` makes
every block of ``robofish`` a block ``fish2.<name>`` of the one-level diagram (nesting to any
depth); the component's ``inputs:`` / ``outputs:`` are its ports (``fish2.f``, ``fish2.X``), its
``parameters:`` its own parameters (``fish2.rho``, held by a parameter-only block named
``fish2``).  The naming rule everywhere: the last segment of a dotted name is the port, parameter
or state, everything before it the block (``fish2.hydro3.S``: block ``fish2.hydro3``, parameter
``S``).  A component type is found like ``extends:`` (a path relative to the file, a shipped
name, a ``ROBOFISH_PATH`` folder).  Nothing here knows about fish.

:func:`flatten` returns the merged form :mod:`robofish.assembly` builds a diagram from, with
hierarchical names and the file:line of every item kept.
"""
from __future__ import annotations

import re
from pathlib import Path

from .errors import AssemblyError
from .framework import registry

#: the holder of the top-level assembly's own ``parameters:`` (a component's is the component's name)
TOP_PARAMETERS = "parameters"
_REF = re.compile(r"^\s*(?P<path>[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)\.(?P<port>[A-Za-z_]\w*)(?P<sel>\s*\[[^\]]*\])?\s*$")
_KEY = re.compile(r"^(?P<head>[A-Za-z_]\w*)(?:\.(?P<rest>.+))?$")


def split_name(text: str) -> tuple[str, str, str]:
    """``fish2.hydro3.S[0]`` -> (``fish2.hydro3``, ``S``, ``[0]``): the one rule for dotted names."""
    m = _REF.match(str(text))
    if not m:
        return "", str(text).strip(), ""
    return m["path"], m["port"], (m["sel"] or "").strip()


def is_component(tname: str) -> bool:
    """A block type that is not a registered block class names an assembly."""
    from .plugins import load_entry_points
    if registry.get(tname) is not None:
        return False
    load_entry_points()
    return registry.get(tname) is None


def flatten(path: Path) -> dict:
    """The assembly at ``path`` with every component expanded (see the module docstring)."""
    from .assembly import _merge_files
    from .plugins import import_modules

    m = _merge_files(path)
    import_modules(m["imports"])
    out = {"name": m["name"], "description": m["description"], "blocks": {}, "connections": {},
           "inputs": {}, "outputs": {}, "initial": {}, "removed": dict(m["removed"]), "imports": list(m["imports"]),
           "files": list(m["files"]), "component_files": [], "poses": {}, "strict": {}, "cut": {},
           "connectors": {}}
    interfaces: dict = {}
    _expand(m, "", (Path(path).resolve(),), out, interfaces, top=True)
    return out


def _expand(m: dict, prefix: str, chain: tuple, out: dict, interfaces: dict, top: bool = False) -> dict:
    """Add the blocks and wiring of merged assembly ``m`` under ``prefix`` to ``out``; returns its
    interface {"inputs": {name: (spec, where)}, "outputs": ...} with flattened refs."""
    from .assembly import _merge_files, resolve_assembly
    from .plugins import import_modules

    holder = prefix.rstrip(".") or TOP_PARAMETERS
    if m.get("parameters"):
        out["blocks"][holder] = _holder_spec(m, holder)
    components = []
    for bname, spec in m["blocks"].items():
        hname = prefix + bname
        tname, twhere = spec["type"]
        params = {k: (_rebind(v, prefix, holder, m, out, f"{hname}.{k}", w), w) for k, (v, w) in spec["params"].items()}
        if not is_component(str(tname)):
            out["blocks"][hname] = dict(spec, params=params)
            continue
        # a modifier '= rho' follows a parameter of *this* assembly: resolved here, before going in
        spec = dict(spec, params=params)
        try:
            cpath = resolve_assembly(tname, spec["type_folder"], "").resolve()
        except AssemblyError:
            from .plugins import block_type
            try:
                block_type(str(tname), f"{twhere}block '{hname}': ")
            except AssemblyError as e:
                raise AssemblyError(f"{e}; nor an assembly (a relative path, shipped name or ROBOFISH_PATH file)") from None
            raise
        if cpath in chain:
            loop = " -> ".join(str(p) for p in chain[chain.index(cpath):]) + f" -> {cpath}"
            raise AssemblyError(f"{twhere}component cycle: block '{hname}' (type {tname}) uses an assembly "
                                f"that uses it: {loop}")
        inner = _merge_files(cpath)
        import_modules(inner["imports"])
        out["imports"] += inner["imports"]
        # the extends chain of the top file stays d.files (base first, the top last); components apart
        out["component_files"] += [f for f in inner["files"] if f not in out["component_files"]]
        if spec["structure"]:
            k, (_, w) = next(iter(spec["structure"].items()))
            raise AssemblyError(f"{w}block '{hname}': a component ({tname}) takes 'params' and 'replace', not 'structure'")
        _modify(inner, hname, str(tname), spec["params"], spec.get("replace", {}))
        components.append(hname)
        interfaces[hname] = _expand(inner, hname + ".", chain + (cpath,), out, interfaces)
        out["removed"].update({f"{hname}.{k}": w for k, w in inner["removed"].items()})
    resolve = _Resolver(prefix, interfaces)
    consumed = set()
    for dest, (src, where) in m["connections"].items():
        d = resolve.dest(dest, where)
        consumed.add(d)
        s = [resolve.source(x, where) for x in src] if isinstance(src, list) else resolve.source(src, where)
        out["connections"][d] = (s, where)
    for key, where in m.get("cut", {}).items():
        out["cut"][prefix + key] = where
    for cname, (members, where) in m.get("connectors", {}).items():
        out["connectors"][prefix + cname] = (_members(cname, members, m, resolve, out, where), where)
    for key, (raw, where) in m["initial"].items():
        out["initial"][prefix + key] = (raw, where)
    for key, (pose, where) in m.get("init", {}).items():
        if isinstance(pose, dict):
            out["poses"].setdefault(prefix + key, {}).update({k: (v, where) for k, v in pose.items()})
        else:
            out["poses"].setdefault(prefix.rstrip("."), {})[key] = (pose, where)
    # the interface: declared inputs/outputs, plus the unconsumed inputs of its components
    iface = {"inputs": {}, "outputs": {}}
    for iname, (spec, where) in m["inputs"].items():
        s = dict(spec, to=resolve.dest(spec["to"], where)) if isinstance(spec, dict) and "to" in spec else spec
        iface["inputs"][iname] = (s, where)
    for oname, (spec, where) in m["outputs"].items():
        s = dict(spec, **{"from": resolve.source(spec["from"], where)}) if isinstance(spec, dict) and "from" in spec else spec
        iface["outputs"][oname] = (s, where)
    fed = {s["to"] for s, _ in iface["inputs"].values() if isinstance(s, dict) and "to" in s}
    declared_outputs = bool(m["outputs"])
    for c in components:
        rel = c[len(prefix):]
        for n, (s, w) in interfaces[c]["inputs"].items():
            if s.get("to") not in consumed and s.get("to") not in fed:
                iface["inputs"][f"{rel}.{n}"] = (s, w)
        if not declared_outputs:
            for n, (s, w) in interfaces[c]["outputs"].items():
                iface["outputs"][f"{rel}.{n}"] = (s, w)
    if top:
        out["inputs"].update(iface["inputs"])
        out["outputs"].update(iface["outputs"])
    return iface


def _members(cname: str, members, m: dict, resolve, out: dict, where: str) -> list:
    """A component's connector ``motion: body.motion`` or ``motion: [body.V, body.omega]``: the
    flattened refs it stands for (an inner component's connector stands for its own members)."""
    if cname in m["inputs"] or cname in m["outputs"] or "." in cname:
        raise AssemblyError(f"{where}connector '{cname}': " + ("a connector is one name, not dotted" if "." in cname
                            else f"the assembly already has an {'input' if cname in m['inputs'] else 'output'} "
                            f"'{cname}'; give the connector another name"))
    flat = []
    for text in members if isinstance(members, list) else [members]:
        ref = resolve.source(text, where)
        if ref == resolve.prefix + str(text).strip():
            ref = resolve.dest(text, where)
        flat += out["connectors"].get(ref, ([ref], ""))[0]
    return flat


class _Resolver:
    """Flattened names of the refs written in one assembly: a component's port (``fish1.f``,
    ``fish1.X``) becomes the inner port it stands for, any other ref gets the prefix."""

    def __init__(self, prefix: str, interfaces: dict):
        self.prefix, self.interfaces = prefix, interfaces

    def _lookup(self, text, where, kind: str):
        if not isinstance(text, str):
            raise AssemblyError(f"{where}expected block.port, got {text!r}")
        path, port, sel = split_name(text)
        full = self.prefix + path
        if path and full in self.interfaces:
            ports = self.interfaces[full][kind]
            key = "to" if kind == "inputs" else "from"
            if port in ports and isinstance(ports[port][0], dict) and key in ports[port][0]:
                inner = ports[port][0][key]
                if sel:
                    if kind == "inputs":
                        raise AssemblyError(f"{where}{text}: connect a component's input whole")
                    ip, iport, isel = split_name(inner)
                    if isel:
                        raise AssemblyError(f"{where}{text}: {full}.{port} is one element ({inner}); "
                                            f"it has no elements to select")
                    inner = f"{ip}.{iport}{sel}"
                return inner
            return self.prefix + str(text).strip()
        return self.prefix + str(text).strip()

    def dest(self, text, where):
        return self._lookup(text, where, "inputs")

    def source(self, text, where):
        return self._lookup(text, where, "outputs")


class _Flat(str):
    """A binding already written with its flattened (absolute) source."""


def _rebind(raw, prefix: str, holder: str, m: dict, out: dict, target: str, where: str):
    """A binding inside a component, flattened: ``= rho`` (a parameter of the assembly) follows
    the holder's ``rho``; ``= body.mass`` follows ``<prefix>body.mass``."""
    if isinstance(raw, _Flat) or not (isinstance(raw, str) and raw.lstrip().startswith("=")):
        return raw
    ref = raw.lstrip()[1:].strip()
    name = re.match(r"^([A-Za-z_]\w*)", ref)
    if name and "." not in ref.split("[")[0]:
        if name[1] not in m.get("parameters", {}):
            raise AssemblyError(f"{where}'{raw}': no parameter '{name[1]}' in this assembly's 'parameters:' "
                                f"(has {', '.join(m.get('parameters', {})) or 'none'}); bind a block "
                                f"parameter as '= block.param'")
        out["strict"][target] = f"{holder}.{ref}"
        return _Flat(f"= {holder}.{ref}")
    return _Flat(f"= {prefix}{ref}")


def _holder_spec(m: dict, holder: str) -> dict:
    """The parameter-only block of an assembly's ``parameters:``."""
    names, decls, params, first = [], [], {}, None
    for pname, (spec, where) in m["parameters"].items():
        first = first or where
        spec = spec if isinstance(spec, dict) else {"value": spec}
        if "value" not in spec:
            raise AssemblyError(f"{where}parameter '{pname}' needs a 'value' (and may have unit, min, max, description)")
        unit = str(spec.get("unit", "")) or _unit_of(spec["value"])
        decls.append({"name": str(pname), "unit": unit, "min": spec.get("min"), "max": spec.get("max"),
                      "description": str(spec.get("description", "")), "default": _plain(spec["value"])})
        params[str(pname)] = (spec["value"], where)
        names.append(pname)
    return {"type": ("Parameters", first), "structure": {"declarations": (decls, first)}, "params": params,
            "where": first, "folder": None, "type_folder": None}


def _unit_of(value) -> str:
    if isinstance(value, str) and value.lstrip().startswith("="):
        return "1"
    if isinstance(value, list):
        return _unit_of(value[0]) if value else "1"
    if isinstance(value, str):
        body, _, unit = value.strip().rpartition(" ")
        return unit if body else "1"
    return "1"


def _plain(value):
    """A default of the declared shape (the value itself is converted and set as a parameter)."""
    if isinstance(value, list):
        return [0.0] * len(value)
    return 0.0


def _modify(inner: dict, hname: str, tname: str, mods: dict, replaces: dict) -> None:
    """Apply a component's modifiers (``params:`` with dotted keys) and ``replace:`` to its merged
    assembly, in place: a key reaches a block of it or, dotted further, a block of a component of it."""
    for key, (value, where) in replaces.items():
        spec = inner["blocks"].get(str(key))
        head, _, rest = str(key).partition(".")
        if spec is None and rest and head in inner["blocks"]:
            inner["blocks"][head].setdefault("replace", {})[rest] = (value, where)
            continue
        if spec is None:
            raise AssemblyError(f"{where}{hname}: replace '{key}': {tname} has no block '{key}' "
                                f"(blocks: {', '.join(inner['blocks'])})")
        if not spec.get("replaceable", (False,))[0]:
            raise AssemblyError(f"{where}{hname}: replace '{key}': block {key} of {tname} is not "
                                f"'replaceable: true' ({spec['where'].rstrip(': ')})")
        if not isinstance(value, dict) or "type" not in value:
            raise AssemblyError(f"{where}{hname}: replace '{key}': expected {{type: T, params: {{...}}}}")
        lines = getattr(value, "lines", {})
        path = where.split(":", 1)[0]
        at = lambda k: f"{path}:{lines.get(k, where)}: " if k in lines else where  # noqa: E731
        inner["blocks"][str(key)] = {
            "type": (str(value["type"]), at("type")),
            "structure": {str(k): (v, at("structure")) for k, v in (value.get("structure") or {}).items()},
            "params": {str(k): (v, at("params")) for k, v in (value.get("params") or {}).items()},
            "where": where, "folder": Path(path).parent, "type_folder": Path(path).parent,
            "constraint": (spec["type"][0], {k: v for k, (v, _) in spec["structure"].items()}, where, f"{hname}.{key}"),
        }
    for key, (value, where) in mods.items():
        m = _KEY.match(str(key).strip())
        if not m:
            raise AssemblyError(f"{where}{hname}: '{key}' is not a parameter name (block.param, block.param[i] or a "
                                f"parameter of {tname})")
        head, rest = m["head"], m["rest"]
        if rest is None or head == str(key).split("[")[0] and "." not in str(key):
            pname = str(key).split("[")[0].strip()
            if pname not in inner.get("parameters", {}):
                raise AssemblyError(f"{where}{hname}: unknown parameter '{key}' ({tname} has parameters: "
                                    f"{', '.join(inner.get('parameters', {})) or 'none'}; a block's parameter is "
                                    f"written block.param, blocks: {', '.join(inner['blocks'])})")
            spec, w = inner["parameters"][pname]
            spec = dict(spec) if isinstance(spec, dict) else {"value": spec}
            spec.setdefault("unit", _unit_of(spec.get("value")))
            spec["value"] = value
            inner["parameters"][pname] = (spec, where)
            continue
        block = inner["blocks"].get(head)
        if block is None:
            raise AssemblyError(f"{where}{hname}: unknown parameter '{key}': {tname} has no block '{head}' "
                                f"(blocks: {', '.join(inner['blocks'])})")
        old = block["params"].get(rest.split("[")[0].strip())
        if old is not None and isinstance(old[0], str) and old[0].lstrip().startswith("="):
            raise AssemblyError(f"{where}{hname}: {key} is bound ({head}.{rest.split('[')[0]}: {old[0].strip()}, "
                                f"{old[1].rstrip(': ')}): set what it follows instead")
        block["params"][rest] = (value, where)


# ------------------------------------------------------------------ wiring: connectors and sums
def _ports(block, ref, kind: str, where: str, text: str):
    """The port names ``ref`` stands for on ``block``: its port, or the ports of its connector."""
    if block.port(kind, ref.port) is not None:
        return None, [ref.port]
    try:
        conn = block.connector(ref.port)
    except ValueError as e:
        raise AssemblyError(f"{where}{e}") from None
    if conn is None or conn[0] != kind:
        names = [p.name for p in (block.inputs if kind == "input" else block.outputs)]
        conns = [n for n in block.connectors if block.connector(n)[0] == kind]
        raise AssemblyError(f"{where}{ref.block} ({type(block).__name__}) has no {kind} port "
                            f"'{ref.port}' ({kind}s: {', '.join(names) or 'none'}"
                            + (f"; connectors: {', '.join(conns)}" if conns else "") + ")")
    return ref.port, [p.name for p in conn[1]]


def _fed_by(d, ref):
    """An input port used as a source (``imu.F: body.F``) stands for the signal that feeds it:
    that Ref (with the selections composed), or None while it is not wired yet."""
    from .graph import Ref

    for c in d.connections:
        if (c.dest.block, c.dest.port) == (ref.block, ref.port):
            s = c.source
            if ref.start is None:
                return s
            base = s.start or 0
            stop = base + ref.stop if ref.stop is not None else s.stop
            return Ref(s.block, s.port, base + ref.start, stop)
    return None


def _side(d, text: str, kind: str, where: str, groups: dict):
    """What one side of a connection stands for: (connector name or None, {port name: Ref}).
    A component's connector (``fish1.motion``, in ``groups``) maps its members' port names to them."""
    from .graph import Ref

    ref = Ref.parse(text, where)
    key = f"{ref.block}.{ref.port}"
    if key not in groups:
        conn, names = _ports(d._block(ref.block, where), ref, kind, where, text)
        return conn, {n: Ref(ref.block, n if conn else ref.port, ref.start, ref.stop) for n in names}
    return key, _group_ports(d, key, kind, groups, ref, text, where)


def _group_ports(d, key: str, kind: str, groups: dict, ref=None, text=None, where=None) -> dict:
    """{port name: Ref} of the members of component connector ``key`` used as ``kind``s (``ref``:
    how a connection wrote it, with an element selection for each of its ports)."""
    from .graph import Ref

    members, declared = groups[key]
    where = declared if where is None else where
    ports: dict = {}
    for member in members:
        mref = Ref.parse(member, declared)
        mb = d._block(mref.block, declared)
        try:
            conn, names = _ports(mb, mref, kind, declared, member)
        except AssemblyError:
            other = "output" if kind == "input" else "input"
            if mb.port(other, mref.port) is None and (mb.connector(mref.port) or (other,))[0] != other:
                raise
            raise AssemblyError(f"{where}{text or key} is a connector of {other}s ({member}, {declared.rstrip(': ')}): "
                                f"connect it as a {'destination' if other == 'input' else 'source'}") from None
        sel = ref is not None and ref.start is not None
        if mref.start is not None and sel:
            raise AssemblyError(f"{where}{text}: its member {member} already selects elements")
        for n in names:
            if n in ports:
                raise AssemblyError(f"{declared}connector {key}: two members have a port '{n}' ({ports[n]}, {member})")
            start, stop = (ref.start, ref.stop) if sel else (mref.start, mref.stop)
            ports[n] = Ref(mref.block, n if conn else mref.port, start, stop)
    return ports


def check_connectors(d, groups: dict) -> None:
    """Every declared component connector names ports (or connectors) of its blocks, all inputs
    or all outputs, no port name twice."""
    from .graph import Ref

    for key, (members, where) in groups.items():
        kinds = {"input", "output"}
        for member in members:
            ref = Ref.parse(member, where)
            block = d._block(ref.block, where)
            conn = block.connector(ref.port) if ref.port in block.connectors else None
            has = {k for k in ("input", "output") if block.port(k, ref.port) is not None or (conn and conn[0] == k)}
            if not has:
                raise AssemblyError(f"{where}connector {key}: {ref.block} ({type(block).__name__}) has no port or "
                                    f"connector '{ref.port}'")
            if not kinds & has:
                raise AssemblyError(f"{where}connector {key} mixes inputs and outputs ({', '.join(members)}): "
                                    f"a connector is all inputs or all outputs")
            kinds &= has
        _group_ports(d, key, sorted(kinds)[0], groups)  # two members with one port name


def connect(d, dest: str, src, where: str, cut=(), groups=None) -> bool:
    """Wire ``dest: src`` into diagram ``d``: ports or connectors (matched by port name; an element
    selection on a source connector selects in each of its ports); a list of sources is summed in
    its order by a :class:`Sum` block (the flow rule), ``<block>_<port>_sum``.  An input port as a
    source reads what feeds it; False when that is not wired yet (call again later).  ``cut``: the
    ``block.port`` names a variant disconnected (``hull.V: null``) out of a connector's connection.
    ``groups``: the components' connectors, ``{"fish1.motion": ([member refs], where)}``."""
    from .graph import Ref
    from . import units

    groups = groups or {}
    resolved = []
    for text in (src if isinstance(src, list) else [src]):
        sref = Ref.parse(str(text), where)
        if f"{sref.block}.{sref.port}" not in groups:
            sb = d._block(sref.block, where)
            if sb.port("output", sref.port) is None and sb.port("input", sref.port) is not None:
                sref = _fed_by(d, sref)
                if sref is None:
                    return False
                text = str(sref)
        resolved.append(str(text))
    src = resolved if isinstance(src, list) else resolved[0]

    dref = Ref.parse(dest, where)
    dconn, dports = _side(d, dest, "input", where, groups)
    if dconn is not None and dref.start is not None:
        raise AssemblyError(f"{where}{dest}: connect a whole connector (select elements on the source)")
    dnames = list(dports)
    summed = isinstance(src, list)
    per_port = {n: [] for n in dnames}
    for text in (src if summed else [src]):
        sconn, sports = _side(d, str(text), "output", where, groups)
        snames = list(sports)
        if (sconn is None) != (dconn is None):
            one, other = (str(text), dest) if sconn is not None else (dest, str(text))
            raise AssemblyError(f"{where}{one} is a connector, {other} is a port: connect a connector to a connector")
        if dconn is not None:
            missing = [n for n in dnames if n not in snames]
            extra = [n for n in snames if n not in dnames]
            if missing or extra:
                side, port = (str(text), missing[0]) if missing else (dest, extra[0])
                raise AssemblyError(f"{where}connector mismatch: {dest} ({', '.join(dnames)}) <- {text} "
                                    f"({', '.join(snames)}): {side.split('[')[0]} has no port '{port}'")
        for n in dnames:
            per_port[n].append(sports[n] if dconn is not None else sports[snames[0]])
    for n, refs in per_port.items():
        target = dports[n]
        if f"{target.block}.{target.port}" in cut:
            continue
        if len(refs) == 1:
            d.connect(refs[0], target, where)
            continue
        port = d.blocks[target.block].port("input", target.port)
        for r in refs:  # both sides named here: the Sum in between is the loader's
            _, sp, s0, s1 = d._port(r, "output", where)
            if units.normalise(sp.unit) != units.normalise(port.unit) or s1 - s0 != port.size:
                raise AssemblyError(f"{where}{r} [{sp.unit}, {s1 - s0} element(s)] cannot be summed into "
                                    f"{target.block}.{target.port} [{port.unit}, {port.size} element(s)]")
        from .plugins import block_type  # the registry's Sum: the loader does not import blocks

        Sum = block_type("Sum")
        name = f"{target.block}_{target.port}_sum"
        d.where[name] = where
        d.add(name, Sum(n=len(refs), size=port.size, unit=port.unit))
        for i, r in enumerate(refs):
            d.connect(r, Ref(name, f"u{i}"), where)
        d.connect(Ref(name, "y"), target, where)
    return True


def check_replacement(block, spec: dict) -> None:
    """A replacement keeps the replaceable block's ports (name, size, unit); it may add outputs."""
    from .plugins import block_type

    tname, structure, where, path = spec["constraint"]
    try:
        was = block_type(str(tname))(**structure)
    except (TypeError, ValueError, AssemblyError):
        return  # the replaced declaration itself is not instantiable alone: nothing to compare with
    new, old = type(block).__name__, type(was).__name__
    for kind, ports in (("input", was.inputs), ("output", was.outputs)):
        for p in ports:
            q = block.port(kind, p.name)
            if q is None:
                raise AssemblyError(f"{where}replace {path}: {new} has no {kind} port '{p.name}' (the replaceable "
                                    f"{old}'s {kind}s: {', '.join(x.name for x in ports)})")
            if q.size != p.size or q.unit != p.unit:
                raise AssemblyError(f"{where}replace {path}: {new}.{p.name} is [{q.unit}, size {q.size}], "
                                    f"the replaceable {old}.{p.name} is [{p.unit}, size {p.size}]")
    extra = [p.name for p in block.inputs if was.port("input", p.name) is None]
    if extra:
        raise AssemblyError(f"{where}replace {path}: {new} has an extra input port '{extra[0]}' that {old} "
                            f"does not have (nothing feeds it; inputs of {old}: "
                            f"{', '.join(x.name for x in was.inputs) or 'none'})")
