"""Unit names and the few conversions the assembly language allows (degrees <-> radians)."""
import math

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
    return _SCALE.get((a, b))
