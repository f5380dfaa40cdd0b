"""What identification fits: the paper's parameter groups and Table II bounds (Section IV-A), and the
parsing of ``--params`` / ``--bounds`` / ``--grid-step`` into :class:`FitParam`."""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

from ..errors import RobofishError

#: Table II: bounds of the hydrodynamic parameters (the same for both fin kinds)
TABLE_II = {"c_L1": (-1.0, 1.0), "c_L2": (-3.0, 3.0), "c_D0": (-1.0, 1.0), "c_D1": (-1.0, 1.0),
            "c_D2": (0.0, 3.0), "C_w": (0.0, 1.0), "C_v": (0.0, 1.0)}
#: the paper's grid intervals: 0.1 for fin lift/drag, 0.05 for moment-related coefficients
PAPER_STEP = {"c_L1": 0.1, "c_L2": 0.1, "c_D0": 0.1, "c_D1": 0.1, "c_D2": 0.1, "C_w": 0.05, "C_v": 0.05}
_FIN_COEFFS = ("c_L1", "c_L2", "c_D0", "c_D1", "c_D2")
#: Section IV-A's five groups; the two pectorals share their coefficients (tied with '+')
GROUPS = {
    "pectoral": [f"hydro1.{c}+hydro2.{c}" for c in _FIN_COEFFS],
    "caudal": [f"hydro3.{c}" for c in _FIN_COEFFS],
    "roll": ["hull.C_w[0]", "hull.C_v[0]"],
    "pitch": ["hull.C_w[1]", "hull.C_v[1]"],
    "yaw": ["hull.C_w[2]", "hull.C_v[2]"],
}


class IdentifyError(RobofishError):
    """Bad identification input: data files, manifests, parameters, bounds."""


_KEY = re.compile(r"^([A-Za-z_]\w*)\.([A-Za-z_]\w*)(?:\[(\d+)\])?$")


@dataclass
class FitParam:
    """One fitted number, written to one or more tied parameter slots ``block.param[index]``."""

    name: str
    slots: list          # [(block.param, index or None)]
    lo: float
    hi: float
    step: float

    @property
    def coeff(self) -> str:
        return self.slots[0][0].split(".", 1)[1]


#: what no fit may return, whatever Table II allows: a fin's drag at zero angle of attack (c_D0)
#: is never negative (Table II's [-1, 1] let the paper's search return c_D0 = -1)
PHYSICAL = {"c_D0": (0.0, None)}
#: the default search box: Table II, with c_D0, c_D1 >= 0 so that the drag c_D0 + c_D1 α + c_D2 α²
#: (c_D2 >= 0 in Table II) is non-negative at every angle; widen c_D1 with --bounds if you must
DEFAULT_BOUNDS = {**TABLE_II, "c_D0": (0.0, 1.0), "c_D1": (0.0, 1.0)}


def _default_bounds(pname: str):
    return DEFAULT_BOUNDS.get(pname)


def parse_params(specs, layout, bounds=None, steps=None, default_step=None) -> list:
    """``['hydro1.c_L1+hydro2.c_L1', 'hull.C_w[2]']`` -> [FitParam]; bounds {name: (lo, hi)}."""
    bounds = dict(bounds or {})
    steps = dict(steps or {})
    out = []
    for spec in specs:
        slots = []
        for part in str(spec).split("+"):
            m = _KEY.match(part.strip())
            if not m:
                raise IdentifyError(f"parameter '{part}': expected block.param or block.param[i]")
            key = f"{m.group(1)}.{m.group(2)}"
            try:
                _, decl = layout.param_decl(key)
            except RobofishError as e:
                raise IdentifyError(f"parameter '{part}': {e}") from None
            idx = None if m.group(3) is None else int(m.group(3))
            if idx is None and decl.size != 1:
                raise IdentifyError(f"parameter '{part}' has {decl.size} components: write {key}[0] .. "
                                    f"{key}[{decl.size - 1}]")
            if idx is not None and idx >= decl.size:
                raise IdentifyError(f"parameter '{part}': index {idx} out of range (size {decl.size})")
            slots.append((key, idx))
        name = str(spec).strip()
        pname = slots[0][0].split(".", 1)[1]
        # a tied parameter's bounds/step may be given under any of its slots
        aliases = [name] + [k if i is None else f"{k}[{i}]" for k, i in slots]
        alias = next((a for a in aliases if a in bounds), None)
        step_alias = next((a for a in aliases if a in steps), None)
        if alias is not None:
            lo, hi = bounds.pop(alias)
        elif _default_bounds(pname) is not None:
            lo, hi = _default_bounds(pname)
        else:
            raise IdentifyError(f"parameter '{name}' has no Table II bounds: give --bounds {name}=LO:HI")
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise IdentifyError(f"bounds of '{name}' must be finite numbers, got {lo}:{hi}")
        if lo >= hi:
            raise IdentifyError(f"bounds of '{name}': low {lo:g} must be below high {hi:g}")
        p_lo, p_hi = layout.param_decl(slots[0][0])[1].bounds
        phys = PHYSICAL.get(pname, (None, None))
        p_lo = phys[0] if p_lo is None else p_lo if phys[0] is None else max(p_lo, phys[0])
        p_hi = phys[1] if p_hi is None else p_hi if phys[1] is None else min(p_hi, phys[1])
        if (p_lo is not None and lo < p_lo) or (p_hi is not None and hi > p_hi):
            raise IdentifyError(f"bounds of '{name}' [{lo:g}, {hi:g}] leave the parameter's physical range "
                                f"[{p_lo if p_lo is not None else '-inf'}, {p_hi if p_hi is not None else 'inf'}]")
        step = steps.pop(step_alias) if step_alias else (default_step or PAPER_STEP.get(pname, (hi - lo) / 10))
        if not step > 0:
            raise IdentifyError(f"grid step of '{name}' must be positive, got {step}")
        out.append(FitParam(name, slots, float(lo), float(hi), float(step)))
    for left in (bounds, steps):
        if left:
            raise IdentifyError(f"bounds/step given for '{next(iter(left))}', which is not fitted "
                                f"(fitted: {', '.join(p.name for p in out)})")
    return out


def parse_ranges(items, what="--bounds") -> dict:
    """['hydro3.c_L1=0:2'] -> {'hydro3.c_L1': (0.0, 2.0)}."""
    out = {}
    for item in items or ():
        name, sep, rng = str(item).rpartition("=")
        lo, sep2, hi = rng.partition(":")
        try:
            if not sep or not sep2:
                raise ValueError
            out[name.strip()] = (float(lo), float(hi))
        except ValueError:
            raise IdentifyError(f"{what} {item}: expected NAME=LOW:HIGH (e.g. hydro3.c_L1=-1:1)") from None
    return out


def parse_steps(items) -> tuple:
    """['0.2'] -> (0.2, {}); ['hull.C_w[2]=0.1'] -> (None, {...})."""
    default, per = None, {}
    for item in items or ():
        name, sep, val = str(item).rpartition("=")
        try:
            v = float(val)
        except ValueError:
            raise IdentifyError(f"--grid-step {item}: expected a number or NAME=NUMBER") from None
        if sep:
            per[name] = v
        else:
            default = v
    return default, per
