"""Batched runs of one assembly over many members, in-process or on a dask.distributed cluster.

    from robofish.sims.runner import run_batch
    res = run_batch("robofish", [{"f": 1.0, "P3": p} for p in (10, 20, 30)], 10.0)
    res["X"][-1]                                   # final X of each member, in member order

A member is a dict whose keys are system input names (``f``, ``P1`` .. ``O3`` in Hz/deg) or
``block.param`` keys (e.g. ``hydro3.c_L1``).  Members are cut into chunks of ``chunk_size``; each
chunk is one batched :class:`~robofish.simulator.Simulator`.  Each chunk gets its own seed derived
from ``seed`` and the chunk's first member index, so a run is reproducible for a given chunk_size no
matter where the chunks run (in-process, a local cluster or a remote one).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from robofish.errors import CommandError, RobofishError
from robofish.simulator import Failure, Result, Simulator

DEFAULT_CHUNK = 1024          # members per chunk: big enough to fill both cores, small enough to stream
_LAYOUTS: dict = {}           # per-process cache: a worker loads (and compiles) each assembly once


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


def _layout(assembly: str, overrides: tuple):
    from robofish.assembly import load_layout

    key = (assembly, overrides)
    if key not in _LAYOUTS:
        _LAYOUTS[key] = load_layout(assembly, overrides=list(overrides))
    return _LAYOUTS[key]


def _chunk_seed(seed: int, start: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(start)]).generate_state(1)[0])


def _apply_members(sim: Simulator, members, start: int):
    """Per-member inputs and parameters: columns built from the member dicts, with defaults filled in."""
    names = sim.input_names
    keys = []
    for m in members:
        for k in m:
            if k not in keys:
                keys.append(k)
    for k in keys:
        if k in names:
            col = sim.inputs()[k].copy()
            for i, m in enumerate(members):
                if k in m:
                    col[i] = _number(m[k], k, start + i)
            try:
                sim.set_input(k, col)
            except CommandError as e:
                raise CommandError(f"member {start + _first_bad(sim, k, col)}: {e}") from None
        elif "." in k:
            cur = sim.get_param(k)
            rows = cur.copy()
            for i, m in enumerate(members):
                if k in m:
                    rows[i] = np.broadcast_to(_number(m[k], k, start + i), rows.shape[1:])
            try:
                sim.set_param(k, rows)
            except RobofishError as e:
                raise type(e)(f"members {start}..{start + len(members) - 1}: {e}") from None
        else:
            raise CommandError(f"member {start + next(i for i, m in enumerate(members) if k in m)}: "
                               f"unknown key '{k}' (inputs: {', '.join(names)}; or block.param)")


def _first_bad(sim, name, col) -> int:
    si = sim.layout.diagram.inputs[name]
    bad = np.flatnonzero(~np.isfinite(col) | (col < si.min) | (col > si.max))
    return int(bad[0]) if len(bad) else 0


def _number(v, key, member):
    try:
        return np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise CommandError(f"member {member}: {key} = {v!r} is not a number") from None


def _apply_init(sim: Simulator, init, members_start: int):
    if not init:
        return
    for key, value in init.items():
        sim.set_initial(key, value)


def run_chunk(job: _Job):
    """Run one chunk; returns (t, names, data (T, n, C), failures with global member indices, units)."""
    if job.threads:
        try:
            import numba
            numba.set_num_threads(min(job.threads, numba.config.NUMBA_NUM_THREADS))
        except ImportError:  # pragma: no cover
            pass
    layout = _layout(job.assembly, job.overrides)
    sim = Simulator(layout, batch=len(job.members), dt=job.dt, integrator=job.integrator,
                    backend=job.backend, seed=_chunk_seed(job.seed, job.start))
    _apply_init(sim, job.init, job.start)
    _apply_members(sim, job.members, job.start)
    res = sim.simulate(job.duration, record_dt=job.record_dt,
                       channels=None if job.channels is None else list(job.channels),
                       schedule=None if job.schedule is None else [(t, dict(c)) for t, c in job.schedule])
    fails = [Failure(f.member + job.start, f.time, f.block) for f in res.failures]
    return res.t, res.names, res.data, fails, res.units


def _chunks(n: int, size: int):
    return [(a, min(n, a + size)) for a in range(0, n, size)]


def run_batch(assembly, members: list[dict], duration: float, *, dt=1e-3, record_dt=0.05, channels=None,
              schedule=None, init=None, overrides=(), backend="compiled", scheduler=None, chunk_size=None,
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
    size = int(chunk_size) if chunk_size else min(n, DEFAULT_CHUNK)
    if size < 1:
        raise RobofishError(f"chunk_size must be >= 1, got {chunk_size}")
    assembly = str(assembly)
    overrides = tuple(overrides)
    # fail fast on bad input here, not on a remote worker
    layout = _layout(assembly, overrides)
    names = list(layout.channels) if channels is None else list(channels)
    sched = None if schedule is None else tuple((float(t), tuple(dict(c).items())) for t, c in schedule)
    jobs = [_Job(assembly, overrides, tuple(members[a:b]), a, float(duration), float(dt), float(record_dt),
                 None if channels is None else tuple(channels), sched, dict(init) if init else None,
                 backend, int(seed), integrator) for a, b in _chunks(n, size)]
    _check_job(jobs[0], layout)
    if scheduler is None:
        parts = _run_local(jobs, progress)
    else:
        parts = _run_dask(jobs, scheduler, progress)
    return _assemble(parts, jobs, names, out)


def _check_job(job: _Job, layout):
    """Validate inputs, parameters and schedule of one member cheaply (numpy backend, no stepping)."""
    sim = Simulator(layout, batch=1, dt=job.dt, backend="numpy")
    _apply_init(sim, job.init, 0)
    _apply_members(sim, job.members[:1], job.start)
    for t, cmd in job.schedule or ():
        sim.set_inputs(**dict(cmd))


def _run_local(jobs, progress):
    from tqdm import tqdm

    parts = {}
    total = sum(len(j.members) for j in jobs)
    with tqdm(total=total, unit="fish", desc="batch", disable=not progress or len(jobs) < 2,
              leave=False) as bar:
        for j in jobs:
            parts[j.start] = run_chunk(j)
            bar.update(len(j.members))
    return parts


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


def _run_dask(jobs, scheduler, progress):
    from distributed import as_completed
    from tqdm import tqdm

    client, cluster = _client(scheduler)
    try:
        # one numba thread per dask worker thread: the workers already fill the cores
        jobs = [_Job(**{**j.__dict__, "threads": 1}) for j in jobs]
        futures = {client.submit(run_chunk, j, retries=3, pure=False): j
                   for j in jobs}
        parts = {}
        total = sum(len(j.members) for j in jobs)
        with tqdm(total=total, unit="fish", desc="batch (dask)", disable=not progress, leave=False) as bar:
            for fut in as_completed(futures):
                j = futures[fut]
                parts[j.start] = fut.result()
                bar.update(len(j.members))
                fut.release()
        return parts
    finally:
        if cluster is not None:
            client.close()
            cluster.close()


def _assemble(parts, jobs, names, out) -> Result:
    first = parts[jobs[0].start]
    t, units = first[0], first[4]
    n = sum(len(j.members) for j in jobs)
    shape = (len(t), n, len(names))
    if out is not None and tuple(out.shape) != shape:
        raise RobofishError(f"out array has shape {tuple(out.shape)}, expected {shape}")
    data = out if out is not None else np.empty(shape)
    failures = []
    for j in jobs:
        _, _, d, fails, _ = parts.pop(j.start)
        data[:, j.start:j.start + len(j.members), :] = d
        failures.extend(fails)
    failures.sort(key=lambda f: f.member)
    return Result(t, names, data, failures, units)
