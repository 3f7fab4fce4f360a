"""The .dpomdp reader (DESIGN.md §6): every benchmark file, hand-checked values, broken input."""

from __future__ import annotations

import random
import warnings
from pathlib import Path

import numpy as np
import pytest

from stratagem.domains.dpomdp import (
    DATA_DIR,
    IndexRangeError,
    builtin_problems,
    load_dpomdp,
    parse_dpomdp,
    problem_path,
)
from stratagem.errors import ParseError, ValidationError

SHARED = Path(__file__).resolve().parents[2] / "shared" / "problems" / "dpomdp"

# file -> (agents, states, actions per agent, observations per agent, discount), as in the README
TABLE = {
    "dectiger": (2, 2, (3, 3), (2, 2), 1.0),
    "dectiger_skewed": (2, 2, (3, 3), (2, 2), 1.0),
    "broadcastChannel": (2, 4, (2, 2), (2, 2), 1.0),
    "mabc": (2, 4, (2, 2), (2, 2), 1.0),
    "recycling": (2, 4, (3, 3), (2, 2), 0.9),
    "GridSmall": (2, 16, (5, 5), (2, 2), 0.9),
    "2generals": (2, 2, (2, 2), (2, 2), 1.0),
    "prisoners": (2, 1, (2, 2), (2, 2), 1.0),
    "relay4": (2, 4, (3, 3), (3, 3), 0.95),
    "boxPushingUAI07": (2, 100, (4, 4), (5, 5), 1.0),
    "Mars": (2, 256, (6, 6), (8, 8), 1.0),
    "Grid3x3corners": (2, 81, (5, 5), (9, 9), 1.0),
    "wirelessWithOverhead": (2, 64, (2, 2), (6, 6), 0.9),
    "wirelessDelay": (2, 64, (2, 2), (6, 6), 0.9),
}

needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason="shared/problems not present")


def _check_counts(model, name: str) -> None:
    agents, states, actions, obs, discount = TABLE[name]
    assert (model.n_agents, model.n_states, model.n_actions, model.n_obs) == (
        agents, states, actions, obs)
    assert model.discount == discount
    ja, jo = int(np.prod(actions)), int(np.prod(obs))
    assert model.T.shape == (states, ja, states)
    assert model.O.shape == (ja, states, jo)
    assert model.R.shape == (states, ja)
    assert model.b0.shape == (states,)


