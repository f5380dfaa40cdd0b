"""The paper's blocks (and generic helpers).  Importing this package registers every block type."""
from . import cpg, fins, body, rigid_body, math, sensors, control, fmu_block  # noqa: F401  (registration)
from ..framework import registry

__all__ = ["registry"]
