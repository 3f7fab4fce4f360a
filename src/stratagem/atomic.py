"""Atomic file writes: readers see the old file or the new one, never half of one.

Write to a temporary file in the same folder, fsync it, rename it over the
target, and fsync the folder. Standard library only, so the numba-free modules
(``controller_io``, used by the on-robot executor) can use it too.

Every file a command writes goes through here:

* a target that is a symbolic link is refused (``UserEnvironmentError``):
  stratagem never creates links, so one at an output path was put there by
  someone else, and renaming over it (or writing through it) would destroy
  what it points at or the link itself;
* out of space, no permission, a read-only disk, a file too large, a name the
  file system cannot encode: the temporary file is removed, the old file (if
  any) is left as it was, and a ``UserEnvironmentError`` names the path and
  the reason (the command line exits 2: the environment, not a bug).

``atomic_path`` hands a temporary path with the target's suffix to writers that
want a file name (``Figure.savefig``, PIL's ``Image.save``); ``save_figure`` is
``fig.savefig`` done that way.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from stratagem.errors import UserEnvironmentError, show_path


def check_target(path: str | os.PathLike) -> Path:
    """``path`` as a Path, unless it is a symbolic link (``UserEnvironmentError``)."""
    path = Path(path)
    try:
        is_link = path.is_symlink()
    except (OSError, ValueError) as exc:
        raise UserEnvironmentError(path, _reason(exc)) from None
    if is_link:
        raise UserEnvironmentError(
            path, "it is a symbolic link; stratagem does not write through links it did not "
                  "create (remove the link or choose another path)")
    return path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path`` (same suffix); on success it replaces ``path``.

    On any failure the temporary file is removed and ``path`` keeps its old
    content; an ``OSError`` or an encoding error becomes ``UserEnvironmentError``.
    """
    path = check_target(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.",
                                   suffix=f".tmp{path.suffix}")
        os.close(fd)
    except (OSError, UnicodeError, ValueError) as exc:
        raise UserEnvironmentError(path, _reason(exc)) from None
    try:
        yield Path(tmp)
        _fsync_file(tmp)
        check_target(path)  # a link planted while we wrote is refused too
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError | UnicodeError):
            raise UserEnvironmentError(path, _reason(exc)) from None
        raise
    _fsync_dir(path.parent)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (write, fsync, rename, fsync the folder)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(data)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Text (UTF-8) version of ``atomic_write_bytes``."""
    try:
        data = text.encode("utf-8")
    except UnicodeError as exc:
        raise UserEnvironmentError(Path(path), _reason(exc)) from None
    atomic_write_bytes(path, data)


def save_figure(fig, path: str | os.PathLike, **kwargs) -> Path:
    """``fig.savefig(path, **kwargs)``, atomically (format from the suffix, else PNG)."""
    path = Path(path)
    fmt = kwargs.pop("format", None) or (path.suffix[1:].lower() or "png")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, **kwargs)
    return path


def _fsync_file(name: str) -> None:
    with open(name, "rb+") as f:
        os.fsync(f.fileno())


def _fsync_dir(directory: Path) -> None:
    try:
        dir_fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:  # pragma: no cover - platforms without directory fsync
        pass


def _reason(exc: BaseException) -> str:
    """What went wrong, in words: the OS's message, or why a name cannot be encoded."""
    if isinstance(exc, UnicodeError):
        return "the name or text cannot be encoded on this system (not valid UTF-8)"
    if isinstance(exc, OSError):
        return exc.strerror or str(exc)
    return str(exc)


__all__ = ["atomic_path", "atomic_write_bytes", "atomic_write_text", "check_target",
           "save_figure", "show_path"]
