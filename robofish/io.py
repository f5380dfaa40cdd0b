"""Writing results: atomic files (an existing output is never half-overwritten), CSV.  Figures: robofish.plots."""
from __future__ import annotations

import contextlib
import csv
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import OutputError


def _target_dir(path: Path) -> Path:
    """The directory ``path`` will be written in, or an OutputError naming what is wrong."""
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"{path}: cannot write, directory '{parent}' does not exist")
    if path.is_dir():
        raise OutputError(f"{path}: cannot write, it is a directory")
    return parent


#: open all_or_nothing() groups, innermost last: lists of (temporary file, target) awaiting their rename
_groups: list[list] = []


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None):
    """Yield a temporary path next to ``path``; on success it replaces ``path`` in one rename (inside
    :func:`all_or_nothing`, at the end of the group, together with the group's other outputs)."""
    path = Path(path)
    parent = _target_dir(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix, dir=parent)
    except OSError as e:
        raise OutputError(f"{path}: cannot write ({e.strerror})") from None
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    deferred = False
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual permissions
        if _groups:
            group = _groups[-1]
            for old in [e for e in group if e[1] == path.resolve()]:  # written twice: the last one counts
                group.remove(old)
                _unlink(old[0])
            group.append((tmp, path.resolve()))
            deferred = True
        else:
            os.replace(tmp, path)
    except OSError as e:
        raise OutputError(f"{path}: cannot write ({e.strerror})") from None
    finally:
        if not deferred and os.path.exists(tmp):
            os.unlink(tmp)


@contextlib.contextmanager
def all_or_nothing():
    """Group the outputs of one command (CSV + plot, JSON + plot, ...): files written through
    :func:`atomic_path` inside the group replace their targets only when the whole group succeeded,
    all together at the end; on any error none of the targets is touched."""
    group: list = []
    _groups.append(group)
    try:
        yield
    except BaseException:
        _groups.remove(group)
        for tmp, _ in group:
            _unlink(tmp)
        raise
    _groups.remove(group)
    if _groups:  # nested: the outer group decides
        _groups[-1].extend(group)
        return
    _commit(group)


def _commit(group) -> None:
    """Rename every temporary file over its target; if one rename fails, put the old files back."""
    done = []  # (target, backup or None)
    try:
        for tmp, target in group:
            backup = None
            if target.exists():
                backup = target.with_name(f".{target.name}.old-{os.getpid()}")
                os.replace(target, backup)
            done.append((target, backup))
            os.replace(tmp, target)
    except OSError as e:
        for target, backup in reversed(done):
            with contextlib.suppress(OSError):
                if backup is not None:
                    os.replace(backup, target)
                elif target.exists():
                    os.unlink(target)
        for tmp, _ in group:
            _unlink(tmp)
        raise OutputError(f"{target}: cannot write ({e.strerror}); no output was replaced") from None
    for _, backup in done:
        if backup is not None:
            _unlink(backup)


def _unlink(path) -> None:
    with contextlib.suppress(OSError):
        os.unlink(path)


def check_writable(path: str | Path) -> None:
    """Fail early (before a long run) if ``path`` cannot be written."""
    path = Path(path)
    parent = _target_dir(path)
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise OutputError(f"{path}: cannot write (permission denied)")


def write_csv(path, columns: dict, fmt: str = "%.9g") -> None:
    """Columns of equal length, header first, written atomically."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            fh.write(",".join(names) + "\n")
            np.savetxt(fh, data, delimiter=",", fmt=fmt)


def read_yaml(path, error=None, schema=None, what: str = "file"):
    """Parse a YAML file keeping line numbers; errors (missing file, bad YAML with its line, an empty
    file, a document that does not fit ``schema``) raise ``error`` naming the file and line."""
    from . import schema as schemas
    from .errors import RobofishError
    error = error or RobofishError
    data = schemas.load(path, error, what)
    if schema is not None:
        schemas.check(data, schema, Path(path), error)
    return data


def read_csv(path) -> dict:
    """A CSV with a header row of names and numeric rows -> {name: array}; errors name the column."""
    path = Path(path)
    from .errors import RobofishError
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as e:
        raise RobofishError(f"{path}: cannot read ({e.strerror})") from None
    if not rows:
        raise RobofishError(f"{path}: empty CSV")
    header = [h.strip() for h in rows[0]]
    cols = {h: [] for h in header}
    for i, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(header):
            raise RobofishError(f"{path}:{i}: {len(row)} values, header has {len(header)}")
        for h, v in zip(header, row):
            try:
                cols[h].append(float(v))
            except ValueError:
                raise RobofishError(f"{path}:{i}: column '{h}' has a non-numeric value '{v}'") from None
    return {h: np.asarray(v) for h, v in cols.items()}
