"""What this CPU and C library offer the generated code: the CPU's feature flags and the maths
functions glibc's libmvec has in 4-lane form.  Shared by the C backends (robofish.codegen) and the
numba backend's maths (robofish.backends.numba_math), so that both call the same functions; a
top-level module, so it travels in a Python FMU's private copy of the package with the backends."""
from __future__ import annotations

from pathlib import Path

#: libm calls that libmvec has in 4-lane form (glibc >= 2.35): grouped by the C generator
#: (grouping sqrt, one instruction, measured slower: the packing costs more than it saves)
LIBMVEC_CALLS = frozenset({"sin", "cos", "tan", "asin", "acos", "atan", "atan2", "exp", "log", "sinh", "cosh",
                           "tanh"})


def cpu_flags() -> set:
    """The CPU's feature flags (Linux /proc/cpuinfo; empty elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("flags"):
                return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()
