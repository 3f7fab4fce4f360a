"""Atomic, pickle-free checkpoints of a G-DICE state: an interrupted run loses nothing.

A checkpoint is two files written with write -> fsync -> rename:
``state.npz`` (the distribution tables, the best controller, and the counters,
threshold, history and any JSON-able ``extra`` the caller stores, as a JSON
string in the array ``meta``; loaded with ``allow_pickle=False``) and
``state.json`` (the same JSON, for people and for the CLI's checks). The
``.npz`` alone is the checkpoint, so a crash at any moment, even between the
two renames, leaves the old or the new state whole, never tables of one
iteration with the counters of another. Checkpoints of the first format
without ``meta`` in the ``.npz`` still load (their counters come from
``state.json``).

``load_state`` checks everything it reads (format, counters, table shapes,
that every row is a probability vector, the best controller's indices) and
raises ``ValidationError`` naming the file and the field, whatever the bytes.
"""

from __future__ import annotations

import io
import json
import math
import tokenize
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from stratagem.atomic import atomic_write_bytes, atomic_write_text
from stratagem.controller import ControllerDistribution
from stratagem.errors import StratagemError, ValidationError
from stratagem.gdice import GDiceState

CHECKPOINT_SECONDS = 10.0  # default wall time between checkpoints of run_gdice and train

FORMAT = "stratagem.checkpoint/1"
_TABLES = ("p_action", "p_next", "p_start", "mask_action", "mask_next", "mask_start")
_BEST = ("best_action", "best_next", "best_start")
PROB_ATOL = 1e-6  # how far a stored probability row may sum from 1


def save_state(directory: Path, state: GDiceState, extra: dict | None = None) -> None:
    """Write ``state`` (and JSON-able ``extra``) into ``directory`` atomically."""
    directory = Path(directory)
    arrays = {name: getattr(state.dist, name) for name in _TABLES}
    if state.best_action is not None:
        arrays.update(best_action=state.best_action, best_next=state.best_next,
                      best_start=state.best_start)
    meta = {
        "format": FORMAT,
        "iteration": state.iteration,
        "threshold": _num(state.threshold),
        "best_value": _num(state.best_value),
        "history": state.history,
        "last_improvement": state.last_improvement,
        "restarts": state.restarts,
        "extra": extra or {},
    }
    text = json.dumps(meta)
    buf = io.BytesIO()
    np.savez(buf, meta=np.array(text), **arrays)  # a str array: loads without pickle
    # the .npz is the checkpoint; state.json is its readable copy, written after it
    atomic_write_bytes(directory / "state.npz", buf.getvalue())
    atomic_write_text(directory / "state.json", text)


