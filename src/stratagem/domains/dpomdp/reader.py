"""The ``.dpomdp`` reader proper: the header, then the T / O / R entries (see the package doc)."""

from __future__ import annotations

import math
import warnings

import numpy as np

from stratagem.domains.dpomdp.lexer import (
    NAME,
    Bad,
    Head,
    IndexRangeError,
    OutOfRange,
    is_int,
    listing,
    number,
    show,
    statements,
    to_int,
    tokens,
    too_large_reward,
)
from stratagem.domains.dpomdp.tables import ALL, assign, reduced_reward
from stratagem.domains.tabular import TabularModel
from stratagem.errors import ParseError
from stratagem.limits import MAX_REWARD

MAX_TABLE_ENTRIES = 2**25  # largest T (S*JA*S) or O (JA*S*JO) the reader allocates
MAX_NAMES = 2**16  # most agents, states, or actions / observations of one agent
MAX_JOINT = 2**16  # most joint actions, and most joint observations

HEADER_KEYS = ("agents", "discount", "values", "states", "start", "actions", "observations")

# per table: the axis of each ':'-separated field, in file order, and what its values are
FIELDS = {
    "T": (("ja", "s", "s"), ("joint action", "start state", "end state"), "probability"),
    "O": (("ja", "s", "jo"), ("joint action", "end state", "joint observation"), "probability"),
    "R": (
        ("ja", "s", "s", "jo"),
        ("joint action", "start state", "end state", "joint observation"),
        "reward",
    ),
}


