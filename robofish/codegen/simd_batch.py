"""Build, cache and call the vector C batch of a diagram (robofish.codegen.c_simd).

``SimdBatch(layout).advance`` and ``.all_outputs`` take the arguments of the numba entry points
(robofish.integrators.advance, all_outputs): arrays (N, size) with the batch axis leading.  They pack
the members into structure-of-arrays chunks of W (the last chunk padded with copies of the last
member), call the C driver and unpack.  The shared object is compiled once per diagram and
flags into the C backend's cache (robofish.codegen.toolchain.compile_shared: ``$ROBOFISH_CACHE/c``,
default ``~/.cache/robofish/c``).
"""
from __future__ import annotations

import ctypes
import functools
import os
import sys
from pathlib import Path

import numpy as np

from .toolchain import compile_shared, cpu_flags, load_library  # noqa: F401  (cpu_flags: read here)
from ..errors import RobofishError

#: -ffp-contract=off: no FMA contraction, as in the C and numba backends (a contracted a*b + c rounds
#: once instead of twice: other bits than theirs)
_BASE_FLAGS = ["-O3", "-fopenmp", "-fno-math-errno", "-fno-trapping-math", "-fno-tree-pre", "-ffp-contract=off",
               "-fPIC"]
_LIBS = ("-lmvec", "-lm")
_LOADED: dict = {}


def vector_isa(width: int | None = None) -> tuple[int, list]:
    """(W, gcc flags) for this CPU: 8 lanes with AVX-512, 4 with AVX2 + FMA, else 2 (SSE2).
    ``width`` (or $ROBOFISH_SIMD_WIDTH) asks for a narrower one."""
    flags = cpu_flags()
    best = 8 if {"avx512f", "avx512dq", "avx2", "fma"} <= flags else 4 if {"avx2", "fma"} <= flags else 2
    env = os.environ.get("ROBOFISH_SIMD_WIDTH", "")
    where = "SIMD width" if width else "SIMD width ($ROBOFISH_SIMD_WIDTH)"
    try:
        want = int(width or env or best)
    except ValueError:
        raise RobofishError(f"{where} must be 2, 4 or 8 lanes, got {env!r}") from None
    if want not in (2, 4, 8):
        raise RobofishError(f"{where} must be 2, 4 or 8 lanes, got {want}")
    if want > best:
        raise RobofishError(f"{where} {want} needs {'AVX-512' if want == 8 else 'AVX2 and FMA'}, "
                            f"which this CPU does not have (at most {best} lanes)")
    isa = {8: ["-mavx512f", "-mavx512dq", "-mavx2", "-mfma", "-mprefer-vector-width=512"],
           4: ["-mavx2", "-mno-fma", "-mprefer-vector-width=256"], 2: ["-msse2"]}[want]  # no FMA: toolchain.vector_flags
    return want, isa


def build(source: str, flags: list, tag: str) -> Path:
    """The shared object of ``source`` (compiled once into the C backend's cache)."""
    return compile_shared({f"{tag}.c": source}, flags=flags, libs=_LIBS, tag=tag)


def threads() -> int:
    """The OpenMP threads of a batch call: numba's setting where numba is imported (the runner's
    per-job setting, 1 on dask workers), else $NUMBA_NUM_THREADS or the CPU count (read once)."""
    numba = sys.modules.get("numba")  # not imported just to ask: that costs ~0.4 s
    if numba is not None:
        return int(numba.get_num_threads())
    return _default_threads()


@functools.lru_cache(maxsize=1)
def _default_threads() -> int:
    return int(os.environ.get("NUMBA_NUM_THREADS") or os.cpu_count() or 1)


_DP = ctypes.POINTER(ctypes.c_double)
_I64 = ctypes.c_int64


