"""The optional dependencies (pyproject.toml's extras): import one at robofish's own lower bound, or
say in one line what to install.  The bounds are read from robofish's package metadata, so that
pyproject.toml stays the one place they are written."""
from __future__ import annotations

import functools
import importlib
import re
from importlib import metadata

from .errors import RobofishError

_REQUIREMENT = re.compile(r"\s*([A-Za-z0-9_.\-]+)\s*(?:\[[^\]]*\])?\s*>=\s*([0-9][^,;\s]*)")
_EXTRA = re.compile(r"extra\s*==\s*['\"]([^'\"]+)['\"]")


@functools.lru_cache(maxsize=None)
def lower_bounds() -> dict:
    """distribution name (lower case) -> (lower bound, the extra that brings it, or None for the core)."""
    try:
        reqs = metadata.requires("robofish") or []
    except metadata.PackageNotFoundError:  # a copy without metadata (an FMU's private package)
        return {}
    out = {}
    for r in sorted(reqs, key=lambda r: _EXTRA.search(r) is not None):  # a core pin wins over an extra's
        m, extra = _REQUIREMENT.match(r), _EXTRA.search(r)
        if m and m.group(1).lower() != "robofish":
            out.setdefault(m.group(1).lower(), (m.group(2), extra.group(1) if extra else None))
    return out


def _release(version: str) -> tuple:
    """The numeric release of a version string: '0.3.30' -> (0, 3, 30); '1.1.0rc1' -> (1, 1, 0)."""
    m = re.match(r"\d+(?:\.\d+)*", version.strip())
    return tuple(int(p) for p in m.group(0).split(".")) if m else ()


def require(module: str, what: str, dist: str | None = None, error: type = RobofishError):
    """``import module`` for ``what`` (say "the FMU block"); a missing module, or an installed
    distribution older than robofish's lower bound for it, raises ``error`` with one line that names
    the version needed and the pip command."""
    dist = (dist or module).lower()
    low, extra = lower_bounds().get(dist, (None, None))
    target = f"'robofish[{extra}]'" if extra else f"'{dist}>={low}'" if low else dist
    try:
        mod = importlib.import_module(module)
    except ImportError as e:
        raise error(f"{what} needs {dist} (pip install {target}): {e}") from None
    if low:
        try:
            found = metadata.version(dist)
        except metadata.PackageNotFoundError:  # importable without metadata (vendored): trust it
            return mod
        if _release(found) < _release(low):
            raise error(f"{what} needs {dist} >= {low}, found {found} (pip install -U {target})")
    return mod
