"""``robofish params ASSEMBLY [--json]``: every parameter with its value, unit, bounds, description
and where it was set (file:line, a binding, ``--set``, or the block's default)."""
from __future__ import annotations

import json

import numpy as np

from .assembly import load_layout
from .layout import parameter_table  # noqa: F401  (the table lives with the layout)


def add_arguments(p):
    p.add_argument("assembly", help="assembly YAML file or shipped name (e.g. robofish)")
    p.add_argument("--set", nargs="*", action="extend", default=[], metavar="block.param=V",
                   help='parameter values in the YAML syntax, e.g. "hydro3.S=60 cm^2" (repeatable)')
    p.add_argument("--json", action="store_true", help="one JSON list of records instead of a table")


def format_table(rows) -> str:
    def fmt(v):
        return "[" + ", ".join(f"{x:g}" for x in v) + "]" if isinstance(v, list) else f"{v:g}"

    def bounds(r):
        if r["min"] is None and r["max"] is None:
            return ""
        lo = "-inf" if r["min"] is None else f"{r['min']:g}"
        hi = "inf" if r["max"] is None else f"{r['max']:g}"
        return f"[{lo}, {hi}]"

    cells = [(r["name"], fmt(r["value"]), r["unit"], bounds(r), r["source"],
              r["description"] + (f" (drives {', '.join(r['drives'])})" if r.get("drives") else "")) for r in rows]
    head = ("parameter", "value", "unit", "bounds", "set at", "description")
    widths = [max(len(c[i]) for c in cells + [head]) for i in range(5)]
    lines = []
    for c in [head] + cells:
        lines.append("  ".join(c[i].ljust(widths[i]) for i in range(5)) + "  " + c[5])
    return "\n".join(line.rstrip() for line in lines)


def run(args) -> int:
    layout = load_layout(args.assembly, args.set)
    rows = parameter_table(layout)
    if args.json:
        print(json.dumps(rows, indent=1, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else str(o)))
    else:
        print(f"{layout.diagram.name}: {len(rows)} parameters ({layout.diagram.source})")
        print(format_table(rows))
    return 0
