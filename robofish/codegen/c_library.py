"""Build and load the C backend's code (compiled by robofish.codegen.toolchain): ctypes wrappers of the
batch library (``Simulator(backend="c")``) and of the one-member model (what a native FMU runs)."""
from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from .c import model_fields, model_sources
from .toolchain import CFLAGS, compile_shared, load_library, shared_library, vector_flags

_P = ctypes.POINTER
_D, _I64 = ctypes.c_double, ctypes.c_int64


class BatchLibrary:
    """A diagram compiled to C with the glue's batch contract (see robofish.integrators)."""

    def __init__(self, lib, layout):
        self.lib, self.path = lib, Path(lib._name)
        self.lib.rf_batch_advance.restype = ctypes.c_int  # 1: the members' parameters are not this code's
        self.lib.rf_batch_outputs.restype = ctypes.c_int
        self.nx, self.ny, self.npar = layout.x_size, layout.y_size, layout.par_size

    @staticmethod
    def _ptr(a, ctype=_D):
        return a.ctypes.data_as(_P(ctype))

    def _check(self, X, Y, PAR):
        for a, n in ((X, self.nx), (Y, self.ny), (PAR, self.npar)):
            if a.dtype != np.float64 or not a.flags.c_contiguous or (a.ndim != 2 or a.shape[1] != n and n):
                raise ValueError("batch arrays must be C-contiguous float64 (N, size)")

    def advance(self, t0, dt, n_steps, X, Y, PAR, unit_norm, failed, fail_time, rec, probe, step0, rec_every,
                rec_base) -> bool:
        """The contract of robofish.integrators.advance; False (nothing done) if a member's parameters
        are not the values this library was specialised for."""
        self._check(X, Y, PAR)
        probe = np.ascontiguousarray(probe, dtype=np.int64)
        if rec_every > 0:
            if rec.dtype != np.float64 or not rec.flags.c_contiguous:
                raise ValueError("the record array must be C-contiguous float64")
        return not self.lib.rf_batch_advance(_D(t0), _D(dt), _I64(int(n_steps)), _I64(X.shape[0]), self._ptr(X), self._ptr(Y),
                                  self._ptr(PAR), self._ptr(failed.view(np.uint8), ctypes.c_uint8),
                                  self._ptr(fail_time), self._ptr(rec), self._ptr(probe, _I64), _I64(len(probe)),
                                  _I64(int(step0)), _I64(int(rec_every)), _I64(int(rec_base)))

    def all_outputs(self, t, X, Y, PAR) -> bool:
        self._check(X, Y, PAR)
        return not self.lib.rf_batch_outputs(_D(t), _I64(X.shape[0]), self._ptr(X), self._ptr(Y), self._ptr(PAR))


_LIBS: dict = {}


def batch_library(layout, fixed: dict | None = None) -> BatchLibrary:
    """The layout compiled as a batch library (cached on disk by source hash, and per layout): one
    member at a time; where the CPU has AVX2 + FMA its isomorphic parts run in 4-lane vectors
    (robofish.codegen.slp) and its remaining independent libm calls four at a time.  ``fixed``
    (robofish.codegen.trace.fixed_values): code for those parameter values only, which refuses others."""
    from .source_key import remember, remembered, source_key
    from .trace import trace_layout

    fx = tuple(sorted((fixed or {}).items()))
    lib = _LIBS.get((id(layout), fx))
    if lib is None or lib[0] is not layout:
        vec = vector_flags()
        flags, libs = vec if vec else (CFLAGS, ["-lm"])  # compile_shared's defaults
        # the members' values come at run time: one library for every diagram of this structure
        key = source_key(layout, "batch", flags, libs, fx, values=False)

        def build():
            # the batch runs sample hits in the simulator: no updates in C
            trace = trace_layout(layout, updates=False, fixed=dict(fx))
            # a failing member's block is named by the Simulator (Simulator._diagnose): no C diagnosis,
            # which was a third of the compile
            files = model_sources(layout, trace=trace, batch=True, vector=vec is not None, fixed=dict(fx), split=True,
                                  diagnosis=False)
            path = compile_shared(files, flags=flags, libs=libs, tag="batch")
            remember("batch", key, path)
            return path

        path = remembered("batch", key)  # a warm start: no tracing, packing or writing the C again
        handle = load_library(build() if path is None else path, build)
        lib = _LIBS[(id(layout), fx)] = (layout, BatchLibrary(handle, layout))
    return lib[1]


class ModelLibrary:
    """The one-member model (:func:`model_sources`) compiled and driven through ctypes: what a native
    FMU runs, for tests and tools.  ``m = ModelLibrary(layout); s = m.new(); m.advance_to(s, 1.0)``
    (``split``: built from two units, as the batch library is)."""

    def __init__(self, layout, split: bool = False):
        self.layout = L = layout
        types = {"double": _D, "int64_t": _I64, "uint64_t": ctypes.c_uint64, "int": ctypes.c_int}

        class State(ctypes.Structure):  # rf_model, from the same description as rf_model.h
            _fields_ = [(name, types[ctype] * n if n else types[ctype]) for name, ctype, n, _ in model_fields(L)]

        self.State = State
        self.lib = shared_library(model_sources(layout, split=split), tag="model")
        self.path = Path(self.lib._name)
        for fn in ("rf_init", "rf_refresh", "rf_failure_cause"):
            getattr(self.lib, fn).restype = None
        self.lib.rf_advance_to.restype = ctypes.c_int

    def new(self, dt: float | None = None, seed: int = 0):
        s = self.State()
        self.lib.rf_init(ctypes.byref(s))
        if dt is not None:
            s.dt = dt
        s.seed = seed
        return s

    def refresh(self, s):
        self.lib.rf_refresh(ctypes.byref(s))

    def advance_to(self, s, t_end: float) -> int:
        return self.lib.rf_advance_to(ctypes.byref(s), _D(t_end))

    def failure_cause(self, s) -> str:
        """After a failure: the first non-finite block of the failing step ('' if none failed)."""
        buf = ctypes.create_string_buffer(512)
        self.lib.rf_failure_cause(ctypes.byref(s), buf, ctypes.c_int(len(buf)))
        return buf.value.decode()

    def set_input(self, s, name: str, value: float):
        s.u[self.layout.input_column[name]] = value
        self.refresh(s)

    def channel(self, s, name: str) -> float:
        col, scale = self.layout.channels[name]
        return s.y[col] * scale
