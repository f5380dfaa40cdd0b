"""Batched runs of one assembly over many members, in-process or on a dask.distributed cluster.

    from robofish.batch import run_batch
    res = run_batch("robofish", [{"f": 1.0, "P3": p} for p in (10, 20, 30)], 10.0)
    res["X"][-1]                                   # final X of each member, in member order

A member is a dict whose keys are system input names (``f``, ``P1`` .. ``O3`` in Hz/deg) or
``block.param`` keys (e.g. ``hydro3.c_L1``).  Members are cut into chunks of ``chunk_size``; each
chunk is one batched :class:`~robofish.simulator.Simulator`.  Member b draws its noise with seed
``seed + b`` (a chunk starting at member ``start`` is seeded ``seed + start``, and the simulator
seeds its member i with ``seed + start + i``), so member b gets what a single run seeded ``seed + b``
gets, whatever the chunk size and wherever the chunks run (in-process, a local cluster or a remote one).
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass

import numpy as np

from .backends import resolve as resolve_backend
from .errors import CommandError, RobofishError
from .simulator import Failure, Result, Simulator

MAX_CHUNK = 1024              # members per chunk: enough to fill the cores, small enough to move around
PIECE_BYTES = 32 * 2 ** 20    # a chunk records at most this much before handing the rows on
_LAYOUTS: dict = {}           # per-process cache: a worker loads (and compiles) each assembly once


class MemberError(RobofishError, ValueError):
    """A member's input or parameter value that is unknown, not a number or out of bounds."""


def default_chunk_size(n: int) -> int:
    """Chunk size from the batch size alone (not from where it runs), so seeds and results do not
    depend on the scheduler: about 8 chunks, 16 to 1024 members each."""
    return max(1, min(n, MAX_CHUNK, max(16, math.ceil(n / 8))))


@dataclass(frozen=True)
class _Job:
    """Everything a worker needs to run one chunk (picklable, independent of the caller's process)."""

    assembly: str
    overrides: tuple
    members: tuple
    start: int
    duration: float
    dt: float
    record_dt: float
    channels: tuple | None
    schedule: tuple | None
    init: dict | None
    backend: str
    seed: int
    integrator: str = "rk4"
    threads: int = 0           # numba threads inside the chunk (0: numba's default)


def cached_layout(assembly, overrides=()):
    """The layout of ``assembly`` with ``overrides``, loaded once per process (the one every batch uses)."""
    from .assembly import load_layout

    key = (str(assembly), tuple(overrides))
    if key not in _LAYOUTS:
        _LAYOUTS[key] = load_layout(key[0], overrides=list(key[1]))
    return _LAYOUTS[key]


def _apply_members(sim: Simulator, members, start: int):
    """Per-member inputs and parameters: columns built from the member dicts, with defaults filled in."""
    with sim.changing():  # the signals once, after every column is set
        _set_columns(sim, members, start)


#: a member key naming one element of a vector parameter: ``hull.A[0]`` (as FMU variables do)
_ELEMENT = re.compile(r"^([A-Za-z_]\w*\.[A-Za-z_]\w*)\[(\d+)\]$")


def _element(layout, key: str, member: int):
    """(``block.param``, index) of an element key, None for any other key."""
    m = _ELEMENT.match(key)
    if m is None:
        return None
    base, index = m.group(1), int(m.group(2))
    try:
        decl = layout.param_decl(base)[1]
    except RobofishError as e:
        raise MemberError(f"member {member}: {e}") from None
    if index >= decl.size:
        raise MemberError(f"member {member}: {key}: {base} has {decl.size} element{'s' * (decl.size != 1)} "
                          f"(indices 0..{decl.size - 1})")
    return base, index


def _set_columns(sim: Simulator, members, start: int):
    names = sim.input_names
    keys = []
    for m in members:
        for k in m:
            if k not in keys:
                keys.append(k)
    keys.sort(key=lambda k: _ELEMENT.match(k) is not None)  # whole parameters first, then their elements
    for k in keys:
        if k in names:  # an input (a school's are dotted: fish2.f)
            col = sim.inputs()[k].copy()
            _assign(col, members, k, start)
            try:
                sim.set_input(k, col)
            except CommandError as e:
                bad = _first_failing(sim.layout.diagram.inputs[k].check, col, CommandError)
                raise MemberError(f"member {start + bad}: {e}") from None
            continue
        target = _element(sim.layout, k, start) or ((k, slice(None)) if "." in k else None)  # block.param[i] or block.param
        if target is None:
            raise MemberError(f"member {start + next(i for i, m in enumerate(members) if k in m)}: "
                              f"unknown key '{k}' (inputs: {', '.join(names)}; or block.param)")
        base, index = target
        rows = sim.get_param(base)
        _assign(rows, members, k, start, index)
        try:
            sim.set_param(base, rows)
        except (RobofishError, ValueError) as e:
            bad = _first_failing(sim.layout.param_decl(base)[1].check, rows, ValueError)
            raise MemberError(f"member {start + bad}: {e}") from None


