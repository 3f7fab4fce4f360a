"""Capture the flag: the opponents' tactics (Table 1), switching opponents E(u), user tactics."""

from __future__ import annotations

import functools
import re
from pathlib import Path

import numpy as np
import pytest

from stratagem.controller import Controller, ControllerDistribution
from stratagem.domains import ctf
from stratagem.domains.ctf.scenario import Scenario
from stratagem.engine import simulate, trace
from stratagem.errors import ValidationError

DOCS = Path(__file__).resolve().parents[1] / "docs" / "ctf.md"
TABLE_1 = {"E1": ("DL", "DC", "DR"), "E2": ("DL", "AS", "DR"), "E3": ("AA", "DC", "AS"),
           "E4": ("AS", "AA", "AS")}


@functools.cache
def domain(opponent: str = "E1", n_red: int = 3, carry: bool = True) -> ctf.Domain:
    config = ctf.CTFConfig(n_red=n_red) if carry else ctf.version2(n_red=n_red)
    return ctf.make_domain(config, opponent=opponent)


def constant_team(d, action: str) -> Controller:
    """Every robot runs ``action`` forever (a one-node controller)."""
    a = d.action_names[0].index(action)
    n = d.n_agents
    return Controller(np.full((n, 1), a), np.zeros((n, 1, d.n_obs), dtype=np.int64),
                      np.zeros(n, dtype=np.int64))


def random_teams(d, n, seed):
    dist = ControllerDistribution.uniform(d.n_agents, 4, d.n_actions, d.n_obs)
    batch = dist.sample(n, np.random.default_rng(seed))
    return [Controller(*batch.take(i)) for i in range(n)]


def red_positions(d, tr) -> np.ndarray:
    """(T + 1, m, 2) opponent positions of a trace."""
    n = d.n_agents
    return np.stack([ctf.decode_snapshot(d, row).pos[n:] for row in tr.snapshots])


# --- Table 1 ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(TABLE_1))
def test_team_tactics_are_table_1(name):
    assert ctf.TEAM_TACTICS[name] == TABLE_1[name]
    d = domain(name)
    assert d.info["team_members"][d.info["team_tactics"].index(name)] == TABLE_1[name]
    tables = ctf.param_tables(d)
    tactics = d.info["tactics"]
    s = d.info["team_tactics"].index(name)
    assert tuple(tactics[t] for t in tables["team_tac"][s]) == TABLE_1[name]
    tr = trace(d, constant_team(d, "Move(bB2)"), seed=0)
    for row in tr.snapshots[:3]:
        assert ctf.decode_snapshot(d, row).tactic == TABLE_1[name]


def test_a_two_robot_team_takes_the_first_two_tactics():
    d = domain("E3", n_red=2)
    tr = trace(d, constant_team(d, "Move(bB2)"), seed=0)
    assert ctf.decode_snapshot(d, tr.snapshots[0]).tactic == ("AA", "DC")


def test_a_single_tactic_name_plays_it_for_every_opponent():
    d = domain("AS")
    assert d.info["team_tactics"] == ("AS",)
    tr = trace(d, constant_team(d, "Move(bB2)"), seed=0)
    assert ctf.decode_snapshot(d, tr.snapshots[0]).tactic == ("AS", "AS", "AS")


# --- defensive tactics --------------------------------------------------------------------


@pytest.mark.slow  # over a second (docs/testing.md)
def test_defenders_never_leave_their_flank():
    # the touch rule: no carrier to chase (under the carry rule a defender chases a carrier
    # of its flag anywhere in its territory: test_ctf_carry.py)
    d = domain("E1", carry=False)
    cfg = d.info["config"]
    teams = random_teams(d, 40, seed=3) + [ctf.scripted_controller(d, k)
                                           for k in ("sweep", "middle-flag")]
    tags = 0
    for i, team in enumerate(teams):
        for episode in range(4):
            tr = trace(d, team, seed=11, episode=episode + 4 * i)
            pos = red_positions(d, tr)
            tags += ctf.episode_outcome(d, tr.snapshots)["red_tags"]
            assert (pos[:, 0, 0] <= cfg.left_flank_x + 1e-9).all()  # DL: left flank
            assert (pos[:, 2, 0] >= cfg.right_flank_x - 1e-9).all()  # DR: right flank
            assert (pos[:, 1, 0] >= cfg.left_flank_x - 1e-9).all()  # DC: the centre
            assert (pos[:, 1, 0] <= cfg.right_flank_x + 1e-9).all()
            assert (pos[:, :, 1] > 0).all()  # all in their own territory
    assert tags > 50  # the defenders did engage


