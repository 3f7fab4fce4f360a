"""The lock of a run directory: one process at a time writes or resumes it.

``RunDir.ensure`` (``stratagem.runs.rundir``) takes the directory's lock file
``.lock`` before anything is written, and a second writer or resumer gets a
``RunLockedError`` naming the owner (pid, host, command, start time). The lock is
a file created atomically (a private temporary file, ``flock``-ed, then
hard-linked into place, which fails if a lock exists) and kept ``flock``-ed for
as long as the process holds it, so a process that died (SIGKILL, a crash)
leaves a lock nobody holds: the next process detects that and takes it over.
The lock goes when the last ``RunDir`` holding it is released; within one
process every ``RunDir`` of a directory shares one hold (``_Lock``).
"""

from __future__ import annotations

import datetime as _dt
import fcntl
import json
import os
import socket
import tempfile
import weakref
from pathlib import Path
from typing import Any

from stratagem.errors import RunLockedError, StratagemError

LOCK = ".lock"  # the owner's pid, host, command and start time (JSON), flock-ed while held


def lock_owner(path: str | os.PathLike) -> dict[str, Any] | None:
    """Who holds ``path``'s lock, if a live process other than this one does (else None).

    The dict has ``pid``, ``host``, ``command``, ``started`` (what the owner wrote).
    """
    lock_path = Path(path) / LOCK
    if _held_here(lock_path):
        return None
    try:
        fd = os.open(lock_path, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return _read_owner(fd)
        fcntl.flock(fd, fcntl.LOCK_UN)  # nobody holds it: stale
        return None
    finally:
        os.close(fd)


def check_unlocked(path: str | os.PathLike, where: str = "") -> None:
    """``RunLockedError`` naming the owner if another live process holds ``path``'s lock."""
    owner = lock_owner(path)
    if owner is not None:
        raise _locked_error(Path(path), owner, where)


def _locked_error(path: Path, owner: dict[str, Any], where: str = "") -> RunLockedError:
    who = f"pid {owner.get('pid', '?')}"
    if owner.get("host"):
        who += f" on {owner['host']}"
    what = f"'stratagem {owner['command']}'" if owner.get("command") else "a stratagem process"
    since = f", started {owner['started']}" if owner.get("started") else ""
    return RunLockedError(
        f"{where}run directory {path} is in use by {what} ({who}{since}); only one process may "
        f"write a run directory at a time: wait for that run to finish or stop it, or choose "
        f"another --out (a lock left by a process that died is taken over automatically)",
        owner)


def _read_owner(fd: int) -> dict[str, Any]:
    try:
        data = os.pread(fd, 4096, 0)
        owner = json.loads(data.decode("utf-8"))
        return owner if isinstance(owner, dict) else {}
    except (OSError, ValueError):
        return {}


_HELD: weakref.WeakValueDictionary[str, _Lock] = weakref.WeakValueDictionary()


def _key(lock_path: Path) -> str:
    return os.path.realpath(lock_path)


def _held_here(lock_path: Path) -> bool:
    lock = _HELD.get(_key(lock_path))
    return lock is not None and lock.valid()


class _Lock:
    """This process's hold on one run directory's lock file (shared by its RunDirs)."""

    def __init__(self, path: Path, fd: int, ino: tuple[int, int]):
        self.path, self.fd, self.ino = path, fd, ino
        self._finalizer = weakref.finalize(self, _unlock, path, fd, ino)

    @classmethod
    def acquire(cls, directory: Path, command: str) -> _Lock:
        lock_path = Path(directory) / LOCK
        held = _HELD.get(_key(lock_path))
        if held is not None and held.valid():
            return held  # the same process again (an in-process resume)
        owner = {"pid": os.getpid(), "host": socket.gethostname(), "command": command,
                 "started": _dt.datetime.now(_dt.UTC).astimezone().isoformat(timespec="seconds")}
        try:
            fd, tmp = tempfile.mkstemp(dir=directory, prefix=".lock.", suffix=".tmp")
        except OSError as exc:
            raise StratagemError(f"cannot lock run directory {directory}: "
                                 f"{exc.strerror or exc}") from None
        try:
            os.write(fd, (json.dumps(owner) + "\n").encode("utf-8"))
            os.fsync(fd)
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # private file: always succeeds
            for _ in range(100):
                try:
                    os.link(tmp, lock_path)  # atomic: fails if a lock exists
                    break
                except FileExistsError:
                    if cls._take_over_stale(lock_path, tmp, directory):
                        break
            else:  # a lock appearing and vanishing 100 times
                raise StratagemError(f"cannot lock run directory {directory}: it keeps changing")
        except BaseException as exc:
            os.close(fd)
            if isinstance(exc, OSError):  # a full disk, a quota: the path and the reason
                raise StratagemError(f"cannot lock run directory {directory}: cannot write "
                                     f"{lock_path}: {exc.strerror or exc}") from None
            raise
        finally:
            with _suppress():
                os.unlink(tmp)
        st = os.fstat(fd)
        lock = cls(lock_path, fd, (st.st_dev, st.st_ino))
        _HELD[_key(lock_path)] = lock
        return lock

    @staticmethod
    def _take_over_stale(lock_path: Path, tmp: str, directory: Path) -> bool:
        """If the existing lock is stale, replace it by ours (True); if live, raise."""
        try:
            fd = os.open(lock_path, os.O_RDONLY)
        except FileNotFoundError:
            return False  # released meanwhile: try the link again
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise _locked_error(directory, _read_owner(fd)) from None
            st = os.fstat(fd)
            try:
                now = os.stat(lock_path)
            except FileNotFoundError:
                return False
            if (now.st_dev, now.st_ino) != (st.st_dev, st.st_ino):
                return False  # someone replaced it meanwhile: look again
            os.replace(tmp, lock_path)  # still holding the stale one: nobody else can do this
            return True
        finally:
            os.close(fd)

    def valid(self) -> bool:
        return self._finalizer.alive

    def drop(self) -> None:
        """Remove the lock now (otherwise it goes when no RunDir refers to it, or at exit)."""
        self._finalizer()


def _unlock(lock_path: Path, fd: int, ino: tuple[int, int]) -> None:
    """Remove the lock file if it is still ours, then let go of the flock."""
    try:
        st = os.stat(lock_path)
        if (st.st_dev, st.st_ino) == ino:
            os.unlink(lock_path)
    except OSError:
        pass
    finally:
        with _suppress():
            os.close(fd)


class _suppress:
    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        return exc_type is not None and issubclass(exc_type, OSError)
