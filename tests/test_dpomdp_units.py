"""Unit tests of the ``.dpomdp`` reader's parts (issue 15): the reward reduction in
blocks against a dense recomputation, joint indices (last agent fastest) against numpy,
selector assignment, the lexer's helpers, and the reader's messages and warnings, each
checked whole. Fast: small inline models, no kernels."""

from __future__ import annotations

import itertools
import os
import sys
import warnings

import numpy as np
import pytest

from stratagem.domains import dpomdp
from stratagem.domains.dpomdp import lexer, tables
from stratagem.domains.dpomdp.reader import Reader
from stratagem.domains.dpomdp.tables import ALL, assign, reduced_reward
from stratagem.errors import ParseError, ValidationError

# --- the reward reduction, in blocks, against the dense sum -------------------------------


def dense_reward(T, O, entries):
    """R[s, a] recomputed whole: R(s, a, s', o) from the entries in order, then the sum,
    keeping R(s, a, ., .) as is where it is one constant."""
    s, ja, _ = T.shape
    jo = O.shape[2]
    full = np.zeros((ja, s, s, jo))
    for sels, value in entries:
        assign(full, sels, value)
    out = np.empty((s, ja))
    for a, i in itertools.product(range(ja), range(s)):
        block = full[a, i]
        out[i, a] = (block.flat[0] if block.min() == block.max()
                     else np.einsum("s,so,so->", T[i, a], O[a], block))
    return out


def random_entries(rng, s, ja, jo, n):
    """R entries with every kind of selector: '*', an int, an index array."""
    def sel(size):
        r = rng.random()
        if r < 0.3:
            return ALL
        if r < 0.6:
            return int(rng.integers(size))
        return np.unique(rng.integers(0, size, size=rng.integers(1, size + 1)))

    entries = []
    for _ in range(n):
        k = int(rng.integers(2, 5))  # fields given: (a, s), (a, s, s'), (a, s, s', o)
        sels = [sel(ja), sel(s)] + [sel(s) if k > 2 else ALL] + [sel(jo) if k > 3 else ALL]
        value = float(rng.normal()) if rng.random() < 0.7 else rng.normal(size=(s, jo))
        if not isinstance(value, float):  # a matrix stands for the trailing axes
            sels = sels[:2]
        entries.append((sels, value))
    return entries


def reduce(T, O, entries):
    """``reduced_reward`` as the reader calls it (R_base and r_detailed as the reader sets them)."""
    s, ja = T.shape[:2]
    base, detailed = np.zeros((s, ja)), np.zeros(ja, dtype=bool)
    for sels, value in entries:
        if all(x is ALL for x in sels[2:]) and np.ndim(value) == 0:
            assign(base.T, sels[:2], value)
        else:
            detailed[sels[0]] = True
    return reduced_reward(T, O, base, detailed, entries)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("chunk", [2**22, 200, 40, 7])  # one block; several actions; rows
def test_reward_reduction_in_blocks_is_the_dense_sum(monkeypatch, seed, chunk):
    rng = np.random.default_rng(seed)
    s, ja, jo = 5, 6, 3
    T = rng.dirichlet(np.ones(s), size=(s, ja))
    O = rng.dirichlet(np.ones(jo), size=(ja, s))
    entries = random_entries(rng, s, ja, jo, 12)
    monkeypatch.setattr(tables, "R_CHUNK_ENTRIES", chunk)
    np.testing.assert_allclose(reduce(T, O, entries), dense_reward(T, O, entries),
                               rtol=1e-12, atol=1e-12)


def test_reward_reduction_without_detailed_entries_is_the_base_copy():
    base = np.arange(6.0).reshape(3, 2)
    got = reduced_reward(np.zeros((3, 2, 3)), np.zeros((2, 3, 2)), base, np.zeros(2, bool), [])
    np.testing.assert_array_equal(got, base)
    assert got is not base


# --- joint actions and observations: last agent fastest -------------------------------------

THREE = """\
agents: ann bob cy
discount: 0.9
values: reward
states: 2
start: uniform
actions:
up down
l m r
2
observations:
2
x y z
w
"""


def header_reader(text=THREE, strict=True):
    """A reader that has read the header (and allocated) but no entry."""
    r = Reader(text + "T: * : uniform\n", "m.dpomdp", strict)
    for stmt in r.stmts[:-1]:
        r._header(*stmt)
    r._allocate(1)
    return r


ACTIONS = (("up", "down"), ("l", "m", "r"), ("a0", "a1"))


@pytest.mark.parametrize("seed", range(5))
def test_joint_actions_by_component_are_numpys_c_order(seed):
    r = header_reader()
    rng = np.random.default_rng(seed)
    for _ in range(20):
        parts, toks = [], []
        for names in ACTIONS:
            c = rng.integers(3)
            if c == 0:
                parts.append(range(len(names)))
                toks.append("*")
            else:
                i = int(rng.integers(len(names)))
                parts.append([i])
                toks.append(names[i] if c == 1 else str(i))
        want = sorted(np.ravel_multi_index(ix, (2, 3, 2)) for ix in itertools.product(*parts))
        got = r._joint("ja", toks)
        if all(t == "*" for t in toks):
            assert got is ALL
        elif len(want) == 1:
            assert got == want[0] and isinstance(got, int)
        else:
            assert isinstance(got, np.ndarray) and sorted(got.tolist()) == want


