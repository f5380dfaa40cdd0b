"""Strict schemas for the YAML files robofish reads (assemblies, schedules, scenarios, manifests).

A schema is built from a few small types (``Map``, ``List``, ``Num``, ``Str``, ``Null``, ``Any``,
``OneOf``); :func:`check` walks a document against one and raises the reader's error class with a
one-line message naming ``file:line``, the key, and the keys or types allowed.  :func:`load` reads a
file keeping the line of every key and list item (and refuses duplicate keys), so the messages can
point at the line.
"""
from __future__ import annotations

import math
from pathlib import Path

import yaml

from .errors import RobofishError


# ------------------------------------------------------------------------------ YAML with lines
class LinedDict(dict):
    """A mapping that remembers the line of each key (``lines``) and its own (``line``)."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.lines: dict = {}
        self.line = 0


class LinedList(list):
    """A list that remembers the line of each item."""

    def __init__(self, *a):
        super().__init__(*a)
        self.lines: dict = {}
        self.line = 0


class _Loader(yaml.SafeLoader):
    error = RobofishError


#: libyaml's parser where PyYAML has it (~10x faster); a file it refuses is parsed again by
#: _Loader, so the message is the same either way
_FastLoader = type("_FastLoader", (yaml.CSafeLoader,), {"error": RobofishError}) if yaml.__with_libyaml__ else None


def _mapping(loader, node, deep=False):
    loader.flatten_mapping(node)
    out = LinedDict()
    out.line = node.start_mark.line + 1
    for k_node, v_node in node.value:
        key = loader.construct_object(k_node, deep=True)
        line = k_node.start_mark.line + 1
        try:
            dup = key in out
        except TypeError:  # an unhashable key ({[1, 2]: x}); check() names it
            key, dup = str(key), False
        if dup:
            raise loader.error(f"{loader.name}:{line}: key '{key}' appears twice (first at line {out.lines[key]})"
                               + (" - an input can be connected only once" if "." in str(key) else ""))
        out[key] = loader.construct_object(v_node, deep=True)
        out.lines[key] = line
    return out


def _sequence(loader, node, deep=False):
    out = LinedList(loader.construct_object(v, deep=True) for v in node.value)
    out.line = node.start_mark.line + 1
    out.lines = {i: v.start_mark.line + 1 for i, v in enumerate(node.value)}
    return out


for _cls in (_Loader, _FastLoader):
    if _cls is not None:
        _cls.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping)
        _cls.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _sequence)


def _parse(text: str, path: Path, error, base):
    loader = type("Loader", (base,), {"error": error})(text)
    loader.name = str(path)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def load(path, error=RobofishError, what: str = "file"):
    """Parse a YAML file with line numbers; a missing, unreadable, malformed or empty file raises
    ``error`` naming the file (and the line)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise error(f"{path}: cannot read ({getattr(e, 'strerror', None) or e})") from None
    try:
        try:
            data = _parse(text, path, error, _FastLoader) if _FastLoader else _parse(text, path, error, _Loader)
        except yaml.YAMLError:
            if not _FastLoader:
                raise
            data = _parse(text, path, error, _Loader)  # the pure-Python parser's message and line
    except yaml.reader.ReaderError as e:  # a character YAML refuses (NUL, \x01 ...): the reader checks first
        line = text.count("\n", 0, e.position) + 1
        column = e.position - text.rfind("\n", 0, e.position)
        char = e.character if isinstance(e.character, int) else ord(str(e.character)[:1] or "\0")
        raise error(f"{path}:{line}:{column}: malformed YAML: control character U+{char:04X} "
                    f"is not allowed") from None
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        line = f":{mark.line + 1}" if mark else ""
        raise error(f"{path}{line}: malformed YAML: {e.problem or e.context}") from None
    except yaml.YAMLError as e:
        raise error(f"{path}: malformed YAML: {str(e).splitlines()[0]}") from None
    if data is None:
        raise error(f"{path}: the {what} is empty")
    return data


# ------------------------------------------------------------------------------ schema types
class Spec:
    name = "a value"

    def errors(self, value) -> str | None:
        """None if ``value`` fits, else what was expected."""
        raise NotImplementedError


class Any(Spec):
    name = "any value"

    def errors(self, value):
        return None


class Null(Spec):
    name = "null"

    def errors(self, value):
        return None if value is None else self.name


class Bool(Spec):
    name = "true or false"

    def errors(self, value):
        return None if isinstance(value, bool) else self.name


class Str(Spec):
    name = "a string"

    def errors(self, value):
        return None if isinstance(value, str) else self.name


