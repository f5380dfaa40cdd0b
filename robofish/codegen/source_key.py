"""A key for generated code, computed without generating it: a warm start finds its compiled library
by this key instead of tracing, packing and writing the C again (a few tenths of a second).

The key hashes everything the generators read: the layout's glue source (its blocks, wiring,
order and sizes), the start state, parameters and inputs that the C tables embed, the source files
of the blocks' modules and of the robofish package (the generators, the framework, the noise), the
compiler's flags and identity, and the generator's own options.  Any change to one of them is a new
key, so a stale library is never found; the cost of a key is reading those files (~5 ms)."""
from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np

_PACKAGE_ROOT = Path(__file__).resolve().parents[1]  # robofish/, without importing it
_PACKAGE: dict = {}  # package folder -> digest of its .py files (read once per process)


def _tree_digest(folder: Path) -> bytes:
    if folder not in _PACKAGE:
        h = hashlib.sha256()
        for f in sorted(folder.rglob("*.py")):
            h.update(str(f.relative_to(folder)).encode() + b"\0" + f.read_bytes() + b"\0")
        _PACKAGE[folder] = h.digest()
    return _PACKAGE[folder]


def compiler_identity() -> str:
    """The C compiler's identity (resolved path, size, mtime): a new compiler is a new key."""
    from .toolchain import c_compiler

    cc = c_compiler()
    return cc.identity if cc is not None else "no compiler"


def source_key(layout, *options, values: bool = True) -> str:
    """The key of the code generated from ``layout`` with ``options`` (flags, widths, kinds...);
    ``values=False``: for code that takes the start state, parameters and inputs at run time (a batch
    library), which is then the same for every diagram of this structure whatever its values and name."""
    h = hashlib.sha256(repr(options).encode())
    h.update(compiler_identity().encode())
    # the glue's first line is a comment naming the diagram
    h.update((layout.source if values else layout.source.partition("\n")[2]).encode())
    d = layout.diagram
    arrays = [layout.initial_state(), layout.default_params(), [d.inputs[n].start for n in d.inputs]] if values else []
    arrays.append([layout.input_scale[n] for n in d.inputs])
    for a in arrays:
        h.update(np.asarray(a, dtype=float).tobytes() + b"|")
    h.update(repr((list(d.inputs), [layout.input_index[n] for n in d.inputs], layout.unit_norm,
                   [(b, type(layout.blocks[b]).__qualname__) for b in layout.order])).encode())
    # the block classes and the classes they inherit kernels from, wherever their files live
    classes = {c for b in layout.blocks.values() for c in type(b).__mro__ if c is not object}
    files = sorted({f for c in classes if (f := getattr(sys.modules.get(c.__module__), "__file__", None))})
    for root in sorted({_PACKAGE_ROOT} | {Path(f).parent for f in files}):
        h.update(_tree_digest(root))
    for f in files:
        h.update(Path(f).read_bytes())
    for cls in sorted(classes, key=lambda c: (c.__module__, c.__qualname__)):
        h.update(_kernels(cls).encode())
    return h.hexdigest()[:24]


def _kernels(cls) -> str:
    """What a block class's kernels are made of beyond its file: a class made by a factory has the
    same file for every product, but its kernels' constants, defaults and closures differ."""
    out = [cls.__module__, cls.__qualname__]
    for name in sorted(vars(cls)):
        fn = vars(cls)[name]
        fn = getattr(fn, "__func__", fn)
        code = getattr(fn, "__code__", None)
        if code is None:
            continue
        cells = [_stable(c.cell_contents) for c in (fn.__closure__ or ()) if _filled(c)]
        out.append(repr((name, _stable(code), _stable(fn.__defaults__), cells)))
    return "\n".join(out)


def _stable(v):
    """A repr-able form of ``v`` without memory addresses (code objects and functions by their code)."""
    if hasattr(v, "co_code"):
        return ("code", v.co_name, v.co_code, tuple(_stable(c) for c in v.co_consts), v.co_names)
    if hasattr(v, "__code__"):
        return ("function", getattr(v, "__qualname__", ""), _stable(v.__code__))
    if isinstance(v, (tuple, list)):
        return tuple(_stable(x) for x in v)
    if isinstance(v, np.ndarray):
        return ("array", v.dtype.str, v.shape, v.tobytes())
    if isinstance(v, (int, float, complex, str, bytes, bool, type(None))):
        return v
    return (type(v).__module__, type(v).__qualname__, repr(v) if type(v).__repr__ is not object.__repr__ else "")


def _filled(cell) -> bool:
    try:
        cell.cell_contents
    except ValueError:
        return False
    return True


def remembered(kind: str, key: str) -> Path | None:
    """The library stored under ``key`` by :func:`remember`, if it is still in the cache."""
    from ..cache import cache_dir

    try:
        name = (cache_dir("c") / f"{kind}_{key}.key").read_text(encoding="utf-8").strip()
    except (OSError, ValueError):  # unreadable or not text: a damaged pointer is a new build
        return None
    if not name.endswith(".so") or name != Path(name).name or "\0" in name:
        return None  # a pointer names a library beside it, nothing else
    path = cache_dir("c") / name
    return path if path.is_file() else None


def remember(kind: str, key: str, library: Path) -> None:
    from ..cache import cache_dir, write_record

    write_record(cache_dir("c") / f"{kind}_{key}.key", Path(library).name.encode("utf-8"))
