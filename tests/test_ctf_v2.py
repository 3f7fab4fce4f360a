"""Rules of version 2 of capture the flag (DESIGN.md §7): flags on any vantage point,
home bases behind the back row, draws, E(u) teams that start together and reconsider
every few steps with the (asymmetric) probabilities u[k, s, s']."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stratagem.domains import ctf
from stratagem.domains.ctf import sim
from stratagem.domains.ctf.scenario import Scenario
from stratagem.engine import trace
from stratagem.errors import ConfigError

QUIET = ctf.version2(noise=0.0)  # the version-2 game: the touch rule (the carry rule: test_ctf_carry.py)

# opponent 0 cycles E1 -> E2 -> E3 -> E4 -> E1, opponent 1 the other way round, opponent 2
# only ever goes E1 -> E3 and E3 -> E1: a transposed table (u[k, s', s]) breaks all three
FORWARD = np.array([[0.5, 0.5, 0, 0], [0, 0.5, 0.5, 0], [0, 0, 0.5, 0.5], [0.5, 0, 0, 0.5]])
ASYMMETRIC = np.stack([
    FORWARD,
    FORWARD.T,
    np.array([[0.4, 0.0, 0.6, 0], [0.1, 0.8, 0.0, 0.1], [0.7, 0.0, 0.3, 0], [0, 0.2, 0.2, 0.6]]),
])


def _tactics_over_time(d, episodes: int, seed: int = 0) -> list[np.ndarray]:
    idle = ctf.scripted_controller(d, "idle")
    out = []
    for e in range(episodes):
        tr = trace(d, idle, seed=seed, episode=e)
        out.append(np.array([ctf.decode_snapshot(d, row).team_tactic for row in tr.snapshots]))
    return out


def test_flags_lie_on_every_vantage_point_with_the_configured_weights():
    weights = tuple(float(i + 1) for i in range(10))  # point i has weight i + 1
    d = ctf.make_domain(ctf.version2(flag_weights=weights, horizon=1), opponent="E1")
    idle = ctf.scripted_controller(d, "idle")
    n = 4000
    counts = np.zeros((2, 10))
    for e in range(n):
        snap = ctf.decode_snapshot(d, trace(d, idle, seed=3, episode=e).snapshots[0])
        counts[0, snap.flags[0]] += 1
        counts[1, snap.flags[1]] += 1
        pts = d.info["points"]
        np.testing.assert_allclose(snap.flag_pos, [pts[snap.flags[0]], pts[10 + snap.flags[1]]])
    p = np.array(weights) / sum(weights)
    for team in range(2):
        z = (counts[team] - n * p) / np.sqrt(n * p * (1 - p))
        assert np.abs(z).max() < 4.5, counts[team]


def test_uniform_flags_by_default_and_bad_weights_are_refused():
    assert np.allclose(QUIET.flag_distribution(), 0.1)
    with pytest.raises(ConfigError, match="flag_weights"):
        ctf.version2(flag_weights=(1.0, 2.0))
    with pytest.raises(ConfigError, match="flag_weights"):
        ctf.version2(flag_weights=(0.0,) * 10)


def test_home_bases_lie_behind_the_back_row_and_mirror_no_flag_candidate():
    homes = QUIET.home_positions()
    assert (homes[:3, 1] == -5).all() and (homes[3:, 1] == 5).all()
    pts = QUIET.points()
    # no home base lines up with (lies on the mirror image of) an enemy flag candidate
    mirrored = pts[10:] * np.array([1.0, -1.0])
    assert np.linalg.norm(homes[:3, None] - mirrored[None], axis=2).min() >= 1.0
    # so no robot captures in fewer steps than from its home to the nearest candidate
    assert QUIET.min_capture_steps() == 6


def test_a_capture_by_both_teams_in_one_step_is_a_draw():
    sc = Scenario(ctf.make_domain(QUIET, opponent="E1"))
    for j in range(3):
        sc.freeze(3 + j)
    sc.set_flags(blue="B3", red="B2")
    sc.state[0][4, sim.I_OUT] = 0
    sc.place("red2", 9.0, -3.7)
    sc.force("red2", "Move(enemy.B3)")
    sc.place("blue2", 5.0, 3.2)
    res = sc.step({"blue2": "Move(rB2)"})
    assert res.terminal and sc.snapshot().captured.tolist() == [True, True]
    assert res.reward == pytest.approx(-3 * QUIET.step_cost)  # no flag reward either way


def test_an_e_u_team_starts_together_from_the_start_distribution():
    u = np.repeat(np.eye(4)[None], 3, axis=0)
    start = [0.1, 0.6, 0.1, 0.2]
    d = ctf.make_domain(ctf.version2(horizon=1), "E1", switching=u, initial_tactic=-1,
                        start_weights=start)
    first = np.array([t[0] for t in _tactics_over_time(d, 2000, seed=4)])
    assert (first == first[:, :1]).all()  # one team tactic for the whole team
    counts = np.bincount(first[:, 0], minlength=4)
    p = np.array(start)
    z = (counts - 2000 * p) / np.sqrt(2000 * p * (1 - p))
    assert np.abs(z).max() < 4.5, counts


def test_opponents_reconsider_within_reconsider_steps_even_inside_long_macro_actions():
    for every in (1, 3, 7):
        nxt = np.roll(np.eye(4), 1, axis=1)  # always move on to the next team tactic
        u = np.repeat(nxt[None], 3, axis=0)
        cfg = ctf.version2(reconsider_steps=every, horizon=30)
        d = ctf.make_domain(cfg, "E1", switching=u, initial_tactic=0)
        for tac in _tactics_over_time(d, 5):
            for k in range(3):
                changes = np.flatnonzero(tac[1:, k] != tac[:-1, k]) + 1
                # snapshot t is the state before step t: after `every` steps in its
                # first tactic an opponent decides at step every + 1
                assert changes.size and changes[0] <= every + 1, (every, k, changes)
                assert np.diff(changes).max(initial=0) <= every, (every, k, changes)


def test_switches_follow_u_k_s_s_prime_not_its_transpose():
    cfg = ctf.version2(horizon=60, noise=0.0)
    d = ctf.make_domain(cfg, "E1", switching=ASYMMETRIC, initial_tactic=-1)
    seen = np.zeros((3, 4, 4))
    for tac in _tactics_over_time(d, 150, seed=7):
        for k in range(3):
            for a, b in zip(tac[:-1, k], tac[1:, k], strict=True):
                if a != b:
                    seen[k, a, b] += 1
    assert seen.sum() > 500
    off = ~np.eye(4, dtype=bool)
    for k in range(3):
        assert (seen[k][off & (ASYMMETRIC[k] == 0)] == 0).all(), (k, seen[k])
        # among the switches out of s, s' comes up in proportion to u[k, s, s']
        for s in range(4):
            row = ASYMMETRIC[k, s] * off[s]
            n = seen[k, s].sum()
            if n < 30 or row.sum() == 0:
                continue
            p = row / row.sum()
            for t in np.flatnonzero(p > 0):
                sd = math.sqrt(n * p[t] * (1 - p[t])) or 1.0
                assert abs(seen[k, s, t] - n * p[t]) < 4.5 * sd, (k, s, seen[k, s], p)