class Reader:
    """One pass over the statements of a file: header first, then T / O / R entries."""

    def __init__(self, text: str, path: str, strict: bool):
        self.path = path
        self.strict = strict  # out-of-range indices raise (True) or are skipped (False)
        self.header: dict[str, int] = {}  # key -> line it was declared on
        self.skipped: list[tuple[int, str]] = []  # (line, reason) of skipped entries
        self.cache: dict[tuple[str, str], object] = {}  # (axis kind, field text) -> selector
        self.entries: dict[tuple, tuple[int, object]] = {}  # exact fields -> (line, value)
        self.repeats: list[tuple[int, int, str]] = []  # (line, earlier line, entry quoted)
        self.stmts, self.last_line = statements(text, path)

    def fail(self, message: str, line: int | None) -> ParseError:
        return ParseError(message, self.path, line)

    def read(self, name: str) -> TabularModel:
        stmts = self.stmts
        i = 0
        while i < len(stmts) and stmts[i][0] not in FIELDS:
            self._header(*stmts[i])
            i += 1
        self._allocate(stmts[i][1] if i < len(stmts) else self.last_line)
        for key, line, rest, data in stmts[i:]:
            if key not in FIELDS:
                raise self.fail(
                    f"'{key}:' belongs to the header, before the first T/O/R entry", line
                )
            try:
                self._entry(key, line, rest, data)
            except Bad as err:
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
        reward = reduced_reward(self.T, self.O, self.R_base, self.r_detailed, self.r_entries)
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
                raise Bad(f"expected a new 'key:' line after '{base}:', got {show(text)}", no)
            toks = tokens(rest)
            if base == "agents":
                self.agent_names = self._names(toks, "agent", "agent")
            elif base == "discount":
                if len(toks) != 1:
                    raise Bad(f"expected one number after 'discount:', got {show(rest.strip())}")
                self.discount = number(toks[0], "a number", "'discount:'")
            elif base == "values":
                if toks not in (["reward"], ["cost"]):
                    raise Bad(f"expected 'reward' or 'cost' after 'values:', got {show(rest)}")
                self.cost = toks == ["cost"]
            elif base == "states":
                self.state_names = self._names(toks, "state", "s")
                self.state_index = {n: i for i, n in enumerate(self.state_names)}
            elif base == "start":
                self.b0 = self._start(key, line, toks, data)
            else:
                self._per_agent(base, line, rest, data)
        except Bad as err:
            raise self.fail(str(err), err.line or line) from None

    @staticmethod
    def _names(toks: list[str], what: str, prefix: str) -> tuple[str, ...]:
        """A count (names generated from ``prefix``) or a list of distinct names."""
        if len(toks) == 1 and is_int(toks[0]):
            n = to_int(toks[0])
            if not 1 <= n <= MAX_NAMES:
                raise Bad(f"expected a number of {what}s between 1 and {MAX_NAMES}, got {n}")
            return tuple(f"{prefix}{i}" for i in range(n))
        if not toks:
            raise Bad(f"expected a number of {what}s or a list of {what} names")
        if len(toks) > MAX_NAMES:
            raise Bad(f"more than {MAX_NAMES} {what}s")
        seen: dict[str, int] = {}
        for pos, tok in enumerate(toks):
            if not NAME.fullmatch(tok):
                raise Bad(
                    f"expected a number of {what}s or a list of {what} names (a letter, then "
                    f"letters, digits, '_' or '-'), got {show(tok)}"
                )
            if tok in seen:
                raise Bad(f"{what} name {tok!r} is listed twice")
            seen[tok] = pos
        return tuple(toks)

    def _per_agent(self, base: str, line: int, rest: str, data: list[tuple[int, str]]) -> None:
        """``actions:`` / ``observations:``: one line per agent, each a count or names."""
        rows = ([(line, rest)] if rest.strip() else []) + data
        n = len(self.agent_names)
        what = "action" if base == "actions" else "observation"
        if len(rows) < n:
            raise Bad(
                f"expected {n} lines after '{base}:', one per agent, got {len(rows)}",
                rows[-1][0] if rows else line,
            )
        if len(rows) > n:
            raise Bad(
                f"expected {n} lines after '{base}:', one per agent; this is line {n + 1}",
                rows[n][0],
            )
        names = []
        for no, text in rows:
            try:
                names.append(self._names(tokens(text), what, what[0]))
            except Bad as err:
                raise Bad(str(err), no) from None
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
            for no, words in [(line, toks)] + [(no, tokens(t)) for no, t in data]:
                for tok in words:
                    if tok == "*":
                        raise Bad(f"'*' is not allowed in {head}; list states", no)
                    try:
                        listed.add(self._state(tok))
                    except Bad as err:
                        raise Bad(f"{err} in {head}", no) from None
                    except OutOfRange as err:
                        self._out_of_range(str(err), head, no)
                        skipped = True
            if not listed and not skipped:
                raise Bad(f"expected a list of states after {head}")
            b0 = np.zeros(n_states)
            if key.endswith("include"):
                b0[sorted(listed)] = 1.0 / max(1, len(listed))
            else:
                if len(listed) == n_states:
                    raise Bad(f"{head} excludes every state")
                b0[:] = 1.0 / (n_states - len(listed))
                b0[sorted(listed)] = 0.0
            return b0
        single = len(toks) == 1 and not data and toks[0] != "uniform"
        if single and (is_int(toks[0]) or NAME.fullmatch(toks[0])):  # one start state
            b0 = np.zeros(n_states)
            try:
                b0[self._state(toks[0])] = 1.0
            except OutOfRange as err:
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
        kinds, labels, noun = FIELDS[key]
        fields = rest.split(":")
        index_fields, inline = fields[:-1], fields[-1]
        k = len(index_fields)
        if k == 0 or k > len(kinds) or (key == "R" and k < 2):
            least = 2 if key == "R" else 1
            raise Bad(
                f"expected '{key}: ' followed by {least} to {len(kinds)} fields "
                f"({', '.join(labels)}), each ending in ':', got {show(key + ':' + rest)}"
            )
        head = Head(key, index_fields)  # the entry as quoted in messages, built on demand
        sels = []
        out_of_range = None
        for kind, text in zip(kinds, index_fields, strict=False):
            try:
                sels.append(self._select(kind, text))
            except Bad as err:
                raise Bad(f"{err} in {head}") from None
            except OutOfRange as err:
                out_of_range = out_of_range or str(err)
                if self.strict:
                    self._out_of_range(out_of_range, head, line)
        s, ja, jo = len(self.state_names), self.ja, self.jo
        dims = {"T": (ja, s, s), "O": (ja, s, jo), "R": (ja, s, s, jo)}[key]
        toks = tokens(inline)
        if len(toks) == 1 and not data and k == len(kinds):  # the common 'x : y : z : 0.5'
            value = number(toks[0], f"a {noun}", head)
            if key == "R" and abs(value) > MAX_REWARD:
                raise Bad(too_large_reward(toks[0], f"a {noun}", head))
            if noun == "probability" and value < 0:
                raise Bad(f"probability {toks[0]} after {head} is negative")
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
            assign(self.views[key], sels, value)
            return
        self.r_entries.append((sels, value))
        if all(sel is ALL for sel in sels[2:]) and np.ndim(value) == 0:
            assign(self.R_base.T, sels[:2], value)  # R(s, a) for every s', o
        else:
            self.r_detailed[sels[0]] = True

    def _data(self, key, shape, line, toks, data, head, what):
        """The numbers (or 'uniform' / 'identity') of an entry, as an array of ``shape``."""
        if toks and data:
            no, text = data[0]
            raise Bad(f"expected a new 'key:' line such as 'T:', got {show(text)} "
                       f"(keys are case-sensitive; {head} has its data on line {line})", no)
        rows = [(line, toks)] if toks else [(no, tokens(text)) for no, text in data]
        want = math.prod(shape)
        if not rows:
            raise Bad(f"expected {self._describe(shape, key, what)} after {head}")
        if len(rows) == 1 and len(rows[0][1]) == 1 and rows[0][1][0] in ("uniform", "identity"):
            word = rows[0][1][0]
            if word == "identity":
                if key != "T" or len(shape) != 2:
                    raise Bad(f"'identity' stands for a whole T matrix, not for data after "
                               f"{head}", rows[0][0])
                return np.eye(shape[0])
            if key == "R" or not shape:
                raise Bad(f"'uniform' stands for a distribution, not for {what} after {head}",
                           rows[0][0])
            return np.full(shape, 1.0 / shape[-1])
        values = []
        for no, words in rows:
            try:
                row = [number(tok, what, head) for tok in words]
            except Bad as err:
                raise Bad(str(err), no) from None
            if key == "R" and row and max(map(abs, row)) > MAX_REWARD:
                bad = next(tok for tok, v in zip(words, row, strict=True) if abs(v) > MAX_REWARD)
                raise Bad(too_large_reward(bad, what, head), no)
            if what == "a probability" and any(v < 0 for v in row):
                bad = next(tok for tok, v in zip(words, row, strict=True) if v < 0)
                raise Bad(f"probability {bad} after {head} is negative", no)
            if len(shape) == 2 and len(rows) == shape[0] and len(row) != shape[1]:
                raise Bad(f"expected a row of {shape[1]} numbers in the {shape[0]} x "
                           f"{shape[1]} matrix after {head}, got {len(row)}", no)
            values.extend(row)
        if len(values) == want:
            return np.array(values).reshape(shape) if shape else values[0]
        if len(values) == 1 and key == "R" and toks:
            return values[0]  # one reward for every missing position
        raise Bad(f"expected {self._describe(shape, key, what)} after {head}, got "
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
        """Resolve one field to an int, ``ALL`` or an index array (cached by its text)."""
        hit = self.cache.get((kind, text))
        if hit is not None:
            return hit
        toks = tokens(text)
        if kind == "s":
            if len(toks) != 1:
                got = show(text.strip())
                raise Bad(f"expected one state (a name, an index or '*'), got {got}")
            sel = ALL if toks[0] == "*" else self._state(toks[0])
        else:
            sel = self._joint(kind, toks)
        self.cache[(kind, text)] = sel
        return sel

    def _state(self, tok: str) -> int:
        n = len(self.state_names)
        if is_int(tok):
            i = to_int(tok)
            if i >= n:
                raise OutOfRange(f"state index {i} is out of range ({n} states, 0..{n - 1})")
            return i
        if tok in self.state_index:
            return self.state_index[tok]
        if NAME.fullmatch(tok):
            raise Bad(f"unknown state {tok!r} (states: {listing(self.state_names)})")
        raise Bad(f"expected a state (a name, an index or '*'), got {show(tok)}")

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
                return ALL
            if is_int(tok):
                i = to_int(tok)
                if i >= total:
                    raise OutOfRange(
                        f"joint {noun} index {i} is out of range ({total} joint {noun}s, "
                        f"0..{total - 1})")
                return i
        if len(toks) != n:
            raise Bad(
                f"expected a joint {noun}: a joint index, '*', or {n} individual {noun}s "
                f"(one per agent), got {show(' '.join(toks))}")
        parts = []
        for agent, tok in enumerate(toks):
            who = self.agent_names[agent]
            if tok == "*":
                parts.append(None)
            elif is_int(tok):
                i = to_int(tok)
                if i >= sizes[agent]:
                    raise OutOfRange(
                        f"{noun} index {i} of {who} is out of range ({sizes[agent]} {noun}s: "
                        f"{listing(names[agent])})")
                parts.append(i)
            elif tok in index[agent]:
                parts.append(index[agent][tok])
            elif NAME.fullmatch(tok):
                raise Bad(f"unknown {noun} {tok!r} of {who} ({who} has "
                           f"{listing(names[agent])})")
            else:
                raise Bad(f"expected an {noun} of {who} (a name, an index or '*'), "
                           f"got {show(tok)}")
        if all(p is None for p in parts):
            return ALL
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
