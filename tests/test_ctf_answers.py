"""The informed team's answer tables and their search (stratagem.domains.ctf.answers)."""

from __future__ import annotations

import numpy as np
import pytest

from stratagem.domains import ctf
from stratagem.domains.ctf import answers as A
from stratagem.domains.ctf import measure as M
from stratagem.engine import simulate
from stratagem.errors import ValidationError

U = np.stack([
    np.array([[0.6, 0.2, 0.2, 0], [0, 0.7, 0.3, 0], [0.2, 0, 0.6, 0.2], [0.1, 0, 0.2, 0.7]]),
    np.array([[0.7, 0, 0.2, 0.1], [0.3, 0.5, 0.2, 0], [0.3, 0, 0.7, 0], [0, 0, 0.2, 0.8]]),
    np.array([[0.7, 0, 0.3, 0], [0, 0.6, 0, 0.4], [0.3, 0, 0.7, 0], [0, 0.1, 0.2, 0.7]]),
])


@pytest.fixture(scope="module")
def game():
    d = ctf.make_domain(None, "E1", switching=U, initial_tactic=-1)
    # C3 idles at home: a team that starts in it and never answers gives the game away
    teams = [ctf.scripted_controller(d, k) for k in ("sweep", "middle-flag", "idle",
                                                     "middle-flag")]
    return d, teams


def _start_only(d, teams, n, seed, it, start_tactic):
    rets = np.stack([simulate(d, c, n, seed=seed, iteration=it, crn=True).returns[0]
                     for c in teams])
    return rets[start_tactic, np.arange(n)]


def test_never_answering_is_the_team_told_only_the_start(game):
    d, teams = game
    m = M.measure_informed(d, teams, 500, seed=2, iteration=4, answers=A.stay_answers(teams))
    np.testing.assert_array_equal(m.returns, _start_only(d, teams, 500, 2, 4, m.start_tactic))
    assert (m.first_switch >= 0).mean() > 0.3  # the opponents did switch


def test_the_start_table_is_the_default_reference(game):
    d, teams = game
    table = A.start_answers(teams)
    assert table.shape == (3, 10 + 1 + 1 + 1, 4)
    # C1's nodes are 0-9, C3's node 11; an answer toward a robot's own stratagem is unused
    assert (table[:, 10:, 0] == 0).all() and (table[:, :11, 2] == 11).all()
    assert (table[:, :10, 0] == -1).all() and (table[:, 11, 2] == -1).all()
    assert A.start_answers(teams).tolist() == A.check_answers(table, teams).tolist()
    a = M.measure_informed(d, teams, 400, seed=5, iteration=1, answers=table)
    b = M.measure_informed(d, teams, 400, seed=5, iteration=1)
    np.testing.assert_array_equal(a.returns, b.returns)
    np.testing.assert_array_equal(a.delays, b.delays)
    stay = M.measure_informed(d, teams, 400, seed=5, iteration=1, answers=A.stay_answers(teams))
    assert (stay.returns != b.returns).any()


def test_an_answer_toward_one_stratagem_only_changes_the_games_that_reach_it(game):
    """Answer only when the matching stratagem becomes C1 (the sweep): an episode that
    neither starts in E1 nor sees an opponent switch to E1 is the start-only team's."""
    d, teams = game
    table = A.stay_answers(teams)
    table[:, :, 0] = A.start_answers(teams)[:, :, 0]
    n = 600
    m = M.measure_informed(d, teams, n, seed=3, iteration=2, answers=table)
    start_only = _start_only(d, teams, n, 3, 2, m.start_tactic)
    untouched = (m.start_tactic != 0) & ~(m.team_switch_to == 0).any(axis=1)
    assert 50 < untouched.sum() < n
    np.testing.assert_array_equal(m.returns[untouched], start_only[untouched])
    assert (m.returns[~untouched] != start_only[~untouched]).any()


def test_answer_tables_are_checked(game):
    _, teams = game
    good = A.start_answers(teams)
    with pytest.raises(ValidationError, match="shape"):
        A.check_answers(good[:, :5], teams)
    with pytest.raises(ValidationError, match="integers"):
        A.check_answers(good.astype(float), teams)
    bad = good.copy()
    bad[1, 4, 2] = 0  # node 0 is C1's, not C3's
    with pytest.raises(ValidationError, match=r"answers\[1, 4, 2\] = 0"):
        A.check_answers(bad, teams)
    bad[1, 4, 2] = 99
    with pytest.raises(ValidationError, match="one of its nodes"):
        A.check_answers(bad, teams)


