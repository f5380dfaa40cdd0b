"""The per-user cache: its folders, and the small records that spare a warm start work it did before
(compiled libraries, lowered kernels, passed kernel-rule checks), keyed by the content of the files
they were made from.  Nothing here imports the rest of robofish: the framework itself keeps records."""
from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

#: cache folders this process has written in already (each is probed once)
_WRITABLE: set = set()


def cache_dir(sub: str) -> Path:
    """``$ROBOFISH_CACHE/sub`` (default ``~/.cache/robofish/sub``), created; a per-user temporary
    folder when that cannot be written (an unwritable HOME must not stop a run)."""
    root = Path(os.environ.get("ROBOFISH_CACHE", Path.home() / ".cache" / "robofish")) / sub
    try:
        root.mkdir(parents=True, exist_ok=True)
        if root not in _WRITABLE:
            # a probe file of its own: threads of one process probing at once must not unlink each other's
            fd, probe = tempfile.mkstemp(prefix=".probe.", dir=root)
            os.close(fd)
            os.unlink(probe)
            _WRITABLE.add(root)
        return root
    except OSError:
        user = os.getuid() if hasattr(os, "getuid") else "user"
        fallback = Path(tempfile.gettempdir()) / f"robofish-cache-{user}" / sub
        fallback.mkdir(parents=True, exist_ok=True)
        return fallback


def file_digest(path: str | Path) -> str | None:
    """A short digest of a file's content, None if it cannot be read."""
    try:
        with open(path, "rb") as f:
            return hashlib.blake2b(f.read(), digest_size=16).hexdigest()
    except OSError:
        return None


def record_path(sub: str, key: str) -> Path | None:
    """Where the record for ``key`` lives in the cache folder ``sub``; None if there is no cache."""
    try:
        return cache_dir(sub) / hashlib.blake2b(key.encode(), digest_size=16).hexdigest()
    except OSError:
        return None


def write_record(path: Path, data: bytes) -> None:
    """Write a record whole (a reader never sees half of one); a cache that cannot be written is
    skipped: the work is done again next time."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError:
        try:
            tmp.unlink()
        except OSError:
            pass