def load_state(directory: Path) -> tuple[GDiceState, dict]:
    """Read a checkpoint written by ``save_state``; raises ``StratagemError`` if unusable."""
    directory = Path(directory)
    meta_path, npz_path = directory / "state.json", directory / "state.npz"
    if not npz_path.exists():
        what = "state.npz missing" if meta_path.exists() else "state.json / state.npz missing"
        raise StratagemError(f"{directory}: no checkpoint here ({what})")
    try:
        with np.load(npz_path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, KeyError, SyntaxError, tokenize.TokenError,
            zipfile.BadZipFile, zlib.error) as exc:  # SyntaxError, TokenError: an array header
        raise ValidationError(f"{npz_path}: checkpoint is unreadable, torn or not a checkpoint "
                              f"({type(exc).__name__}: {exc})") from None
    if "meta" in arrays:  # the counters saved with the tables
        where = f"{npz_path}: meta"
        raw = arrays.pop("meta")
        if raw.dtype.kind != "U" or raw.ndim != 0:
            raise ValidationError(f"{where} is not a JSON string")
        text = str(raw)
    else:  # a checkpoint of the first format: the counters live only in state.json
        where = str(meta_path)
        try:
            text = meta_path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ValidationError(f"{meta_path}: checkpoint is unreadable ({exc})") from None
    try:
        meta = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise ValidationError(f"{where}: checkpoint is unreadable, not JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValidationError(f"{where}: not a {FORMAT} checkpoint")
    iteration = meta.get("iteration")
    if type(iteration) is not int or iteration < 0:
        raise ValidationError(f"{where}: iteration = {iteration!r}, expected a count >= 0")
    threshold = _unnum(meta.get("threshold"), f"{where}: threshold")
    best_value = _unnum(meta.get("best_value"), f"{where}: best_value")
    history, extra = meta.get("history", []), meta.get("extra", {})
    if not isinstance(history, list) or not all(isinstance(row, dict) for row in history):
        raise ValidationError(f"{where}: history is not a list of objects")
    if not isinstance(extra, dict):
        raise ValidationError(f"{where}: extra is not an object")
    counters = {}
    for name in ("last_improvement", "restarts"):  # absent in older checkpoints: 0
        value = meta.get(name, 0)
        if type(value) is not int or value < 0:
            raise ValidationError(f"{where}: {name} = {value!r}, expected a count >= 0")
        counters[name] = value
    dist = _distribution(arrays, npz_path)
    best = _best(arrays, dist, iteration, npz_path)
    state = GDiceState(dist=dist, iteration=iteration, threshold=threshold,
                       best_action=best[0], best_next=best[1], best_start=best[2],
                       best_value=best_value, history=list(history), **counters)
    return state, extra


def _distribution(arrays: dict[str, np.ndarray], where: Path) -> ControllerDistribution:
    """The sampling distribution, checked: shapes agree, rows are probability vectors."""
    missing = [t for t in _TABLES if t not in arrays]
    if missing:
        raise ValidationError(f"{where}: checkpoint lacks tables {missing}")
    t = {name: arrays[name] for name in _TABLES}
    if t["p_action"].ndim != 3 or t["p_next"].ndim != 4 or t["p_start"].ndim != 2:
        raise ValidationError(f"{where}: tables have {t['p_action'].ndim}, {t['p_next'].ndim}, "
                              f"{t['p_start'].ndim} axes; expected p_action (agents, nodes, "
                              f"actions), p_next (agents, nodes, obs, nodes), p_start (agents, "
                              f"nodes)")
    k, q, _ = t["p_action"].shape
    if t["p_next"].shape[:2] != (k, q) or t["p_next"].shape[3] != q or t["p_start"].shape != (k, q):
        raise ValidationError(f"{where}: table shapes disagree: p_action {t['p_action'].shape}, "
                              f"p_next {t['p_next'].shape}, p_start {t['p_start'].shape}")
    for name in ("action", "next", "start"):
        p, m = t[f"p_{name}"], t[f"mask_{name}"]
        if m.shape != p.shape or m.dtype != np.bool_:
            raise ValidationError(f"{where}: mask_{name} is {m.dtype} {m.shape}, expected bool "
                                  f"{p.shape}")
        if p.dtype.kind != "f" or not np.all(np.isfinite(p)) or np.any(p < 0):
            raise ValidationError(f"{where}: p_{name} holds entries that are not finite "
                                  f"non-negative numbers")
        if np.any(p[~m] != 0) or np.any(np.abs(p.sum(-1) - 1.0) > PROB_ATOL):
            raise ValidationError(f"{where}: p_{name} has a row that is not a probability "
                                  f"vector over its allowed entries")
    return ControllerDistribution(*(t[name].copy() for name in _TABLES))


def _best(arrays: dict[str, np.ndarray], dist: ControllerDistribution, iteration: int,
          where: Path) -> tuple[Any, Any, Any]:
    """The best controller seen (all three tables, or none before the first iteration)."""
    present = [name for name in _BEST if name in arrays]
    if not present:
        if iteration > 0:
            raise ValidationError(f"{where}: checkpoint after {iteration} iterations lacks the "
                                  f"best controller")
        return None, None, None
    if len(present) != len(_BEST):
        raise ValidationError(f"{where}: checkpoint holds only {present} of {list(_BEST)}")
    k, q, n_act = dist.p_action.shape
    n_obs = dist.p_next.shape[2]
    expected = {"best_action": ((k, q), n_act), "best_next": ((k, q, n_obs), q),
                "best_start": ((k,), q)}
    out = []
    for name in _BEST:
        arr = arrays[name]
        shape, bound = expected[name]
        if arr.shape != shape or arr.dtype.kind not in "iu" or (
                arr.size and (arr.min() < 0 or arr.max() >= bound)):
            raise ValidationError(f"{where}: {name} is {arr.dtype} {arr.shape}, expected "
                                  f"integers in [0, {bound}) of shape {shape}")
        out.append(arr.astype(np.int64))
    return tuple(out)


def _num(x: float):
    return x if math.isfinite(x) else ("-inf" if x < 0 else "inf")


def _unnum(x: Any, where: str) -> float:
    if x in ("inf", "-inf") or (isinstance(x, int | float) and not isinstance(x, bool)):
        value = float(x)
        if not math.isnan(value):
            return value
    raise ValidationError(f"{where} = {x!r}, expected a number, 'inf' or '-inf'")
