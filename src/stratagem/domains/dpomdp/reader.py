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
"""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import numpy as np

from stratagem.domains.tabular import TabularModel
from stratagem.errors import ParseError, ValidationError

MAX_TABLE_ENTRIES = 2**25  # largest T (S*JA*S) or O (JA*S*JO) the reader allocates
MAX_NAMES = 2**16  # most agents, states, or actions / observations of one agent
MAX_JOINT = 2**16  # most joint actions, and most joint observations
R_CHUNK_ENTRIES = 2**22  # size of the R(s, a, s', o) slab rebuilt at a time for the reduction

DATA_DIR = Path(__file__).resolve().parents[2] / "data" / "dpomdp"  # the shipped problems
SUFFIX = ".dpomdp"

HEADER_KEYS = ("agents", "discount", "values", "states", "start", "actions", "observations")
_KEY = re.compile(
    r"\s*(agents|discount|values|states|start(?:\s+(?:include|exclude))?|actions|observations"
    r"|T|O|R)\s*:"
)
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*")
_NUMBER_CHARS = frozenset("0123456789+-.eE")
_ALL = slice(None)  # a '*' that covers a whole axis

# per table: the axis of each ':'-separated field, in file order, and what its values are
_FIELDS = {
    "T": (("ja", "s", "s"), ("joint action", "start state", "end state"), "probability"),
    "O": (("ja", "s", "jo"), ("joint action", "end state", "joint observation"), "probability"),
    "R": (
        ("ja", "s", "s", "jo"),
        ("joint action", "start state", "end state", "joint observation"),
        "reward",
    ),
}


class IndexRangeError(ParseError, ValidationError):
    """An index beyond the declared states, actions or observations.

    A ``ParseError`` (it names file and line) and a ``ValidationError``: with
    ``validate=False`` the entry is skipped instead.
    """


class _Bad(Exception):
    """Malformed input; the caller adds the file, and the line unless given here."""

    def __init__(self, message: str, line: int | None = None):
        super().__init__(message)
        self.line = line


class _OutOfRange(Exception):
    """A well-formed index outside its declared range."""


# --- public API ------------------------------------------------------------------------


def parse_dpomdp(
    text: str, path: str = "<string>", validate: bool = True, name: str | None = None
) -> TabularModel:
    """Parse the text of a ``.dpomdp`` file; ``path`` is only used in messages."""
    if isinstance(text, bytes | bytearray):
        text = _decode(bytes(text))
    if name is None:
        name = Path(path).stem if path != "<string>" else "dpomdp"
    model = _Reader(text, path, strict=validate).read(name)
    if validate:
        return model.validate()
    for message in model.row_warnings():
        warnings.warn(message, stacklevel=2)
    return model


def load_dpomdp(path: str | Path, validate: bool = True) -> TabularModel:
    """Read and parse a ``.dpomdp`` file; a missing or unreadable file is a ``ParseError``."""
    where = str(path)
    try:
        raw = Path(path).read_bytes()
    except (OSError, ValueError) as err:
        reason = getattr(err, "strerror", None) or str(err)
        raise ParseError(f"cannot read the file: {reason}", where) from None
    return parse_dpomdp(_decode(raw), where, validate=validate, name=Path(path).stem)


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


# --- the reader ------------------------------------------------------------------------


def _decode(raw: bytes) -> str:
    """UTF-8 text, else Latin-1 (never fails; garbage then fails in the parser with a line)."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def _show(text: str, width: int = 40) -> str:
    """A short quoted excerpt of user text for messages."""
    return repr(text if len(text) <= width else text[:width] + "...")


def _listing(names: tuple[str, ...], most: int = 8) -> str:
    shown = ", ".join(names[:most])
    return shown if len(names) <= most else f"{shown}, ... ({len(names)} in all)"


def _is_int(tok: str) -> bool:
    return tok.isascii() and tok.isdigit()


def _to_int(tok: str) -> int:
    """The value of a digit string; absurdly long ones map to a huge number (no int() limit)."""
    return int(tok) if len(tok) <= 18 else 10**18


