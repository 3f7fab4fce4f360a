"""Switching-weight files (``--weights``, ``--switching-weights``, a fuse run's ``weights.json``).

``.json`` (``{"weights": [...]}`` or a bare nested list) or ``.npz`` (an array
named ``weights``, ``u``, ``known`` or ``training``, the only array, or the one
named after a colon: ``switching_weights.npz:unseen``), holding one u
``(opponents, S, S)`` or a stack ``(m, opponents, S, S)``; read without pickle.
"""

from __future__ import annotations

import io
import os
import re
import tokenize
import zipfile
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from stratagem import limits
from stratagem.errors import ConfigError, StratagemError, ValidationError
from stratagem.inputfile import read_bytes

_WEIGHT_KEYS = ("weights", "u", "known", "training")  # .npz array names tried in order


def _show(value: Any, width: int = 50) -> str:
    text = repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."


def load_weights(spec: str | os.PathLike, n_opponents: int,
                 team_tactics: Sequence[str]) -> np.ndarray:
    """Switching weights from a ``.json`` / ``.npz`` file: ``(m, opponents, S, S)``, checked."""
    from stratagem.domains import ctf

    text = os.fspath(spec)
    path, key = Path(text), None
    m = re.match(r"^(.*\.(?:npz|json)):(\w+)$", text)
    if m and not path.exists():
        path, key = Path(m.group(1)), m.group(2)
    where = str(path) + (f":{key}" if key else "")
    if path.suffix not in (".npz", ".json"):
        raise ConfigError(f"{where}: switching weights are read from .json or .npz files")
    try:
        data = read_bytes(path, "switching weights file", error=ConfigError)
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read the weights file: {exc.strerror or exc}") from None
    names = tuple(team_tactics)
    if path.suffix == ".json":
        arr = _json_weights(data, where, key, names)
    else:
        arr = _npz_weights(data, path, where, key)
    if arr.ndim == 3:
        arr = arr[None]
    s = len(names)
    if arr.ndim != 4 or arr.shape[1:] != (n_opponents, s, s):
        raise ConfigError(
            f"{where}: weights of shape {arr.shape}; expected one u of shape (opponents, "
            f"tactics, tactics) = ({n_opponents}, {s}, {s}) or a stack (m, {n_opponents}, {s}, "
            f"{s}) (team tactics in order: {', '.join(names)})")
    out = np.empty_like(arr, dtype=np.float64)
    for i, u in enumerate(arr):
        label = f" (set {i + 1} of {len(arr)})" if len(arr) > 1 else ""
        try:
            out[i] = ctf.validate_switching(u, n_opponents, s)
        except StratagemError as exc:
            raise ConfigError(f"{where}{label}: {exc}") from None
    return out


def _json_weights(data: bytes, where: str, key: str | None, names: tuple[str, ...]) -> np.ndarray:
    from stratagem.controller_io import parse_json

    try:
        doc = parse_json(data, where)
    except ValidationError as exc:
        raise ConfigError(str(exc)) from None
    if isinstance(doc, dict):
        if "team_tactics" in doc and not isinstance(doc["team_tactics"], list):
            raise ConfigError(f"{where}: team_tactics must be a list of team tactic names, got "
                              f"{_show(doc['team_tactics'])}")
        if "team_tactics" in doc and doc["team_tactics"] != list(names):
            raise ConfigError(f"{where}: the weights are over the team tactics "
                              f"{doc['team_tactics']}, the game has {list(names)}")
        field_name = key or "weights"
        if field_name not in doc:
            raise ConfigError(f"{where}: no {field_name!r} entry (keys: {', '.join(doc)})")
        doc = doc[field_name]
    try:
        return np.asarray(doc, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: weights must be nested lists of numbers of equal "
                          f"lengths") from None


def _npz_weights(data: bytes, path: Path, where: str, key: str | None) -> np.ndarray:
    """The array of a ``.npz`` file's bytes; a member that unpacks past the input limit (a
    small archive of a huge array) is refused before it is unpacked."""
    try:
        npz = np.load(io.BytesIO(data), allow_pickle=False)
        if not isinstance(npz, np.lib.npyio.NpzFile):  # a .npy file: np.load gives the array
            raise ConfigError(f"{where}: a single .npy array, not a .npz archive; save the "
                              f"weights with np.savez(FILE, weights=u)")
        with npz:
            keys = list(npz.keys())
            if key is None:
                key = next((k for k in _WEIGHT_KEYS if k in keys), None)
                if key is None and len(keys) == 1:
                    key = keys[0]
            if key is None or key not in keys:
                raise ConfigError(f"{where}: which array? It holds {', '.join(keys) or 'none'}; "
                                  f"name one after a colon, e.g. {path}:{keys[0] if keys else 'u'}")
            size = npz.zip.getinfo(f"{key}.npy").file_size
            cap = limits.limit("MAX_INPUT_BYTES")
            if size > cap:
                raise ConfigError(f"{where}: the array {key} unpacks to {size} bytes, more than "
                                  f"the input limit of {cap}; "
                                  f"{limits.how_to_raise('MAX_INPUT_BYTES')}")
            arr = npz[key]
    except ConfigError:
        raise
    except (OSError, ValueError, EOFError, KeyError, SyntaxError, tokenize.TokenError,
            zipfile.BadZipFile, zlib.error) as exc:  # SyntaxError, TokenError: an array header
        raise ConfigError(f"{where}: not a readable .npz file, torn or corrupt "
                          f"({type(exc).__name__}: {exc})") from None
    if arr.dtype.kind not in "fiu":
        raise ConfigError(f"{where}: weights must be numbers, got dtype {arr.dtype}")
    return arr.astype(np.float64)


def weights_doc(weights: np.ndarray, team_tactics: Sequence[str], **extra: Any) -> str:
    """The JSON text of a weights file (``load_weights`` reads it back)."""
    from stratagem.controller_io import dumps

    doc = {"format": "stratagem.switching/1", "team_tactics": list(team_tactics), **extra,
           "weights": np.asarray(weights).tolist()}
    return dumps(doc)
