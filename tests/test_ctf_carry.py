"""Capture the flag, version 3: the flag carried home (DESIGN.md §7), in hand-built situations.

A robot within ``capture_range`` of the enemy flag picks it up; its team scores when the
carrier is inside its own territory; a tagged carrier drops the flag, which goes back to
its point; defenders chase a carrier of their flag anywhere in their territory; both
teams scoring in one step is a draw. The touch rule of version 2 is pinned in
``test_ctf_rules.py``.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from stratagem.domains import ctf
from stratagem.domains.ctf import sim
from stratagem.domains.ctf.scenario import Scenario
from stratagem.engine import simulate

QUIET = ctf.CTFConfig(noise=0.0)


@functools.cache
def domain(opponent: str = "E1") -> ctf.Domain:
    return ctf.make_domain(QUIET, opponent=opponent)


def frozen(opponent: str = "E1", red_flag: str = "F3", blue_flag: str = "B1") -> Scenario:
    """Every opponent frozen at home; red's flag on its ``red_flag`` point."""
    sc = Scenario(domain(opponent))
    for j in range(QUIET.n_red):
        sc.freeze(QUIET.n_blue + j)
    sc.set_flags(blue=blue_flag, red=red_flag)
    return sc


def point(name: str) -> np.ndarray:
    return QUIET.points()[QUIET.point_names().index(name)]


def test_picking_up_does_not_score_carrying_home_does():
    sc = frozen(red_flag="F3")
    sc.place("blue1", 5.0, 3.6)  # 1.6 behind red's F3 at (5, 2)
    rewards = []
    res = sc.step({"blue1": "Move(rF3)"})  # (5, 2.6): 0.6 away, not yet in reach
    rewards.append(res.reward)
    assert sc.snapshot().carrier[1] == -1 and not res.terminal
    res = sc.step()  # on the point: picked up
    rewards.append(res.reward)
    snap = sc.snapshot()
    assert snap.carrier.tolist() == [-1, 0] and not res.terminal
    np.testing.assert_allclose(snap.flag_pos[1], sc.position("blue1"))  # it moves with blue1
    assert res.done[0] and res.bits(0)["g"] and res.bits(0)["a"] and res.bits(0)["b"]
    out = [sc.step({"blue1": "Move(bF3)"})]  # home: (5, 1), (5, 0), (5, -1)
    while not out[-1].terminal and len(out) < 10:
        out.append(sc.step())
    assert len(out) == 3  # y = 0 is the boundary, not yet home
    assert [r.terminal for r in out] == [False, False, True]
    assert out[-1].reward == pytest.approx(500.0 - 3 * QUIET.step_cost)
    assert all(r == pytest.approx(-3 * QUIET.step_cost) for r in rewards + [o.reward for o in
                                                                             out[:-1]])
    assert sc.snapshot().captured.tolist() == [True, False]


def test_the_touch_rule_scores_on_reaching_the_flag():
    cfg = ctf.version2(noise=0.0)
    sc = Scenario(ctf.make_domain(cfg, opponent="E1"))
    for j in range(cfg.n_red):
        sc.freeze(cfg.n_blue + j)
    sc.set_flags(blue="B1", red="F3")
    sc.place("blue1", 5.0, 2.0)
    res = sc.step({"blue1": "Move(rF3)"})
    assert res.terminal and res.reward == pytest.approx(500.0 - 3 * cfg.step_cost)
    assert sc.snapshot().carrier.tolist() == [-1, -1]


def test_a_tagged_carrier_drops_the_flag_and_it_goes_back_to_its_point():
    sc = frozen(red_flag="B2")  # (5, 7)
    sc.place("blue1", 2.0, 5.0)
    sc.give_flag("blue1")
    np.testing.assert_allclose(sc.snapshot().flag_pos[1], (2.0, 5.0))
    sc.place("red1", 2.0, 6.0)  # a defender within tag_range
    sc.state[0][3, sim.I_OUT] = 0  # red1 back in action
    sc.force("red1", "Tag")
    res = sc.step({"blue1": "Move(bF1)"})
    snap = sc.snapshot()
    assert snap.tagged[0] and snap.carrier.tolist() == [-1, -1]
    np.testing.assert_allclose(snap.flag_pos[1], point("rB2"))  # back at its point
    np.testing.assert_allclose(sc.position("blue1"), QUIET.home_positions()[0])
    assert res.reward == pytest.approx(-QUIET.tagged_penalty - 3 * QUIET.step_cost)
    assert not res.terminal


def _chase(place, config=QUIET) -> tuple[Scenario, float]:
    """Only red1 (DL: the left flank) plays; blue1 stands still at ``place`` with red's flag."""
    sc = Scenario(ctf.make_domain(config, opponent="E1"))
    sc.set_flags(blue="B1", red="B3")
    for j in (1, 2):
        sc.freeze(3 + j)
    for r in (1, 2):
        sc.freeze(r)
    sc.place("blue1", *place)
    sc.give_flag("blue1")
    sc.freeze("blue1")
    return sc, float(np.linalg.norm(sc.position("red1") - sc.position("blue1")))