def test_defender_tags_an_intruder_in_its_zone_and_resumes_its_patrol():
    d = domain("E1")
    sc = Scenario(d, seed=0)
    sc.freeze("red2")
    sc.freeze("red3")
    sc.set_flags(red="B1")
    for r in range(3):
        sc.freeze(r)
    sc.place("blue1", 2.5, 1.5)  # frozen intruder on the left flank
    seen = []
    for _ in range(12):
        sc.step()
        snap = sc.snapshot()
        seen.append((snap.tactic_state[0], snap.action_name[3], bool(snap.tagged[0])))
        if snap.tagged[0]:
            break
    assert any(state == "tag" and action == "Tag" for state, action, _ in seen)
    assert seen[-1][2], seen
    sc.step()
    assert sc.snapshot().tactic_state[0] == "patrol"


# --- attacking tactics --------------------------------------------------------------------


@pytest.mark.parametrize("tactic", ["AS", "AA"])
def test_attackers_capture_an_undefended_flag(tactic):
    no_f3 = tuple(0.0 if lab == "F3" else 1.0 for lab in ctf.CTFConfig().point_labels())
    d = ctf.make_domain(ctf.CTFConfig(flag_weights=no_f3), opponent=tactic)
    away = constant_team(d, "Move(rF3)")  # our robots stand far away, on red's F3 (no flag)
    result = simulate(d, away, 200, seed=2)
    lost = result.returns < -d.info["config"].captured_penalty + 1e-9
    assert lost.mean() > 0.95, lost.mean()
    assert result.lengths.mean() < 40


def test_attackers_look_then_attack_the_flag_they_found():
    d = domain("AS")
    away = constant_team(d, "Move(rF3)")
    tr = trace(d, away, seed=0, episode=1)
    snaps = [ctf.decode_snapshot(d, row) for row in tr.snapshots]
    assert snaps[-1].captured[1]
    attacked = 0
    for k in range(3):
        states = [s.tactic_state[k] for s in snaps]
        assert states[0] == "look"
        if "attack" in states:
            attacked += 1
            first = states.index("attack")
            # AS never gives up: it attacks, then carries the flag home
            assert all(state in ("attack", "return") for state in states[first:])
            assert snaps[first - 1].action_name[3 + k].startswith("Move(b")  # was looking
    assert attacked >= 1


def test_aa_retreats_when_an_opponent_comes_close_then_resumes():
    d = domain("AA")
    cfg = d.info["config"]
    sc = Scenario(d, seed=4)
    sc.freeze("red2")
    sc.freeze("red3")
    while sc.position("red1")[1] > -0.3:  # AA walks into our territory to look
        sc.step()
    x, y = sc.position("red1")
    sc.place("blue1", x, y - 1.2)  # one of ours, close by
    sc.freeze("blue1")
    sc.step()
    snap = sc.snapshot()
    assert snap.tactic_state[0] == "retreat"
    target = snap.action_name[3]
    assert re.fullmatch(r"Move\(r[MB]\d\)", target), target  # a safe point of its own
    ys = [sc.position("red1")[1]]
    for _ in range(20):
        sc.step()
        if sc.snapshot().tactic_state[0] != "retreat":
            break
        ys.append(sc.position("red1")[1])
    assert ys[-1] >= cfg.retreat_depth - 1e-9  # it got there
    assert all(b > a for a, b in zip(ys, ys[1:], strict=False))  # always away from us
    assert sc.snapshot().tactic_state[0] in ("look", "attack")  # and resumed