def _same_model(a, b) -> None:
    for key in ("T", "O", "R", "b0"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert (a.state_names, a.action_names, a.obs_names, a.discount) == (
        b.state_names, b.action_names, b.obs_names, b.discount)


# --- the benchmark files ------------------------------------------------------------------


@needs_shared
@pytest.mark.parametrize("name", sorted(TABLE))
def test_every_shared_file_parses_and_validates(name):
    model = load_dpomdp(SHARED / f"{name}.dpomdp")  # validate=True: rows sum to one
    _check_counts(model, name)
    assert model.name == name and model.source == str(SHARED / f"{name}.dpomdp")


@pytest.mark.parametrize("name", sorted(TABLE))
def test_every_shipped_copy_parses(name):
    model = load_dpomdp(problem_path(name))
    _check_counts(model, name)


@needs_shared
def test_shipped_copies_are_the_shared_files():
    shared = sorted(p.name for p in SHARED.glob("*.dpomdp"))
    assert sorted(f"{n}.dpomdp" for n in builtin_problems()) == shared
    assert set(TABLE) | {"example"} == set(builtin_problems())
    for name in shared:
        assert (DATA_DIR / name).read_bytes() == (SHARED / name).read_bytes(), name
    assert (DATA_DIR / "README.md").is_file()


def test_problem_path_resolves_names_paths_and_refuses_unknown(tmp_path):
    assert problem_path("dectiger") == DATA_DIR / "dectiger.dpomdp"
    assert problem_path("dectiger.dpomdp") == DATA_DIR / "dectiger.dpomdp"
    assert problem_path("mars") == DATA_DIR / "Mars.dpomdp"  # case-insensitive when unique
    mine = tmp_path / "mine.dpomdp"
    mine.write_text("")
    assert problem_path(str(mine)) == mine
    with pytest.raises(ParseError, match="shipped problems: .*dectiger.*Mars"):
        problem_path("no-such-problem")


# --- hand-checked values ------------------------------------------------------------------


def test_dectiger_values_match_the_file():
    m = load_dpomdp(problem_path("dectiger"))
    listen, left, right = 0, 1, 2
    ja = {(a, b): a * 3 + b for a in range(3) for b in range(3)}  # last agent fastest
    assert m.agent_names == ("agent0", "agent1")
    assert m.state_names == ("tiger-left", "tiger-right")
    assert m.action_names == (("listen", "open-left", "open-right"),) * 2
    assert m.obs_names == (("hear-left", "hear-right"),) * 2
    np.testing.assert_array_equal(m.b0, [0.5, 0.5])
    np.testing.assert_array_equal(m.T[:, ja[listen, listen], :], np.eye(2))
    for a in range(1, 9):
        np.testing.assert_array_equal(m.T[:, a, :], np.full((2, 2), 0.5))
    # each agent hears the tiger right with 0.85, independently: joint 0.85 * 0.85
    assert m.O[ja[listen, listen], 0, 0] == pytest.approx(0.85 * 0.85) == 0.7225
    np.testing.assert_allclose(m.O[0, 0], [0.7225, 0.1275, 0.1275, 0.0225])
    np.testing.assert_allclose(m.O[0, 1], [0.0225, 0.1275, 0.1275, 0.7225])
    np.testing.assert_array_equal(m.O[ja[left, right]], np.full((2, 4), 0.25))
    tl, tr = 0, 1
    assert (m.R[:, ja[listen, listen]] == -2).all()
    assert m.R[tl, ja[left, left]] == -50 and m.R[tr, ja[left, left]] == 20
    assert m.R[tr, ja[right, right]] == -50 and m.R[tl, ja[right, right]] == 20
    assert m.R[tl, ja[left, right]] == -100 == m.R[tr, ja[right, left]]
    assert m.R[tl, ja[left, listen]] == -101 and m.R[tr, ja[left, listen]] == 9
    assert m.R[tl, ja[listen, right]] == 9 and m.R[tr, ja[listen, right]] == -101


def test_skewed_start_vector():
    np.testing.assert_array_equal(load_dpomdp(problem_path("dectiger_skewed")).b0, [0.8, 0.2])


def test_broadcast_channel_one_line_start_and_mabc_is_the_same_problem():
    plain = load_dpomdp(problem_path("broadcastChannel"))
    quoted = load_dpomdp(problem_path("mabc"))  # "S00", "*", values: "reward", R: ja : s : r
    np.testing.assert_array_equal(plain.b0, [0, 0, 0, 1])  # start: S11
    assert plain.state_names == quoted.state_names == ("S00", "S01", "S10", "S11")
    _same_model(plain, quoted)


def test_relay4_start_include():
    m = load_dpomdp(problem_path("relay4"))
    np.testing.assert_array_equal(m.b0, [0, 0, 0, 1])  # start include: l2_r2
    assert m.discount == 0.95


def test_recycling_discount_and_generated_observation_names():
    m = load_dpomdp(problem_path("recycling"))
    assert m.discount == 0.9
    assert m.state_names == ("s0", "s1", "s2", "s3")
    assert m.obs_names == (("o0", "o1"),) * 2


def test_gridsmall_rewards_on_reaching_a_corner_are_reduced_under_t():
    m = load_dpomdp(problem_path("GridSmall"))  # R: * : * : <corner> : * : 1.0
    np.testing.assert_allclose(m.R, m.T[:, :, [0, 5, 10, 15]].sum(axis=2))


def test_example_fails_validation_and_loads_without_it():
    path = problem_path("example")
    with pytest.raises(ValidationError, match="--no-validate") as info:
        load_dpomdp(path)
    # its first problem: 'T: 1 2 :' names action 2 of an agent with two actions
    first = path.read_text().split("\n").index("T: 1 2 :") + 1
    assert isinstance(info.value, IndexRangeError) and info.value.line == first
    with pytest.warns(UserWarning, match="skipped 5 entries"):
        m = load_dpomdp(path, validate=False)
    assert m.agent_names == ("agent0", "agent1")
    assert m.action_names == (("agent1-a1", "a12", "a13"), ("a0", "a1"))
    assert m.obs_names == (("o0", "o1"), ("hear-left", "hear-right"))
    np.testing.assert_array_equal(m.b0, [1, 0])  # start exclude: s2
    np.testing.assert_allclose(m.T[0, 0], [0.11111, 0.88888])  # T: 0 0 : 0 :
    np.testing.assert_allclose(m.T[0, 1], [0.123, 0.876])  # T: 1 : 0 :
    np.testing.assert_array_equal(m.T[:, 2, :], np.eye(2))  # T: 2 : identity
    np.testing.assert_allclose(m.T[:, 3, :], [[0.2222, 0.2233], [0.2244, 0.2255]])
    np.testing.assert_allclose(m.O[3, 1], [0.1, 0.1, 0.1, 0.6])  # O: a12 1 : s2 :
    np.testing.assert_allclose(m.O[2, 1], [0.25, 0.0225, 0.25, 0.0225])  # * hear-right
    # R(s2, (agent1-a1, a0)) only comes from the 'R: * : s2 :' matrix, so it is reduced:
    # T = (0.5, 0.5) and O = 0.9 everywhere there, so 0.45 * (sum row 1 + sum row 2)
    assert m.R[1, 0] == pytest.approx(0.45 * (4.3 + 34.2 + 253 + 12 + 5.3 + 2352 + 2.3 + 1.2))
    assert m.R[1, 5] == 9 and m.R[0, 2] == -100 and m.R[1, 2] == -2
    with pytest.raises(ValidationError, match="sums to .* expected 1 .*--no-validate"):
        m.validate()


# --- inline models: every construct -------------------------------------------------------

HEADER = """\
agents: 2
discount: 0.95
values: {values}
states: s1 s2
start:
0.25 0.75
actions:
go stay
2
observations:
2
2
"""


def _model(body: str, values: str = "reward", validate: bool = False):
    return parse_dpomdp(HEADER.format(values=values) + body, "inline.dpomdp", validate=validate)


def test_wildcards_joint_indices_and_overwrite_order():
    # joint actions: (go, a0)=0, (go, a1)=1, (stay, a0)=2, (stay, a1)=3
    m = _model("""\
T: * :
uniform
T: go * : s1 :
0.0 1.0
T: 1 : s1 :
1.0 0.0
T: stay a1 :
identity
T: * a0 : s2 : s2 : 1
T: * a0 : s2 : s1 : 0
O: * :
uniform
O: go * : s2 : 1 * : 0.0
O: * : * : 0 0 : 0.9
O: 3 : * : 1 : 0.6
R: * : * : * : * : -1
R: stay * : s2 : * : * : 5
R: * a1 : * : * : * : 2
""")
    t = m.T
    np.testing.assert_array_equal(t[0], [[0, 1], [1, 0], [0.5, 0.5], [1, 0]])
    np.testing.assert_array_equal(t[1], [[0, 1], [0.5, 0.5], [0, 1], [0, 1]])
    np.testing.assert_allclose(m.O[0, 0], [0.9, 0.25, 0.25, 0.25])
    np.testing.assert_allclose(m.O[1, 1], [0.9, 0.25, 0, 0])  # 1 * -> joint 2, 3
    np.testing.assert_allclose(m.O[3, 0], [0.9, 0.6, 0.25, 0.25])  # joint index 1
    np.testing.assert_array_equal(m.R, [[-1, 2, -1, 2], [-1, 2, 5, 2]])
    np.testing.assert_array_equal(m.b0, [0.25, 0.75])


def test_cost_negates_rewards():
    body = "T: * :\nidentity\nO: * :\nuniform\nR: * : * : * : * : 3\nR: go * : s2 : * : * : -1\n"
    reward = _model(body, values="reward").R
    cost = _model(body, values="cost").R
    np.testing.assert_array_equal(reward, [[3, 3, 3, 3], [-1, -1, 3, 3]])
    np.testing.assert_array_equal(cost, -reward)


def test_reward_of_end_state_and_observation_is_reduced_by_hand():
    text = """\
agents: 1
discount: 1
values: reward
states: a b
start: a
actions:
go
observations:
x y
T: go : a :
0.25 0.75
T: go : b :
1 0
O: go : * : x : 0.6
O: go : * : y : 0.4
R: go : * : * : * : 1
R: go : a : b : y : 11
R: go : b : a :
2 3
"""
    m = parse_dpomdp(text)
    # R(a) = 0.25 * 1 + 0.75 * (0.6 * 1 + 0.4 * 11);  R(b) = 1.0 * (0.6 * 2 + 0.4 * 3)
    np.testing.assert_allclose(m.R[:, 0], [0.25 + 0.75 * 5.0, 2.4])
    # a later R(s, a) entry overwrites the dependence on s' and o again
    m = parse_dpomdp(text + "R: go : b : * : * : 7\n")
    np.testing.assert_allclose(m.R[:, 0], [4.0, 7.0])
    assert m.agent_names == ("agent0",) and m.action_names == (("go",),)
    np.testing.assert_array_equal(m.b0, [1, 0])


def test_a_reward_constant_in_end_state_and_observation_is_kept_even_if_t_is_empty():
    m = _model("R: * : s1 : 4\nR: * : s2 : * : 6\n")  # no T or O at all: validate=False
    np.testing.assert_array_equal(m.R, [[4] * 4, [6] * 4])


@pytest.mark.parametrize(
    "start, b0",
    [
        ("start:\nuniform", [0.5, 0.5]),
        ("start: uniform", [0.5, 0.5]),
        ("start: s2", [0, 1]),
        ('start: "s2"', [0, 1]),
        ("start: 0", [1, 0]),
        ("start:\n0.3 0.7", [0.3, 0.7]),
        ("start: 0.3 0.7", [0.3, 0.7]),
        ("start include: 1 s1", [0.5, 0.5]),
        ("start include: s2", [0, 1]),
        ("start exclude: 0", [0, 1]),
    ],
)
def test_start_forms(start, b0):
    text = HEADER.format(values="reward").replace("start:\n0.25 0.75", start)
    np.testing.assert_allclose(parse_dpomdp(text, validate=False).b0, b0)


def test_named_agents_crlf_comments_and_blank_lines():
    text = (
        "# a comment\r\nagents: alice bob\r\n\r\ndiscount: 1 # trailing comment\r\n"
        "values: reward\r\nstates: 1\r\nstart: 0\r\nactions:\r\n1\r\n1\r\n"
        "observations:\r\n1\r\n1\r\n  T: * :   \r\nuniform\r\n\r\nO: * : * : * : 1\r\n"
    )
    m = parse_dpomdp(text)
    assert m.agent_names == ("alice", "bob") and m.state_names == ("s0",)
    assert m.action_names == (("a0",), ("a0",)) and m.R.shape == (1, 1)


def test_out_of_range_index_is_a_parse_error_or_a_skip():
    body = "T: * :\nidentity\nO: * :\nuniform\nT: 4 : s1 : s2 : 0.5\n"
    with pytest.raises(ParseError, match="joint action index 4 is out of range") as info:
        _model(body, validate=True)
    assert info.value.line == HEADER.count("\n") + 5
    with pytest.warns(UserWarning, match="skipped 1 entries"):
        m = _model(body)
    np.testing.assert_array_equal(m.T[:, 0, :], np.eye(2))


# --- broken input ------------------------------------------------------------------------

DECTIGER = (Path(DATA_DIR) / "dectiger.dpomdp").read_text()
DECTIGER_LINES = DECTIGER.split("\n")
FIRST_T = DECTIGER_LINES.index("T: * :") + 1  # 1-based line of the first entry
DECTIGER_STATES = "states: tiger-left tiger-right     "


def _replace(old: str, new: str) -> tuple[str, int]:
    """dectiger with the line ``old`` replaced by ``new``, and that line's number."""
    i = DECTIGER_LINES.index(old)
    return "\n".join(DECTIGER_LINES[:i] + [new] + DECTIGER_LINES[i + 1 :]), i + 1


def _append(extra: str) -> tuple[str, int]:
    """dectiger with ``extra`` appended, and the number of its first line."""
    base = DECTIGER.rstrip("\n")
    return base + "\n" + extra + "\n", base.count("\n") + 2


BROKEN = {
    "not a number": (
        _append("T: listen listen : tiger-left : tiger-left : abc"),
        r"expected a probability after 'T: listen listen : tiger-left : tiger-left :', got 'abc'",
    ),
    "unknown state": (_append("T: * : tiger-middle : * : 0.5"), r"unknown state 'tiger-middle'"),
    "unknown action": (
        _append("O: listen jump : * : * : 0.5"), r"unknown action 'jump' of agent1 .*listen"),
    "vector too long": (
        (_append("T: * : tiger-left :\n0.5 0.25 0.25")[0], _append("")[1] + 1),
        r"expected 2 numbers \(one per end state\) after 'T: \* : tiger-left :', got 3",
    ),
    "matrix row too short": (
        (_append("O: * :\n0.25 0.25 0.25 0.25\n0.5 0.5")[0], _append("")[1] + 2),
        r"expected a row of 4 numbers in the 2 x 4 matrix",
    ),
    "missing header key": (
        (_replace("discount: 1 ", "#")[0], FIRST_T), r"missing 'discount:' before the first entry"),
    "action index out of range": (
        _append("T: 0 5 : 0 : 0 : 1"), r"action index 5 of agent1 is out of range"),
    "state index out of range": (
        _append("R: * : 2 : * : * : 1"), r"state index 2 is out of range \(2 states"),
    "nan": (_append("R: * : * : * : * : nan"), r"expected a reward .* got 'nan'"),
    "infinite": (_append("R: * : * : * : * : 1e999"), r"reward '1e999' .* is not finite"),
    "negative probability": (_append("O: * : * : * : -0.5"), r"probability -0.5 .* is negative"),
    "too many fields": (_append("T: * : * : * : * : 0.5"), r"followed by 1 to 3 fields"),
    "one action for two agents": (
        _append("T: listen : * : * : 0.5"), r"expected a joint action: .* 2 individual actions"),
    "data after an inline value": (
        (_append("T: * : * : * : 0.5\n0.5")[0], _append("")[1] + 1), r"expected a new 'key:' line"),
    "lower-case key": (
        (_append("t: * : * : * : 0.5")[0], _append("")[1]), r"got 't: .*case-sensitive"),
    "duplicate header key": (
        (_replace("values: reward", "states: 3")[0], DECTIGER_LINES.index(DECTIGER_STATES) + 1),
        r"'states:' appears twice \(first on line",
    ),
    "header key after entries": (_append("discount: 0.9"), r"'discount:' belongs to the header"),
    "bad values": (_replace("values: reward", "values: profit"), r"expected 'reward' or 'cost'"),
    "uniform reward": (
        (_append("R: * : * :\nuniform")[0], _append("")[1] + 1), r"'uniform' stands for a distr"),
    "unbalanced quote": (_append('T: "listen listen : * : * : 0.5'), r"unbalanced or empty quotes"),
    "missing action line": (
        (_replace("hear-left hear-right", "")[0], DECTIGER_LINES.index("observations: ") + 3),
        r"expected 2 lines after 'observations:', one per agent, got 1",
    ),
    "zero states": (_replace(DECTIGER_STATES, "states: 0"), r"between 1"),
    "start vector too short": (
        (_replace("uniform", "0.5")[0], DECTIGER_LINES.index("uniform") + 1),
        r"expected 2 numbers \(one per state\) after 'start:', got 1",
    ),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_broken_input_names_file_line_and_what_was_expected(case):
    (text, line), message = BROKEN[case]
    with pytest.raises(ParseError, match=message) as info:
        parse_dpomdp(text, "dectiger.dpomdp")
    assert info.value.line == line, str(info.value)
    assert str(info.value).startswith(f"dectiger.dpomdp:{line}: ")


@pytest.mark.parametrize(
    "text, line",
    [("", 1), ("# only a comment\n\n", 1), ("\x00\x01\x02garbage", 1), ("agents: 2\n\x00", 2),
     ("hello world", 1), ("agents: 2\ndiscount: 1\n", 2)],
)
def test_empty_or_garbage_text_is_a_parse_error(text, line):
    with pytest.raises(ParseError) as info:
        parse_dpomdp(text, "x.dpomdp")
    assert info.value.line == line and info.value.path == "x.dpomdp"


def test_unreadable_files_are_parse_errors_naming_them(tmp_path):
    with pytest.raises(ParseError, match="missing.dpomdp: cannot read the file"):
        load_dpomdp(tmp_path / "missing.dpomdp")
    with pytest.raises(ParseError, match="cannot read the file"):
        load_dpomdp(tmp_path)  # a directory
    garbage = tmp_path / "garbage.dpomdp"
    garbage.write_bytes(bytes(random.Random(0).randrange(256) for _ in range(2000)))
    with pytest.raises(ParseError, match="garbage.dpomdp:"):
        load_dpomdp(garbage)


def test_too_large_models_are_refused_before_allocating():
    text = "agents: 2\ndiscount: 1\nvalues: reward\nstates: 60000\nstart: 0\n"
    text += "actions:\n1000\n1000\nobservations:\n1\n1\n"
    with pytest.raises(ParseError, match="too large"):
        parse_dpomdp(text)


def test_mutated_files_raise_only_parse_or_validation_errors():
    rng = random.Random(1)
    texts = [(DATA_DIR / f"{n}.dpomdp").read_text() for n in ("dectiger", "mabc", "relay4")]
    pieces = [" ", ":", "*", "#", '"', "\n", "0", "7", "-1", "nan", "1e999", "uniform",
              "identity", "T:", "R:", "start include:", "\x00", "é", "listen", "99999999999999"]
    for _ in range(300):
        lines = rng.choice(texts).split("\n")
        for _ in range(rng.randint(1, 3)):
            i = rng.randrange(len(lines))
            op = rng.random()
            if op < 0.25:
                del lines[i]
            elif op < 0.4:
                lines.insert(i, rng.choice(lines))
            else:
                j = rng.randint(0, len(lines[i]))
                lines[i] = lines[i][:j] + rng.choice(pieces) + lines[i][j + rng.randint(0, 3) :]
        for validate in (True, False):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    parse_dpomdp("\n".join(lines), "fuzz.dpomdp", validate=validate)
                except (ParseError, ValidationError):
                    pass


# --- the largest shipped files (parse times: benchmarks/bench_engine.py) -----------------


@pytest.mark.parametrize("name", ["Mars", "boxPushingUAI07", "Grid3x3corners"])
def test_the_largest_files_parse(name):
    model = load_dpomdp(problem_path(name))
    assert model.n_states > 1 and model.n_agents == 2
