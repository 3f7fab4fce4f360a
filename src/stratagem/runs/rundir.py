"""Run directories: where every command writes what it used and what it produced.

DESIGN.md §9: a run directory per command holds the config used (TOML), the
per-iteration metrics (JSON lines), the best controllers (JSON), the result and
the checkpoint. Output paths are checked *before* any work starts, a
run that already wrote something is never overwritten, and ``--resume DIR``
continues a run with the settings stored in its ``config.toml``.

A new run goes to ``--out DIR`` or, by default, ``runs/<command>-<timestamp>``
under the current directory. The directory may exist only if it is empty. The
layout every command shares::

    config.toml     every setting the run used ([run] provenance + per-command sections)
    metrics.jsonl   one JSON object per G-DICE iteration (written by stratagem.training)
    state.npz       checkpoint: distribution tables, best controller, and the counters,
                    threshold and history (stratagem.checkpoint; no pickle)
    state.json      a readable copy of the checkpoint's counters, threshold and history
    controller.json the best controller found (stratagem.controller_io)
    result.json     the final numbers, also printed by ``--json``

Commands add their own outputs (``learning_curve.png`` and, for fuse,
``weights.json``; ``matrix.md/.csv`` and ``heatmap.png`` for evaluate-matrix;
the report, tables, figures and sub-runs of reproduce); docs/cli.md lists them
("What a run writes").

Resuming: ``open_for_resume`` reads ``config.toml`` back and ``reconcile``
merges it with what the command line gave: an option that contradicts the
stored value is an error (the run would no longer be the one it started as),
except for options listed as free to change (thread count, output flags, and
for G-DICE a larger iteration count, which extends the run exactly as an
uninterrupted longer run would have gone).

One process at a time: ``RunDir.ensure`` takes the directory's lock
file ``.lock`` before anything is written, and a second writer or resumer gets
a ``RunLockedError`` naming the owner (pid, host, command, start time); how the
lock is made, held and taken over from a dead process is ``stratagem.runs.runlock``
(``lock_owner`` and ``check_unlocked`` are importable from here too). The lock
goes when the last ``RunDir`` holding it is released (``with run:``,
``run.release()``, garbage collection, or interpreter exit). A default run name
(``runs/<command>-<timestamp>``) is reserved by an atomic ``mkdir`` in ``ensure``
and gets ``-2``, ``-3``... if another run took it, even within one second.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from stratagem._version import __version__
from stratagem.atomic import atomic_write_text
from stratagem.errors import ConfigError, StratagemError
from stratagem.runs.runlock import (  # noqa: F401 - lock_owner re-exported
    LOCK,
    _Lock,
    _suppress,
    check_unlocked,
    lock_owner,
)
from stratagem.tomlfile import read_toml

CONFIG = "config.toml"
RESULT = "result.json"
METRICS = "metrics.jsonl"
CONTROLLER = "controller.json"
DEFAULT_ROOT = Path("runs")  # relative to the current directory


def _member(name: str) -> property:
    """A ``RunDir`` property: the path of the file ``name`` inside the run directory."""
    def path(self) -> Path:
        return self.file(name)

    return property(path, doc=f"``{name}``.")


@dataclass
class RunDir:
    """One command's run directory (created by ``prepare`` or ``open_for_resume``)."""

    path: Path  # the directory
    command: str  # the command that owns it ("solve", "train", ...)
    resumed: bool = False  # True when continuing an earlier run
    default_name: bool = False  # the path is the default name: ensure() may bump it if taken
    _lock: _Lock | None = field(default=None, init=False, repr=False, compare=False)
    _made: list[Path] = field(default_factory=list, init=False, repr=False, compare=False)

    def __enter__(self) -> RunDir:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    @property
    def locked(self) -> bool:
        """Whether this process holds the directory's lock through this object."""
        return self._lock is not None

    def lock(self) -> RunDir:
        """Take the directory's lock (see the module docstring); ``RunLockedError`` if owned."""
        if self._lock is None:
            self._lock = _Lock.acquire(self.path, self.command)
        return self

    def release(self) -> None:
        """Give the lock back (the file goes once no ``RunDir`` of this process holds it)."""
        lock, self._lock = self._lock, None
        if lock is not None:
            lock.drop()

    def file(self, name: str) -> Path:
        """The path of ``name`` inside the run directory."""
        return self.path / name

    config_path = _member(CONFIG)
    result_path = _member(RESULT)
    metrics_path = _member(METRICS)
    controller_path = _member(CONTROLLER)

    def has_checkpoint(self) -> bool:
        """Whether a checkpoint is present: ``state.npz`` (``load_state`` checks the rest)."""
        return self.file("state.npz").is_file()

    def ensure(self) -> RunDir:
        """Create the directory (and missing parents) and take its lock; fail with the path named.

        A new run's directory must still be empty (but for a stale lock) once
        locked: another process may have filled it since ``check_new``.
        """
        try:
            missing = [p for p in (self.path, *self.path.parents) if not p.exists()]
            if self.default_name and not self.resumed and not self.locked:
                self.path = _reserve(self.path)
                missing[:1] = [self.path]
            else:
                self.path.mkdir(parents=True, exist_ok=True)
            if not self.locked and not self.resumed:
                self._made = missing  # what discard() may remove again: deepest first
        except OSError as exc:
            raise StratagemError(
                f"cannot create run directory {self.path}: {exc.strerror or exc}"
            ) from None
        if not self.locked:
            try:
                self.lock()
            except BaseException:  # (no space for the lock file, say): leave nothing made
                for directory in self._made:
                    with _suppress():
                        directory.rmdir()
                self._made = []
                raise
            if not self.resumed:
                try:
                    check_new(self.path, ignore=(LOCK,))
                except StratagemError:
                    self.release()
                    raise
        return self

    @contextlib.contextmanager
    def kept_if_resumable(self) -> Iterator[RunDir]:
        """The work of a new run: if it fails (an error, Ctrl-C) before the run has a checkpoint
        to resume from, what it wrote is removed again, so that nothing half-made is left and
        the same command line can simply be run again. A resumed run, or one with a
        checkpoint, is kept as it is: ``--resume`` continues it."""
        try:
            yield self
        except BaseException:
            if not self.resumed and not self.has_checkpoint():
                self.discard()
            raise

    def discard(self) -> None:
        """Remove a new run's files, its lock and the directories ``ensure`` made for it (a
        directory that was there before, empty, stays). Only while this process holds the
        lock: then everything in the directory was written by this run."""
        if self.resumed or not self.locked:
            return
        for entry in self.path.iterdir():
            if entry.name == LOCK:
                continue
            with _suppress():
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry)
                else:
                    entry.unlink()
        self.release()
        for directory in self._made:
            with _suppress():
                directory.rmdir()
        self._made = []

    def write_config(self, sections: Mapping[str, Mapping[str, Any]]) -> Path:
        """Write ``config.toml``: a ``[run]`` provenance table plus ``sections``."""
        doc: dict[str, Any] = {"run": self._provenance()}
        if self.resumed and self.config_path.exists():
            old = read_toml(self.config_path).get("run", {})
            doc["run"]["created"] = old.get("created", doc["run"]["created"])
            doc["run"]["resumed"] = int(old.get("resumed", 0)) + 1
        for name, table in sections.items():
            doc[name] = _tomlable(table)
        try:
            atomic_write_text(self.config_path, tomli_w.dumps(doc))
        except OSError as exc:
            raise StratagemError(f"cannot write {self.config_path}: {exc.strerror or exc}") from None
        return self.config_path

    def read_config(self) -> dict[str, Any]:
        """The stored ``config.toml`` as a dict."""
        return read_toml(self.config_path)

    def write_result(self, result: Mapping[str, Any]) -> Path:
        """Write ``result.json`` atomically (non-finite numbers become null)."""
        text = json.dumps(json_safe(result), indent=2, sort_keys=False) + "\n"
        atomic_write_text(self.result_path, text)
        return self.result_path

    def _provenance(self) -> dict[str, Any]:
        now = _dt.datetime.now(_dt.UTC).astimezone().isoformat(timespec="seconds")
        from stratagem.runs.schema import SCHEMA

        # path: where the run was (last) written, so that inputs stored by absolute path can
        # be found beside it after the run and its inputs moved together (ctf.relocated)
        return {"command": self.command, "schema": SCHEMA, "stratagem_version": __version__,
                "created": now, "updated": now, "resumed": 0, "path": str(self.path.resolve())}