@pytest.mark.slow  # over a second (docs/testing.md)
def test_learned_answers_leave_the_idle_stratagem_and_pay_on_fresh_episodes(game):
    d, teams = game
    learned = A.learn_answers(d, teams, 400, seed=7, iteration=3, sweeps=2)
    assert learned.value >= max(learned.stay_value, learned.start_value)
    assert all(b > a for a, b in zip(learned.history, learned.history[1:], strict=False))
    again = M.measure_informed(d, teams, 400, seed=7, iteration=3, answers=learned.answers)
    assert again.returns.mean() == pytest.approx(learned.value)
    idle = 11  # C3's only node: every robot answers out of it toward the sweep
    assert (learned.answers[:, idle, 0] >= 0).all()
    fresh = M.measure_informed(d, teams, 3000, seed=7, iteration=9, answers=learned.answers)
    stay = M.measure_informed(d, teams, 3000, seed=7, iteration=9,
                              answers=A.stay_answers(teams))
    diff = fresh.returns - stay.returns
    assert diff.mean() > 3 * diff.std(ddof=1) / np.sqrt(diff.size)
    assert learned.n_answering == int((learned.answers >= 0).sum()) > 0


# --- the search's paired test and its ties, on a scorer written out by hand ---------------


def _strats(sizes):
    """One robot's stratagems of ``sizes`` nodes, two observations each (start node 0)."""
    from stratagem.controller import Controller

    return [Controller(action=np.zeros((1, q), np.int64), next=np.zeros((1, q, 2), np.int64),
                       start=np.zeros(1, np.int64)) for q in sizes]


def _one_robot_world(monkeypatch, worth, sizes=(1, 2), common=None):
    """One robot; stratagems of ``sizes`` nodes (default C1 of one node (0) and C2 of two
    (1, 2; its start node 1)). An answer table is scored by ``worth(table)`` plus episode
    noise common to every table (the informed team's episodes are paired; default 8
    episodes of s.d. 50), recorded."""
    from types import SimpleNamespace

    strats = _strats(sizes)
    if common is None:
        common = np.random.default_rng(0).normal(0.0, 50.0, 8)
    scored = []

    def fake_measure(domain, action, nxt, start, owner, entry, table, *rest):
        scored.append(table.copy())
        return SimpleNamespace(returns=common + worth(table))

    monkeypatch.setattr(A, "_measure", fake_measure)
    monkeypatch.setattr(A, "_check", lambda domain: None)
    domain = SimpleNamespace(info={"team_tactics": tuple(f"E{j + 1}" for j in range(len(sizes)))})
    return domain, strats, scored


def _pattern(mean: float, t: float) -> np.ndarray:
    """8 episodes whose mean is ``mean`` and whose one-sample t statistic is ``t``."""
    w = np.array([1.0, -1.0, 2.0, -2.0, 0.5, -0.5, 1.5, -1.5])
    w = w / w.std(ddof=1)
    return mean + (mean * np.sqrt(8) / t) * w


PENALTY = 100.0  # answering from C2 back to C1 costs this on every episode


def _worth(a1, a2):
    """Worth of answering C2 from C1's node with node 1 (``a1``) or node 2 (``a2``)."""
    def worth(table):
        out = {-1: np.zeros(8), 1: a1, 2: a2}[int(table[0, 0, 1])]
        return out - PENALTY * bool((table[0, 1:, 0] >= 0).any())
    return worth


def test_a_move_is_taken_when_its_paired_t_statistic_passes_z():
    """From the team that never answers: node 1 gains 3 at t = 1.9 (ddof=1; 2.03 with
    ddof=0), node 2 gains 2 at t = 2.5. At z = 2 only node 2 is taken (scipy's paired t
    decides), although node 1 looks better on its mean. (An unpaired test, its s.e. swamped
    by the common noise of s.d. 50, takes neither.)"""
    from scipy import stats

    a1, a2 = _pattern(3.0, 1.9), _pattern(2.0, 2.5)
    assert stats.ttest_rel(a1, np.zeros(8)).statistic == pytest.approx(1.9)
    assert a1.mean() / (a1.std() / np.sqrt(8)) > 2.0  # ddof=0 would take it
    mp = pytest.MonkeyPatch()
    domain, strats, scored = _one_robot_world(mp, _worth(a1, a2))
    try:
        got = A.learn_answers(domain, strats, 8, seed=0, iteration=0, sweeps=3, z=2.0)
    finally:
        mp.undo()
    assert got.answers.tolist() == [[[-1, 2], [-1, -1], [-1, -1]]]
    assert got.history == pytest.approx([got.stay_value, got.stay_value + 2.0])
    assert got.evaluations == len(scored)