class _Library:
    """The diagram's vector C compiled for one lane count W."""

    def __init__(self, layout, trace, width: int, mixed_widths: bool = True):
        from .c_simd import simd_source

        self.W, isa = vector_isa(width)
        self.source = simd_source(layout, trace, self.W, mixed_widths)
        def make():
            return build(self.source, _BASE_FLAGS + isa, tag=f"simd{self.W}")

        self.path = make()
        key = str(self.path)
        if key not in _LOADED:
            # OpenMP threads that finish a call early sleep instead of spinning: on a shared machine a
            # spinning thread waits for one the OS has descheduled (read once, when libgomp starts)
            os.environ.setdefault("OMP_WAIT_POLICY", "passive")
            _LOADED[key] = load_library(self.path, make)
        lib = _LOADED[key]
        if lib.rf_simd_width() != self.W:  # pragma: no cover - a corrupt cache entry
            raise RobofishError(f"{self.path}: built for another width")
        self.advance = lib.rf_simd_advance
        self.advance.restype = None
        self.advance.argtypes = [ctypes.c_double, ctypes.c_double, _I64, _I64, _I64, _DP, _DP, _DP,
                                 ctypes.POINTER(ctypes.c_uint8), _DP, _DP, _I64, _I64, _I64, _I64,
                                 ctypes.POINTER(_I64), _I64, _I64, _I64, _I64, ctypes.c_int]
        self.outputs = lib.rf_simd_outputs
        self.outputs.restype = None
        self.outputs.argtypes = [ctypes.c_double, _I64, _DP, _DP, _DP]

    def pack(self, A: np.ndarray) -> np.ndarray:
        """(n, size) -> (chunks, size, W), the last chunk padded with copies of the last member."""
        pad = -A.shape[0] % self.W
        if pad:
            A = np.concatenate([A, np.repeat(A[-1:], pad, axis=0)])
        return np.ascontiguousarray(A.reshape(-1, self.W, *A.shape[1:]).swapaxes(1, 2))

    @staticmethod
    def unpack(P: np.ndarray, n: int) -> np.ndarray:
        return P.swapaxes(1, 2).reshape(-1, P.shape[1])[:n]


