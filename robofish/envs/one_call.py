"""A control period of every member of a plant in one call of its compiled batch.

``Simulator.advance_to`` serves every caller (sample hits, FMU blocks, recording, the divergence
diagnosis) and on the vector C packs the whole batch into the chunk layout and back at each call
(robofish.codegen.simd_batch).  An environment steps a plant one period at a time, always alike,
so this keeps the chunk buffers and the C call's arguments from one period to the next: a period is
one ctypes call and a few array copies.  It runs the code the simulator's backend runs for these
parameters (specialised for their switches and zeros: robofish.codegen.trace.fixed_values) over the
same steps from the same time, so it gives the same bits as ``advance_to``.

It serves plants whose period is pure C: the ``simd`` or ``c`` backend, RK4, no sampled blocks
(their updates run in the simulator, between C calls) and no blocks with outside state (FMUs).
:func:`one_call_advance` returns None for the others, which go through ``advance_to``.  What it
keeps of the simulator's bookkeeping: the time, the states, every signal, and the divergence marks
(``failed``, ``fail_time``); it adds no divergence diagnosis to the simulator's failure list.
"""
from __future__ import annotations

import ctypes

import numpy as np

_U8P = ctypes.POINTER(ctypes.c_uint8)
_I64P = ctypes.POINTER(ctypes.c_int64)
_DP = ctypes.POINTER(ctypes.c_double)


def _ptr(a: np.ndarray, ctype=_DP):
    return a.ctypes.data_as(ctype)


def one_call_advance(sim, n_steps: int):
    """A callable ``advance(t_end)`` stepping ``sim`` from ``sim.t`` by ``n_steps`` RK4 steps of
    ``sim.dt`` (one period) in one C call, or None where the period needs the simulator."""
    L = sim.layout
    if sim.integrator != "rk4" or L.discrete_blocks or any(b.external for b in L.blocks.values()):
        return None
    if sim.backend == "simd":
        return _SimdPeriod(sim, n_steps)
    if sim.backend == "c":
        return _CPeriod(sim, n_steps)
    return None


class _CPeriod:
    """The one-member-at-a-time C batch: it steps the simulator's (N, size) arrays in place."""

    def __init__(self, sim, n_steps: int):
        self.sim, self.n = sim, int(n_steps)
        self.fn = self._code(sim)
        self._none = (np.zeros((1, 1, 1)), np.zeros(0, dtype=np.int64))   # no recording
        self._tail = (_ptr(self._none[0]), _ptr(self._none[1], _I64P)) + (ctypes.c_int64(0),) * 4
        self._arrays = None

    def __call__(self, t_end: float):
        sim = self.sim
        if np.count_nonzero(sim.failed) == sim.N:   # the simulator's rule: no member left to step, the clock stays
            return
        arrays = (sim.X, sim.Y, sim.PAR, sim.failed, sim.fail_time)   # new objects after sim.reset()
        if self._arrays is None or any(a is not b for a, b in zip(arrays, self._arrays)):
            self._arrays = arrays
            self._args = (ctypes.c_double(sim.dt), ctypes.c_int64(self.n), ctypes.c_int64(sim.N),
                          _ptr(sim.X), _ptr(sim.Y), _ptr(sim.PAR), _ptr(sim.failed.view(np.uint8), _U8P),
                          _ptr(sim.fail_time)) + self._tail
        if self.fn(ctypes.c_double(sim.t), *self._args):   # 1: these parameters are not the code's (nothing done)
            self.fn = self._code(sim)
            self.fn(ctypes.c_double(sim.t), *self._args)
        sim.t = t_end

    @staticmethod
    def _code(sim):
        """rf_batch_advance of the code the backend runs for the members' parameters (it refuses others)."""
        return sim.compiled_code().lib.rf_batch_advance


class _Chunks:
    """Members a..b of the batch in one vector library's chunk layout (chunks, size, W), the buffers
    and the call's arguments made once.  The padding lanes of a last, partial chunk start as copies
    of the last member and then run on their own (lanes never mix; they are never read back)."""

    def __init__(self, lib, a: int, b: int, sim):
        self.lib, self.a, self.b = lib, a, b
        self.full, self.tail = divmod(b - a, lib.W)
        self.x, self.y, self.par = lib.pack(sim.X[a:b]), lib.pack(sim.Y[a:b]), lib.pack(sim.PAR[a:b])
        chunks = self.x.shape[0]
        self.dead = np.zeros((chunks, lib.W), dtype=np.uint8)
        self.fail_time = np.full((chunks, lib.W), np.nan)
        # (chunks, W, size) views: member m of the part is [m // W, m % W]
        self.xt, self.yt, self.part = (v.transpose(0, 2, 1) for v in (self.x, self.y, self.par))
        self._none = (np.zeros((1, 1, 1)), np.zeros(0, dtype=np.int64))
        self.args = (chunks, b - a, _ptr(self.x), _ptr(self.y), _ptr(self.par), _ptr(self.dead, _U8P),
                     _ptr(self.fail_time), _ptr(self._none[0]), 0, 0, 0, a, _ptr(self._none[1], _I64P), 0, 0, 0, 0)
        self.dead_rows = self.dead.reshape(-1)[:b - a]          # the part's members' lanes, views
        self.fail_time_rows = self.fail_time.reshape(-1)[:b - a]

    def pairs(self, rows: np.ndarray, chunk: np.ndarray, columns) -> list:
        """[(simulator view, chunk view)] of the part's members: ``rows`` (N, size), ``chunk`` the
        (chunks, W, size) view, ``columns`` a slice of the sizes (views both sides, made once)."""
        a, f, t, W = self.a, self.full, self.tail, self.lib.W
        out = []
        if f:
            block = rows[a:a + f * W].reshape(f, W, -1)
            if not np.shares_memory(block, rows):   # pragma: no cover - the simulator's arrays are contiguous
                raise ValueError("the simulator's batch arrays must be C-contiguous")
            out.append((block[..., columns], chunk[:f][..., columns]))
        if t:
            out.append((rows[a + f * W:self.b][:, columns], chunk[f][:t, columns]))
        return out

    def load(self, src: np.ndarray, dst: np.ndarray, columns):
        """Rows a..b of ``src`` (N, size) -> the chunk view ``dst``, ``columns`` an index array."""
        a, f, t, W = self.a, self.full, self.tail, self.lib.W
        if f:
            dst[:f, :, columns] = src[a:a + f * W, columns].reshape(f, W, -1)
        if t:
            dst[f][:t, columns] = src[a + f * W:self.b, columns]


