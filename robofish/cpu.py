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
#: the maths calls of two arguments (the others take one)
BINARY_CALLS = frozenset({"atan2", "pow", "hypot"})


def _cpuinfo(key: str) -> str | None:
    """The value of the first ``key`` line of /proc/cpuinfo (Linux; None elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith(key):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def cpu_flags() -> set:
    """The CPU's feature flags (empty where /proc/cpuinfo is not)."""
    return set((_cpuinfo("flags") or "").split())


def cpu_model() -> str | None:
    """The CPU's model name, as /proc/cpuinfo gives it."""
    return _cpuinfo("model name")
