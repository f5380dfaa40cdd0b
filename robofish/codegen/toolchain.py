"""The C toolchain: which compiler there is (probed once, cached by its identity), the flags, and the
compile of generated sources into a cached shared library.  Imports no other module of
robofish.codegen (only its package's error class), so every C backend can use it without a circle."""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from . import CodegenError
from ..cpu import cpu_flags  # noqa: F401  (re-exported: read here by the generators)
from ..cache import cache_dir

#: the C backend's flags: no fast-math, no FMA contraction (-std=c99 implies -ffp-contract=off)
CFLAGS = ["-O2", "-fno-math-errno", "-fPIC", "-std=c99"]
_PROBE_SOURCE = "int rf_probe(void) { return 42; }\n"


class ToolchainError(CodegenError):
    """No working C compiler, or generated C that does not compile."""


@dataclass(frozen=True)
class Compiler:
    path: str
    identity: str  # resolved path, size and mtime of the binary: a new compiler is probed again


def candidates() -> list[str]:
    """The compilers tried, in order: ``$CC`` alone when it is set, else cc, then gcc."""
    cc = os.environ.get("CC", "").strip()
    return [cc] if cc else ["cc", "gcc"]


_FOUND: dict = {}


def c_compiler() -> Compiler | None:
    """The first candidate that compiles a shared library, or None.  Probed once per process (per
    $CC and $PATH); the compile test is cached on disk under the compiler's identity."""
    key = (os.environ.get("CC", ""), os.environ.get("PATH", ""))
    if key not in _FOUND:
        _FOUND[key] = next((c for c in map(_probe, candidates()) if c is not None), None)
    return _FOUND[key]


def missing_reason() -> str:
    """Why there is no C compiler, in the words of the fallback line."""
    return f"no C compiler found (tried {', '.join(candidates())})"


def _probe(name: str) -> Compiler | None:
    path = shutil.which(name)
    if path is None:
        return None
    real = Path(path).resolve()
    try:
        st = real.stat()
    except OSError:
        return None
    comp = Compiler(path, f"{real}:{st.st_size}:{int(st.st_mtime)}")
    ok = cache_dir("c") / f"probe_{hashlib.sha256(comp.identity.encode()).hexdigest()[:16]}.ok"
    if ok.exists():
        return comp
    with tempfile.TemporaryDirectory() as tmp:
        src, lib = Path(tmp, "probe.c"), Path(tmp, "probe.so")
        src.write_text(_PROBE_SOURCE, encoding="utf-8")
        try:
            res = subprocess.run([path, *CFLAGS, "-shared", "-o", str(lib), str(src)], capture_output=True,
                                 text=True, timeout=60)
        except (OSError, subprocess.SubprocessError):
            return None
        if res.returncode or not lib.exists():
            return None
    ok.write_text(comp.identity + "\n", encoding="utf-8")
    return comp


def vector_flags():
    """(compiler flags, libraries) for grouped libmvec calls on this CPU, or None without AVX2 + FMA.
    No FMA at all: -ffp-contract=off alone does not stop gcc 12's SLP vectoriser from fusing the
    alternating a*b - c*d, a*b + c*d of a quaternion product into vfmaddsub (measured: another last
    bit than numba and the vector batch).  The maths functions are libmvec's on every backend."""
    if not {"avx2", "fma"} <= cpu_flags():
        return None
    return CFLAGS + NO_FMA_AVX2, ["-lmvec", "-lm"]


#: AVX2 code generation without FMA instructions (see vector_flags)
NO_FMA_AVX2 = ["-mavx2", "-mno-fma", "-ffp-contract=off"]


@contextmanager
def _building(out: Path):
    """Hold ``out``'s build lock: processes that want the same library at once (the workers of a
    sweep or of the test suite) wait for the first one's compile instead of each compiling it."""
    try:
        import fcntl
    except ImportError:  # no POSIX locks (Windows): each process compiles, os.replace keeps it whole
        yield
        return
    with open(out.with_suffix(".lock"), "a", encoding="utf-8") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX)
        except OSError:  # a file system without locks (some network mounts): compile unlocked
            yield
            return
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _check(res) -> None:
    if res.returncode:
        first = next((l for l in res.stderr.splitlines() if "error" in l), res.stderr.strip()[:300])
        raise ToolchainError(f"the generated C does not compile: {first}")