class Num(Spec):
    """A number (not a bool, not NaN), optionally within [lo, hi] and finite."""

    def __init__(self, lo=None, hi=None, finite=True, integer=False, positive=False):
        self.lo, self.hi, self.finite, self.integer, self.positive = lo, hi, finite, integer, positive
        kind = "an integer" if integer else ("a finite number" if finite else "a number")
        rng = " > 0" if positive else ""
        if lo is not None and hi is not None:
            rng = f" in [{lo:g}, {hi:g}]"
        elif lo is not None:
            rng = f" >= {lo:g}"
        elif hi is not None:
            rng = f" <= {hi:g}"
        self.name = kind + rng

    def errors(self, value):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return self.name
        if self.integer and not isinstance(value, int):
            return self.name
        if math.isnan(value) or (self.finite and not math.isfinite(value)):
            return self.name
        if (self.lo is not None and value < self.lo) or (self.hi is not None and value > self.hi) \
                or (self.positive and not value > 0):
            return self.name
        return None


class OneOf(Spec):
    def __init__(self, *specs):
        self.specs = specs
        self.name = " or ".join(s.name for s in specs)

    def errors(self, value):
        return None if any(_fits(s, value) for s in self.specs) else self.name


class List(Spec):
    def __init__(self, item: Spec = Any(), min_len: int = 0):
        self.item, self.min_len = item, min_len
        size = "" if not min_len else ("non-empty " if min_len == 1 else f"at-least-{min_len}-item ")
        self.name = f"a {size}list" + ("" if isinstance(item, Any) else f" (each item {item.name})")

    def errors(self, value):
        return None if isinstance(value, list) and len(value) >= self.min_len else self.name


class Map(Spec):
    """A mapping with declared ``fields`` (name -> Spec), ``required`` names, and ``extra``: the
    Spec of any other key (None: other keys are refused)."""

    def __init__(self, fields: dict | None = None, required=(), extra: Spec | None = None, name: str = "",
                 noun: str = "key"):
        self.fields, self.required, self.extra, self.noun = dict(fields or {}), tuple(required), extra, noun
        self.name = name or "a mapping"

    def errors(self, value):
        return None if isinstance(value, dict) else self.name


def _fits(spec: Spec, value) -> bool:
    try:
        _walk(value, spec, "", "", lambda msg: (_ for _ in ()).throw(_Mismatch()))
    except _Mismatch:
        return False
    return True


class _Mismatch(Exception):
    pass