def test_joint_index_and_star_and_observations():
    r = header_reader()
    assert r.ja == 12 and r.jo == 6
    assert r._joint("ja", ["11"]) == 11 and r._joint("ja", ["*"]) is ALL
    assert r._joint("jo", ["5"]) == 5
    assert r._joint("jo", ["1", "z", "0"]) == 1 * 3 + 2
    np.testing.assert_array_equal(r._joint("jo", ["*", "y", "w"]), [1, 4])
    refused = [
        (lexer.OutOfRange, "ja", ["12"],
         "joint action index 12 is out of range (12 joint actions, 0..11)"),
        (lexer.OutOfRange, "jo", ["6"],
         "joint observation index 6 is out of range (6 joint observations, 0..5)"),
        (lexer.OutOfRange, "ja", ["up", "3", "0"],
         "action index 3 of bob is out of range (3 actions: l, m, r)"),
        (lexer.OutOfRange, "jo", ["0", "0", "1"],
         "observation index 1 of cy is out of range (1 observations: w)"),
        (lexer.Bad, "ja", ["up", "m"],
         "expected a joint action: a joint index, '*', or 3 individual actions (one per "
         "agent), got 'up m'"),
        (lexer.Bad, "ja", ["up", "n", "a0"], "unknown action 'n' of bob (bob has l, m, r)"),
        (lexer.Bad, "jo", ["o0", "x", "%"],
         "expected an observation of cy (a name, an index or '*'), got '%'"),
    ]
    for error, kind, tokens, message in refused:
        with pytest.raises(error) as err:
            r._joint(kind, tokens)
        assert str(err.value) == message, tokens
    with pytest.raises(lexer.Bad) as err:
        r._joint("ja", ["down"])  # one name for three agents
    assert "3 individual actions" in str(err.value)


def test_one_agent_tokens_are_its_own_actions():
    text = THREE.replace("agents: ann bob cy", "agents: 1").replace(
        "actions:\nup down\nl m r\n2\n", "actions:\nup down\n").replace(
        "observations:\n2\nx y z\nw\n", "observations:\n3\n")
    r = header_reader(text)
    assert r._joint("ja", ["down"]) == 1 and r._joint("ja", ["1"]) == 1
    assert r._joint("ja", ["*"]) is ALL
    with pytest.raises(lexer.OutOfRange) as err:
        r._joint("ja", ["2"])  # a per-agent index: the agent's message
    assert str(err.value) == "action index 2 of agent0 is out of range (2 actions: up, down)"


def test_selectors_are_cached_by_their_text():
    r = header_reader()
    first = r._select("ja", " * m a1 ")
    assert r._select("ja", " * m a1 ") is first
    np.testing.assert_array_equal(first, [3, 9])
    assert r._select("s", " 1 ") == 1 and r._select("s", "*") is ALL
    assert r.cache[("s", " 1 ")] == 1
    with pytest.raises(lexer.Bad) as err:
        r._select("s", " s0 s1 ")
    assert str(err.value) == "expected one state (a name, an index or '*'), got 's0 s1'"


# --- the lexer's helpers ---------------------------------------------------------------------

def test_show_listing_and_integers():
    assert lexer.show("abc") == "'abc'"
    assert lexer.show("x" * 40) == repr("x" * 40)
    assert lexer.show("x" * 41) == repr("x" * 40 + "...")
    assert lexer.show("abcdef", width=3) == "'abc...'"
    names = tuple(f"n{i}" for i in range(9))
    assert lexer.listing(names[:8]) == "n0, n1, n2, n3, n4, n5, n6, n7"
    assert lexer.listing(names) == "n0, n1, n2, n3, n4, n5, n6, n7, ... (9 in all)"
    assert lexer.listing(names, most=2) == "n0, n1, ... (9 in all)"
    assert lexer.is_int("042") and not lexer.is_int("-1") and not lexer.is_int("1.0")
    assert not lexer.is_int("\u0663") and not lexer.is_int("")  # an Arabic-Indic digit
    assert lexer.to_int("9" * 18) == 10**18 - 1 and lexer.to_int("1" + "0" * 18) == 10**18
    assert lexer.to_int("2" + "0" * 18) == 10**18  # 19 digits: capped
    assert lexer.to_int("9" * 5000) == 10**18


@pytest.mark.parametrize(("tok", "value"), [
    ("0.5", 0.5), ("-2", -2.0), ("+3e-2", 0.03), (".25", 0.25), ("1E3", 1000.0),
])
def test_number_reads_plain_decimals(tok, value):
    assert lexer.number(tok, "a reward", "'R:'") == value


@pytest.mark.parametrize(("tok", "message"), [
    ("", "expected a reward after 'R: x :', got ''"),
    ("nan", "expected a reward after 'R: x :', got 'nan'"),
    ("inf", "expected a reward after 'R: x :', got 'inf'"),
    ("1_0", "expected a reward after 'R: x :', got '1_0'"),
    ("1e", "expected a reward after 'R: x :', got '1e'"),
    ("--1", "expected a reward after 'R: x :', got '--1'"),
    ("1e999", "a reward '1e999' after 'R: x :' is not finite"),
    ("-1e400", "a reward '-1e400' after 'R: x :' is not finite"),
])
def test_number_refuses_what_is_not_a_finite_decimal(tok, message):
    with pytest.raises(lexer.Bad) as err:
        lexer.number(tok, "a reward", "'R: x :'")
    assert str(err.value) == message and err.value.line is None


