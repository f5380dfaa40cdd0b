"""The CSV of one run, as ``robofish simulate --out`` and ``Run.to_csv`` write it: ``t``, the paper's
channels in their order, then the assembly's other channels."""
from __future__ import annotations

CSV_COLUMNS = ("X", "Y", "Z", "roll", "pitch", "yaw", "Vx", "Vy", "Vz", "wx", "wy", "wz",
               "zeta1", "zeta2", "zeta3")


def run_columns(result, member: int = 0) -> dict:
    """The CSV's columns of one member of a :class:`robofish.simulator.Result`."""
    cols = {"t": result.t}
    names = [c for c in CSV_COLUMNS if c in result.names] + [c for c in result.names if c not in CSV_COLUMNS]
    for n in names:
        cols[n] = result[n][:, member]
    return cols


def write_run_csv(path, result, member: int = 0) -> None:
    """Write one member's CSV atomically."""
    from .io import write_csv

    write_csv(path, run_columns(result, member))
