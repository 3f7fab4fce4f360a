"""Reader for MADP's ``.dpomdp`` format into a ``TabularModel`` (DESIGN.md §6).

The format (Oliehoek, Spaan et al., the MADP toolbox) is documented in the
comments of ``problems/dpomdp/example.dpomdp``. This reader supports:

* the header keys ``agents`` (count or names), ``discount``, ``values``
  (``reward``, or ``cost``, which negates every reward), ``states`` (count or
  names), ``start`` and ``actions`` / ``observations`` (one line per agent, each
  a count or names). Each key must appear once, before the first entry; their
  order is free as long as ``states`` comes before ``start`` and ``agents``
  before ``actions`` / ``observations``.
* ``start:`` followed by a vector of ``S`` probabilities or ``uniform`` (on the
  same line or the next ones), ``start: <state name or index>``, and
  ``start include: ...`` / ``start exclude: ...`` (uniform over the listed
  states, or over all the others; names and indices may be mixed).
* ``T: ja : s : s' : p``, ``O: ja : s' : jo : p`` and
  ``R: ja : s : s' : jo : r`` with fewer fields followed by the missing
  dimensions as data: a row vector or a matrix on the next lines, or
  ``uniform`` (T and O) or ``identity`` (a whole T matrix). Data may also sit on
  the entry's own line, and a long vector may wrap over several lines: the
  count of numbers is what is checked (and, for a matrix written one row per
  line, the length of each row).
* ``R: ja : s : r`` and ``R: ja : s : s' : r``: a single reward on the entry's
  line fills every missing position (the form of Mars.dpomdp and mabc.dpomdp).
* states, actions and observations by name or by 0-based index, ``*`` in any
  position; a joint action (or observation) as one joint index, ``*``, or one
  component per agent, joint indices counting with the *last agent fastest*.
* later entries overwriting earlier ones, ``#`` comments (also after content),
  blank lines, CRLF line ends, and the quoted-identifier dialect (``"S00"``,
  ``"*"``, ``values: "reward"``).

Choices the format leaves open:

* Counts give generated names: ``agent0``, ``s0``, ``a0``, ``o0``, ...
* ``R(s, a, s', o)`` is reduced to the expected immediate reward
  ``R[s, a] = sum_{s', o} T[s, a, s'] O[a, s', o] R(s, a, s', o)`` once T and O
  are complete; where ``R(s, a, ., .)`` is one constant that constant is kept as
  is (the same number when the rows of T and O sum to one).
* An index beyond the declared range (``T: 1 2 :`` when agent 1 has two
  actions) raises ``IndexRangeError``, which is both a ``ParseError`` and a
  ``ValidationError``. With ``validate=False`` such entries are skipped with one
  warning instead: MADP's own example.dpomdp has several, and MADP itself stops
  reading at the first. Unknown *names* are always a ``ParseError``.
* Negative probabilities, NaN or infinite numbers, vectors of the wrong
  length, unknown names, missing or repeated header keys, and models above
  ``MAX_JOINT`` joint actions / observations or ``MAX_TABLE_ENTRIES`` table
  entries are a ``ParseError`` naming the file, the 1-based line and what was
  expected. Rows that do not sum to one, and a discount outside [0, 1], are
  left to ``TabularModel.validate`` (a ``ValidationError``).
* Legal but probably a mistake, so a warning (``warnings.warn``, naming the file
  and line): a model with no ``R:`` line (every reward 0, every controller worth
  0); an entry whose exact fields repeat an earlier line with a different value
  (the later one wins, as the format says, but it looks like a typo); and, when
  loaded with ``validate=False``, rows that sum to nearly but not quite one
  (0.99, 1.01: ``TabularModel.row_warnings``).

The modules: ``lexer`` (statements, tokens, numbers and the errors),
``reader`` (the header and the T / O / R entries, names and indices) and
``tables`` (assigning through ``*`` selectors, and the reward reduction).
"""

from __future__ import annotations

import warnings
from pathlib import Path

from stratagem.domains.dpomdp.lexer import IndexRangeError, decode
from stratagem.domains.dpomdp.reader import (
    HEADER_KEYS,
    MAX_JOINT,
    MAX_NAMES,
    MAX_TABLE_ENTRIES,
    Reader,
)
from stratagem.domains.dpomdp.tables import R_CHUNK_ENTRIES
from stratagem.domains.tabular import TabularModel
from stratagem.errors import ParseError
from stratagem.inputfile import read_bytes

__all__ = [
    "DATA_DIR", "HEADER_KEYS", "MAX_JOINT", "MAX_NAMES", "MAX_TABLE_ENTRIES", "R_CHUNK_ENTRIES",
    "SUFFIX", "IndexRangeError", "builtin_problems", "load_dpomdp", "parse_dpomdp", "problem_path",
]

DATA_DIR = Path(__file__).resolve().parents[2] / "data" / "dpomdp"  # the shipped problems
SUFFIX = ".dpomdp"


def parse_dpomdp(
    text: str, path: str = "<string>", validate: bool = True, name: str | None = None
) -> TabularModel:
    """Parse the text of a ``.dpomdp`` file; ``path`` is only used in messages."""
    if isinstance(text, bytes | bytearray):
        text = decode(bytes(text))
    if name is None:
        name = Path(path).stem if path != "<string>" else "dpomdp"
    model = Reader(text, path, strict=validate).read(name)
    if validate:
        return model.validate()
    for message in model.row_warnings():
        warnings.warn(message, stacklevel=2)
    return model


def load_dpomdp(path: str | Path, validate: bool = True) -> TabularModel:
    """Read and parse a ``.dpomdp`` file; a missing or unreadable file is a ``ParseError``."""
    where = str(path)
    try:
        raw = read_bytes(path, "model file")
    except (OSError, ValueError) as err:
        reason = getattr(err, "strerror", None) or str(err)
        raise ParseError(f"cannot read the file: {reason}", where) from None
    return parse_dpomdp(decode(raw), where, validate=validate, name=Path(path).stem)


def builtin_problems() -> list[str]:
    """Names of the benchmark problems shipped with the package (``problem_path`` takes them)."""
    return sorted((p.stem for p in DATA_DIR.glob(f"*{SUFFIX}")), key=str.lower)


def problem_path(name_or_path: str) -> Path:
    """An existing file as is, else the shipped problem of that name (``.dpomdp`` optional)."""
    given = Path(name_or_path)
    if given.is_file():
        return given
    stem = name_or_path[: -len(SUFFIX)] if name_or_path.endswith(SUFFIX) else name_or_path
    names = builtin_problems()
    matches = [n for n in names if n == stem] or [n for n in names if n.lower() == stem.lower()]
    if len(matches) == 1:
        return DATA_DIR / f"{matches[0]}{SUFFIX}"
    raise ParseError(
        f"no file and no shipped problem named {name_or_path!r}; shipped problems: "
        + ", ".join(names)
    )