def _type_name(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    if isinstance(value, str):
        return f"the string '{value}'" if len(value) < 40 else "a string"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    return type(value).__name__


def _walk(value, spec: Spec, key: str, where: str, fail) -> None:
    expected = spec.errors(value)
    if expected is not None and not isinstance(spec, OneOf):
        fail(f"{where}{key + ': ' if key else ''}expected {expected}, got {_type_name(value)}")
    if isinstance(spec, OneOf):
        if expected is None:
            return
        # one alternative of the value's own shape (a mapping, a list): report its inner mismatch
        shaped = [s for s in spec.specs if isinstance(s, (Map, List)) and s.errors(value) is None]
        if len(shaped) == 1:
            _walk(value, shaped[0], key, where, fail)
        fail(f"{where}{key + ': ' if key else ''}expected {expected}, got {_type_name(value)}")
    if isinstance(spec, Map):
        path = where.split(":", 1)[0] if where else ""
        for k in value:
            at = _at(path, value, k)
            sub = f"{key}.{k}" if key else str(k)
            if not isinstance(k, str):
                fail(f"{at}{sub}: a key must be a name, got {_type_name(k)}")
            if k in spec.fields:
                _walk(value[k], spec.fields[k], sub, at, fail)
            elif spec.extra is not None:
                _walk(value[k], spec.extra, sub, at, fail)
            else:
                allowed = ", ".join(sorted(spec.fields)) or "none"
                fail(f"{at}{sub}: unknown {spec.noun} '{k}' ({spec.noun}s: {allowed})")
        for r in spec.required:
            if r not in value:
                fail(f"{_at(path, value, None)}{key + ': ' if key else ''}missing '{r}' "
                     f"(keys: {', '.join(sorted(spec.fields))})")
    elif isinstance(spec, List):
        path = where.split(":", 1)[0] if where else ""
        for i, item in enumerate(value):
            _walk(item, spec.item, f"{key}[{i}]" if key else f"entry {i + 1}", _at(path, value, i), fail)


def _at(path: str, container, key) -> str:
    lines = getattr(container, "lines", {})
    line = lines.get(key) if key is not None else None
    line = line or getattr(container, "line", 0)
    if not path:
        return ""
    return f"{path}:{line}: " if line else f"{path}: "


def check(data, spec: Spec, path, error=RobofishError) -> None:
    """Raise ``error("file:line: key: ...")`` at the first place where ``data`` does not fit ``spec``."""
    def fail(msg):
        raise error(msg)
    _walk(data, spec, "", f"{path}:{getattr(data, 'line', 1) or 1}: ", fail)


# ------------------------------------------------------------------------------ the project's files
#: a parameter or initial-state value: a number, "value unit", a binding ("= body.mass"), or a list
QUANTITY = OneOf(Num(), Str(), List(OneOf(Num(), Str()), min_len=1))

_DESCRIPTION = OneOf(Str(), List(Str()))
_REPLACEMENT = Map({"type": Str(), "description": Str(), "structure": Map(extra=Any()), "params": Map(extra=QUANTITY)},
                   required=("type",), name="a replacement {type: T, params: {...}}")
ASSEMBLY = Map({
    "name": Str(), "description": Str(), "extends": Str(), "imports": List(Str()),
    "blocks": Map(extra=OneOf(Null(), Map({"type": Str(), "description": Str(),
                                           "structure": Map(extra=Any()),
                                           "params": Map(extra=QUANTITY), "replaceable": Bool(),
                                           "replace": Map(extra=_REPLACEMENT)}, name="a block mapping"))),
    # destination: source, or a list of sources that add up (the flow rule)
    "connections": Map(extra=OneOf(Null(), Str(), List(Str(), min_len=1))),
    # a component's named groups of its inner ports: {motion: body.motion} or {motion: [body.V, body.omega]}
    "connectors": Map(extra=OneOf(Null(), Str(), List(Str(), min_len=1))),
    "parameters": Map(extra=OneOf(Null(), QUANTITY, Map({"value": QUANTITY, "unit": Str(), "description": Str(),
                                                         "min": Num(finite=False), "max": Num(finite=False)},
                                                        required=("value",), name="a parameter mapping"))),
    # initial poses of components: {fish2: {Y: 0.3, yaw: 10}} (m, deg, m/s, deg/s)
    "init": Map(extra=OneOf(Num(), Map(extra=Num(), name="a pose mapping {X: m, yaw: deg, ...}"))),
    # several names ("P1 P2 P3") take one element each of the port, and a description each if a list
    "inputs": Map(extra=OneOf(Null(), Map({"to": Str(), "unit": Str(), "description": _DESCRIPTION, "start": Num(),
                                           "min": Num(finite=False), "max": Num(finite=False)},
                                          required=("to",), name="an input mapping"))),
    "outputs": Map(extra=OneOf(Null(), Map({"from": Str(), "unit": Str(), "description": _DESCRIPTION},
                                           required=("from",), name="an output mapping"))),
    "initial": Map(extra=OneOf(Null(), QUANTITY)),
}, name="an assembly mapping (name, blocks, connections, inputs, outputs, ...)", noun="section")

#: one entry of a schedule: a time and command values
SCHEDULE_ENTRY = Map({"t": Num(lo=0)}, required=("t",), extra=Num(), name="an entry {t: s, NAME: value}")
SCHEDULE = OneOf(List(SCHEDULE_ENTRY, min_len=1),
                 Map({"schedule": List(SCHEDULE_ENTRY, min_len=1)}, required=("schedule",),
                     name="a mapping {schedule: [...]}"))

_CLAIM = Map({"text": Str(), "metric": Str(), "paper": Num(), "measured": Num(), "rel_tol": Num(positive=True),
              "above": Num(), "below": Num(), "abs_above": Num(), "abs_below": Num()},
             required=("text", "metric"), name="a claim mapping")

SCENARIO = Map({
    "name": Str(), "title": Str(), "figure": Str(), "description": Str(),
    "duration": Num(positive=True), "record_dt": Num(positive=True),
    "commands": Map(extra=Num()), "schedule": List(SCHEDULE_ENTRY), "initial": Map(extra=Num()),
    "panels": List(Str()), "metrics": List(Str()), "claims": List(_CLAIM),
}, required=("duration", "commands"), name="a scenario mapping (duration, commands, ...)")

_TARGET = Map({"value": Num(), "sigma": Num(positive=True), "window": List(Num(lo=0), min_len=2),
               "kind": Str()}, required=("value", "window"), name="a target {value, sigma, window: [t0, t1]}")
MANIFEST_RUN = Map({"name": Str(), "csv": Str(), "commands": Map(extra=Num()), "channels": List(Str()),
                    "targets": Map(extra=_TARGET), "duration": Num(positive=True),
                    "schedule": List(SCHEDULE_ENTRY), "init": Map(extra=Num()),
                    "sigma": Map(extra=Num(positive=True))}, name="a run mapping (csv or targets, commands, ...)")
MANIFEST = OneOf(List(MANIFEST_RUN, min_len=1), Map({"runs": List(MANIFEST_RUN, min_len=1)}, required=("runs",),
                                                   name="a mapping {runs: [...]}"))