def default_path(command: str, root: Path = DEFAULT_ROOT, now: _dt.datetime | None = None) -> Path:
    """``runs/<command>-<YYYYmmdd-HHMMSS>``, with ``-2``, ``-3``... if that exists.

    Only a proposal: ``RunDir.ensure`` reserves it with an atomic ``mkdir`` and
    moves on to the next free suffix if another process got there first.
    """
    stamp = (now or _dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
    base = Path(root) / f"{command}-{stamp}"
    path, i = base, 1
    while path.exists():
        i += 1
        path = base.with_name(f"{base.name}-{i}")
    return path


def _reserve(path: Path) -> Path:
    """Create ``path`` (or ``path-2``, ``path-3``... if taken) with an atomic mkdir; return it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    base = path
    stem = base.name
    i = 1
    if stem.rsplit("-", 1)[-1].isdigit() and stem.count("-") >= 3:  # already bumped: continue
        stem, n = stem.rsplit("-", 1)
        i = int(n)
    while True:
        try:
            path.mkdir()
            return path
        except FileExistsError:
            i += 1
            path = base.with_name(f"{stem}-{i}")


def check_new(path: Path, ignore: Iterable[str] = ()) -> None:
    """Fail now, naming ``path``, unless a new run can be written there.

    It can if ``path`` is an empty directory we may write to, or does not exist
    and its nearest existing ancestor is a directory we may write to; either is
    probed by creating and removing a temporary directory there.
    """
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise StratagemError(f"run directory {path} is an existing file, not a directory")
        check_unlocked(path)  # from here on a lock file is stale or ours: not content
        skip = {LOCK, *ignore}
        entries = sorted(p.name for p in path.iterdir() if p.name not in skip
                         and not (p.name.startswith(".lock.") and p.name.endswith(".tmp")))
        if entries:
            shown = ", ".join(entries[:4]) + (", ..." if len(entries) > 4 else "")
            hint = ""
            if (path / CONFIG).exists() and (path / "state.npz").exists():
                hint = f"; continue it with --resume {path}"
            elif (path / CONFIG).exists():
                hint = (f"; it holds no checkpoint to resume from (that run stopped before its "
                        f"first one): remove {path} to start it again")
            raise StratagemError(
                f"run directory {path} is not empty ({shown}); refusing to overwrite it: "
                f"choose another --out{hint}"
            )
        _check_writable_dir(path, path)
        return
    parent = path.parent
    while not parent.exists() and parent.parent != parent:
        parent = parent.parent
    if not parent.is_dir():
        raise StratagemError(f"cannot create run directory {path}: {parent} is a file, not a directory")
    _check_writable_dir(parent, path)


def _check_writable_dir(directory: Path, target: Path) -> None:
    if not _writable(directory):
        raise StratagemError(f"cannot create run directory {target}: {directory} is not writable")


def _writable(directory: Path) -> bool:
    """Whether we can create entries in ``directory``: tried, not guessed from its mode bits
    (``os.access`` says yes to root everywhere, and knows nothing of read-only mounts)."""
    try:
        os.rmdir(tempfile.mkdtemp(dir=directory, prefix=".stratagem-probe-"))
    except OSError:
        return False
    return True


def prepare(out: str | os.PathLike | None, command: str) -> RunDir:
    """A new run directory at ``out`` (or the default), checked but not yet created."""
    if out is not None and not os.fspath(out).strip():
        raise StratagemError(f"--out {str(out)!r}: an empty run directory name; give a path")
    path = Path(out) if out is not None else default_path(command)
    check_new(path)
    return RunDir(path, command, default_name=out is None)


def open_for_resume(path: str | os.PathLike, command: str, need_checkpoint: bool = True) -> RunDir:
    """An existing run directory of ``command`` to continue; fails unless it can be resumed."""
    path = Path(path)
    if not path.exists():
        raise StratagemError(f"--resume {path}: no such run directory")
    if not path.is_dir():
        raise StratagemError(f"--resume {path}: not a directory")
    run = RunDir(path, command, resumed=True)
    if not run.config_path.is_file():
        raise StratagemError(f"--resume {path}: not a run directory ({CONFIG} missing)")
    stored = run.read_config().get("run", {}).get("command")
    if stored != command:
        raise StratagemError(
            f"--resume {path}: that run was made by 'stratagem {stored}', not 'stratagem {command}'"
        )
    if need_checkpoint and not run.has_checkpoint():
        raise StratagemError(
            f"--resume {path}: no checkpoint to resume from (state.json / state.npz missing)"
        )
    if not _writable(path):
        raise StratagemError(f"--resume {path}: the directory is not writable")
    check_unlocked(path, f"--resume {path}: ")
    return run


def reconcile(
    stored: Mapping[str, Any],
    given: Mapping[str, Any],
    *,
    labels: Mapping[str, str] | None = None,
    free: Iterable[str] = (),
    where: str = "",
) -> dict[str, Any]:
    """Merge command-line settings into stored ones, refusing contradictions.

    ``given`` holds only options the user typed (None = not given). A given
    value equal to the stored one is fine; a different one is a
    ``ConfigError`` listing every contradiction, unless its key is in
    ``free``, in which case the given value wins. ``labels`` maps keys to the
    option names shown in the message.
    """
    labels = labels or {}
    free = set(free)
    merged = dict(stored)
    clashes = []
    for key, value in given.items():
        if value is None:
            continue
        if key in stored and not _same(stored[key], value) and key not in free:
            clashes.append(f"{labels.get(key, key)} {_show(value)} (the run has {_show(stored[key])})")
        else:
            merged[key] = value
    if clashes:
        raise ConfigError(
            f"{where}options contradict the run's stored {CONFIG}: " + "; ".join(clashes)
            + ". Leave them out to use the stored settings, or start a new run with --out"
        )
    return merged


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return bool(a) == bool(b) and type(a) is type(b)
    if isinstance(a, int | float) and isinstance(b, int | float):
        return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0) or a == b
    return a == b


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "on" if value else "off"
    return str(value)


def file_sha256(path: Path) -> str:
    """Hex SHA-256 of a file's bytes (to notice a problem file changed under a run)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def json_safe(value: Any) -> Any:
    """``value`` with NaN / infinity replaced by None and numpy scalars made plain."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "item") and callable(value.item):  # numpy scalar
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _tomlable(table: Mapping[str, Any]) -> dict[str, Any]:
    """TOML has no null: drop None values; paths become strings; non-finite floats stay."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        if v is None:
            continue
        if isinstance(v, Mapping):
            out[k] = _tomlable(v)
        elif isinstance(v, Path):
            out[k] = str(v)
        elif hasattr(v, "item") and callable(v.item):
            out[k] = v.item()
        elif isinstance(v, tuple):
            out[k] = list(v)
        else:
            out[k] = v
    return out
