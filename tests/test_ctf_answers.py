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


def _one_robot_world(monkeypatch, worth):
    """One robot, C1 of one node (0) and C2 of two (1, 2; its start node 1). An answer
    table is scored by ``worth(table)`` plus episode noise common to every table (the
    informed team's episodes are paired), recorded."""
    from types import SimpleNamespace

    from stratagem.controller import Controller

    strats = [Controller(action=np.zeros((1, q), np.int64), next=np.zeros((1, q, 2), np.int64),
                         start=np.zeros(1, np.int64)) for q in (1, 2)]
    common = np.random.default_rng(0).normal(0.0, 50.0, 8)
    scored = []

    def fake_measure(domain, action, nxt, start, owner, entry, table, *rest):
        scored.append(table.copy())
        return SimpleNamespace(returns=common + worth(table))

    monkeypatch.setattr(A, "_measure", fake_measure)
    monkeypatch.setattr(A, "_check", lambda domain: None)
    domain = SimpleNamespace(info={"team_tactics": ("E1", "E2")})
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