def _number(tok: str, what: str, head: object) -> float:
    """A finite float written as a plain decimal number (no 'nan', 'inf', '1_0')."""
    if not tok or not _NUMBER_CHARS.issuperset(tok):
        raise _Bad(f"expected {what} after {head}, got {_show(tok)}")
    try:
        value = float(tok)
    except ValueError:
        raise _Bad(f"expected {what} after {head}, got {_show(tok)}") from None
    if not math.isfinite(value):
        raise _Bad(f"{what} {_show(tok)} after {head} is not finite")
    return value


def _tokens(text: str) -> list[str]:
    """Whitespace-separated tokens, with the quotes of the quoted dialect removed."""
    out = text.split()
    for i, tok in enumerate(out):
        if '"' in tok:
            if len(tok) < 3 or tok[0] != '"' or tok[-1] != '"' or '"' in tok[1:-1]:
                raise _Bad(f"unbalanced or empty quotes in {_show(tok)}")
            out[i] = tok[1:-1]
    return out


def _assign(table: np.ndarray, sels: list, value) -> None:
    """``table[sels] = value`` where each selector is an int, ``_ALL`` or an index array."""
    for sel in sels:
        if isinstance(sel, np.ndarray):
            break
    else:
        table[tuple(sels)] = value
        return
    arrays = []
    for sel, dim in zip(sels, table.shape, strict=False):
        if isinstance(sel, np.ndarray):
            arrays.append(sel)
        elif isinstance(sel, slice):
            arrays.append(np.arange(dim))
        else:
            arrays.append(np.array([sel]))
    table[np.ix_(*arrays)] = value


class _Head:
    """An entry's fields up to its last ':', formatted only when a message needs it."""

    __slots__ = ("key", "fields")

    def __init__(self, key: str, fields: list[str]):
        self.key, self.fields = key, fields

    def __str__(self) -> str:
        return f"'{self.key}: " + " : ".join(f.strip() for f in self.fields) + " :'"