def test_tokens_unquote_and_refuse_broken_quotes():
    assert lexer.tokens('  a "b" "*"\t c ') == ["a", "b", "*", "c"]
    assert lexer.tokens("") == []
    for bad in ('"', '""', '"a', 'a"', '"a"b"', 'x"y', '""a"', '"a""'):
        with pytest.raises(lexer.Bad) as err:
            lexer.tokens(f"ok {bad}")
        assert str(err.value) == f"unbalanced or empty quotes in {lexer.show(bad)}"
    assert lexer.tokens('"ab"') == ["ab"] and lexer.tokens('"a"') == ["a"]


def test_head_quotes_the_fields_only_when_shown():
    assert str(lexer.Head("T", [" 0 1 ", "s1  ", " *"])) == "'T: 0 1 : s1 : * :'"
    assert str(lexer.Head("R", ["*"])) == "'R: * :'"
    assert lexer.Head.__slots__ == ("key", "fields")


def test_bad_keeps_its_line():
    err = lexer.Bad("msg", 7)
    assert str(err) == "msg" and err.line == 7 and lexer.Bad("m").line is None


def test_statements_group_lines_under_their_keys():
    text = ("\ufeff# c\nagents: 2 # two\n\n  start   include :  s0\n  s1 # more # again\nT: * :\n"
            "0.5 0.5\n\t# gap\n0.5 0.5\nR:* : * : 1")
    stmts, last = lexer.statements(text, "p")
    assert stmts == [("agents", 2, " 2", []),
                     ("start include", 4, "  s0", [(5, "s1")]),
                     ("T", 6, " * :", [(7, "0.5 0.5"), (9, "0.5 0.5")]),
                     ("R", 10, "* : * : 1", [])]
    assert last == 10
    assert lexer.statements("agents: 1\n\n# end\n\n", "p")[1] == 1


@pytest.mark.parametrize(("text", "line", "message"), [
    ("agents: 2\n\nx\x00y", 3, "NUL character: this is not a text .dpomdp file"),
    ("\x00", 1, "NUL character: this is not a text .dpomdp file"),
    ("\nagents\x00", 2, "NUL character: this is not a text .dpomdp file"),
    ("a\x00\nb\x00", 1, "NUL character: this is not a text .dpomdp file"),  # the first
    ("", 1, "empty file: expected a .dpomdp model starting with 'agents:'"),
    ("# c\n \n", 1, "empty file: expected a .dpomdp model starting with 'agents:'"),
    ("\n\nhello: 1\nagents: 2", 3, "expected the header, starting with 'agents:', got 'hello: 1'"),
])
def test_statements_errors_name_the_line(text, line, message):
    with pytest.raises(ParseError) as err:
        lexer.statements(text, "f.dpomdp")
    assert (err.value.path, err.value.line, err.value.detail) == ("f.dpomdp", line, message)


def test_decode_utf8_with_or_without_bom_else_latin1():
    assert lexer.decode("é".encode()) == "é"
    assert lexer.decode(b"\xef\xbb\xbfagents") == "agents"
    assert lexer.decode(b"\xe9t\xe9") == "été"


def test_index_range_error_is_both_kinds():
    assert issubclass(lexer.IndexRangeError, ParseError)
    assert issubclass(lexer.IndexRangeError, ValidationError)


# --- the reader's messages, whole ------------------------------------------------------------

BASE = """\
agents: 2
discount: 0.95
values: reward
states: s1 s2
start: uniform
actions:
go stay
2
observations:
2
2
"""  # 11 lines; the first entry is line 12
BODY = "T: * : uniform\nO: * : uniform\nR: * : * : 1\n"


def failure(text, strict=True):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ParseError) as err:
            dpomdp.parse_dpomdp(text, "m.dpomdp", validate=strict)
    assert str(err.value) == f"m.dpomdp:{err.value.line}: {err.value.detail}"
    return err.value.line, err.value.detail


def header_with(old, new):
    assert old in BASE
    return BASE.replace(old, new, 1) + BODY


