"""Assembly files: where a name is found (beside the file, the shipped assemblies, ``ROBOFISH_PATH``)
and the merge of an ``extends`` chain into one mapping that keeps, for every value, the file and
line it was written at.  The shapes (sections, keys, mappings) are the schema's, checked as each
file is read; what the values mean is the loader's (:mod:`robofish.assembly`) and the component
expander's (:mod:`robofish.compose`), which both start here."""
from __future__ import annotations

import os
import re
from pathlib import Path

from . import schema
from .errors import AssemblyError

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