def test_of_equal_gains_the_first_candidate_is_taken():
    """Nodes 1 (C2's start node, tried first) and 2 gain the same on every episode: the
    search keeps the first of them."""
    gain = _pattern(5.0, 8.0)
    mp = pytest.MonkeyPatch()
    domain, strats, _ = _one_robot_world(mp, _worth(gain, gain.copy()))
    try:
        got = A.learn_answers(domain, strats, 8, seed=0, iteration=0, sweeps=2, z=2.0)
    finally:
        mp.undo()
    assert got.answers[0, 0, 1] == 1


# --- the search's order, its budget of sweeps and its arguments ---------------------------

S = -1  # a table entry that stays


def _learn(worth, sizes=(1, 2), common=None, **kw):
    mp = pytest.MonkeyPatch()
    domain, strats, scored = _one_robot_world(mp, worth, sizes, common)
    try:
        got = A.learn_answers(domain, strats, len(common) if common is not None else 8,
                              seed=0, iteration=0, **kw)
    finally:
        mp.undo()
    return got, [t.tolist() for t in scored]


def test_one_sweep_scores_these_tables_in_this_order_by_hand():
    """Nothing gains: the two references (never answer, answer with the start nodes), then
    the team moves (C1's node toward C2: its entry 1, node 1, node 2; C2's nodes toward C1:
    its entry 0, node 0), then the single entries (C1's node toward C2 with node 1 or 2;
    each of C2's nodes toward C1 with node 0). A table equal to the incumbent (every
    "stay") is not scored again; nothing moves, so the search ends after one sweep."""
    got, scored = _learn(lambda t: np.zeros(8), sweeps=3)
    assert scored == [
        [[[S, S], [S, S], [S, S]]],            # never answer
        [[[S, 1], [0, S], [0, S]]],            # answer with the start nodes
        [[[S, 1], [S, S], [S, S]]], [[[S, 1], [S, S], [S, S]]], [[[S, 2], [S, S], [S, S]]],
        [[[S, S], [0, S], [0, S]]], [[[S, S], [0, S], [0, S]]],
        [[[S, 1], [S, S], [S, S]]], [[[S, 2], [S, S], [S, S]]],
        [[[S, S], [0, S], [S, S]]],
        [[[S, S], [S, S], [0, S]]],
    ]
    assert got.answers.tolist() == scored[0]  # of equal references, never answering
    assert got.evaluations == 11 and got.history == [got.stay_value] and got.n_answering == 0


def test_three_stratagems_every_scored_table_is_a_valid_answer_table():
    """Sizes 1, 2, 1: one sweep scores 2 references, 14 team moves (for each ordered pair
    of stratagems, its entry and each node of the target) and 10 single entries (each node
    toward each node of every other stratagem), all valid tables."""
    got, scored = _learn(lambda t: np.zeros(8), sizes=(1, 2, 1), sweeps=1)
    assert len(scored) == got.evaluations == 26
    strats = _strats((1, 2, 1))
    for t in scored:
        A.check_answers(np.array(t), strats)
    assert scored[1] == A.start_answers(strats).tolist()


def test_the_sweeps_run_while_something_moves():
    """Where every new table beats the incumbent on every episode (its worth grows with
    each scoring), every sweep moves and the search runs all of them (three by default);
    where only the first team move gains, a second sweep finds nothing and ends it."""
    calls = [0]

    def growing(table):
        calls[0] += 1
        return np.full(8, float(calls[0]))

    counts = {}
    for sweeps in (1, 2, 3, None):
        calls[0] = 0
        kw = {} if sweeps is None else {"sweeps": sweeps}
        got, scored = _learn(growing, **kw)
        counts[sweeps] = got.evaluations
        assert len(got.history) - 1 == {1: 5, 2: 10, 3: 15, None: 15}[sweeps]  # 5 moves a sweep
    assert counts[1] < counts[2] < counts[3] == counts[None]

    def first_team_move(table):  # only C1's node answering C2 with node 2 gains
        return np.full(8, 10.0 * (table[0, 0, 1] == 2))

    one, _ = _learn(first_team_move, sweeps=1)
    three, _ = _learn(first_team_move, sweeps=3)
    assert one.answers.tolist() == three.answers.tolist() == [[[S, 2], [S, S], [S, S]]]
    assert one.history == [0.0 + one.stay_value, one.stay_value + 10.0]
    assert one.evaluations < three.evaluations < 3 * one.evaluations  # two sweeps, not three


