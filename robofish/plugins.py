"""Blocks from outside robofish: modules an assembly ``imports:`` and packages that register
blocks through the entry-point group ``robofish.blocks``.

An imported module registers its blocks with :func:`robofish.register` as a side effect of being
imported.  A module named in ``imports:`` is looked for next to the YAML file that names it first
(``my_blocks.py`` or a package folder ``lab/``), then on ``sys.path``.
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
import traceback
from pathlib import Path

from .errors import AssemblyError
from .framework import registry

ENTRY_POINT_GROUP = "robofish.blocks"
_entry_points_loaded = False


def local_module(name: str, folder: Path) -> Path | None:
    """The file (``x.py``) or package folder (``x/``) of the top-level module of ``name`` in
    ``folder``, or None when it is not there."""
    top = name.split(".")[0]
    for cand in (Path(folder) / f"{top}.py", Path(folder) / top):
        if cand.is_file() or (cand / "__init__.py").is_file():
            return cand
    return None


def import_modules(imports) -> None:
    """Import every (module name, folder of the YAML file, where) of an assembly's ``imports``."""
    for name, folder, where in imports:
        try:
            _import(name, Path(folder), where)
        except AssemblyError:
            raise
        except ModuleNotFoundError as e:
            if e.name and (name == e.name or name.startswith(e.name + ".")):
                raise AssemblyError(f"{where}imports: no module '{name}' (looked next to the file, in "
                                    f"{folder}, then on sys.path)") from None
            raise AssemblyError(f"{where}imports: {name}: {_origin(e)}") from None
        except Exception as e:  # the user's module failed while importing: say where
            raise AssemblyError(f"{where}imports: {name}: {_origin(e)}") from None


def _import(name: str, folder: Path, where: str):
    local = local_module(name, folder)
    top = name.split(".")[0]
    if local is None:
        return importlib.import_module(name)
    loaded = sys.modules.get(top)
    if loaded is None or _same_place(loaded, local):
        sys.path.insert(0, str(folder))
        try:
            return importlib.import_module(name)
        finally:
            sys.path.remove(str(folder))
    if local.suffix == ".py" and "." not in name:
        # another file of the same name is imported already (another assembly's, or an FMU's copy):
        # load this one beside it under a name of its own
        unique = f"{top}_{hashlib.sha256(str(local.resolve()).encode()).hexdigest()[:10]}"
        if unique not in sys.modules:
            spec = importlib.util.spec_from_file_location(unique, local)
            module = importlib.util.module_from_spec(spec)
            sys.modules[unique] = module  # numba's cache and the glue's fingerprint find it here
            try:
                spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[unique]
                raise
        return sys.modules[unique]
    raise AssemblyError(f"{where}imports: {name}: a different module '{top}' is imported already "
                        f"(from {getattr(loaded, '__file__', '?')}); rename one of them")


def _same_place(module, local: Path) -> bool:
    f = getattr(module, "__file__", None)
    if not f:
        return False
    f = Path(f).resolve()
    return f == local.resolve() or f == (local / "__init__.py").resolve()


def _origin(e: BaseException) -> str:
    """'ZeroDivisionError: division by zero (my_blocks.py:12)': the error and the user's line."""
    frames = [f for f in traceback.extract_tb(e.__traceback__) if "importlib" not in f.filename]
    at = f" ({Path(frames[-1].filename).name}:{frames[-1].lineno})" if frames else ""
    if isinstance(e, SyntaxError) and e.filename:
        at = f" ({Path(e.filename).name}:{e.lineno})"
    return f"{type(e).__name__}: {e}{at}"


def block_type(name: str, where: str = "") -> type:
    """The registered block class ``name``; installed ``robofish.blocks`` entry points are loaded
    the first time a name is not registered yet."""
    cls = registry.get(name)
    if cls is None:
        load_entry_points()
        cls = registry.get(name)
    if cls is None:
        import difflib

        public = sorted(t for t in registry.types if not t.startswith("_"))  # not the tests' private ones
        close = difflib.get_close_matches(str(name), public, 3)
        hint = f"did you mean {' or '.join(close)}? " if close else ""
        raise AssemblyError(f"{where}unknown block type '{name}' ({hint}types: {', '.join(public)}; "
                            "your own: 'imports: [my_blocks]', docs/blocks.md)")
    return cls


def load_entry_points() -> None:
    """Import every module of the ``robofish.blocks`` entry-point group (once per process)."""
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            ep.load()
        except Exception as e:
            raise AssemblyError(f"entry point '{ep.name} = {ep.value}' (group {ENTRY_POINT_GROUP}) "
                                f"failed to load: {_origin(e)}") from None
