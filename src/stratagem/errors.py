"""The error types a user can see. Every user-facing failure is one of these.

The CLI turns any ``StratagemError`` into one clear message on stderr and exit
code 2; anything else is a bug (exit code 1).
"""

from __future__ import annotations


class StratagemError(Exception):
    """Base class: bad input, an impossible config, a wrong shape."""


class ParseError(StratagemError):
    """A file could not be read: names the file, the line and what was expected."""

    def __init__(self, message: str, path: str | None = None, line: int | None = None):
        self.path = path
        self.line = line
        self.detail = message
        where = ""
        if path is not None:
            where = f"{path}:{line}: " if line is not None else f"{path}: "
        super().__init__(f"{where}{message}")


class ValidationError(StratagemError):
    """Content that parsed but is not a valid model, controller or config."""


class ConfigError(StratagemError):
    """An option or config field outside its allowed range."""
