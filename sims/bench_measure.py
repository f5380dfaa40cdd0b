"""The measurements ``robofish bench`` is made of (one fish, batches, the machine it runs on), apart
from the command and its report so that the parts of the bench (sims.bench_simd, ...) import them
without importing the bench back."""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from ..errors import RobofishError


COMMAND = {"f": 1.0, "P3": 15.0}
MANEUVER = {"f": 1.2, "P1": 20.0, "P2": 10.0, "P3": 25.0, "O1": -30.0, "O2": 20.0, "O3": 10.0}
TARGETS = {"realtime": 100.0, "vs_baseline": 50.0, "n10000": 1000.0, "memory_gib": 4.0,
           # issue 13: the vector C batch (backend "simd")
           "simd_n10000": 5000.0, "simd_vs_baseline_batch": 20.0, "simd_realtime": 1500.0, "simd_rel_diff": 1e-9,
           # issue 21: what the default path gives (medians of 5)
           "default_realtime": 2000.0, "default_n10000": 8000.0,
           # issue 21: every backend but numpy gives the same trajectories (robofish.backends.agreement)
           "backends_rel_diff": 1e-12}
SCALING_N = (1, 10, 100, 1000, 10000, 100000)


# ---------------------------------------------------------------------------------- machine
def machine() -> dict:
    from ..cpu import cpu_model
    cpu = cpu_model() or platform.processor() or platform.machine()
    info = {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "load_avg": [round(x, 2) for x in os.getloadavg()]}
    try:
        import numba
        info["numba"] = numba.__version__
        info["numba_threads"] = numba.config.NUMBA_NUM_THREADS
    except ImportError:  # pragma: no cover
        info["numba"] = None
    return info


class AnonMemory:
    """Peak anonymous memory (RssAnon) of this process while the block runs, sampled every 20 ms.
    File-backed pages of a memmap do not count: the kernel writes them out and drops them."""

    def __init__(self):
        self.peak = self.base = self._now()
        self._stop = threading.Event()

    @staticmethod
    def _now() -> int:
        try:
            for line in Path("/proc/self/status").read_text(encoding="utf-8").splitlines():
                if line.startswith("RssAnon:"):
                    return int(line.split()[1]) * 1024
        except OSError:
            pass
        return 0

    def _watch(self):
        while not self._stop.wait(0.02):
            self.peak = max(self.peak, self._now())

    def __enter__(self):
        self._t = threading.Thread(target=self._watch, daemon=True)
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join()
        self.peak = max(self.peak, self._now())


def _walls(fn, repeats: int):
    """(wall of each of ``repeats`` calls, last result)."""
    walls, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - t0)
    return walls, out


def _best(fn, repeats: int):
    """(best wall, last result) of ``repeats`` calls."""
    walls, out = _walls(fn, repeats)
    return min(walls), out


def _say(*a):
    print(*a, flush=True)


# ---------------------------------------------------------------------------------- parts
def one_fish(layout, duration: float, repeats: int, backend: str = "auto") -> dict:
    from ..simulator import Simulator

    t0 = time.perf_counter()
    warm = Simulator(layout, batch=1, backend=backend)          # loads (or compiles) the generated code
    warm.set_inputs(**COMMAND)
    warm.advance_to(0.01)
    prepare = time.perf_counter() - t0
    warm.simulate(duration, record_dt=0.01)  # untimed: a process's first run was 2-3 % slower than the next

    def run():
        sim = Simulator(layout, batch=1, backend=backend)
        sim.set_inputs(**COMMAND)
        return sim.simulate(duration, record_dt=0.01)

    walls, res = _walls(run, repeats)
    wall, median = min(walls), float(np.median(walls))
    return {"duration_s": duration, "wall_s": wall, "fish_s_per_s": duration / wall, "median_wall_s": median,
            "median_fish_s_per_s": duration / median, "repeats": repeats, "prepare_s": prepare, "result": res}


def baseline_fish(duration: float) -> dict:
    from . import baseline

    t0 = time.perf_counter()
    t, d = baseline.simulate(duration, f=COMMAND["f"], P=(0.0, 0.0, COMMAND["P3"]), record_dt=0.01)
    wall = time.perf_counter() - t0
    return {"duration_s": duration, "wall_s": wall, "fish_s_per_s": duration / wall, "t": t, "data": d}


def accuracy(layout, duration: float, dts=(1e-3, 2e-3, 4e-3, 5e-3)) -> list[dict]:
    """Position error after ``duration`` (and its max over the run) against dt = 0.5 ms RK4."""
    from ..simulator import Simulator

    def run(dt):
        sim = Simulator(layout, batch=2, dt=dt)
        for k in set(COMMAND) | set(MANEUVER):
            sim.set_input(k, [COMMAND.get(k, 0.0), MANEUVER.get(k, 0.0)])
        t0 = time.perf_counter()
        res = sim.simulate(duration, record_dt=0.02, channels=["X", "Y", "Z"])
        return res, time.perf_counter() - t0

    ref, _ = run(5e-4)
    out = []
    for dt in dts:
        res, wall = run(dt)
        err = np.linalg.norm(res.data - ref.data, axis=2)         # (T, 2) metres
        out.append({"dt_ms": dt * 1e3, "final_err_m": err[-1].tolist(), "max_err_m": err.max(axis=0).tolist(),
                    "travel_m": np.linalg.norm(ref.data[-1], axis=1).tolist(), "wall_s": wall})
    return out


def grid_members(n: int) -> list[dict]:
    """n different members: a sweep over frequency, caudal amplitude and offset, pectoral amplitude."""
    rng = np.random.default_rng(1)
    return [{"f": float(rng.uniform(0.5, 2.0)), "P3": float(rng.uniform(5, 30)), "O3": float(rng.uniform(-30, 30)),
             "P1": float(rng.uniform(0, 20)), "P2": float(rng.uniform(0, 20))} for _ in range(n)]


def batch(n: int, duration: float, repeats: int, stream_dir: str | None = None, backend: str | None = "auto") -> dict:
    """``backend=None``: run_batch's default."""
    from ..batch import run_batch

    members = grid_members(n)
    out = None
    if stream_dir is not None:
        shape = (int(round(duration / 0.01)) + 1, n, 19)
        out = np.lib.format.open_memmap(Path(stream_dir) / f"bench_{n}.npy", mode="w+", shape=shape)
    how = {} if backend is None else {"backend": backend}
    with AnonMemory() as mem:
        cpu0 = time.process_time()
        walls, res = _walls(lambda: run_batch("robofish", members, duration, record_dt=0.01, out=out,
                                              progress=False, **how), repeats)
        cpu = (time.process_time() - cpu0) / repeats
    wall, median = min(walls), float(np.median(walls))
    return {"n": n, "duration_s": duration, "wall_s": wall, "fish_s_per_s": n * duration / wall,
            "median_wall_s": median, "median_fish_s_per_s": n * duration / median, "repeats": repeats,
            "cpu_s": cpu, "failures": len(res.failures), "anon_peak_mib": (mem.peak - mem.base) / 2 ** 20,
            "streamed": out is not None, "backend": _resolved(backend, n)}


def _resolved(backend, n: int) -> str:
    """The backend a batch of ``n`` ran on (``None``: run_batch's default)."""
    import inspect

    from ..backends import resolve
    from ..batch import run_batch
    return resolve(backend or inspect.signature(run_batch).parameters["backend"].default, batch=n)
