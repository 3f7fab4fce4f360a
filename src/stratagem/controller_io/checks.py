"""Type and range checks of a parsed JSON document; each error names the file and JSON path."""

from __future__ import annotations

import json
import math
from typing import Any

from stratagem.controller_io.schema import MAX_DEPTH, PROB_ATOL
from stratagem.errors import ValidationError


def check_depth(doc: Any, where: str) -> None:
    """Refuse documents nested deeper than MAX_DEPTH, or holding non-finite numbers."""
    stack = [(doc, 0)]
    while stack:
        value, depth = stack.pop()
        if isinstance(value, float) and not math.isfinite(value):
            raise ValidationError(f"{where}: {_locate(doc, value)} = {value} is not a finite "
                                  f"number (too large?)")
        if isinstance(value, (list, dict)):
            if depth >= MAX_DEPTH:
                raise ValidationError(f"{where}: {_locate(doc, value)} is nested deeper than "
                                      f"{MAX_DEPTH} levels")
            items = value.values() if isinstance(value, dict) else value
            stack.extend((v, depth + 1) for v in items)


def _locate(doc: Any, target: Any) -> str:
    """The JSON path of the object ``target`` inside ``doc`` (for error messages)."""
    stack = [(doc, "")]
    while stack:
        value, path = stack.pop()
        if value is target:
            return path or "the document"
        if isinstance(value, dict):
            stack.extend((v, join(path, k)) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((v, f"{path}[{i}]") for i, v in enumerate(value))
    return "a value"


class Reader:
    """Type and range checks whose errors name the file and the JSON path."""

    def __init__(self, where: str):
        self.where = where

    def fail(self, path: str, message: str):
        where = f"{self.where}: {path}" if path else f"{self.where}:"
        raise ValidationError(f"{where}{message}")

    def obj(self, value: Any, path: str, required: tuple, optional: tuple) -> None:
        """``value`` is an object with all ``required`` keys and no unknown ones."""
        label = path or "the document"
        allowed = ", ".join(required + optional)
        if not isinstance(value, dict):
            raise ValidationError(f"{self.where}: {label} is {json_type(value)}, expected an object")
        for key in required:
            if key not in value:
                raise ValidationError(f"{self.where}: {label} is missing the key {key!r} "
                                      f"(expected keys: {allowed})")
        for key in value:
            if key not in required and key not in optional:
                self.fail(join(path, key), f": unknown key (allowed here: {allowed})")

    def list(self, value: Any, path: str, length: int | None = None, min_len: int = 0,
             what: str = "entries") -> None:
        """``value`` is a list of exactly ``length`` (or at least ``min_len``) items."""
        if not isinstance(value, list):
            self.fail(path, f" = {show(value)} is {json_type(value)}, expected a list of {what}")
        if length is not None and len(value) != length:
            self.fail(path, f" has length {len(value)}, expected {length} {what}")
        if len(value) < min_len:
            self.fail(path, f" is an empty list, expected {what}")

    def string(self, value: Any, path: str) -> str:
        if not isinstance(value, str) or not value:
            self.fail(path, f" = {show(value)} is {json_type(value)}, expected a non-empty string")
        return value

    def names(self, value: Any, path: str) -> tuple[str, ...]:
        """A non-empty list of distinct non-empty names."""
        self.list(value, path, min_len=1, what="distinct names")
        seen: dict[str, int] = {}
        for i, name in enumerate(value):
            self.string(name, f"{path}[{i}]")
            if name in seen:
                self.fail(f"{path}[{i}]", f" = {show(name)} repeats {path}[{seen[name]}]; "
                                          f"names must be distinct")
            seen[name] = i
        return tuple(value)

    def index(self, value: Any, path: str, n: int, what: str, hint: str = "") -> int:
        """An integer (not a bool) in [0, n); ``what`` has its article ("a node index")."""
        if type(value) is not int:
            self.fail(path, f" = {show(value)} is {json_type(value)}, expected an integer "
                            f"({what} in [0, {n})){hint}")
        if not 0 <= value < n:
            self.fail(path, f" = {value} is not {what} in [0, {n}){hint}")
        return value

    def prob_row(self, holder: dict, key: str, mask_key: str, path: str, n: int, what: str,
                 index: int | None = None) -> tuple[list[float], list[bool]]:
        """``holder[key]``: n probabilities summing to 1, zero where the mask is false."""
        sub = "" if index is None else f"[{index}]"
        ppath, mpath = f"{path}.{key}{sub}", f"{path}.{mask_key}{sub}"
        row = holder[key]
        self.list(row, ppath, length=n, what=what)
        probs = []
        for j, x in enumerate(row):
            if type(x) not in (int, float):
                self.fail(f"{ppath}[{j}]", f" = {show(x)} is {json_type(x)}, expected a probability")
            if not 0.0 <= x <= 1.0 + PROB_ATOL:
                self.fail(f"{ppath}[{j}]", f" = {show(x)} is not a probability in [0, 1]")
            probs.append(float(x))
        total = math.fsum(probs)
        if abs(total - 1.0) > PROB_ATOL:
            self.fail(ppath, f" sums to {total:.10g}, expected 1 (within {PROB_ATOL:g})")
        mask = [True] * n
        if mask_key in holder:
            raw = holder[mask_key]
            self.list(raw, mpath, length=n, what=what)
            for j, m in enumerate(raw):
                if type(m) is not bool:
                    self.fail(f"{mpath}[{j}]", f" = {show(m)} is {json_type(m)}, expected true or "
                                               f"false")
                if not m and probs[j] != 0.0:
                    self.fail(f"{ppath}[{j}]", f" = {show(row[j])}, but {mpath}[{j}] is false "
                                               f"(a masked-out entry has probability 0)")
            mask = list(raw)
        return probs, mask


def join(path: str, key: str) -> str:
    """The JSON path of ``key`` inside the object at ``path``."""
    return f"{path}.{key}" if path else key


_JSON_TYPES = ((bool, "a boolean"), (int, "an integer"), (float, "a number"),
               (str, "a string"), (list, "a list"), (dict, "an object"))  # bool before int


def json_type(value: Any) -> str:
    """The JSON type of a parsed value, with an article."""
    if value is None:
        return "null"
    for kind, name in _JSON_TYPES:
        if isinstance(value, kind):
            return name
    return f"a {type(value).__name__}"


def show(value: Any, width: int = 60) -> str:
    """A short JSON rendering of a value for error messages."""
    try:
        text = json.dumps(value)
    except (TypeError, ValueError, RecursionError):
        text = repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."
