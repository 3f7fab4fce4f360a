"""The text layer of the ``.dpomdp`` reader: statements, tokens, numbers and their errors."""

from __future__ import annotations

import math
import re

from stratagem.errors import ParseError, ValidationError

KEY = re.compile(
    r"\s*(agents|discount|values|states|start(?:\s+(?:include|exclude))?|actions|observations"
    r"|T|O|R)\s*:"
)
NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*")
NUMBER_CHARS = frozenset("0123456789+-.eE")

Statement = tuple[str, int, str, list[tuple[int, str]]]  # key, line, rest of line, data lines


class IndexRangeError(ParseError, ValidationError):
    """An index beyond the declared states, actions or observations.

    A ``ParseError`` (it names file and line) and a ``ValidationError``: with
    ``validate=False`` the entry is skipped instead.
    """


class Bad(Exception):
    """Malformed input; the caller adds the file, and the line unless given here."""

    def __init__(self, message: str, line: int | None = None):
        super().__init__(message)
        self.line = line


class OutOfRange(Exception):
    """A well-formed index outside its declared range."""


def decode(raw: bytes) -> str:
    """UTF-8 text, else Latin-1 (never fails; garbage then fails in the parser with a line)."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def show(text: str, width: int = 40) -> str:
    """A short quoted excerpt of user text for messages."""
    return repr(text if len(text) <= width else text[:width] + "...")


def listing(names: tuple[str, ...], most: int = 8) -> str:
    shown = ", ".join(names[:most])
    return shown if len(names) <= most else f"{shown}, ... ({len(names)} in all)"


def is_int(tok: str) -> bool:
    return tok.isascii() and tok.isdigit()


def to_int(tok: str) -> int:
    """The value of a digit string; absurdly long ones map to a huge number (no int() limit)."""
    return int(tok) if len(tok) <= 18 else 10**18


def number(tok: str, what: str, head: object) -> float:
    """A finite float written as a plain decimal number (no 'nan', 'inf', '1_0')."""
    if not tok or not NUMBER_CHARS.issuperset(tok):
        raise Bad(f"expected {what} after {head}, got {show(tok)}")
    try:
        value = float(tok)
    except ValueError:
        raise Bad(f"expected {what} after {head}, got {show(tok)}") from None
    if not math.isfinite(value):
        raise Bad(f"{what} {show(tok)} after {head} is not finite")
    return value


def too_large_reward(tok: str, what: str, head: object) -> str:
    """Why a reward beyond ``MAX_REWARD`` in magnitude is refused."""
    from stratagem.limits import MAX_REWARD

    return (f"{what} {show(tok)} after {head} is larger than {MAX_REWARD:g} in magnitude "
            f"(MAX_REWARD): returns summed over an episode would overflow")


def tokens(text: str) -> list[str]:
    """Whitespace-separated tokens, with the quotes of the quoted dialect removed."""
    out = text.split()
    for i, tok in enumerate(out):
        if '"' in tok:
            if len(tok) < 3 or tok[0] != '"' or tok[-1] != '"' or '"' in tok[1:-1]:
                raise Bad(f"unbalanced or empty quotes in {show(tok)}")
            out[i] = tok[1:-1]
    return out


class Head:
    """An entry's fields up to its last ':', formatted only when a message needs it."""

    __slots__ = ("key", "fields")

    def __init__(self, key: str, fields: list[str]):
        self.key, self.fields = key, fields

    def __str__(self) -> str:
        return f"'{self.key}: " + " : ".join(f.strip() for f in self.fields) + " :'"


def statements(text: str, path: str) -> tuple[list[Statement], int]:
    """Group lines into (key, line, text after 'key:', following non-key lines).

    Returns the statements and the last line with content (for messages about the end).
    """
    if text.startswith("\ufeff"):
        text = text[1:]
    nul = text.find("\x00")
    if nul >= 0:
        line = text.count("\n", 0, nul) + 1
        raise ParseError("NUL character: this is not a text .dpomdp file", path, line)
    stmts: list[Statement] = []
    last_line = 1
    for no, raw in enumerate(text.split("\n"), 1):
        cut = raw.find("#")
        line = (raw if cut < 0 else raw[:cut]).strip()
        if not line:
            continue
        last_line = no
        m = KEY.match(line)
        if m:
            key = " ".join(m.group(1).split())
            stmts.append((key, no, line[m.end() :], []))
        elif not stmts:
            raise ParseError(
                f"expected the header, starting with 'agents:', got {show(line)}", path, no
            )
        else:
            stmts[-1][3].append((no, line))
    if not stmts:
        raise ParseError("empty file: expected a .dpomdp model starting with 'agents:'", path, 1)
    return stmts, last_line