def _compile_units(cc: str, flags: list, srcs: list) -> None:
    """``cc -c`` of every source at once, each into its .o beside it; the first error raised."""
    procs = []
    try:
        for src in srcs:
            procs.append(subprocess.Popen([cc, *flags, "-c", "-o", src[:-2] + ".o", src], stdout=subprocess.DEVNULL,
                                          stderr=subprocess.PIPE, text=True))
    except OSError as e:  # the compiler went away since the probe
        for p in procs:
            p.kill()
            p.communicate()
        raise ToolchainError(f"the C compiler {cc} could not be started: {e.strerror or e}") from None
    errors = [p.communicate()[1] for p in procs]  # each reads its own pipe to the end: none blocks on a full one
    for p, err in zip(procs, errors):
        _check(subprocess.CompletedProcess(p.args, p.returncode, "", err))


def compile_shared(files: dict, flags=None, libs=("-lm",), tag: str = "model") -> Path:
    """Compile ``files`` (name -> text; the .c ones are compiled) into a cached shared library, keyed
    by the sources, the flags and the compiler's identity.  Several .c files compile side by side
    (a compiler process each), so a model split in two units builds in about half the wall time."""
    cc = c_compiler()
    if cc is None:
        raise ToolchainError(f"{missing_reason()}: the C backends need gcc or cc")
    flags = list(CFLAGS if flags is None else flags)
    h = hashlib.sha256(" ".join(flags + list(libs) + [cc.identity]).encode())
    for name, text in sorted(files.items()):
        h.update(name.encode() + b"\0" + text.encode() + b"\0")
    out = cache_dir("c") / f"{tag}_{h.hexdigest()[:20]}.so"
    if out.exists():
        return out
    with _building(out), tempfile.TemporaryDirectory() as tmp:
        if out.exists():  # another process built it while this one waited
            return out
        for name, text in files.items():
            Path(tmp, name).write_text(text, encoding="utf-8")
        srcs = [str(Path(tmp, n)) for n in files if n.endswith(".c")]
        lib = Path(tmp, "lib.so")
        if len(srcs) > 1:  # one compiler per unit, all at once (the cores are otherwise idle), then the link
            _compile_units(cc.path, flags, srcs)
            srcs = [s[:-2] + ".o" for s in srcs]
        _check(subprocess.run([cc.path, *flags, "-shared", "-o", str(lib), *srcs, *libs], capture_output=True, text=True))
        tmp_out = out.with_suffix(f".{os.getpid()}.tmp")
        tmp_out.write_bytes(lib.read_bytes())  # the temporary folder may be on another file system
        os.replace(tmp_out, out)
    return out


def load_library(path: Path, rebuild=None):
    """ctypes' handle on a library from the cache.  One that does not load (a damaged cache: a
    truncated file, not a library) is removed and, with ``rebuild`` (which returns the path of the
    library built again), built once more; a ToolchainError naming the file if that fails too."""
    import ctypes

    try:
        return ctypes.CDLL(str(path))
    except OSError as e:
        why = e
    Path(path).unlink(missing_ok=True)
    if rebuild is not None:
        path = rebuild()
        try:
            return ctypes.CDLL(str(path))
        except OSError as e:
            why = e
            Path(path).unlink(missing_ok=True)
    raise ToolchainError(f"{path}: the compiled library cannot be loaded ({why}); removed from the cache")


def shared_library(files: dict, flags=None, libs=("-lm",), tag: str = "model"):
    """:func:`compile_shared` and :func:`load_library`: a damaged cached library is compiled again."""
    def build():
        return compile_shared(files, flags=flags, libs=libs, tag=tag)
    return load_library(build(), build)

