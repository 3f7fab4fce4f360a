"""``CTFConfig.switch_together``: the opposing team switches as one, at its first robot's
draws from ``u[0]``; the others follow at once and never draw. Off (the paper's), each
opponent switches on its own from ``u[k]``."""

from __future__ import annotations

import numpy as np
import pytest

from stratagem.domains import ctf
from stratagem.domains.ctf import sim
from stratagem.domains.ctf.scenario import Scenario
from test_ctf_v2 import _tactics_over_time as _team_tactics  # each opponent's, per step

E1, E2, E3, E4 = range(4)


def _u(first: np.ndarray, others: np.ndarray) -> np.ndarray:
    return np.stack([first, others, others])


def _domain(together: bool, u: np.ndarray, **changes) -> ctf.Domain:
    cfg = ctf.CTFConfig(switch_together=together, horizon=40, **changes)
    return ctf.make_domain(cfg, "E1", switching=u, initial_tactic=0)


def test_the_team_follows_its_first_robots_draw_and_the_others_never_draw():
    """u[0] sends E1 to E3 and then stays; the others' rows always move on. Together, all
    three play E3 from the first robot's first decision on; alone, the others cycle."""
    first = np.eye(4)
    first[E1] = [0, 0, 1, 0]
    cycle = np.roll(np.eye(4), 1, axis=1)
    together = _team_tactics(_domain(True, _u(first, cycle)), 4)
    for tac in together:
        assert (tac == tac[:, :1]).all()  # one team tactic at every step
        assert set(np.unique(tac)) == {E1, E3} and tac[-1, 0] == E3
        assert (np.diff(tac[:, 0]) >= 0).all()  # E1, then E3 for good
    alone = _team_tactics(_domain(False, _u(first, cycle)), 4)
    for tac in alone:
        assert tac[-1, 0] == E3
        assert len(set(tac[:, 1])) == 4  # opponent 2 cycles through all four on its own


def test_a_first_robot_that_keeps_its_tactic_keeps_the_whole_team():
    cycle = np.roll(np.eye(4), 1, axis=1)
    for tac in _team_tactics(_domain(True, _u(np.eye(4), cycle)), 3):
        assert (tac == E1).all()


@pytest.mark.parametrize("seed", [0, 3])
def test_together_the_team_switches_as_u0_says(seed):
    """Switches of the team tactic out of s go to s' in proportion to u[0, s, s']; the
    other rows (here: never leave) play no part."""
    rng = np.random.default_rng(seed)
    first = rng.dirichlet(np.ones(4), size=4) * 0.5 + np.eye(4) * 0.5
    d = _domain(True, _u(first, np.eye(4)), reconsider_steps=2)
    seen = np.zeros((4, 4))
    for tac in _team_tactics(d, 60, seed=seed):
        assert (tac == tac[:, :1]).all()
        for a, b in zip(tac[:-1, 0], tac[1:, 0], strict=True):
            if a != b:
                seen[a, b] += 1
    assert seen.sum() > 100
    for s in range(4):
        row = first[s] * (1 - np.eye(4)[s])
        n = seen[s].sum()
        if n < 30:
            continue
        p = row / row.sum()
        sd = np.sqrt(n * p * (1 - p)) + 1.0
        assert (np.abs(seen[s] - n * p) < 4.5 * sd).all(), (s, seen[s], p)


def test_a_follower_whose_role_changes_restarts_its_table_and_one_whose_role_stays_does_not():
    """E1 = (DL, DC, DR) to E3 = (AA, DC, AS): red2 keeps DC and its table state (it is
    pursuing an intruder), red3 moves from DR to AS, starts AS's table at its first state
    and its first macro-action (a lookout: a Move into our territory)."""
    first = np.eye(4)
    first[E1] = [0, 0, 1, 0]
    d = _domain(True, _u(first, np.eye(4)), reconsider_steps=1, noise=0.0)
    sc = Scenario(d)
    for r in (0, 1, 2):
        sc.freeze(r)
    sc.place("blue1", 6.0, 5.1)  # 3.9 ahead of red2 (DC, home (6, 9)): it gives chase
    after = sc.snapshot()
    for _ in range(3):  # the first robot decides within reconsider_steps + 1 steps
        before, _ = after, sc.step()
        after = sc.snapshot()
        if after.team_tactic[0] != E1:
            break
    assert before.tactic == ("DL", "DC", "DR")
    assert after.team_tactic.tolist() == [E3, E3, E3]
    assert after.tactic == ("AA", "DC", "AS")
    info = d.info
    dc_first = info.tactic_states[info.tactics.index("DC")][0]
    assert before.tactic_state[1] != dc_first  # chasing: a later state of DC's table
    assert after.tactic_state[1] == before.tactic_state[1]  # red2 is still where DC was
    assert sc.state[0][4, sim.I_ELAPSED] == 2  # and its Tag goes on (not begun again)
    assert info.red_action_names[after.action[5]].startswith("Move(b"), after.action
    as_first = info.tactic_states[info.tactics.index("AS")][0]
    assert after.tactic_state[2] == as_first


def test_switching_together_is_off_by_default_and_checked():
    from stratagem.errors import ConfigError

    assert ctf.CTFConfig().switch_together is False
    with pytest.raises(ConfigError, match="switch_together must be true or false"):
        ctf.CTFConfig(switch_together=1)