def test_a_better_start_table_is_where_the_search_begins():
    """When answering with the start nodes beats never answering, the search starts from it."""
    got, scored = _learn(lambda t: np.full(8, 5.0 * (t[0, 1, 0] == 0 and t[0, 0, 1] == 1)),
                         sweeps=1)
    assert got.answers.tolist() == [[[S, 1], [0, S], [0, S]]]
    assert got.history == [got.start_value] and got.start_value == got.stay_value + 5.0


@pytest.mark.parametrize("d, z, taken", [
    ([3.0, 3.0, 3.0, -1.0], 2.0, False),   # mean 2, s.e. exactly 1: t = 2 is not above z = 2
    ([3.0, 3.0, 3.0, -1.0], 1.99, True),
    ([0.5, 0.5, 0.5, 0.5], 2.0, True),     # a sure gain of half a point (s.e. 0)
    ([0.0, 0.0, 0.0, 0.0], 0.0, False),    # no gain at all, whatever z
])
def test_a_move_at_the_edge_of_its_paired_test(d, z, taken):
    """Integer episode returns, so mean and s.e. are exact: the deviations (1, 1, 1, -3)
    have s.d. 2 (ddof=1) and s.e. 1 over four episodes."""
    d = np.array(d)
    got, _ = _learn(lambda t: d if t[0, 0, 1] == 2 else np.zeros(4),
                    common=np.array([7.0, -3.0, 12.0, 0.0]), sweeps=1, z=z)
    assert bool(got.answers[0, 0, 1] == 2) is taken


def test_a_t_statistic_just_above_z_is_taken_with_the_sample_s_d():
    """t = 2.05 with ddof=1 passes the default z = 2; with ddof=2 it would be 1.90."""
    a = _pattern(2.0, 2.05)
    got, _ = _learn(lambda t: a if t[0, 0, 1] == 2 else np.zeros(8), sweeps=1)
    assert got.answers[0, 0, 1] == 2


def test_learn_answers_checks_its_arguments_at_their_edges():
    for n, sweeps, msg in [(1, 1, "n_episodes must be at least 2, got 1"),
                           (2, -1, "sweeps must be >= 0, got -1")]:
        mp = pytest.MonkeyPatch()
        domain, strats, _ = _one_robot_world(mp, lambda t, n=n: np.zeros(n))
        try:
            with pytest.raises(ValidationError) as info:
                A.learn_answers(domain, strats, n, seed=0, iteration=0, sweeps=sweeps)
        finally:
            mp.undo()
        assert str(info.value) == msg
    got, scored = _learn(lambda t: np.zeros(2), common=np.zeros(2), sweeps=0)  # the edges
    assert len(scored) == 2 and got.history == [got.stay_value]


def test_learn_answers_refuses_a_game_that_is_not_capture_the_flag():
    from stratagem.domains import make

    d, _ = make("dectiger")
    with pytest.raises(ValidationError, match="need a capture-the-flag domain, got 'dectiger'"):
        A.learn_answers(d, [], 10, seed=0, iteration=0)


def test_the_references_are_the_informed_teams_on_the_same_episodes(game):
    """No sweep: the two reference tables, each the informed team measured on the episodes
    given (n, seed, stream, the match of tactics to stratagems), and the better one kept."""
    d, teams = game
    match = (1, 0, 2, 3)
    got = A.learn_answers(d, teams, 120, seed=4, iteration=6, match=match, sweeps=0)
    stay = M.measure_informed(d, teams, 120, seed=4, iteration=6, match=match,
                              answers=A.stay_answers(teams))
    start = M.measure_informed(d, teams, 120, seed=4, iteration=6, match=match)
    assert got.stay_value == pytest.approx(stay.returns.mean(), abs=0)
    assert got.start_value == pytest.approx(start.returns.mean(), abs=0)
    other = M.measure_informed(d, teams, 120, seed=4, iteration=6)  # the default match
    assert other.returns.mean() != start.returns.mean()
    better = max(got.stay_value, got.start_value)
    assert got.value == better and got.history == [better] and got.evaluations == 2
    want = A.start_answers(teams) if got.start_value > got.stay_value else A.stay_answers(teams)
    np.testing.assert_array_equal(got.answers, want)