def _as_slice(index: np.ndarray):
    """A contiguous ascending index array as the slice it is (so its copies are views), else None."""
    if len(index) and np.array_equal(index, np.arange(index[0], index[0] + len(index))):
        return slice(int(index[0]), int(index[0]) + len(index))
    return None


class _SimdPeriod:
    """The vector C batch, in the simulator's segments (robofish.codegen.simd_batch.SimdBatch): the
    same libraries over the same members, so the same bits.

    In: the states and the input signals (the only signals the C reads: the others are its own
    outputs, in a plant without sampled blocks or FMUs); the parameters when ``sim.PAR`` is a new
    array (the first period, after ``sim.reset()``, i.e. a seeded env reset) or after
    :meth:`reload_parameters` (call it after changing ``sim.PAR`` in place: copying the parameters
    of 1024 members each period would cost a tenth of the period).  Out: the states, every signal
    and the divergence marks."""

    def __init__(self, sim, n_steps: int):
        from ..codegen.simd_batch import threads

        self.sim, self.n = sim, int(n_steps)
        self.inputs = np.asarray(sim.layout.input_offset, dtype=np.int64)
        self._input_slice = _as_slice(self.inputs)
        self._code = None           # the vector batch the parts run (the backend's code for sim.PAR)
        self.threads = threads()   # the C call's OpenMP threads, read once per plant
        self._par = None
        self._bound = None
        self._marked = False        # a lane of the chunks holds a divergence mark

    def _choose(self, sim):
        """The parts on the code the backend runs for the members' parameters (new parts when that is
        other code; the views onto them are made again)."""
        code = sim.compiled_code()
        if code is not self._code:
            self.parts = [_Chunks(lib, a, b, sim) for lib, a, b in code.segments(sim.N)]
            self._code, self._bound = code, None

    def reload_parameters(self):
        """Read ``sim.PAR`` again at the next period (after ``sim.set_param``)."""
        self._par = None

    def _bind(self, sim):
        """The copies' views of the simulator's arrays (made again when they are new arrays)."""
        self._bound = (sim.X, sim.Y, sim.failed, sim.fail_time)
        every = slice(None)
        self._x = [pq for p in self.parts for pq in p.pairs(sim.X, p.xt, every)]
        self._y = [pq for p in self.parts for pq in p.pairs(sim.Y, p.yt, every)]
        self._u = ([pq for p in self.parts for pq in p.pairs(sim.Y, p.yt, self._input_slice)]
                   if self._input_slice is not None else None)
        self._flags = [(sim.failed[p.a:p.b], p.dead_rows) for p in self.parts] + \
                      [(sim.fail_time[p.a:p.b], p.fail_time_rows) for p in self.parts]

    def __call__(self, t_end: float):
        sim = self.sim
        failed = np.count_nonzero(sim.failed)
        if failed == sim.N:   # the simulator's rule: no member left to step, the clock stays
            return
        new_parameters = self._par is not sim.PAR
        if new_parameters:
            self._choose(sim)   # before binding: other code means new parts
        if self._bound is None or any(a is not b for a, b in zip((sim.X, sim.Y, sim.failed, sim.fail_time),
                                                                 self._bound)):
            self._bind(sim)
        if new_parameters:
            for p in self.parts:
                p.load(sim.PAR, p.part, slice(None))
            self._par = sim.PAR
        for rows, chunk in self._x:
            np.copyto(chunk, rows)
        if self._u is not None:
            for rows, chunk in self._u:
                np.copyto(chunk, rows)
        else:
            for p in self.parts:
                p.load(sim.Y, p.yt, self.inputs)
        flags = failed or self._marked      # else every lane of the members is 0 both sides
        if flags:
            for rows, lanes in self._flags:
                np.copyto(lanes, rows, casting="unsafe")
        for p in self.parts:
            p.lib.advance(sim.t, sim.dt, self.n, *p.args, self.threads)
        for rows, chunk in self._x + self._y:
            np.copyto(rows, chunk)
        self._marked = any(np.count_nonzero(p.dead_rows) for p in self.parts)
        if flags or self._marked:           # a mark only ever goes from 0 to 1 in the call
            for rows, lanes in self._flags:
                np.copyto(rows, lanes, casting="unsafe")
        sim.t = t_end
