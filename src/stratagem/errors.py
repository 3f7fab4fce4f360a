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


class UserEnvironmentError(StratagemError):
    """The user's environment refused: out of space, no permission, a read-only disk, a
    symbolic link at an output path, a name the file system cannot encode. Not a bug.

    ``path`` is the file concerned and ``reason`` what went wrong; the message is
    ``cannot write PATH: REASON`` (the command line exits 2).
    """

    def __init__(self, path, reason: str, action: str = "write"):
        self.path = path
        self.reason = reason
        super().__init__(f"cannot {action} {show_path(path)}: {reason}")


def show_path(path) -> str:
    """A path as printable text: bytes that are not UTF-8 shown as ``\\xNN`` escapes."""
    text = str(path)
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


class RunLockedError(StratagemError):
    """A run directory is in use by another live process (``owner``: pid, host, started)."""

    def __init__(self, message: str, owner: dict | None = None):
        self.owner = owner or {}
        super().__init__(message)
