"""CPG commands and schedules in the user's terms: ``f=1.0 P3=15`` and YAML schedule files."""
from __future__ import annotations

from pathlib import Path

from .errors import CommandError
from .io import read_yaml


def parse_assignments(items, what: str = "--cmd") -> dict:
    """['f=1.0', 'P3=15'] -> {'f': 1.0, 'P3': 15.0}; errors name the item."""
    out = {}
    for item in items or ():
        key, sep, val = str(item).partition("=")
        if not sep or not key.strip():
            raise CommandError(f"{what} {item}: expected NAME=VALUE")
        try:
            v = float(val)
        except ValueError:
            raise CommandError(f"{what} {item}: '{val}' is not a number") from None
        out[key.strip()] = v
    return out


def check_commands(commands: dict, inputs: dict, t: float = 0.0, where: str = "") -> None:
    """Validate values against the diagram's system inputs (finite, within [min, max])."""
    for k, v in commands.items():
        if k not in inputs:
            raise CommandError(f"{where}unknown command '{k}' (commands: {', '.join(inputs)})")
        inputs[k].check(v, t, where, "command")


def load_schedule(path, inputs: dict, duration: float | None = None, dt: float | None = None) -> list:
    """A schedule file: a list of ``{t: seconds, <command>: value, ...}`` entries (or a mapping
    ``schedule:`` of the same), times increasing and inside the run.  Returns [(t, {command: value})]."""
    from . import schema

    path = Path(path)
    data = read_yaml(path, CommandError, schema.SCHEDULE, "schedule")
    if isinstance(data, dict):
        data = data["schedule"]
    return parse_schedule(data, inputs, str(path), duration, dt, data.lines)


def parse_schedule(data, inputs: dict, where: str = "schedule", duration: float | None = None,
                   dt: float | None = None, lines: dict | None = None) -> list:
    """The entries of a schedule (a list of ``{t: s, command: value}`` dicts, from a file or given as
    Python data) -> [(t, {command: value})]: times increase and fall inside the run, commands are known
    and in range; errors name ``where`` (and the entry's line, with ``lines``) and the entry."""
    from .validate import schedule_times

    def at(i):
        line = (lines or {}).get(i)
        return f"{where}{f':{line}' if line else ''}: entry {i + 1}: "

    if not isinstance(data, list):
        raise CommandError(f"{where}: a schedule is a list of entries like {{'t': 0, 'f': 1.0, 'P3': 15}}")
    out = []
    for i, entry in enumerate(data):
        if not isinstance(entry, dict) or "t" not in entry:
            raise CommandError(f"{at(i)}needs a time 't' and commands")
        try:
            out.append((float(entry["t"]), {str(k): float(v) for k, v in entry.items() if k != "t"}))
        except (TypeError, ValueError):
            raise CommandError(f"{at(i)}values must be numbers") from None
    schedule_times(out, duration, where, dt, CommandError, lines)
    for i, (t, c) in enumerate(out):
        check_commands(c, inputs, t, at(i))
    return out