class _Reader:
    """One pass over the statements of a file: header first, then T / O / R entries."""

    def __init__(self, text: str, path: str, strict: bool):
        self.path = path
        self.strict = strict  # out-of-range indices raise (True) or are skipped (False)
        self.header: dict[str, int] = {}  # key -> line it was declared on
        self.skipped: list[tuple[int, str]] = []  # (line, reason) of skipped entries
        self.cache: dict[tuple[str, str], object] = {}  # (axis kind, field text) -> selector
        self.entries: dict[tuple, tuple[int, object]] = {}  # exact fields -> (line, value)
        self.repeats: list[tuple[int, int, str]] = []  # (line, earlier line, entry quoted)
        self.stmts = self._statements(text)

    def fail(self, message: str, line: int | None) -> ParseError:
        return ParseError(message, self.path, line)

    # -- statements --

    def _statements(self, text: str) -> list[tuple[str, int, str, list[tuple[int, str]]]]:
        """Group lines into (key, line, text after 'key:', following non-key lines)."""
        if text.startswith("\ufeff"):
            text = text[1:]
        nul = text.find("\x00")
        if nul >= 0:
            line = text.count("\n", 0, nul) + 1
            raise self.fail("NUL character: this is not a text .dpomdp file", line)
        stmts: list[tuple[str, int, str, list[tuple[int, str]]]] = []
        self.last_line = 1  # the last line with content
        for no, raw in enumerate(text.split("\n"), 1):
            cut = raw.find("#")
            line = (raw if cut < 0 else raw[:cut]).strip()
            if not line:
                continue
            self.last_line = no
            m = _KEY.match(line)
            if m:
                key = " ".join(m.group(1).split())
                stmts.append((key, no, line[m.end() :], []))
            elif not stmts:
                raise self.fail(
                    f"expected the header, starting with 'agents:', got {_show(line)}", no
                )
            else:
                stmts[-1][3].append((no, line))
        if not stmts:
            raise self.fail("empty file: expected a .dpomdp model starting with 'agents:'", 1)
        return stmts

    def read(self, name: str) -> TabularModel:
        stmts = self.stmts
        i = 0
        while i < len(stmts) and stmts[i][0] not in _FIELDS:
            self._header(*stmts[i])
            i += 1
        self._allocate(stmts[i][1] if i < len(stmts) else self.last_line)
        for key, line, rest, data in stmts[i:]:
            if key not in _FIELDS:
                raise self.fail(
                    f"'{key}:' belongs to the header, before the first T/O/R entry", line
                )
            try:
                self._entry(key, line, rest, data)
            except _Bad as err:
                raise self.fail(str(err), err.line or line) from None
        if self.repeats:
            line, first, head = self.repeats[0]
            more = f" ({len(self.repeats)} such lines)" if len(self.repeats) > 1 else ""
            warnings.warn(
                f"{self.path}:{line}: {head} repeats line {first} with a different value; the "
                f"later line wins, but this looks like a typo{more}",
                stacklevel=3,
            )
        if not self.r_entries:
            warnings.warn(
                f"{self.path}:{self.last_line}: the model has no 'R:' line, so every reward is 0 "
                f"and every controller is worth 0 (add 'R:' entries)",
                stacklevel=3,
            )
        if self.skipped:
            line, why = self.skipped[0]
            warnings.warn(
                f"{self.path}: skipped {len(self.skipped)} entries with out-of-range indices "
                f"(first on line {line}: {why})",
                stacklevel=3,
            )
        reward = self._reduced_reward()
        if self.cost:
            reward = -reward
        return TabularModel(
            agent_names=self.agent_names,
            state_names=self.state_names,
            action_names=self.action_names,
            obs_names=self.obs_names,
            T=self.T,
            O=self.O,
            R=reward,
            b0=self.b0,
            discount=self.discount,
            name=name,
            source=self.path,
        )

    # -- header --

    def _header(self, key: str, line: int, rest: str, data: list[tuple[int, str]]) -> None:
        base = key.split()[0]
        if base in self.header:
            raise self.fail(f"'{base}:' appears twice (first on line {self.header[base]})", line)
        needs = {"start": "states", "actions": "agents", "observations": "agents"}.get(base)
        if needs and needs not in self.header:
            raise self.fail(f"'{base}:' must come after '{needs}:'", line)
        self.header[base] = line
        try:
            if base in ("agents", "discount", "values", "states") and data:
                no, text = data[0]
                raise _Bad(f"expected a new 'key:' line after '{base}:', got {_show(text)}", no)
            toks = _tokens(rest)
            if base == "agents":
                self.agent_names = self._names(toks, "agent", "agent")
            elif base == "discount":
                if len(toks) != 1:
                    raise _Bad(f"expected one number after 'discount:', got {_show(rest.strip())}")
                self.discount = _number(toks[0], "a number", "'discount:'")
            elif base == "values":
                if toks not in (["reward"], ["cost"]):
                    raise _Bad(f"expected 'reward' or 'cost' after 'values:', got {_show(rest)}")
                self.cost = toks == ["cost"]
            elif base == "states":
                self.state_names = self._names(toks, "state", "s")
                self.state_index = {n: i for i, n in enumerate(self.state_names)}
            elif base == "start":
                self.b0 = self._start(key, line, toks, data)
            else:
                self._per_agent(base, line, rest, data)
        except _Bad as err:
            raise self.fail(str(err), err.line or line) from None

    @staticmethod
    def _names(toks: list[str], what: str, prefix: str) -> tuple[str, ...]:
        """A count (names generated from ``prefix``) or a list of distinct names."""
        if len(toks) == 1 and _is_int(toks[0]):
            n = _to_int(toks[0])
            if not 1 <= n <= MAX_NAMES:
                raise _Bad(f"expected a number of {what}s between 1 and {MAX_NAMES}, got {n}")
            return tuple(f"{prefix}{i}" for i in range(n))
        if not toks:
            raise _Bad(f"expected a number of {what}s or a list of {what} names")
        if len(toks) > MAX_NAMES:
            raise _Bad(f"more than {MAX_NAMES} {what}s")
        seen: dict[str, int] = {}
        for pos, tok in enumerate(toks):
            if not _NAME.fullmatch(tok):
                raise _Bad(
                    f"expected a number of {what}s or a list of {what} names (a letter, then "
                    f"letters, digits, '_' or '-'), got {_show(tok)}"
                )
            if tok in seen:
                raise _Bad(f"{what} name {tok!r} is listed twice")
            seen[tok] = pos
        return tuple(toks)

    def _per_agent(self, base: str, line: int, rest: str, data: list[tuple[int, str]]) -> None:
        """``actions:`` / ``observations:``: one line per agent, each a count or names."""
        rows = ([(line, rest)] if rest.strip() else []) + data
        n = len(self.agent_names)
        what = "action" if base == "actions" else "observation"
        if len(rows) < n:
            raise _Bad(
                f"expected {n} lines after '{base}:', one per agent, got {len(rows)}",
                rows[-1][0] if rows else line,
            )
        if len(rows) > n:
            raise _Bad(
                f"expected {n} lines after '{base}:', one per agent; this is line {n + 1}",
                rows[n][0],
            )
        names = []
        for no, text in rows:
            try:
                names.append(self._names(_tokens(text), what, what[0]))
            except _Bad as err:
                raise _Bad(str(err), no) from None
        index = [{nm: i for i, nm in enumerate(agent)} for agent in names]
        if base == "actions":
            self.action_names, self.action_index = tuple(names), index
        else:
            self.obs_names, self.obs_index = tuple(names), index

    def _start(self, key: str, line: int, toks: list[str], data: list[tuple[int, str]]):
        """The initial distribution b0 (S,)."""
        n_states = len(self.state_names)
        head = f"'{key}:'"
        if key != "start":  # include / exclude lists, on this line or the next
            listed, skipped = set(), False
            for no, words in [(line, toks)] + [(no, _tokens(t)) for no, t in data]:
                for tok in words:
                    if tok == "*":
                        raise _Bad(f"'*' is not allowed in {head}; list states", no)
                    try:
                        listed.add(self._state(tok))
                    except _Bad as err:
                        raise _Bad(f"{err} in {head}", no) from None
                    except _OutOfRange as err:
                        self._out_of_range(str(err), head, no)
                        skipped = True
            if not listed and not skipped:
                raise _Bad(f"expected a list of states after {head}")
            b0 = np.zeros(n_states)
            if key.endswith("include"):
                b0[sorted(listed)] = 1.0 / max(1, len(listed))
            else:
                if len(listed) == n_states:
                    raise _Bad(f"{head} excludes every state")
                b0[:] = 1.0 / (n_states - len(listed))
                b0[sorted(listed)] = 0.0
            return b0
        single = len(toks) == 1 and not data and toks[0] != "uniform"
        if single and (_is_int(toks[0]) or _NAME.fullmatch(toks[0])):  # one start state
            b0 = np.zeros(n_states)
            try:
                b0[self._state(toks[0])] = 1.0
            except _OutOfRange as err:
                self._out_of_range(str(err), head, line)
            return b0
        value = self._data("start", (n_states,), line, toks, data, head, "a probability")
        return np.broadcast_to(value, (n_states,)).astype(np.float64)

    def _allocate(self, line: int) -> None:
        """Check the header is complete and the tables fit, then allocate them."""
        for key in HEADER_KEYS:
            if key not in self.header:
                raise self.fail(
                    f"missing '{key}:' before the first entry (the header needs "
                    + ", ".join(f"'{k}:'" for k in HEADER_KEYS)
                    + ")",
                    line,
                )
        s = len(self.state_names)
        self.n_actions = tuple(len(a) for a in self.action_names)
        self.n_obs = tuple(len(o) for o in self.obs_names)
        self.ja, self.jo = math.prod(self.n_actions), math.prod(self.n_obs)
        for what, size, limit in (("joint actions", self.ja, MAX_JOINT),
                                  ("joint observations", self.jo, MAX_JOINT)):
            if size > limit:
                raise self.fail(f"the model is too large: {size} {what}, more than "
                                f"MAX_JOINT = {limit} (stratagem.domains.dpomdp)", line)
        for table, size in (("T", s * self.ja * s), ("O", self.ja * s * self.jo)):
            if size > MAX_TABLE_ENTRIES:
                raise self.fail(
                    f"the model is too large: {table} would have {size} entries, more than "
                    f"MAX_TABLE_ENTRIES = {MAX_TABLE_ENTRIES} (stratagem.domains.dpomdp)",
                    line,
                )
        self.T = np.zeros((s, self.ja, s))  # (S, JA, S)  P(s' | s, a)
        self.O = np.zeros((self.ja, s, self.jo))  # (JA, S, JO) P(o | a, s')
        self.R_base = np.zeros((s, self.ja))  # (S, JA)     R(s, a) while it ignores s', o
        self.r_entries: list[tuple[list, object]] = []  # every R entry, in file order
        self.r_detailed = np.zeros(self.ja, dtype=bool)  # (JA,) R depends on s' or o there
        self.views = {"T": self.T.transpose(1, 0, 2), "O": self.O}  # in field order

    # -- entries --

    def _entry(self, key: str, line: int, rest: str, data: list[tuple[int, str]]) -> None:
        kinds, labels, noun = _FIELDS[key]
        fields = rest.split(":")
        index_fields, inline = fields[:-1], fields[-1]
        k = len(index_fields)
        if k == 0 or k > len(kinds) or (key == "R" and k < 2):
            least = 2 if key == "R" else 1
            raise _Bad(
                f"expected '{key}: ' followed by {least} to {len(kinds)} fields "
                f"({', '.join(labels)}), each ending in ':', got {_show(key + ':' + rest)}"
            )
        head = _Head(key, index_fields)  # the entry as quoted in messages, built on demand
        sels = []
        out_of_range = None
        for kind, text in zip(kinds, index_fields, strict=False):
            try:
                sels.append(self._select(kind, text))
            except _Bad as err:
                raise _Bad(f"{err} in {head}") from None
            except _OutOfRange as err:
                out_of_range = out_of_range or str(err)
                if self.strict:
                    self._out_of_range(out_of_range, head, line)
        s, ja, jo = len(self.state_names), self.ja, self.jo
        dims = {"T": (ja, s, s), "O": (ja, s, jo), "R": (ja, s, s, jo)}[key]
        toks = _tokens(inline)
        if len(toks) == 1 and not data and k == len(kinds):  # the common 'x : y : z : 0.5'
            value = _number(toks[0], f"a {noun}", head)
            if noun == "probability" and value < 0:
                raise _Bad(f"probability {toks[0]} after {head} is negative")
        else:
            value = self._data(key, dims[k:], line, toks, data, head, f"a {noun}")
        if out_of_range:
            self._out_of_range(out_of_range, head, line)
            return
        exact = (key, tuple(f.strip() for f in index_fields))
        earlier = self.entries.get(exact)
        if earlier is not None and not np.array_equal(earlier[1], value):
            self.repeats.append((line, earlier[0], str(head)))
        self.entries[exact] = (line, value)
        if key != "R":
            _assign(self.views[key], sels, value)
            return
        self.r_entries.append((sels, value))
        if all(sel is _ALL for sel in sels[2:]) and np.ndim(value) == 0:
            _assign(self.R_base.T, sels[:2], value)  # R(s, a) for every s', o
        else:
            self.r_detailed[sels[0]] = True

    def _data(self, key, shape, line, toks, data, head, what):
        """The numbers (or 'uniform' / 'identity') of an entry, as an array of ``shape``."""
        if toks and data:
            no, text = data[0]
            raise _Bad(f"expected a new 'key:' line such as 'T:', got {_show(text)} "
                       f"(keys are case-sensitive; {head} has its data on line {line})", no)
        rows = [(line, toks)] if toks else [(no, _tokens(text)) for no, text in data]
        want = math.prod(shape)
        if not rows:
            raise _Bad(f"expected {self._describe(shape, key, what)} after {head}")
        if len(rows) == 1 and len(rows[0][1]) == 1 and rows[0][1][0] in ("uniform", "identity"):
            word = rows[0][1][0]
            if word == "identity":
                if key != "T" or len(shape) != 2:
                    raise _Bad(f"'identity' stands for a whole T matrix, not for data after "
                               f"{head}", rows[0][0])
                return np.eye(shape[0])
            if key == "R" or not shape:
                raise _Bad(f"'uniform' stands for a distribution, not for {what} after {head}",
                           rows[0][0])
            return np.full(shape, 1.0 / shape[-1])
        values = []
        for no, words in rows:
            try:
                row = [_number(tok, what, head) for tok in words]
            except _Bad as err:
                raise _Bad(str(err), no) from None
            if what == "a probability" and any(v < 0 for v in row):
                bad = next(tok for tok, v in zip(words, row, strict=True) if v < 0)
                raise _Bad(f"probability {bad} after {head} is negative", no)
            if len(shape) == 2 and len(rows) == shape[0] and len(row) != shape[1]:
                raise _Bad(f"expected a row of {shape[1]} numbers in the {shape[0]} x "
                           f"{shape[1]} matrix after {head}, got {len(row)}", no)
            values.extend(row)
        if len(values) == want:
            return np.array(values).reshape(shape) if shape else values[0]
        if len(values) == 1 and key == "R" and toks:
            return values[0]  # one reward for every missing position
        raise _Bad(f"expected {self._describe(shape, key, what)} after {head}, got "
                   f"{len(values)} number{'s' if len(values) != 1 else ''}", rows[0][0])

    @staticmethod
    def _describe(shape: tuple[int, ...], key: str, what: str) -> str:
        axes = {"T": ("end state",), "O": ("joint observation",), "start": ("state",),
                "R": ("joint observation",)}[key]
        if not shape:
            return what
        if len(shape) == 1:
            return f"{shape[0]} numbers (one per {axes[0]})"
        rows = "start state" if key == "T" else "end state"
        cols = "end state" if key == "T" else "joint observation"
        return f"a {shape[0]} x {shape[1]} matrix (a row per {rows}, a column per {cols})"

    def _out_of_range(self, why: str, head: str, line: int) -> None:
        """Raise (validate=True) or note the skip (validate=False)."""
        if self.strict:
            raise IndexRangeError(
                f"{why} in {head} (load with --no-validate to skip such entries)",
                self.path,
                line,
            )
        self.skipped.append((line, why))

    # -- names and indices --

    def _select(self, kind: str, text: str):
        """Resolve one field to an int, ``_ALL`` or an index array (cached by its text)."""
        hit = self.cache.get((kind, text))
        if hit is not None:
            return hit
        toks = _tokens(text)
        if kind == "s":
            if len(toks) != 1:
                got = _show(text.strip())
                raise _Bad(f"expected one state (a name, an index or '*'), got {got}")
            sel = _ALL if toks[0] == "*" else self._state(toks[0])
        else:
            sel = self._joint(kind, toks)
        self.cache[(kind, text)] = sel
        return sel

    def _state(self, tok: str) -> int:
        n = len(self.state_names)
        if _is_int(tok):
            i = _to_int(tok)
            if i >= n:
                raise _OutOfRange(f"state index {i} is out of range ({n} states, 0..{n - 1})")
            return i
        if tok in self.state_index:
            return self.state_index[tok]
        if _NAME.fullmatch(tok):
            raise _Bad(f"unknown state {tok!r} (states: {_listing(self.state_names)})")
        raise _Bad(f"expected a state (a name, an index or '*'), got {_show(tok)}")

    def _joint(self, kind: str, toks: list[str]):
        """A joint action / observation: one joint index or '*', or one token per agent."""
        if kind == "ja":
            noun, sizes, index, names, total = (
                "action", self.n_actions, self.action_index, self.action_names, self.ja)
        else:
            noun, sizes, index, names, total = (
                "observation", self.n_obs, self.obs_index, self.obs_names, self.jo)
        n = len(sizes)
        if len(toks) == 1 and (n > 1 or toks[0] == "*"):
            tok = toks[0]
            if tok == "*":
                return _ALL
            if _is_int(tok):
                i = _to_int(tok)
                if i >= total:
                    raise _OutOfRange(
                        f"joint {noun} index {i} is out of range ({total} joint {noun}s, "
                        f"0..{total - 1})")
                return i
        if len(toks) != n:
            raise _Bad(
                f"expected a joint {noun}: a joint index, '*', or {n} individual {noun}s "
                f"(one per agent), got {_show(' '.join(toks))}")
        parts = []
        for agent, tok in enumerate(toks):
            who = self.agent_names[agent]
            if tok == "*":
                parts.append(None)
            elif _is_int(tok):
                i = _to_int(tok)
                if i >= sizes[agent]:
                    raise _OutOfRange(
                        f"{noun} index {i} of {who} is out of range ({sizes[agent]} {noun}s: "
                        f"{_listing(names[agent])})")
                parts.append(i)
            elif tok in index[agent]:
                parts.append(index[agent][tok])
            elif _NAME.fullmatch(tok):
                raise _Bad(f"unknown {noun} {tok!r} of {who} ({who} has "
                           f"{_listing(names[agent])})")
            else:
                raise _Bad(f"expected an {noun} of {who} (a name, an index or '*'), "
                           f"got {_show(tok)}")
        if all(p is None for p in parts):
            return _ALL
        if all(p is not None for p in parts):
            joint = 0
            for p, size in zip(parts, sizes, strict=True):
                joint = joint * size + p
            return joint
        joint = np.zeros(1, dtype=np.int64)  # last agent fastest
        for p, size in zip(parts, sizes, strict=True):
            part = np.arange(size) if p is None else np.array([p])
            joint = (joint[:, None] * size + part[None, :]).ravel()
        return joint

    # -- reward reduction --

    def _reduced_reward(self) -> np.ndarray:
        """R[s, a] = sum_{s', o} T[s, a, s'] O[a, s', o] R(s, a, s', o), where R needs s', o.

        The full table is rebuilt from the R entries in file order, one block of
        (joint actions, start states) at a time, so memory stays bounded.
        """
        reward = self.R_base.copy()  # (S, JA)
        detailed = np.flatnonzero(self.r_detailed)  # joint actions where R depends on s', o
        if detailed.size == 0:
            return reward
        s, jo = len(self.state_names), self.jo
        n_acts = max(1, R_CHUNK_ENTRIES // (s * s * jo))
        n_rows = s if n_acts > 1 else max(1, min(s, R_CHUNK_ENTRIES // (s * jo)))
        rank = {int(a): i // n_acts for i, a in enumerate(detailed)}  # joint action -> block
        blocks: list[list] = [[] for _ in range(-(-detailed.size // n_acts))]
        for entry in self.r_entries:  # the entries of each block, in file order
            sel = entry[0][0]
            if sel is _ALL:
                touched = range(len(blocks))
            elif isinstance(sel, np.ndarray):
                touched = sorted({rank[a] for a in sel.tolist() if a in rank})
            else:
                touched = (rank[sel],) if sel in rank else ()
            for b in touched:
                blocks[b].append(entry)
        for b, entries in enumerate(blocks):
            acts = detailed[b * n_acts : (b + 1) * n_acts]
            for lo in range(0, s, n_rows):
                hi = min(s, lo + n_rows)
                slab = np.zeros((acts.size, hi - lo, s, jo))  # (acts, rows, S', JO)
                for sels, value in entries:
                    a_local = _local_acts(sels[0], acts)
                    rows = None if a_local is None else _local_rows(sels[1], lo, hi)
                    if rows is not None:
                        _assign(slab, [a_local, rows, *sels[2:]], value)
                t_block = self.T[lo:hi][:, acts, :].transpose(1, 0, 2)  # (acts, rows, S')
                expected = np.einsum("ais,aso,aiso->ai", t_block, self.O[acts], slab)
                flat = slab.reshape(acts.size, hi - lo, -1)
                const = flat.min(axis=2) == flat.max(axis=2)
                reward[lo:hi, acts] = np.where(const, flat[:, :, 0], expected).T
        return reward


def _local_acts(sel, acts: np.ndarray):
    """A joint-action selector as positions in the sorted block ``acts``, or None if it misses."""
    if sel is _ALL:
        return _ALL
    pos = np.searchsorted(acts, sel)
    if isinstance(sel, np.ndarray):
        hit = acts[np.minimum(pos, acts.size - 1)] == sel
        return pos[hit] if hit.any() else None
    return int(pos) if pos < acts.size and acts[pos] == sel else None


def _local_rows(sel, lo: int, hi: int):
    """A state selector restricted to rows lo..hi-1 of a slab, or None if it misses them."""
    if sel is _ALL:
        return _ALL
    if isinstance(sel, np.ndarray):
        inside = sel[(sel >= lo) & (sel < hi)] - lo
        return inside if inside.size else None
    return sel - lo if lo <= sel < hi else None