class SimdBatch:
    """The diagram's vector C: ``advance`` and ``all_outputs`` with the numba entry points' contract.

    Members go in chunks of the widest vector (8 lanes with AVX-512); a remainder of at most half a
    chunk (and a batch of 1 to 4) goes in 4-lane chunks, which cost half as much.  Both widths give
    the same bits: the lane loops do the same operations in the same order, and every libm function
    they call has the same result in its 4- and 8-lane libmvec forms (asin, which has not, is
    generated as atan2; tests/test_simd.py checks it).  A diagram calling a function not known to
    agree (c_simd.WIDTH_SAFE_OPS) runs all its members in 8-lane chunks."""

    def __init__(self, layout, width: int | None = None, fixed: dict | None = None):
        from .trace import trace_layout

        self.layout = layout
        fixed = dict(sorted((fixed or {}).items()))  # parameter index -> the value the code is for
        self._fixed_index = np.array(list(fixed), dtype=np.int64)
        self._fixed_value = np.array(list(fixed.values()), dtype=float)
        trace = trace_layout(layout, updates=False, fixed=fixed)  # sample hits run in the simulator
        from .c_simd import WIDTH_SAFE_OPS, graph_ops

        W = vector_isa(width)[0]
        mix = W == 8 and width is None and graph_ops(trace) <= WIDTH_SAFE_OPS
        wide = _Library(layout, trace, width, mixed_widths=mix)
        self.libs = [wide] + ([_Library(layout, trace, 4, mixed_widths=True)] if mix else [])
        self.W = wide.W
        self.path = wide.path

    def segments(self, N: int):
        """[(library, first member, end)] covering members 0..N: whole wide chunks, then a narrow
        tail.  A library has ``W``, ``pack`` and ``advance`` (rf_simd_advance's ctypes function)."""
        wide = self.libs[0]
        if len(self.libs) == 1:
            return [(wide, 0, N)]
        narrow = self.libs[1]
        tail = N % wide.W
        head = N - tail if tail <= narrow.W else N
        return [(lib, a, b) for lib, a, b in ((wide, 0, head), (narrow, head, N)) if b > a]

    def other_values(self, PAR) -> bool:
        """Whether a member's parameter is not a value this code was specialised for (a zero's sign
        counts: the code folded +0)."""
        if not len(self._fixed_index):
            return False
        got = PAR[:, self._fixed_index]
        return bool(((got != self._fixed_value) | (np.signbit(got) != np.signbit(self._fixed_value))).any())

    def advance(self, t0, dt, n_steps, X, Y, PAR, unit_norm, failed, fail_time, rec, probe, step0, rec_every,
                rec_base) -> bool:
        """robofish.integrators.advance on the vector C (``unit_norm`` is compiled in); False (nothing
        done) if a member's parameters are not this code's (:meth:`other_values`)."""
        if self.other_values(PAR):
            return False
        N = X.shape[0]
        probe = np.zeros(0, dtype=np.int64) if probe is None else np.ascontiguousarray(probe, dtype=np.int64)
        recording = rec is not None and rec_every > 0 and len(probe) > 0
        buf = rec if recording else np.zeros((1, 1, 1))
        if recording and not (rec.dtype == np.float64 and rec.flags.writeable and rec.strides[2] == 8
                              and rec.strides[0] % 8 == 0 and rec.strides[1] % 8 == 0):
            buf = np.ascontiguousarray(rec, dtype=np.float64)   # record into a copy, written back below
        n_rec = len(buf) if recording else 0
        row_stride, member_stride = buf.strides[0] // 8, buf.strides[1] // 8
        for lib, a, b in self.segments(N):
            x, y, par = lib.pack(X[a:b]), lib.pack(Y[a:b]), lib.pack(PAR[a:b])
            dead = lib.pack(failed[a:b].astype(np.uint8)[:, None])[:, 0, :].copy()
            ft = lib.pack(fail_time[a:b, None])[:, 0, :].copy()
            lib.advance(float(t0), float(dt), int(n_steps), x.shape[0], b - a, _ptr(x), _ptr(y), _ptr(par),
                        dead.ctypes.data_as(ctypes.POINTER(ctypes.c_uint8)), _ptr(ft), _ptr(buf), n_rec,
                        row_stride, member_stride, a, probe.ctypes.data_as(ctypes.POINTER(_I64)), len(probe), int(step0),
                        int(rec_every) if n_rec else 0, int(rec_base), threads())
            X[a:b] = lib.unpack(x, b - a)
            Y[a:b] = lib.unpack(y, b - a)
            newly = dead.reshape(-1)[:b - a].astype(bool) & ~failed[a:b]
            fail_time[a:b][newly] = ft.reshape(-1)[:b - a][newly]
            failed[a:b] |= newly
        if recording and buf is not rec:
            rec[...] = buf
        return True

    def all_outputs(self, t, X, Y, PAR) -> bool:
        """Every signal of every member at time ``t`` (Y updated in place); False as :meth:`advance`."""
        if self.other_values(PAR):
            return False
        for lib, a, b in self.segments(X.shape[0]):
            x, y, par = lib.pack(X[a:b]), lib.pack(Y[a:b]), lib.pack(PAR[a:b])
            lib.outputs(float(t), x.shape[0], _ptr(x), _ptr(y), _ptr(par))
            Y[a:b] = lib.unpack(y, b - a)
        return True


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(_DP)


_BATCHES: dict = {}


def simd_batch(layout, width: int | None = None, fixed: dict | None = None) -> SimdBatch:
    """The layout's vector batch (traced and loaded once per layout, width and fixed parameter values
    in this process; ``fixed``: see :class:`SimdBatch`)."""
    key = (id(layout), width, tuple(sorted((fixed or {}).items())))
    hit = _BATCHES.get(key)
    if hit is None or hit[0] is not layout:
        hit = _BATCHES[key] = (layout, SimdBatch(layout, width, fixed))
    return hit[1]