def test_defenders_chase_a_carrier_of_their_flag_in_range_outside_their_zone():
    sc, start = _chase((6.5, 7.0))  # right of DL's flank, 3.2 from its base at (4, 9)
    assert start <= QUIET.chase_range
    sc.step()
    snap = sc.snapshot()
    assert snap.tactic_state[0] == "tag" and snap.action_name[3] == "Tag"
    steps = 1
    while not sc.snapshot().tagged[0]:
        assert steps < 5, "the carrier was not caught"
        sc.step()
        steps += 1
    # caught from within tag_range, straight on: (3.2 - 1.5) / speed steps, outside DL's zone
    assert steps == int(np.ceil((start - QUIET.tag_range) / QUIET.speed))
    assert sc.position("red1")[0] > QUIET.left_flank_x
    assert sc.snapshot().carrier[1] == -1


def test_a_carrier_out_of_chase_range_is_not_chased_unless_the_range_reaches():
    sc, start = _chase((8.5, 3.0))  # 7.8 from DL's base
    assert start > QUIET.chase_range
    sc.step()
    assert sc.snapshot().tactic_state[0] == "patrol"
    wide = ctf.CTFConfig(noise=0.0, chase_range=20.0)
    sc, _ = _chase((8.5, 3.0), wide)
    sc.step()
    assert sc.snapshot().tactic_state[0] == "tag"


def test_without_a_carrier_a_defender_stays_in_its_zone():
    sc = Scenario(domain("E1"))
    sc.set_flags(blue="B1", red="B3")
    for j in (1, 2):
        sc.freeze(3 + j)
    for r in range(3):
        sc.freeze(r)
    sc.place("blue1", 8.5, 6.0)  # an intruder outside DL's zone, carrying nothing
    home_x = sc.position("red1")[0]  # 4: DL walks from its base into its flank's loop
    for _ in range(6):
        sc.step()
        assert sc.position("red1")[0] <= home_x + 1e-9
        assert sc.snapshot().tactic_state[0] == "patrol"


def _carriers(red_moves: bool) -> Scenario:
    """blue1 carries red's flag and red1 blue's, each one step from home; red plays AS
    (a carrier returns home), frozen unless ``red_moves``."""
    sc = Scenario(domain("AS"))
    sc.set_flags(blue="F5", red="F1")
    for j in (1, 2):
        sc.freeze(3 + j)
    for r in (1, 2):
        sc.freeze(r)
    sc.place("blue1", 2.0, 0.6)
    sc.give_flag("blue1")
    sc.place("red1", 8.0, -0.6)
    sc.give_flag("red1")
    if not red_moves:
        sc.freeze("red1")
    return sc


def test_a_same_step_double_score_is_a_draw_and_one_alone_is_not():
    sc = _carriers(red_moves=True)
    res = sc.step({"blue1": "Move(bF1)"})
    assert res.terminal and sc.snapshot().captured.tolist() == [True, True]
    assert res.reward == pytest.approx(-3 * QUIET.step_cost)  # a draw: no flag reward
    sc = _carriers(red_moves=False)
    res = sc.step({"blue1": "Move(bF1)"})
    assert res.terminal and sc.snapshot().captured.tolist() == [True, False]
    assert res.reward == pytest.approx(500.0 - 3 * QUIET.step_cost)


def test_red_scores_when_its_carrier_crosses_home():
    sc = _carriers(red_moves=True)
    sc.freeze("blue1")
    res = sc.step()
    assert sc.snapshot().tactic_state[0] == "return"  # AS carries it home
    assert res.terminal and sc.snapshot().captured.tolist() == [False, True]
    assert res.reward == pytest.approx(-500.0 - 3 * QUIET.step_cost)


def test_only_the_carrier_reads_bit_g():
    sc = frozen(red_flag="F3")
    sc.place("blue1", 5.0, 2.0)
    sc.place("blue2", 6.5, 2.0)  # sees the flag (1.5 away), does not hold it
    res = sc.step({"blue1": "Move(rF3)", "blue2": "Move(rF4)"})
    assert sc.snapshot().carrier[1] == 0
    res = sc.run({"blue2": "Move(rF4)"})[-1]
    assert res.done[1] and res.bits(1)["b"] and not res.bits(1)["g"]


def test_the_fastest_capture_and_return_bound_holds():
    """No team carries a flag home faster than ``min_capture_steps`` says: a robot running
    straight from each home base to each candidate and straight back scores no sooner."""
    d = domain("E1")
    names = d.action_names[0]
    fastest = []
    for flag in QUIET.point_labels():
        for r in range(QUIET.n_blue):
            sc = frozen(red_flag=flag)
            for other in range(QUIET.n_blue):
                if other != r:
                    sc.freeze(other)
            res = [sc.step({f"blue{r + 1}": f"Move(r{flag})"})]
            while not res[-1].done[r]:
                res.append(sc.step())
            res.append(sc.step({f"blue{r + 1}": f"Move(b{flag})"}))
            while not res[-1].terminal:
                res.append(sc.step())
            fastest.append(len(res))
    assert "Move(rF3)" in names
    assert min(fastest) >= QUIET.min_capture_steps() == 13
    assert min(fastest) <= QUIET.min_capture_steps() + 3  # and is nearly reached


def test_carried_games_are_longer_than_touched_ones():
    """The point of version 3: the same attackers take far longer to score."""
    lengths = {}
    for name, cfg in (("v3", QUIET), ("v2", ctf.version2(noise=0.0))):
        d = ctf.make_domain(cfg, opponent="E4")
        away = ctf.scripted_controller(d, "idle")
        lengths[name] = float(np.median(simulate(d, away, 400, seed=1).lengths))
    assert lengths["v3"] >= 2 * lengths["v2"], lengths
