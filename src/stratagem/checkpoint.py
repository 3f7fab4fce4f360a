"""Atomic, pickle-free checkpoints of a G-DICE state (issue: nothing lost).

A checkpoint is two files written with write -> fsync -> rename, so a crash at
any moment leaves either the old or the new checkpoint, never a torn one:
``state.npz`` (the distribution tables and best controller; loaded with
``allow_pickle=False``) and ``state.json`` (counters, threshold, history, and any JSON-able ``extra`` the
caller stores; the CLI checks a resume's settings against the run's
``config.toml``).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from stratagem.controller import ControllerDistribution
from stratagem.errors import StratagemError
from stratagem.gdice import GDiceState

FORMAT = "stratagem.checkpoint/1"
_TABLES = ("p_action", "p_next", "p_start", "mask_action", "mask_next", "mask_start")


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old or the new file, never half."""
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
    """Text version of ``atomic_write_bytes``."""
    atomic_write_bytes(path, text.encode())


def save_state(directory: Path, state: GDiceState, extra: dict | None = None) -> None:
    """Write ``state`` (and JSON-able ``extra``) into ``directory`` atomically."""
    directory = Path(directory)
    arrays = {name: getattr(state.dist, name) for name in _TABLES}
    if state.best_action is not None:
        arrays.update(best_action=state.best_action, best_next=state.best_next,
                      best_start=state.best_start)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    meta = {
        "format": FORMAT,
        "iteration": state.iteration,
        "threshold": _num(state.threshold),
        "best_value": _num(state.best_value),
        "history": state.history,
        "extra": extra or {},
    }
    # arrays first: a state.json always refers to arrays at least as new as itself
    atomic_write_bytes(directory / "state.npz", buf.getvalue())
    atomic_write_text(directory / "state.json", json.dumps(meta))


def load_state(directory: Path) -> tuple[GDiceState, dict]:
    """Read a checkpoint written by ``save_state``; raises ``StratagemError`` if unusable."""
    directory = Path(directory)
    meta_path, npz_path = directory / "state.json", directory / "state.npz"
    if not meta_path.exists() or not npz_path.exists():
        raise StratagemError(f"{directory}: no checkpoint here (state.json / state.npz missing)")
    try:
        meta = json.loads(meta_path.read_text())
        with np.load(npz_path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError) as exc:
        raise StratagemError(f"{directory}: checkpoint is unreadable ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise StratagemError(f"{meta_path}: not a {FORMAT} checkpoint")
    missing = [t for t in _TABLES if t not in arrays]
    if missing:
        raise StratagemError(f"{npz_path}: checkpoint lacks tables {missing}")
    dist = ControllerDistribution(*(arrays[t] for t in _TABLES))
    state = GDiceState(
        dist=dist,
        iteration=int(meta["iteration"]),
        threshold=_unnum(meta["threshold"]),
        best_action=arrays.get("best_action"),
        best_next=arrays.get("best_next"),
        best_start=arrays.get("best_start"),
        best_value=_unnum(meta["best_value"]),
        history=list(meta.get("history", [])),
    )
    return state, meta.get("extra", {})


def _num(x: float):
    return x if math.isfinite(x) else ("-inf" if x < 0 else "inf")


def _unnum(x) -> float:
    return float(x)