def _assign(target: np.ndarray, members, key: str, start: int, index=None):
    """``target[i]`` (``target[i, index]``) = member i's value of ``key``, for each member that sets it:
    all in one assignment when the values make one array, else member by member."""
    who = [i for i, m in enumerate(members) if key in m]

    def at(rows):
        return rows if index is None else (rows, index)
    try:
        values = np.asarray([members[i][key] for i in who], dtype=float)
    except (TypeError, ValueError):  # values of different shapes (a number here, a vector there)
        for i in who:
            target[at(i)] = _number(members[i][key], key, start + i)
        return
    if isinstance(index, slice) and values.ndim == 1:  # one number per member for the whole vector
        values = values[:, None]
    target[at(np.array(who, dtype=np.int64))] = values


def _first_failing(check, values, error) -> int:
    """The index of the first value ``check`` refuses with ``error`` (0 if none does)."""
    for i, v in enumerate(values):
        try:
            check(v)
        except error:
            return i
    return 0


def _number(v, key, member):
    try:
        return np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise MemberError(f"member {member}: {key} = {v!r} is not a number") from None


def _apply_init(sim: Simulator, init, members_start: int):
    if not init:
        return
    for key, value in init.items():
        sim.set_initial(key, value)


def _pieces(job: _Job, n_channels: int):
    """Time pieces [(t0, t1)] of one chunk: each records at most PIECE_BYTES (depends on the job only)."""
    n_rec = _n_records(job.duration, job.dt, job.record_dt) - 1
    rows = max(1, int(PIECE_BYTES // (8 * n_channels * len(job.members))))
    edges = list(range(0, n_rec, rows)) + [n_rec]
    pieces = [(a * job.record_dt, b * job.record_dt) for a, b in zip(edges[:-1], edges[1:])]
    # a duration that is not a multiple of record_dt runs on, unrecorded, to its end (as simulate does)
    if not pieces:
        return [(0.0, job.duration)]
    pieces[-1] = (pieces[-1][0], job.duration)
    return pieces


def _n_records(duration, dt, record_dt) -> int:
    """Rows simulate() records over ``duration``: t = 0 and every whole record interval."""
    return int(round(duration / dt)) // int(round(record_dt / dt)) + 1


def simulate_chunk(job: _Job, write, out=None):
    """Run one chunk piece by piece; ``write(row0, data)`` receives the recorded rows (rows, n, C) in
    order.  ``out``: this chunk's (T, n, C) part of the whole recording (e.g. a memmap's columns),
    which each piece then records into directly (``write`` gets views of it).  Returns (t, names,
    failures with global member indices, units)."""
    if job.threads:
        try:
            import numba
            numba.set_num_threads(min(job.threads, numba.config.NUMBA_NUM_THREADS))
        except ImportError:  # pragma: no cover
            pass
    layout = cached_layout(job.assembly, job.overrides)
    sim = Simulator(layout, batch=len(job.members), dt=job.dt, integrator=job.integrator,
                    backend=job.backend, seed=job.seed + job.start)
    _apply_init(sim, job.init, job.start)
    _apply_members(sim, job.members, job.start)
    channels = list(layout.channels) if job.channels is None else list(job.channels)
    schedule = [(t, dict(c)) for t, c in job.schedule or ()]
    times, res = [], None
    for i, (t0, t1) in enumerate(_pieces(job, len(channels))):
        # an entry at a piece boundary belongs to the piece that ends there (as in one long run)
        sched = [(t, c) for t, c in schedule if (t <= t1 + 1e-12 if i == 0 else t0 + 1e-12 < t <= t1 + 1e-12)]
        skip = 0 if i == 0 else 1          # the first row repeats the previous piece's last one
        view = None
        if out is not None:
            first = len(times) - skip
            view = out[first:first + _n_records(t1 - t0, job.dt, job.record_dt)]
        res = sim.simulate(t1 - t0, record_dt=job.record_dt, channels=channels, schedule=sched, out=view)
        write(len(times), res.data[skip:])
        times.extend(res.t[skip:])
    fails = [Failure(f.member + job.start, f.time, f.block) for f in res.failures]
    return np.array(times), res.names, fails, res.units


def run_chunk(job: _Job):
    """A whole chunk in memory: (t, names, data (T, n, C), failures, units) (what a dask task returns)."""
    parts = []
    t, names, fails, units = simulate_chunk(job, lambda row0, d: parts.append(d.copy()))
    return t, names, np.concatenate(parts), fails, units


def _chunks(n: int, size: int):
    return [(a, min(n, a + size)) for a in range(0, n, size)]


def run_batch(assembly, members: list[dict], duration: float, *, dt=1e-3, record_dt=0.05, channels=None,
              schedule=None, init=None, overrides=(), backend="auto", scheduler=None, chunk_size=None,
              progress=True, seed=0, integrator="rk4", out=None) -> Result:
    """Simulate every member for ``duration`` s; one :class:`Result` with N = len(members), in order.

    ``schedule``: [(t, {input: value})] applied to all members.  ``init``: {block.state: value}
    initial states for all members.  ``scheduler``: None (in-process), ``"local"`` (a dask
    LocalCluster started here) or ``"tcp://host:port"`` / a ``distributed.Client``.  ``out``: a
    preallocated (T, N, C) array (e.g. ``np.lib.format.open_memmap``) to stream the recording into.
    """
    if not isinstance(members, (list, tuple)) or not members:
        raise RobofishError("run_batch needs a non-empty list of member dicts")
    for i, m in enumerate(members):
        if not isinstance(m, dict):
            raise RobofishError(f"member {i} must be a dict of input/parameter values, got {type(m).__name__}")
    if not (duration > 0 and math.isfinite(duration)):
        raise RobofishError(f"duration must be a positive number of seconds, got {duration}")
    n = len(members)
    size = int(chunk_size) if chunk_size else default_chunk_size(n)
    if size < 1:
        raise RobofishError(f"chunk_size must be >= 1, got {chunk_size}")
    assembly = str(assembly)
    overrides = tuple(overrides)
    # fail fast on bad input here, not on a remote worker
    layout = cached_layout(assembly, overrides)
    backend = resolve_backend(backend, n)  # once for the whole batch: every chunk runs the same code
    names = list(layout.channels) if channels is None else list(channels)
    sched = None if schedule is None else tuple((float(t), tuple(dict(c).items())) for t, c in schedule)
    every = record_dt / dt
    if abs(every - round(every)) > 1e-6 or round(every) < 1:
        raise RobofishError(f"record interval {record_dt} s must be a multiple of dt = {dt} s")
    jobs = [_Job(assembly, overrides, tuple(members[a:b]), a, float(duration), float(dt), float(record_dt),
                 None if channels is None else tuple(channels), sched, dict(init) if init else None,
                 backend, int(seed), integrator) for a, b in _chunks(n, size)]
    _check_members(members, layout)
    _check_job(jobs[0], layout)
    for nm in names:
        if nm not in layout.channels:
            raise RobofishError(f"unknown output channel '{nm}' (channels: {', '.join(layout.channels)})")
    shape = (_n_records(duration, dt, record_dt), n, len(names))
    if out is not None and tuple(out.shape) != shape:
        raise RobofishError(f"out array has shape {tuple(out.shape)}, expected {shape} (T, N, channels)")
    data = out if out is not None else np.empty(shape)
    if scheduler is None:
        meta = _run_local(jobs, progress, data)
    else:
        meta = _run_dask(jobs, scheduler, progress, data)
    t, _, _, units = meta[0]
    failures = sorted((f for m in meta.values() for f in m[2]), key=lambda f: f.member)
    return Result(t, names, data, failures, units)


def _check_members(members, layout):
    """Every member's keys and values, before any work is sent out (one line naming the member).
    Each key is checked for all its members at once; where that refuses anything, member by member,
    so that the message names the first member (and key) at fault."""
    columns: dict = {}
    for m in members:
        for k, v in m.items():
            columns.setdefault(k, []).append(v)
    if not all(_column_passes(layout, k, values) for k, values in columns.items()):
        _check_members_one_by_one(members, layout)


def _column_passes(layout, key: str, values: list) -> bool:
    """Whether every value of ``key`` (one per member that sets it) passes its check."""
    try:
        x = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        return False
    inputs = layout.diagram.inputs
    try:
        if key in inputs:
            if x.ndim != 1:
                return False
            inputs[key].check(x)
            return True
        if "." not in key:
            return False
        element = _element(layout, key, 0)
        decl = layout.param_decl(element[0] if element else key)[1]
        if x.ndim == 1:                      # one number per member: the whole vector, or the element
            decl.check(np.repeat(x[:, None], decl.size, axis=1))
            return True
        if element is None and x.ndim == 2:  # a vector per member
            decl.check(x)
            return True
    except (RobofishError, ValueError):
        pass
    return False


def _check_members_one_by_one(members, layout):
    inputs = layout.diagram.inputs
    decls = {}
    for i, m in enumerate(members):
        for k, v in m.items():
            x = _number(v, k, i)
            if k in inputs:
                if x.size != 1:
                    raise MemberError(f"member {i}: input {k} = {v!r} is not one number")
                try:
                    inputs[k].check(x)  # the one range rule of inputs (robofish.diagram.SystemInput)
                except CommandError as e:
                    raise MemberError(f"member {i}: {e}") from None
                continue
            if "." not in k:
                raise MemberError(f"member {i}: unknown key '{k}' (inputs: {', '.join(inputs)}; or block.param)")
            element = _element(layout, k, i)
            base = element[0] if element else k
            if base not in decls:
                try:
                    decls[base] = layout.param_decl(base)[1]
                except RobofishError as e:
                    raise MemberError(f"member {i}: {e}") from None
            if element and x.size != 1:
                raise MemberError(f"member {i}: {k} = {v!r} is not one number")
            try:
                decls[base].check(np.full(decls[base].size, float(x)) if element else x, f"{k.split('.')[0]}.")
            except ValueError as e:  # an element's value is checked as the whole vector: name the element
                raise MemberError(f"member {i}: {str(e).replace(f'{base} = ', f'{k} = ', 1)}") from None


def _check_job(job: _Job, layout):
    """Initial states and schedule, on one member (numpy backend, no stepping)."""
    sim = Simulator(layout, batch=1, dt=job.dt, backend="numpy")
    _apply_init(sim, job.init, 0)
    for t, cmd in job.schedule or ():
        try:
            sim.set_inputs(**dict(cmd))
        except CommandError as e:
            raise CommandError(f"schedule at t = {t:g} s: {e}") from None


def _run_local(jobs, progress, data):
    from tqdm import tqdm

    meta = {}
    total = sum(len(j.members) for j in jobs) * jobs[0].duration
    fmt = "{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} fish·s [{elapsed}<{remaining}]"
    with tqdm(total=total, desc="batch", bar_format=fmt, disable=not progress, leave=False) as bar:
        for j in jobs:
            a, b = j.start, j.start + len(j.members)

            # the vector C records straight into the chunk's columns of data (a strided view, saving two
            # passes over the recording); the numba and one-member C entry points take contiguous arrays
            direct = j.backend == "simd"

            def write(row0, d, a=a, b=b, j=j, direct=direct):
                if not direct:
                    data[row0:row0 + len(d), a:b, :] = d
                bar.update((len(d) - (row0 == 0)) * j.record_dt * (b - a))

            meta[j.start] = simulate_chunk(j, write, out=data[:, a:b, :] if direct else None)
    return meta

def _client(scheduler):
    from distributed import Client, LocalCluster

    if hasattr(scheduler, "submit"):
        return scheduler, None
    if scheduler == "local":
        n_workers = os.cpu_count() or 1
        cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        return Client(cluster), cluster
    if isinstance(scheduler, str) and "://" in scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except OSError as e:
            raise RobofishError(f"cannot reach dask scheduler {scheduler}: {e}") from None
    raise RobofishError(f"scheduler must be None, 'local' or an address like tcp://host:8786, got {scheduler!r}")


def _run_dask(jobs, scheduler, progress, data):
    from distributed import as_completed
    from tqdm import tqdm

    client, cluster = _client(scheduler)
    try:
        # one numba thread per dask worker thread: the workers already fill the cores
        jobs = [_Job(**{**j.__dict__, "threads": 1}) for j in jobs]
        # retries: a chunk whose worker died (or that raised) is run again elsewhere
        futures = {client.submit(run_chunk, j, retries=3, pure=False): j for j in jobs}
        meta = {}
        total = sum(len(j.members) for j in jobs)
        with tqdm(total=total, unit="fish", desc="batch (dask)", disable=not progress, leave=False) as bar:
            for fut in as_completed(futures):
                j = futures.pop(fut)
                t, names, d, fails, units = fut.result()
                data[:, j.start:j.start + len(j.members), :] = d
                meta[j.start] = (t, names, fails, units)
                bar.update(len(j.members))
                fut.release()
        return meta
    finally:
        if cluster is not None:
            client.close()
            cluster.close()
