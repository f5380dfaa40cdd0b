"""Unit names and conversions: degrees <-> radians directly, anything else pint knows (``cm^2`` ->
``m^2``, ``g`` -> ``kg``) through pint, imported only when a value is written in another unit."""
import functools
import math
import re

_ALIASES = {"N·m": "N*m", "Nm": "N*m", "N m": "N*m", "kg·m^2": "kg*m^2", "kg m^2": "kg*m^2",
            "kg·m²": "kg*m^2", "m²": "m^2", "m³": "m^3", "s⁻¹": "1/s", "°": "deg", "-": "1", "": "1",
            "N·m·s": "N*m*s", "kg/m³": "kg/m^3", "m/s²": "m/s^2", "°/s": "deg/s"}
_SCALE = {("deg", "rad"): math.pi / 180, ("rad", "deg"): 180 / math.pi,
          ("deg/s", "rad/s"): math.pi / 180, ("rad/s", "deg/s"): 180 / math.pi}


def normalise(unit: str) -> str:
    unit = str(unit).strip()
    return _ALIASES.get(unit, unit)


def scale(from_unit: str, to_unit: str) -> float | None:
    """Factor converting a value in ``from_unit`` to ``to_unit``, or None if they are incompatible."""
    a, b = normalise(from_unit), normalise(to_unit)
    if a == b:
        return 1.0
    if (a, b) in _SCALE:  # the common case (deg commands into rad ports) needs no pint import
        return _SCALE[(a, b)]
    return 1.0 if interchangeable(a, b) else _pint_scale(a, b)


@functools.lru_cache(maxsize=None)
def interchangeable(a: str, b: str) -> bool:
    """Whether a value in unit ``a`` means the same number in unit ``b``: the same unit, or two units
    pint counts as dimensionless with factor 1 between them (rad and 1, 1 and dimensionless).  deg
    and 1 are not (a factor pi/180), nor cycle and 1; units with a dimension must be the same
    (pint would equate Hz and rad/s)."""
    a, b = normalise(a), normalise(b)
    if a == b:
        return True
    try:
        import pint
    except ImportError:  # pragma: no cover - pint is a dependency
        return False
    try:
        qa, qb = _registry().Quantity(1.0, a), _registry().Quantity(1.0, b)
        return qa.dimensionless and qb.dimensionless and math.isclose(qa.to(qb.units).magnitude, 1.0, rel_tol=1e-12)
    except (pint.errors.PintError, AttributeError, TypeError, ValueError, AssertionError):
        return False


_ANGLES = re.compile(r"rad|deg|Hz|cycle|rev|rpm|turn|sr")


@functools.lru_cache(maxsize=None)
def _pint_scale(a: str, b: str) -> float | None:
    # pint counts angles as dimensionless, so it would turn Hz into rad/s and 1 into deg with no 2π:
    # angles convert only through _SCALE above, and dimensionless values not at all
    if _ANGLES.search(a) or _ANGLES.search(b):
        return None
    try:
        import pint
    except ImportError:  # pragma: no cover - pint is a dependency; without it only deg<->rad converts
        return None
    try:
        qa, qb = _registry().Quantity(1.0, a), _registry().Quantity(1.0, b)
        if qa.dimensionless or qb.dimensionless:
            return None
        return float(qa.to(qb.units).magnitude)
    except (pint.errors.PintError, AttributeError, TypeError, ValueError, AssertionError):
        return None


@functools.lru_cache(maxsize=1)
def _registry():
    import pint

    return pint.UnitRegistry()
