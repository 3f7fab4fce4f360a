"""Reading TOML files with errors that name the file, the line and the key.

The domain-agnostic part of config files: ``parse_toml`` (text to a dict, a
syntax error as ``FILE:LINE:COL: invalid TOML: ...``), ``read_toml`` (a file)
and ``Locator`` (``file:line: [table] key: message`` for a value found wrong
after parsing). The capture-the-flag config on top of it is
``stratagem.domains.ctf.configfile``.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

from stratagem.errors import ConfigError, StratagemError


def parse_toml(text: str, where: str) -> dict[str, Any]:
    """TOML text to a dict; a syntax error becomes ``FILE:LINE:COL: invalid TOML: ...``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(toml_error(exc, where)) from None
    except ValueError as exc:  # tomllib's int(), e.g. an integer of more than 4300 digits
        raise ConfigError(f"{where}: invalid TOML: {exc}") from None


def toml_error(exc: tomllib.TOMLDecodeError, where: str) -> str:
    """``where:line:col: invalid TOML: message`` from a ``TOMLDecodeError``."""
    text = str(exc)
    m = re.match(r"(.*) \(at line (\d+), column (\d+)\)$", text)
    if m:
        return f"{where}:{m.group(2)}:{m.group(3)}: invalid TOML: {m.group(1)}"
    m = re.match(r"(.*) \(at end of document\)$", text)
    if m:
        return f"{where}: invalid TOML at the end of the file: {m.group(1)}"
    return f"{where}: invalid TOML: {text}"


def read_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file (read with the input size limit); every error names the file: a
    syntax error its line too, a binary file the first byte that is not UTF-8."""
    from stratagem.inputfile import read_text

    try:
        text = read_text(path, "TOML file")
    except OSError as exc:
        raise StratagemError(f"cannot read {path}: {exc.strerror or exc}") from None
    return parse_toml(text, str(path))


class Locator:
    """Names ``file:line: [table] key`` in messages (the line when the file text is known)."""

    def __init__(self, where: str, text: str | None):
        self.where = where
        self.lines = text.splitlines() if text is not None else None

    def line_of(self, path: tuple[str, ...], key: str) -> int | None:
        """The line of ``key = ...`` inside table ``path`` (or of the header ``[path.key]``)."""
        if self.lines is None:
            return None
        header = re.compile(r"^\s*\[\[?\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")
        key_re = re.compile(rf"^\s*(\"{re.escape(key)}\"|'{re.escape(key)}'|{re.escape(key)})"
                            r"\s*=")
        current: tuple[str, ...] = ()
        for i, line in enumerate(self.lines, start=1):
            m = header.match(line)
            if m:
                current = tuple(p.strip().strip("\"'") for p in m.group(1).split("."))
                if current == path + (key,):
                    return i
                continue
            if current == path and key_re.match(line):
                return i
        return None

    def error(self, path: tuple[str, ...], key: str, message: str) -> ConfigError:
        """A ``ConfigError`` naming the file, the line (if found) and ``[table] key``."""
        line = self.line_of(path, key)
        where = f"{self.where}:{line}" if line is not None else self.where
        table = f"[{'.'.join(path)}] " if path else ""
        return ConfigError(f"{where}: {table}{key}: {message}")
