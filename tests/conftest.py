"""Fixtures shared by the test files.

- ``layout``: the paper's prototype, loaded once per test process.
- ``sim_factory``: ``make(batch=1, **kw)`` -> a Simulator of it.
- ``builds``: what several files build (FMUs, C test hosts), built once per test session for all the
  xdist workers: ``builds.native_fmu("robofish", fmi=3)``, ``builds.python_fmu("robofish-depth-hold",
  backend="numpy")`` (the builders' own keywords), ``builds.file(name, make, *key)`` for anything else.
  The files are shared: read them, never change them (copy one into ``tmp_path`` to change it).  A test
  about the build itself (its errors, its options' effect on the file) builds its own.
"""
from __future__ import annotations

import hashlib
import os
import re
import warnings
from pathlib import Path

# before numpy: OpenBLAS's pool would spin ~0.1 s of the other core in this worker and in every
# Python process a test starts (they inherit it); nothing here needs threaded BLAS
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from robofish.assembly import load_layout  # noqa: E402
from robofish.simulator import Simulator  # noqa: E402

warnings.filterwarnings("ignore", category=Warning, module="numba")


@pytest.fixture(scope="session")
def layout():
    """The paper's prototype, compiled once per test process."""
    return load_layout("robofish")


@pytest.fixture
def sim_factory(layout):
    def make(batch=1, **kw):
        return Simulator(layout, batch=batch, **kw)
    return make


def steady_mean(x, t, t_from):
    return float(np.mean(x[t >= t_from]))


class SessionBuilds:
    """Builds keyed by what they are made from, each done once per session: by the first worker that
    asks for it, under a file lock, while a second asker waits for it instead of building it again."""

    def __init__(self, root: Path):
        self.root = root
        root.mkdir(parents=True, exist_ok=True)

    def file(self, name: str, make, *key) -> Path:
        """``make(dest)`` writes ``dest`` (called ``name``) once per session for ``key``: its path."""
        from filelock import FileLock

        digest = hashlib.sha256(repr((name, key)).encode()).hexdigest()[:16]
        folder, done = self.root / digest, self.root / f"{digest}.done"
        with FileLock(str(self.root / f"{digest}.lock")):
            if not done.exists():  # a build that raised left no mark: the next asker tries again
                folder.mkdir(exist_ok=True)
                make(folder / name)
                done.touch()
        return folder / name

    def native_fmu(self, assembly, fmi: int = 2, **options) -> Path:
        """build_native_fmu(assembly, ..., fmi=fmi, **options), once."""
        from robofish.fmu_export.native.builder import build_native_fmu

        return self.file(_fmu_name(assembly, "native", fmi), lambda dest: build_native_fmu(assembly, dest, fmi=fmi, **options),
                         "native", str(assembly), fmi, sorted(options.items()))

    def python_fmu(self, assembly, fmi: int = 2, **options) -> Path:
        """build_fmu(assembly, ..., fmi=fmi, **options) (the Python-backed FMU), once."""
        from robofish.fmu_export.builder import build_fmu

        return self.file(_fmu_name(assembly, "py", fmi), lambda dest: build_fmu(assembly, dest, fmi=fmi, **options),
                         "python", str(assembly), fmi, sorted(options.items()))


def _fmu_name(assembly, kind: str, fmi: int) -> str:
    return re.sub(r"\W+", "_", Path(str(assembly)).stem) + f"-{kind}{fmi}.fmu"


@pytest.fixture(scope="session")
def builds(tmp_path_factory) -> SessionBuilds:
    """One folder for the whole session: xdist gives each worker a subfolder of the same base."""
    base = tmp_path_factory.getbasetemp()
    return SessionBuilds((base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "session-builds")


# ------------------------------------------------------------------ --cpu-durations=N
# The machine is shared and noisy: wall-clock durations say how loaded it was, CPU seconds (the test
# process's own and those of the programs it ran: compilers, hosts, subprocess CLIs) what a test costs.
def pytest_addoption(parser):
    parser.addoption("--cpu-durations", type=int, default=None, metavar="N",
                     help="list the N tests that used the most CPU (their own and their subprocesses'), "
                          "the CPU seconds per file and in all (0: only the totals)")


def _cpu_seconds() -> float:
    import resource

    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item):
    start = _cpu_seconds()
    yield
    item._cpu_setup = _cpu_seconds() - start


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    start = _cpu_seconds()
    yield
    item.user_properties.append(("cpu_s", getattr(item, "_cpu_setup", 0.0) + _cpu_seconds() - start))


_CPU: dict = {}


def pytest_runtest_logreport(report):
    if report.when == "call":
        _CPU.update((report.nodeid, v) for k, v in report.user_properties if k == "cpu_s")


def pytest_terminal_summary(terminalreporter, config):
    n = config.getoption("--cpu-durations")
    if n is None or not _CPU:
        return
    tr = terminalreporter
    tr.write_sep("=", f"CPU seconds (setup + call, with subprocesses): {sum(_CPU.values()):.1f} s in {len(_CPU)} tests")
    for nodeid, s in sorted(_CPU.items(), key=lambda kv: -kv[1])[:n]:
        tr.write_line(f"{s:8.2f} s  {nodeid}")
    files: dict = {}
    for nodeid, s in _CPU.items():
        files[nodeid.split("::")[0]] = files.get(nodeid.split("::")[0], 0.0) + s
    tr.write_sep("-", "per file")
    for name, s in sorted(files.items(), key=lambda kv: -kv[1]):
        tr.write_line(f"{s:8.1f} s  {name}")


# ------------------------------------------------------------------ the order of the files
LONG_MARKS = ("browser", "slow")


def pytest_collection_modifyitems(session, config, items):
    """Files with long whole-system tests (marked browser or slow) first, each file's tests together in
    their own order: the xdist workers (test.sh: --dist worksteal) then finish on short tests together,
    instead of one waiting for the other's last long run, and a file's fixtures are set up once."""
    long_files = {item.path for item in items if any(item.get_closest_marker(m) for m in LONG_MARKS)}
    items.sort(key=lambda item: item.path not in long_files)  # stable: the rest keeps its order
