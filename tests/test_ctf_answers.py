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