@pytest.mark.parametrize(("text", "line", "detail"), [
    (header_with("agents: 2", "agents:"), 1,
     "expected a number of agents or a list of agent names"),
    (header_with("agents: 2", "agents: 0"), 1,
     f"expected a number of agents between 1 and {dpomdp.MAX_NAMES}, got 0"),
    (header_with("agents: 2", f"agents: {dpomdp.MAX_NAMES + 1}"), 1,
     f"expected a number of agents between 1 and {dpomdp.MAX_NAMES}, got {dpomdp.MAX_NAMES + 1}"),
    (header_with("agents: 2", "agents: a 1b"), 1,
     "expected a number of agents or a list of agent names (a letter, then letters, digits, "
     "'_' or '-'), got '1b'"),
    (header_with("agents: 2", "agents: a b a"), 1, "agent name 'a' is listed twice"),
    (header_with("agents: 2", "agents: 2\n3"), 2,
     "expected a new 'key:' line after 'agents:', got '3'"),
    (header_with("discount: 0.95", "discount: 0.95\n0.9"), 3,
     "expected a new 'key:' line after 'discount:', got '0.9'"),
    (header_with("values: reward", "values: reward\ncost"), 4,
     "expected a new 'key:' line after 'values:', got 'cost'"),
    (header_with("states: s1 s2", "states: s1 s2\ns3"), 5,
     "expected a new 'key:' line after 'states:', got 's3'"),
    ("observations:\n2\n2\nagents: 2\n", 1, "'observations:' must come after 'agents:'"),
    (header_with("start: uniform", "start include: s1\ns2 *"), 6,
     "'*' is not allowed in 'start include:'; list states"),
    (header_with("start: uniform", "start: 0.5\n0.5"), 6,
     "expected a new 'key:' line such as 'T:', got '0.5' (keys are case-sensitive; 'start:' "
     "has its data on line 5)"),
    (header_with("discount: 0.95", "discount: 0.9 0.1"), 2,
     "expected one number after 'discount:', got '0.9 0.1'"),
    (header_with("discount: 0.95", "discount:"), 2, "expected one number after 'discount:', got ''"),
    (header_with("discount: 0.95", "discount: x"), 2,
     "expected a number after 'discount:', got 'x'"),
    (header_with("values: reward", "values: reward cost"), 3,
     "expected 'reward' or 'cost' after 'values:', got ' reward cost'"),
    (header_with("states: s1 s2", "states: s1 s1"), 4, "state name 's1' is listed twice"),
    (header_with("states: s1 s2", "states: 0"), 4,
     f"expected a number of states between 1 and {dpomdp.MAX_NAMES}, got 0"),
    (header_with("values: reward", "values: reward\nvalues: cost"), 4,
     "'values:' appears twice (first on line 3)"),
    ("agents: 2\ndiscount: 1\nvalues: reward\nstart: uniform\nstates: 2\n" + BODY, 4,
     "'start:' must come after 'states:'"),
    ("actions:\n2\n2\nagents: 2\n", 1, "'actions:' must come after 'agents:'"),
    (header_with("observations:\n2\n2\n", "observations:\n2\n"), 10,
     "expected 2 lines after 'observations:', one per agent, got 1"),
    (header_with("observations:\n2\n2\n", "observations:\n"), 9,
     "expected 2 lines after 'observations:', one per agent, got 0"),
    (header_with("actions:\ngo stay\n2\n", "actions:\ngo stay\n2\n3\n"), 9,
     "expected 2 lines after 'actions:', one per agent; this is line 3"),
    (header_with("actions:\ngo stay\n2\n", "actions:\ngo go\n2\n"), 7,
     "action name 'go' is listed twice"),
    (header_with("observations:\n2\n2\n", "observations:\n2\n0\n"), 11,
     f"expected a number of observations between 1 and {dpomdp.MAX_NAMES}, got 0"),
    (header_with("start: uniform", "start: *"), 5,
     "expected a probability after 'start:', got '*'"),
    (header_with("start: uniform", "start include: *"), 5,
     "'*' is not allowed in 'start include:'; list states"),
    (header_with("start: uniform", "start exclude:\ns1\ns3"), 7,
     "unknown state 's3' (states: s1, s2) in 'start exclude:'"),
    (header_with("start: uniform", "start include:"), 5,
     "expected a list of states after 'start include:'"),
    (header_with("start: uniform", "start exclude: s1 s2"), 5,
     "'start exclude:' excludes every state"),
    (header_with("start: uniform", "start: 5"), 5,
     "state index 5 is out of range (2 states, 0..1) in 'start:' (load with --no-validate to "
     "skip such entries)"),
    (header_with("start: uniform", "start include: 0 7"), 5,
     "state index 7 is out of range (2 states, 0..1) in 'start include:' (load with "
     "--no-validate to skip such entries)"),
    (header_with("start: uniform", "start: %"), 5, "expected a probability after 'start:', got '%'"),
    (header_with("start: uniform", "start:"), 5,
     "expected 2 numbers (one per state) after 'start:'"),
    (header_with("start: uniform", "start: identity"), 5, "unknown state 'identity' (states: s1, s2)"),
    (header_with("start: uniform", "start:\nidentity"), 6,
     "'identity' stands for a whole T matrix, not for data after 'start:'"),
    (BASE.replace("start: uniform\n", "") + BODY, 11,
     "missing 'start:' before the first entry (the header needs 'agents:', 'discount:', "
     "'values:', 'states:', 'start:', 'actions:', 'observations:')"),
    (BASE + BODY + "states: 3\n", 15, "'states:' belongs to the header, before the first T/O/R entry"),
])
def test_header_errors(text, line, detail):
    assert failure(text) == (line, detail)


def test_header_forms():
    text = header_with("start: uniform", "start include: s2 0")
    assert dpomdp.parse_dpomdp(text).b0.tolist() == [0.5, 0.5]
    m = dpomdp.parse_dpomdp(header_with("start: uniform", "start exclude:\n1"))
    assert m.b0.tolist() == [1.0, 0.0]
    m = dpomdp.parse_dpomdp(header_with("actions:\ngo stay\n2\n", "actions: go stay\n2\n"))
    assert m.action_names == (("go", "stay"), ("a0", "a1"))
    m = dpomdp.parse_dpomdp(header_with("agents: 2", "agents: x-1 y_2"))
    assert m.agent_names == ("x-1", "y_2") and m.discount == 0.95
    assert m.obs_names == (("o0", "o1"), ("o0", "o1")) and m.state_names == ("s1", "s2")
    m = dpomdp.parse_dpomdp(BASE.replace("states: s1 s2", "states: 3").replace(
        "start: uniform", "start: s2") + BODY)
    assert m.state_names == ("s0", "s1", "s2") and m.b0.tolist() == [0, 0, 1]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = dpomdp.parse_dpomdp(header_with("start: uniform", "start: 9"), validate=False)
    assert m.b0.tolist() == [0, 0]  # skipped: left to validation
    m = dpomdp.parse_dpomdp(header_with("start: uniform", "start:\n0.2\n0.8"))
    assert m.b0.tolist() == [0.2, 0.8] and m.b0.dtype == np.float64


