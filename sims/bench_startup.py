"""``robofish bench``'s start-up lines: whole processes, as a user starts them, timed from outside.

* ``robofish --help``;
* ``robofish simulate robofish --duration 1 --out o.csv`` on a warm cache (the compiled library and
  the compiler probe found on disk);
* the same on an empty cache (a new ``$ROBOFISH_CACHE`` each run): the first run of an assembly,
  tracing, generating and compiling the C included;
* that first run for the largest shipped assembly (the most blocks: the most C to compile).

Each is run ``repeats`` times after one warm-up; wall and CPU (the process and what it waited for:
gcc) are medians.  On a loaded machine the wall clock waits for other processes: the CPU figure is
the one that does not depend on the load.
"""
from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TARGETS = {"help": 0.2, "warm": 0.5, "cold": 2.0, "cold_largest": 2.0}  # issue 21, wall seconds


def _command() -> list:
    """The console script next to this interpreter (what ``./run.sh`` runs), else ``python -m``."""
    script = Path(sys.executable).with_name("robofish")
    return [str(script)] if script.exists() else [sys.executable, "-m", "robofish.cli"]


def _time(argv, env, repeats: int, fresh_cache: bool) -> dict:
    walls, cpus = [], []
    with tempfile.TemporaryDirectory(prefix="robofish-startup-") as tmp:
        for k in range(repeats + 1):  # the first is a warm-up, not counted
            run_env = dict(env)
            if fresh_cache:
                run_env["ROBOFISH_CACHE"] = tempfile.mkdtemp(dir=tmp)
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            res = subprocess.run([a.replace("{out}", str(Path(tmp, "o.csv"))) for a in argv], env=run_env,
                                 capture_output=True, text=True, cwd=tmp)
            wall = time.perf_counter() - t0
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            if res.returncode:
                raise RuntimeError(f"{' '.join(argv)} failed: {res.stderr.strip()[-300:]}")
            if k:
                walls.append(wall)
                cpus.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
            if fresh_cache:
                shutil.rmtree(run_env["ROBOFISH_CACHE"], ignore_errors=True)
    return {"wall_s": float(np.median(walls)), "cpu_s": float(np.median(cpus)), "wall_min_s": min(walls),
            "wall_max_s": max(walls)}


def stale_bytecode() -> list:
    """The package's modules without an up-to-date .pyc (an editable install writes none; with
    PYTHONDONTWRITEBYTECODE set they are compiled at every start: scripts/bootstrap.sh writes them)."""
    import importlib.util

    from .. import blocks, errors, fmu_export
    stale = []
    for root in {Path(errors.__file__).parent, Path(blocks.__file__).parent, Path(fmu_export.__file__).parent,
                 Path(__file__).parent}:
        for f in root.rglob("*.py"):
            pyc = Path(importlib.util.cache_from_source(str(f)))
            if not pyc.exists() or pyc.stat().st_mtime < f.stat().st_mtime:
                stale.append(f)
    return stale


def largest_shipped() -> tuple:
    """(name, blocks) of the shipped assembly with the most blocks."""
    from ..assemblies import ASSEMBLY_DIR
    from ..assembly import load_layout
    sizes = {p.stem: len(load_layout(p).blocks) for p in sorted(ASSEMBLY_DIR.glob("*.yaml"))}
    name = max(sizes, key=lambda n: (sizes[n], n))
    return name, sizes[name]


def run_startup(say, repeats: int = 5) -> dict:
    """Time the four commands (see the module docstring) and print one line each."""
    cmd = _command()
    env = dict(os.environ)
    simulate = cmd + ["simulate", "robofish", "--duration", "1", "--out", "{out}"]
    largest, blocks = largest_shipped()
    out = {"help": _time(cmd + ["--help"], env, repeats, False),
           "warm": _time(simulate, env, repeats, False),
           "cold": _time(simulate, env, repeats, True),
           "cold_largest": _time(cmd + ["simulate", largest, "--duration", "1", "--out", "{out}"], env, repeats, True)}
    what = {"help": "robofish --help", "warm": "robofish simulate robofish --duration 1 --out o.csv, warm cache",
            "cold": "the same, first run (empty cache: generating and compiling the C included)",
            "cold_largest": f"first run of the largest shipped assembly, {largest} ({blocks} blocks)"}
    say(f"start-up (whole processes, medians of {repeats}"
        + ("; PYTHONDONTWRITEBYTECODE is set: a module changed since its .pyc is compiled at every import" if env.get("PYTHONDONTWRITEBYTECODE")
           else "") + "):")
    stale = stale_bytecode()
    if stale and env.get("PYTHONDONTWRITEBYTECODE"):
        say(f"    ({len(stale)} of robofish's modules have no up-to-date .pyc, so they are compiled at every start: "
            "scripts/bootstrap.sh or ./run.sh writes them)")
    out["stale_pyc"] = len(stale)
    for key, r in out.items():
        if key == "stale_pyc":
            continue
        say(f"    {what[key]}: {r['wall_s']:.3f} s wall ({r['wall_min_s']:.3f}-{r['wall_max_s']:.3f}), "
            f"{r['cpu_s']:.3f} s CPU; target <= {TARGETS[key]:g} s")
    out["targets"] = {f"start-up: {what[k].split(',')[0] if k == 'help' else what[k]} <= {TARGETS[k]:g} s wall (median)":
                      out[k]["wall_s"] <= TARGETS[k] for k in TARGETS}
    return out
