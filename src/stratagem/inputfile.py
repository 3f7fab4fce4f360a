"""Reading input files, every one with a size limit.

``--config /dev/zero`` used to read without bound (9 GB in 6 s, then
``MemoryError``). Every file a command reads (config files, ``config.toml`` of a
run being resumed, ``.dpomdp`` models, controller files, metrics) goes through
``read_bytes``: a regular file larger than the limit is refused from its size
before a byte is read, and anything else (a device, a pipe) is read up to the
limit and refused if there is more. The limit is ``limits.MAX_INPUT_BYTES``
(``STRATAGEM_MAX_INPUT_BYTES`` raises it). ``read_text`` adds the UTF-8 decoding,
with an error that names the file. Standard library only.
"""

from __future__ import annotations

import os
import stat

from stratagem import limits
from stratagem.errors import ParseError, StratagemError


def read_bytes(path: str | os.PathLike, what: str = "input file", *, limit: int | None = None,
               error: type[StratagemError] = ParseError) -> bytes:
    """The bytes of ``path`` (``what`` names it in messages), at most ``limit`` of them
    (default: the input limit); a larger file is ``error`` naming the file and the limit.
    ``OSError`` (no such file, no permission) is left to the caller."""
    cap = limits.limit("MAX_INPUT_BYTES") if limit is None else int(limit)
    with open(path, "rb") as f:
        info = os.fstat(f.fileno())
        if stat.S_ISREG(info.st_mode) and info.st_size > cap:
            raise _too_large(path, what, f"is {info.st_size} bytes,", cap, limit, error)
        data = f.read(cap + 1)
    if len(data) > cap:
        raise _too_large(path, what, "holds", cap, limit, error)
    return data


def read_text(path: str | os.PathLike, what: str = "input file", *,
              limit: int | None = None, error: type[StratagemError] = ParseError) -> str:
    """``read_bytes`` decoded as UTF-8; a byte that is not UTF-8 is ``error`` naming the file."""
    data = read_bytes(path, what, limit=limit, error=error)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _error(error, path, f"byte {exc.start} is not UTF-8 text; a {what} is text (is "
                                  f"this a binary file?)") from None


def _too_large(path, what: str, size: str, cap: int, limit: int | None,
               error: type[StratagemError]) -> StratagemError:
    how = "" if limit is not None else f"; {limits.how_to_raise('MAX_INPUT_BYTES')}"
    return _error(error, path, f"the {what} {size} more than the limit of {cap} bytes for "
                               f"one input file{how}")


def _error(error: type[StratagemError], path, message: str) -> StratagemError:
    if error is ParseError:
        return ParseError(message, os.fspath(path))
    return error(f"{os.fspath(path)}: {message}")