def body_with(extra):
    """BASE + BODY + ``extra``; the line of ``extra``'s first line is 15."""
    return BASE + BODY + extra


@pytest.mark.parametrize(("extra", "line", "detail"), [
    ("T: 0.5\n", 15, "expected 'T: ' followed by 1 to 3 fields (joint action, start state, end "
     "state), each ending in ':', got 'T: 0.5'"),
    ("R: * : 2\n", 15, "expected 'R: ' followed by 2 to 4 fields (joint action, start state, end "
     "state, joint observation), each ending in ':', got 'R: * : 2'"),
    ("O: * : * : * : * : 1\n", 15, "expected 'O: ' followed by 1 to 3 fields (joint action, end "
     "state, joint observation), each ending in ':', got 'O: * : * : * : * : 1'"),
    ("T: * : s3 : 1\n", 15, "unknown state 's3' (states: s1, s2) in 'T: * : s3 :'"),
    ("T: * : s1 s2 : * : 1\n", 15,
     "expected one state (a name, an index or '*'), got 's1 s2' in 'T: * : s1 s2 : * :'"),
    ("T: * : ? : * : 1\n", 15,
     "expected a state (a name, an index or '*'), got '?' in 'T: * : ? : * :'"),
    ("T: 7 : * : * : 1\n", 15, "joint action index 7 is out of range (4 joint actions, 0..3) in "
     "'T: 7 : * : * :' (load with --no-validate to skip such entries)"),
    ("T: * : 0 : 2 : 1\n", 15, "state index 2 is out of range (2 states, 0..1) in "
     "'T: * : 0 : 2 :' (load with --no-validate to skip such entries)"),
    ("T: * : * : * : -0.25\n", 15, "probability -0.25 after 'T: * : * : * :' is negative"),
    ("O: * : * :\n0 -0.5 1 0.5\n", 16,  # the first negative number, not a zero before it
     "probability -0.5 after 'O: * : * :' is negative"),
    ("T: * : * : * :\n", 15, "expected a probability after 'T: * : * : * :'"),
    ("R: * : * : * : -0.25\n", None, None),  # a negative reward is fine
    ("T: * :\n", 15, "expected a 2 x 2 matrix (a row per start state, a column per end "
     "state) after 'T: * :'"),
    ("T: * : * :\n", 15, "expected 2 numbers (one per end state) after 'T: * : * :'"),
    ("O: * :\n", 15, "expected a 2 x 4 matrix (a row per end state, a column per joint "
     "observation) after 'O: * :'"),
    ("O: * : * :\n0.5 0.5\n", 16, "expected 4 numbers (one per joint observation) after "
     "'O: * : * :', got 2 numbers"),
    ("R: * : * : * :\n1 2 3\n", 16, "expected 4 numbers (one per joint observation) after "
     "'R: * : * : * :', got 3 numbers"),
    ("R: * : * :\n1\n", 16, "expected a 2 x 4 matrix (a row per end state, a column per joint "
     "observation) after 'R: * : * :', got 1 number"),
    ("T: * :\n1 0 0\n1\n", 16, "expected a row of 2 numbers in the 2 x 2 matrix after "
     "'T: * :', got 3"),
    ("T: * : * : * : 0.5 0.5\n", 15, "expected a probability after 'T: * : * : * :', got 2 "
     "numbers"),
    ("T: * : * : 1\n0.5\n", 16, "expected a new 'key:' line such as 'T:', got '0.5' (keys are "
     "case-sensitive; 'T: * : * :' has its data on line 15)"),
    ("O: * : * :\nidentity\n", 16,
     "'identity' stands for a whole T matrix, not for data after 'O: * : * :'"),
    ("T: * : * : *:\nidentity\n", 16,
     "'identity' stands for a whole T matrix, not for data after 'T: * : * : * :'"),
    ("R: * : * :\nuniform\n", 16,
     "'uniform' stands for a distribution, not for a reward after 'R: * : * :'"),
    ("T: * : * : * :\nuniform\n", 16,
     "'uniform' stands for a distribution, not for a probability after 'T: * : * : * :'"),
    ("O: * : * :\n0.25 x 0.25 0.25\n", 16, "expected a probability after 'O: * : * :', got 'x'"),
    ("T: stay : * : * : 1\n", 15, "expected a joint action: a joint index, '*', or 2 individual "
     "actions (one per agent), got 'stay' in 'T: stay : * : * :'"),
])
def test_entry_errors(extra, line, detail):
    if detail is None:
        dpomdp.parse_dpomdp(body_with(extra), "m.dpomdp")
        return
    assert failure(body_with(extra)) == (line, detail)