def test_as_does_not_retreat():
    d = domain("AS")
    sc = Scenario(d, seed=4)
    sc.freeze("red2")
    sc.freeze("red3")
    while sc.position("red1")[1] > -0.3:
        sc.step()
    x, y = sc.position("red1")
    sc.place("blue1", x, y - 1.2)
    sc.freeze("blue1")
    sc.step()
    assert sc.snapshot().tactic_state[0] in ("look", "attack")


# --- switching opponents E(u) -------------------------------------------------------------


def team_tactic_series(d, team, episodes, seed=0):
    out = []
    for e in range(episodes):
        tr = trace(d, team, seed=seed, episode=e)
        out.append(np.stack([ctf.decode_snapshot(d, row).team_tactic for row in tr.snapshots]))
    return out


def test_identity_switching_never_switches():
    u = np.eye(4)[None].repeat(3, axis=0)
    d = ctf.make_domain(opponent="E2", switching=u)
    team = ctf.scripted_controller(d, "sweep")
    for series in team_tactic_series(d, team, 30):
        assert (series == 1).all()
    stationary = ctf.make_domain(opponent="E2")
    a = simulate(d, team, 300, seed=3).returns
    b = simulate(stationary, team, 300, seed=3).returns
    np.testing.assert_array_equal(a, b)


def test_stationary_tactic_is_identity_switching_started_there():
    for s, name in enumerate(sorted(TABLE_1)):
        a = ctf.make_domain(opponent=name)
        b = ctf.make_domain(opponent="E1", switching=np.eye(4)[None].repeat(3, 0),
                            initial_tactic=s)
        team = ctf.scripted_controller(a, "sweep")
        np.testing.assert_array_equal(simulate(a, team, 100, seed=1).returns,
                                      simulate(b, team, 100, seed=1).returns)


def test_forced_switching_moves_to_the_next_tactic_at_each_decision():
    u = np.zeros((3, 4, 4))
    for s in range(4):
        u[:, s, (s + 1) % 4] = 1.0  # always move on to the next team tactic
    d = ctf.make_domain(opponent="E1", switching=u)
    team = ctf.scripted_controller(d, "sweep")
    switches = 0
    for e, series in enumerate(team_tactic_series(d, team, 10)):
        tr = trace(d, team, seed=0, episode=e)
        snaps = [ctf.decode_snapshot(d, row) for row in tr.snapshots]
        assert (series[0] == 0).all()
        for t in range(1, len(series)):
            for k in range(3):
                if series[t, k] != series[t - 1, k]:
                    switches += 1
                    assert series[t, k] == (series[t - 1, k] + 1) % 4
                    names = d.info["team_tactics"]
                    assert snaps[t].tactic[k] == TABLE_1[names[series[t, k]]][k]
    assert switches > 20


def test_random_switching_visits_every_tactic():
    rng = np.random.default_rng(0)
    u = ctf.sample_switching_weights(3, 4, 1.0, rng)
    d = ctf.make_domain(opponent="E1", switching=u)
    team = ctf.scripted_controller(d, "middle-flag")
    seen = set()
    for series in team_tactic_series(d, team, 20):
        seen |= set(np.unique(series).tolist())
    assert seen == {0, 1, 2, 3}


def test_initial_tactic_minus_one_draws_it_per_episode():
    d = ctf.make_domain(opponent="E1", initial_tactic=-1)
    team = ctf.scripted_controller(d, "sweep")
    first = {int(s[0, 0]) for s in team_tactic_series(d, team, 40)}
    assert first == {0, 1, 2, 3}


def test_sample_switching_weights_are_dirichlet_rows():
    rng = np.random.default_rng(1)
    u = ctf.sample_switching_weights(3, 4, 0.5, rng)
    assert u.shape == (3, 4, 4)
    np.testing.assert_allclose(u.sum(axis=2), 1.0)
    assert (u >= 0).all()
    flat = ctf.sample_switching_weights(2, 4, 1e4, np.random.default_rng(2))
    np.testing.assert_allclose(flat, 0.25, atol=0.03)
    np.testing.assert_array_equal(ctf.sample_switching_weights(3, 4, 0.5, np.random.default_rng(1)),
                                  u)
    ctf.make_domain(switching=u)  # a draw is a valid E(u)


