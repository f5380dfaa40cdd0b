"""Actions: a Box in [-1, 1], one element per CPG command a task uses, mapped linearly onto the
command's declared input range and rate limited; and the checks that name a bad action, seed or
reset option in one line."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import RobofishError

#: default rate limit: a command moves at most this fraction of its range per second
RATE_LIMIT = 2.0


class EnvError(RobofishError, ValueError):
    """A bad action, seed, reset option or environment argument (one line, names the culprit)."""


@dataclass(frozen=True)
class Command:
    """One action element: ``label`` drives the plant inputs ``inputs`` (e.g. P -> P1, P2)."""

    label: str
    inputs: tuple
    lo: float
    hi: float
    unit: str

    def to_input(self, a: np.ndarray) -> np.ndarray:
        """[-1, 1] -> [lo, hi] (the input's unit)."""
        return np.clip(self.lo + (a + 1.0) * 0.5 * (self.hi - self.lo), self.lo, self.hi)

    def to_action(self, value) -> np.ndarray:
        return 2.0 * (np.asarray(value, dtype=float) - self.lo) / (self.hi - self.lo) - 1.0


def commands_of(plant_inputs: dict, wanted: tuple, env_id: str) -> list[Command]:
    """The task's commands ((label, (input, ...)), ...) that the assembly has as inputs; the range
    is the first input's declared [min, max]."""
    out = []
    for label, names in wanted:
        present = tuple(n for n in names if n in plant_inputs)
        if present:
            si = plant_inputs[present[0]]
            out.append(Command(label, present, float(si.min), float(si.max), si.unit))
    if not out:
        want = ", ".join(n for _, names in wanted for n in names)
        raise EnvError(f"{env_id}: the assembly has none of the commands this task drives ({want}); "
                       f"its inputs are {', '.join(plant_inputs) or 'none'}")
    return out


def check_actions(actions, n_members: int, n_act: int, env_id: str, t: float) -> np.ndarray:
    """(n_members, n_act) float64 actions, or an EnvError naming the member, element and time."""
    a = np.asarray(actions)
    shape = (n_act,) if n_members == 0 else (n_members, n_act)
    if a.shape == shape and a.dtype.kind == "f":   # the usual case, in a few operations (NaN fails <=)
        rows = a.astype(np.float64).reshape(max(n_members, 1), n_act)
        if np.logical_and.reduce(np.abs(rows) <= 1.0, axis=None):
            return rows
    if a.shape != shape:
        raise EnvError(f"{env_id}: action has shape {a.shape}, expected {shape} at t = {t:g} s")
    if not np.issubdtype(a.dtype, np.number) or np.issubdtype(a.dtype, np.complexfloating):
        raise EnvError(f"{env_id}: action of dtype {a.dtype} is not real numbers")
    a = a.astype(np.float64).reshape(max(n_members, 1), n_act)
    bad = ~np.isfinite(a) | (a < -1.0) | (a > 1.0)
    if bad.any():
        m, j = (int(i) for i in np.argwhere(bad)[0])
        where = f"action[{m}, {j}]" if n_members else f"action[{j}]"
        what = "is not a finite number" if not np.isfinite(a[m, j]) else "is outside the action space [-1, 1]"
        raise EnvError(f"{env_id}: {where} = {float(a[m, j]):g} {what} at t = {t:g} s")
    return a


def check_action(action, n_act: int, env_id: str, t: float) -> list:
    """One env's action as a list of floats, or :func:`check_actions`' EnvError (the usual case, a
    float array of the right shape inside [-1, 1], in one numpy call and three built-ins: max and
    min bound the numbers, a NaN makes the sum NaN)."""
    if type(action) is np.ndarray and action.shape == (n_act,) and action.dtype.char in "fd":
        values = action.tolist()           # float32 -> the same values as float64
        total = sum(values)
        if total == total and max(values) <= 1.0 and min(values) >= -1.0:
            return values
    return check_actions(action, 0, n_act, env_id, t)[0].tolist()


def check_seed(seed, env_id: str):
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise EnvError(f"{env_id}: seed must be a non-negative integer or None, got {seed!r}")
    return int(seed)


def check_options(options, allowed: dict, env_id: str) -> dict:
    """Reset options: a dict whose keys are in ``allowed`` ({key: description})."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise EnvError(f"{env_id}: reset options must be a dict, got {type(options).__name__}")
    for k in options:
        if k not in allowed:
            keys = "; ".join(f"{a} ({d})" for a, d in allowed.items())
            raise EnvError(f"{env_id}: unknown reset option '{k}' (options: {keys})")
    return dict(options)


def option_vector(options: dict, key: str, size: int, env_id: str, lo=None, hi=None) -> np.ndarray | None:
    """A reset option holding ``size`` finite numbers (inside [lo, hi] where given), or None."""
    if key not in options:
        return None
    try:
        v = np.asarray(options[key], dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise EnvError(f"{env_id}: reset option '{key}' = {options[key]!r} is not numbers") from None
    if v.size != size or not np.all(np.isfinite(v)):
        raise EnvError(f"{env_id}: reset option '{key}' = {options[key]!r} must be {size} finite number(s)")
    if lo is not None and (np.any(v < lo) or np.any(v > hi)):
        raise EnvError(f"{env_id}: reset option '{key}' = {options[key]!r} is outside [{lo}, {hi}]")
    return v