def test_entry_data_forms():
    m = dpomdp.parse_dpomdp(body_with(
        "T: go * : s1 :\n0.25 0.75\nT: stay * :\n0.5\n0.5\n0 1\n"  # a wrapped matrix
        "O: 0 : s2 :\n0.1 0.2 0.3 0.4\nR: 3 : s2 : 5\nR: * : s1 :\n1 2 3 4\n5 6 7 8\n"
        "T: 3 : s2 : s1 :\n0.125\nT: 3 : s2 : s2 :\n0.875\n"
        ), "m.dpomdp")
    np.testing.assert_allclose(m.T[0, 0], [0.25, 0.75])
    np.testing.assert_allclose(m.T[:, 2], [[0.5, 0.5], [0, 1]])
    np.testing.assert_allclose(m.T[:, 3], [[0.5, 0.5], [0.125, 0.875]])  # then entries
    np.testing.assert_allclose(m.T[:, 1], [[0.25, 0.75], [0.5, 0.5]])
    np.testing.assert_allclose(m.O[0, 1], [0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(m.O[1, 0], [0.25] * 4)
    assert m.R[1, 3] == 5  # one reward for every end state and observation
    # R(s1, a) from the matrix: sum_{s', o} T O R
    for a in range(4):
        want = sum(m.T[0, a, s2] * m.O[a, s2, o] * (1 + 4 * s2 + o)
                   for s2 in range(2) for o in range(4))
        assert m.R[0, a] == pytest.approx(want)
    assert m.R[1, 0] == 1


def test_identity_for_a_whole_t_matrix():
    m = dpomdp.parse_dpomdp(body_with("T: 2 :\nidentity\nT: 1 : identity\n"), "m.dpomdp")
    np.testing.assert_array_equal(m.T[:, 2], np.eye(2))
    np.testing.assert_array_equal(m.T[:, 1], np.eye(2))
    np.testing.assert_array_equal(m.T[:, 0], [[0.5, 0.5], [0.5, 0.5]])


def test_uniform_fills_the_missing_axes_with_one_over_the_last():
    m = dpomdp.parse_dpomdp(body_with("O: 1 : uniform\nO: 2 : s1 : uniform\n"), "m.dpomdp")
    np.testing.assert_array_equal(m.O[1], np.full((2, 4), 0.25))
    np.testing.assert_array_equal(m.O[2], np.full((2, 4), 0.25))


# --- warnings, and the package's functions -----------------------------------------------------

UNDER_MUTMUT = "MUTANT_UNDER_TEST" in os.environ  # its trampoline adds a frame to each call


CALLS = {}  # the file and line of the last call to the reader made by ``caught``


def at_caller(w):
    """A warning points at the line that called the reader (``stacklevel``)."""
    return UNDER_MUTMUT or (w.filename, w.lineno) == CALLS["parse"]


def caught(text, validate=False, path="m.dpomdp"):
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        CALLS["parse"] = (__file__, sys._getframe().f_lineno + 1)
        model = dpomdp.parse_dpomdp(text, path, validate=validate)
    return model, got


def test_repeated_entries_with_another_value_warn_once_with_the_count():
    _, got = caught(body_with("T: 0 : s1 : s1 : 0.25\nT: 0 : s1 : s1 : 0.75\n"
                              "R: * : * : 1\nR: *  : * : 2\nT: 0 : s1 : s1 : 0.75\n"))
    (w,) = got
    assert str(w.message) == ("m.dpomdp:16: 'T: 0 : s1 : s1 :' repeats line 15 with a different "
                              "value; the later line wins, but this looks like a typo (2 such lines)")
    assert at_caller(w)
    _, got = caught(body_with("T: 0 : s1 : s1 : 0.5\nT: 0 : s1 : s1 : 0.25\n"))
    assert [str(w.message) for w in got] == [
        "m.dpomdp:16: 'T: 0 : s1 : s1 :' repeats line 15 with a different value; the later line "
        "wins, but this looks like a typo"]
    _, got = caught(body_with("O: * : uniform\nT: 1 : s2 :\n0.5 0.5\nT: 1 : s2 :\n0.5 0.5\n"))
    assert got == []  # the same value again: no warning


def test_a_model_without_rewards_warns():
    _, got = caught(BASE + "T: * : uniform\nO: * : uniform\n# end\n")
    (w,) = got
    assert str(w.message) == ("m.dpomdp:13: the model has no 'R:' line, so every reward is 0 and "
                              "every controller is worth 0 (add 'R:' entries)")
    assert at_caller(w)


def test_skipped_entries_warn_once_with_the_count_and_the_first():
    m, got = caught(body_with("T: 9 : * : * : 1\nO: * : 5 : * : 1\nT: * : 0 : 0 : 1\n"))
    (w,) = got
    assert str(w.message) == ("m.dpomdp: skipped 2 entries with out-of-range indices (first on "
                              "line 15: joint action index 9 is out of range (4 joint actions, "
                              "0..3))")
    assert at_caller(w)
    assert (m.T[0, :, 0] == 1).all() and (m.O[:, 1] == 0.25).all()  # the skipped ones: no trace


def test_out_of_range_with_bad_data_is_still_a_data_error():
    # the skip happens after the data are read: broken data are reported either way
    text = body_with("T: 9 : * : * : x\n")
    assert failure(text, strict=False) == (
        15, "expected a probability after 'T: 9 : * : * :', got 'x'")
    assert failure(text)[1].startswith("joint action index 9 is out of range")


def test_rows_near_one_warn_without_validation_and_fail_with_it():
    text = body_with("T: 0 : s1 :\n0.5 0.49\n")
    m, got = caught(text)
    assert len(got) == 1 and "sums to 0.99" in str(got[0].message) and at_caller(got[0])
    with pytest.raises(ValidationError, match="sums to 0.99"):
        dpomdp.parse_dpomdp(text)
    assert m.source == "m.dpomdp" and m.name == "m"


def test_cost_negates_the_reduced_reward():
    body = BASE + "T: * : uniform\nO: * : uniform\nR: * : * :\n1 2 3 4\n5 6 7 8\n"
    reward = dpomdp.parse_dpomdp(body).R
    cost = dpomdp.parse_dpomdp(body.replace("values: reward", "values: cost")).R
    np.testing.assert_allclose(reward, np.full((2, 4), 0.5 * 2.5 + 0.5 * 6.5))
    np.testing.assert_array_equal(cost, -reward)


def test_parse_names_the_model_and_takes_bytes():
    text = body_with("")
    assert dpomdp.parse_dpomdp(text).name == "dpomdp"
    assert dpomdp.parse_dpomdp(text).source == "<string>"
    assert dpomdp.parse_dpomdp(text, "dir/some.model.dpomdp").name == "some.model"
    assert dpomdp.parse_dpomdp(text, "x.dpomdp", name="given").name == "given"
    for raw in (text.encode(), bytearray(b"\xef\xbb\xbf" + text.encode())):
        m = dpomdp.parse_dpomdp(raw)
        assert m.state_names == ("s1", "s2") and m.name == "dpomdp"
    latin = text.replace("s1 s2", "s1 s\xe9").encode("latin-1")
    with pytest.raises(ParseError, match="expected a number of states or a list"):
        dpomdp.parse_dpomdp(latin)


def test_load_names_the_model_after_the_file(tmp_path):
    path = tmp_path / "my-model.dpomdp"
    path.write_bytes(body_with("T: 0 : s1 :\n0.5 0.49\n").encode())
    with pytest.raises(ValidationError, match="sums to 0.99"):
        dpomdp.load_dpomdp(path)
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        m = dpomdp.load_dpomdp(str(path), validate=False)
    assert m.name == "my-model" and m.source == str(path) and len(got) == 1
    with pytest.raises(ParseError) as err:
        dpomdp.load_dpomdp(tmp_path / "none.dpomdp")
    assert str(err.value) == f"{tmp_path / 'none.dpomdp'}: cannot read the file: No such file or directory"
    with pytest.raises(ParseError) as err:
        dpomdp.load_dpomdp("bad\x00name")  # ValueError: no strerror
    assert str(err.value) == "bad\x00name: cannot read the file: embedded null byte"


def test_load_names_a_file_called_like_the_string_placeholder(monkeypatch, tmp_path):
    (tmp_path / "<string>").write_text(body_with(""))
    monkeypatch.chdir(tmp_path)
    m = dpomdp.load_dpomdp("<string>")
    assert m.name == "<string>" and m.source == "<string>"


def test_builtin_problems_and_problem_path(monkeypatch, tmp_path):
    names = dpomdp.builtin_problems()
    assert names == sorted(names, key=str.lower) and "dectiger" in names and "Mars" in names
    assert names.index("boxPushingUAI07") < names.index("dectiger") < names.index("Mars")
    for n in ("c", "A", "b", "B", "xY", "Xy"):
        (tmp_path / f"{n}{dpomdp.SUFFIX}").write_text("")
    (tmp_path / "d.txt").write_text("")
    monkeypatch.setattr(dpomdp, "DATA_DIR", tmp_path)
    got = dpomdp.builtin_problems()  # case-blind order (b and B in the directory's order)
    assert [n.lower() for n in got] == ["a", "b", "b", "c", "xy", "xy"]
    assert sorted(got) == sorted(["A", "b", "B", "c", "xY", "Xy"])
    with pytest.raises(ParseError, match="no shipped problem named 'XY'"):
        dpomdp.problem_path("XY")  # two matches in another case: ambiguous
    assert dpomdp.problem_path("a") == tmp_path / "A.dpomdp"  # the only match, any case
    assert dpomdp.problem_path("b.dpomdp") == tmp_path / "b.dpomdp"  # an exact match first
    assert dpomdp.problem_path("B") == tmp_path / "B.dpomdp"
    with pytest.raises(ParseError) as err:
        dpomdp.problem_path("C.dpomdp.dpomdp")
    assert str(err.value).startswith("no file and no shipped problem named 'C.dpomdp.dpomdp'")
    assert dpomdp.problem_path("C") == tmp_path / "c.dpomdp"
    mine = tmp_path / "d.txt"
    assert dpomdp.problem_path(str(mine)) == mine
    with pytest.raises(ParseError) as err:
        dpomdp.problem_path(str(tmp_path))  # a directory is not a file
    assert str(err.value).endswith("shipped problems: " + ", ".join(dpomdp.builtin_problems()))


def test_assign_through_every_kind_of_selector():
    rng = np.random.default_rng(4)
    for _ in range(30):
        shape = (3, 4, 2)
        sels, index = [], []
        for dim in shape:
            r = rng.integers(3)
            if r == 0:
                sels.append(ALL)
                index.append(range(dim))
            elif r == 1:
                i = int(rng.integers(dim))
                sels.append(i)
                index.append([i])
            else:
                arr = np.unique(rng.integers(0, dim, size=2))
                sels.append(arr)
                index.append(arr.tolist())
        table, want = np.zeros(shape), np.zeros(shape)
        assign(table, sels, 7.0)
        for ix in itertools.product(*index):
            want[ix] = 7.0
        np.testing.assert_array_equal(table, want)
    # a value for the trailing axes, and fewer selectors than axes
    table = np.zeros((2, 3, 2))
    assign(table, [np.array([0, 1]), 2], [5.0, 6.0])
    np.testing.assert_array_equal(table[:, 2], [[5, 6], [5, 6]])
    assert table.sum() == 22


def test_the_size_limits_are_checked_at_their_bounds(monkeypatch):
    from stratagem.domains.dpomdp import reader

    text = BASE + BODY  # 2 states, 4 joint actions, 4 joint observations: T and O have 16 and 32
    monkeypatch.setattr(reader, "MAX_JOINT", 4)
    monkeypatch.setattr(reader, "MAX_TABLE_ENTRIES", 32)
    dpomdp.parse_dpomdp(text)  # at the limits: fine
    monkeypatch.setattr(reader, "MAX_TABLE_ENTRIES", 31)
    assert failure(text) == (12, "the model is too large: O would have 32 entries, more than "
                                 "MAX_TABLE_ENTRIES = 31 (stratagem.domains.dpomdp)")
    monkeypatch.setattr(reader, "MAX_TABLE_ENTRIES", 15)
    assert failure(text)[1].startswith("the model is too large: T would have 16 entries")
    monkeypatch.setattr(reader, "MAX_TABLE_ENTRIES", 2**25)
    monkeypatch.setattr(reader, "MAX_JOINT", 3)
    assert failure(text) == (12, "the model is too large: 4 joint actions, more than "
                                 "MAX_JOINT = 3 (stratagem.domains.dpomdp)")
    monkeypatch.setattr(reader, "MAX_JOINT", 4)
    more = text.replace("observations:\n2\n2", "observations:\n2\n3")
    assert failure(more)[1] == ("the model is too large: 6 joint observations, more than "
                                "MAX_JOINT = 4 (stratagem.domains.dpomdp)")
    monkeypatch.setattr(reader, "MAX_NAMES", 3)
    assert failure(text.replace("states: s1 s2", "states: a b c d"))[1] == "more than 3 states"
    dpomdp.parse_dpomdp(text.replace("states: s1 s2", "states: 3").replace(
        "start: uniform", "start: 2"))  # a count at the limit


def test_a_reward_for_one_end_state_and_observation_is_reduced_under_t_and_o():
    # only action 0 has a reward that depends on s' and o; action 1's is one constant
    text = BASE + ("T: * : s1 :\n0.25 0.75\nT: * : s2 :\n1 0\nO: * : * :\n0.1 0.2 0.3 0.4\n"
                   "R: * : * : 1\nR: 0 : s1 : s2 : 1 : 11\nR: 1 : * : * : 3\n"
                   "R: 2 : s2 : * :\n1 2 3 4\n")
    m = dpomdp.parse_dpomdp(text)
    # R(s1, 0) = 1 + T(s2 | s1) O(1 | s2) (11 - 1); R(s2, 2) = sum_o O(o) (1 + o)
    np.testing.assert_allclose(m.R, [[1 + 0.75 * 0.2 * 10, 3, 1, 1], [1, 3, 3.0, 1]])


def test_a_one_state_one_observation_model_keeps_a_constant_reward():
    text = ("agents: 1\ndiscount: 1\nvalues: reward\nstates: 1\nstart: 0\nactions:\n2\n"
            "observations:\n1\nT: * : identity\nO: * : uniform\nR: 0 : 0 : 0 : 0 : 5\n"
            "R: 1 : 0 : * : 2\n")
    np.testing.assert_array_equal(dpomdp.parse_dpomdp(text).R, [[5, 2]])


def test_start_forms_with_three_states_and_skipped_states():
    three = BASE.replace("states: s1 s2", "states: s1 s2 s3")
    body = "T: * : uniform\nO: * : uniform\nR: * : * : 1\n"
    m = dpomdp.parse_dpomdp(three.replace("start: uniform", "start exclude: s2") + body)
    np.testing.assert_allclose(m.b0, [0.5, 0, 0.5])
    m = dpomdp.parse_dpomdp(three.replace("start: uniform", "start include: s3 s1") + body)
    np.testing.assert_allclose(m.b0, [0.5, 0, 0.5])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = dpomdp.parse_dpomdp(three.replace("start: uniform", "start include: 7") + body,
                                validate=False)  # only a skipped state: nothing to start in
    np.testing.assert_array_equal(m.b0, [0, 0, 0])


def test_exactly_max_names_names_are_allowed(monkeypatch):
    from stratagem.domains.dpomdp import reader

    monkeypatch.setattr(reader, "MAX_NAMES", 3)
    text = BASE.replace("states: s1 s2", "states: a b c") + BODY
    assert dpomdp.parse_dpomdp(text).state_names == ("a", "b", "c")