@pytest.mark.parametrize(
    "u, message",
    [(np.ones((3, 4, 3)) / 3, "shape"), (np.full((3, 4, 4), 0.3), "sums to"),
     (np.where(np.eye(4)[None].repeat(3, 0) > 0, 1.5, -0.5 / 3), "negative"),
     (np.full((3, 4, 4), np.nan), "NaN")],
)
def test_bad_switching_weights_are_refused(u, message):
    with pytest.raises(ValidationError, match=f"switching.*{message}|{message}.*"):
        ctf.make_domain(switching=u)


# --- user tactics (the extension point) ---------------------------------------------------


def test_the_documented_user_tactic_example_runs():
    text = DOCS.read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    example = [b for b in blocks if "EXAMPLE" in b]
    assert example, "docs/ctf.md lost its worked example"
    scope: dict = {}
    exec(compile(example[0], str(DOCS), "exec"), scope)  # noqa: S102 - our own docs
    d = scope["domain"]
    assert d.info["team_members"][d.info["team_tactics"].index("E5")] == ("GB", "AS", "GB")
    tr = trace(d, ctf.scripted_controller(d, "sweep"), seed=0)
    pos = red_positions(d, tr)
    assert (pos[:, 0, 1] > 0).all()  # the guard stays at home
    assert scope["result"].mean.shape == (1,)


def test_user_tactics_can_mix_actions_and_use_conditions():
    wander = ctf.Tactic("WANDER", (
        ctf.TacticState("roam", {"Move(own.F1)": 1.0, "Move(own.F5)": 1.0, "Tag": 0.0},
                        on_end=(("not enemy_near", "roam"), ("always", "chase"))),
        ctf.TacticState("chase", "Tag", on_end=(("always", "roam"),)),
    ))
    d = ctf.make_domain(opponent="WANDER", tactics={**ctf.TACTICS, "WANDER": wander})
    tr = trace(d, ctf.scripted_controller(d, "idle"), seed=0)
    targets = {ctf.decode_snapshot(d, row).action_name[3] for row in tr.snapshots[1:]}
    assert targets <= {"Move(rF1)", "Move(rF5)", "Tag"} and len(targets) >= 2


@pytest.mark.parametrize(
    "tactic, message",
    [
        (ctf.Tactic("X", (ctf.TacticState("a", "Dance"),)), "Dance"),
        (ctf.Tactic("X", (ctf.TacticState("a", "Tag", on_end=(("sunny", "a"),)),)), "sunny"),
        (ctf.Tactic("X", (ctf.TacticState("a", "Tag", interrupts=(("always", "b"),)),)), "'b'"),
        (ctf.Tactic("X", (ctf.TacticState("a", "Tag"), ctf.TacticState("a", "Tag"))), "twice"),
        (ctf.Tactic("X", ()), "at least one state"),
        (ctf.Tactic("X", (ctf.TacticState("a", "Tag"),), zone="middle"), "zone"),
    ],
)
def test_bad_user_tactics_are_refused_with_a_named_field(tactic, message):
    with pytest.raises(ValidationError, match=re.escape(message)):
        ctf.make_domain(opponent="X", tactics={**ctf.TACTICS, "X": tactic})


def test_unknown_opponent_and_team_member_are_refused():
    with pytest.raises(ValidationError, match="E9"):
        ctf.make_domain(opponent="E9")
    with pytest.raises(ValidationError, match="ZZ"):
        ctf.make_domain(opponent="E5", team_tactics={**ctf.TEAM_TACTICS, "E5": ("ZZ",)})


def test_with_switching_swaps_the_weights_of_a_domain():
    u = ctf.sample_switching_weights(3, 4, 2.0, np.random.default_rng(5))
    base = ctf.make_domain(opponent="E3", horizon=60)
    swapped = ctf.with_switching(base, u)
    direct = ctf.make_domain(opponent="E3", switching=u, horizon=60)
    assert swapped.horizon == 60 and swapped.info["opponent"] == "E3"
    for a, b in zip(swapped.params, direct.params, strict=True):
        np.testing.assert_array_equal(a, b)
    team = ctf.scripted_controller(base, "sweep")
    assert not np.array_equal(simulate(base, team, 200, seed=0).returns,
                              simulate(swapped, team, 200, seed=0).returns)
