"""Atomic file writes: readers see the old file or the new one, never half of one.

Write to a temporary file in the same folder, fsync it, rename it over the
target, and fsync the folder. Standard library only, so the numba-free modules
(``controller_io``, used by the on-robot executor) can use it too.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (write, fsync, rename, fsync the folder)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    try:
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:  # pragma: no cover - platforms without directory fsync
        pass


def atomic_write_text(path: Path, text: str) -> None:
    """Text (UTF-8) version of ``atomic_write_bytes``."""
    atomic_write_bytes(path, text.encode("utf-8"))
