"""Build and load the C backend's code: the compiler call and its cache, and ctypes wrappers of the
batch library (``Simulator(backend="c")``) and of the one-member model (what a native FMU runs)."""
from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from robofish.codegen import CodegenError
from robofish.io import cache_dir

#: the C backend's flags: no fast-math, no FMA contraction (-std=c99 implies -ffp-contract=off)
CFLAGS = ["-O2", "-fno-math-errno", "-fPIC", "-std=c99"]


def _dim(n: int) -> int:  # C arrays of the model struct have at least one element
    return max(int(n), 1)

def compile_shared(files: dict, flags=None, libs=("-lm",), tag: str = "model") -> Path:
    """Compile ``files`` (name -> text; the .c ones are compiled) into a cached shared library."""
    flags = list(CFLAGS if flags is None else flags)
    h = hashlib.sha256(" ".join(flags + list(libs)).encode())
    for name, text in sorted(files.items()):
        h.update(name.encode() + b"\0" + text.encode() + b"\0")
    out = cache_dir("c") / f"{tag}_{h.hexdigest()[:20]}.so"
    if out.exists():
        return out
    with tempfile.TemporaryDirectory() as tmp:
        for name, text in files.items():
            Path(tmp, name).write_text(text)
        cc = os.environ.get("CC", "cc")
        srcs = [str(Path(tmp, n)) for n in files if n.endswith(".c")]
        lib = Path(tmp, "lib.so")
        try:
            res = subprocess.run([cc, *flags, "-shared", "-o", str(lib), *srcs, *libs],
                                 capture_output=True, text=True)
        except FileNotFoundError:
            raise CodegenError(f"no C compiler ('{cc}') found: the C backend needs gcc or cc") from None
        if res.returncode:
            first = next((l for l in res.stderr.splitlines() if "error" in l), res.stderr.strip()[:300])
            raise CodegenError(f"the generated C does not compile: {first}")
        tmp_out = out.with_suffix(f".{os.getpid()}.tmp")
        tmp_out.write_bytes(lib.read_bytes())  # the temporary folder may be on another file system
        os.replace(tmp_out, out)
    return out


_P = ctypes.POINTER
_D, _I64 = ctypes.c_double, ctypes.c_int64


class BatchLibrary:
    """A diagram compiled to C with the glue's batch contract (see robofish.integrators)."""

    def __init__(self, path: Path, layout):
        self.path = path
        self.lib = ctypes.CDLL(str(path))
        self.lib.rf_batch_advance.restype = None
        self.lib.rf_batch_outputs.restype = None
        self.nx, self.ny, self.npar = layout.x_size, layout.y_size, layout.par_size

    @staticmethod
    def _ptr(a, ctype=_D):
        return a.ctypes.data_as(_P(ctype))

    def _check(self, X, Y, PAR):
        for a, n in ((X, self.nx), (Y, self.ny), (PAR, self.npar)):
            if a.dtype != np.float64 or not a.flags.c_contiguous or (a.ndim != 2 or a.shape[1] != n and n):
                raise ValueError("batch arrays must be C-contiguous float64 (N, size)")

    def advance(self, t0, dt, n_steps, X, Y, PAR, unit_norm, failed, fail_time, rec, probe, step0, rec_every, rec_base):
        self._check(X, Y, PAR)
        probe = np.ascontiguousarray(probe, dtype=np.int64)
        if rec_every > 0:
            if rec.dtype != np.float64 or not rec.flags.c_contiguous:
                raise ValueError("the record array must be C-contiguous float64")
        self.lib.rf_batch_advance(_D(t0), _D(dt), _I64(int(n_steps)), _I64(X.shape[0]), self._ptr(X), self._ptr(Y),
                                  self._ptr(PAR), self._ptr(failed.view(np.uint8), ctypes.c_uint8),
                                  self._ptr(fail_time), self._ptr(rec), self._ptr(probe, _I64), _I64(len(probe)),
                                  _I64(int(step0)), _I64(int(rec_every)), _I64(int(rec_base)))

    def all_outputs(self, t, X, Y, PAR):
        self._check(X, Y, PAR)
        self.lib.rf_batch_outputs(_D(t), _I64(X.shape[0]), self._ptr(X), self._ptr(Y), self._ptr(PAR))


_LIBS: dict = {}


def vector_flags():
    """(compiler flags, libraries) for grouped libmvec calls on this CPU, or None without AVX2 + FMA.
    FMA contraction stays off: the arithmetic is the kernels' own, only libmvec's last ulp differs."""
    from robofish.codegen.simd_batch import cpu_flags
    if not {"avx2", "fma"} <= cpu_flags():
        return None
    return CFLAGS + ["-mavx2", "-mfma", "-ffp-contract=off"], ["-lmvec", "-lm"]


def batch_library(layout) -> BatchLibrary:
    """The layout compiled as a batch library (cached on disk by source hash, and per layout): one
    member at a time; where the CPU has AVX2 + FMA its isomorphic parts run in 4-lane vectors
    (robofish.codegen.slp) and its remaining independent libm calls four at a time."""
    from robofish.codegen.c import model_sources
    from robofish.codegen.trace import trace_layout

    lib = _LIBS.get(id(layout))
    if lib is None or lib[0] is not layout:
        vec = vector_flags()
        # the batch runs sample hits in the simulator: a block whose update is Python (an FMU) needs none in C
        python_updates = any(getattr(b, "native", True) is False for b in layout.blocks.values())
        trace = trace_layout(layout, updates=False) if python_updates else None
        files = model_sources(layout, trace=trace, batch=True, vector=vec is not None)
        path = compile_shared(files, flags=vec[0], libs=vec[1], tag="batch") if vec else compile_shared(files, tag="batch")
        lib = _LIBS[id(layout)] = (layout, BatchLibrary(path, layout))
    return lib[1]


class ModelLibrary:
    """The one-member model (:func:`model_sources`) compiled and driven through ctypes: what a native
    FMU runs, for tests and tools.  ``m = ModelLibrary(layout); s = m.new(); m.advance_to(s, 1.0)``."""

    def __init__(self, layout):
        self.layout = L = layout
        nu, ns = len(L.diagram.inputs), len(L.discrete_blocks)

        class State(ctypes.Structure):
            _fields_ = [("t", _D), ("dt", _D), ("x", _D * _dim(L.x_size)), ("y", _D * _dim(L.y_size)),
                        ("par", _D * _dim(L.par_size)), ("u", _D * _dim(nu)), ("next_hit", _I64 * _dim(ns)),
                        ("seed", ctypes.c_uint64), ("failed", ctypes.c_int), ("fail_time", _D)]

        from robofish.codegen.c import model_sources

        self.State = State
        self.path = compile_shared(model_sources(layout), tag="model")
        self.lib = ctypes.CDLL(str(self.path))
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
