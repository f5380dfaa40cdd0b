"""SI base-unit exponents of the unit strings blocks declare (for the FMU's UnitDefinitions)."""
from __future__ import annotations

import math
import re

# unit -> (exponents over kg, m, s, rad; factor to SI)
_BASE = {"kg": ({"kg": 1}, 1.0), "m": ({"m": 1}, 1.0), "s": ({"s": 1}, 1.0), "rad": ({"rad": 1}, 1.0),
         "deg": ({"rad": 1}, math.pi / 180), "N": ({"kg": 1, "m": 1, "s": -2}, 1.0),
         "Hz": ({"s": -1}, 1.0), "1": ({}, 1.0)}
_TOKEN = re.compile(r"([*/]?)\s*([A-Za-z]+|1)(?:\^(-?\d+))?")


def base_unit(unit: str) -> dict | None:
    """'kg*m^2' -> {'kg': '1', 'm': '2'}; 'deg/s' -> {'rad': '1', 's': '-1', 'factor': ...};
    None when a token is unknown (the unit is then declared by name only)."""
    exps: dict[str, int] = {}
    factor = 1.0
    pos = 0
    text = unit.replace(" ", "")
    for m in _TOKEN.finditer(text):
        if m.start() != pos:
            return None
        pos = m.end()
        op, name, power = m.groups()
        if name not in _BASE:
            return None
        sign = -1 if op == "/" else 1
        n = sign * int(power or 1)
        base, f = _BASE[name]
        for k, e in base.items():
            exps[k] = exps.get(k, 0) + e * n
        factor *= f ** n
    if pos != len(text) or not text:
        return None
    out = {k: str(v) for k, v in exps.items() if v}
    if factor != 1.0:
        out["factor"] = f"{factor:.17g}"
    return out
