"""Capture the flag: the rules of DESIGN.md §7, pinned in hand-built situations.

Each test places robots by hand (``Scenario``), freezes the opponents it does
not need, and steps the simulator's own jitted functions.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from stratagem.domains import ctf
from stratagem.domains.ctf import sim
from stratagem.domains.ctf.scenario import Scenario
from stratagem.engine import trace

QUIET = ctf.version2(noise=0.0)  # the version-2 game: the touch rule (the carry rule: test_ctf_carry.py)


@functools.cache
def domain(config: ctf.CTFConfig = QUIET, opponent: str = "E1") -> ctf.Domain:
    return ctf.make_domain(config, opponent=opponent)


def frozen(config: ctf.CTFConfig = QUIET, opponent: str = "E1", flags=(0, 0)) -> Scenario:
    """A scenario whose opponents are all frozen at home; ``flags`` index the back rows
    (0 = B1), where the rule tests put them."""
    sc = Scenario(domain(config, opponent))
    for j in range(config.n_red):
        sc.freeze(config.n_blue + j)
    sc.set_flags(blue=f"B{flags[0] + 1}", red=f"B{flags[1] + 1}")
    return sc


def point(name: str) -> np.ndarray:
    names = QUIET.point_names()
    return QUIET.points()[names.index(name)]


def steps_until_done(sc: Scenario, who: str, action: str, limit: int = 100) -> tuple[int, list]:
    r = sc.robot(who)
    results = sc.run({who: action}, max_steps=limit)
    assert results[-1].done[r], "the macro-action did not end"
    return len(results), results


# --- Move ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "start, target",
    [((1.0, -4.0), "bF3"), ((1.0, -4.0), "bM1"), ((0.3, -4.7), "rM2"), ((9.0, -4.0), "bB1"),
     ((4.2, -0.6), "rB2"), ((5.0, -1.0), "bF3")],
)
def test_move_takes_ceil_distance_over_speed_steps(start, target):
    sc = frozen(flags=(0, 0))
    sc.place("blue1", *start)
    n, _ = steps_until_done(sc, "blue1", f"Move({target})")
    dist = float(np.hypot(*(point(target) - np.array(start))))
    assert n == max(1, math.ceil(dist / QUIET.speed - 1e-9))
    np.testing.assert_allclose(sc.position("blue1"), point(target))


def test_move_time_scales_with_speed():
    cfg = ctf.version2(noise=0.0, speed=0.7)
    sc = frozen(cfg)
    sc.place("blue1", 1.0, -4.0)
    n, _ = steps_until_done(sc, "blue1", "Move(bF5)")
    assert n == math.ceil(np.hypot(8.0, 3.0) / 0.7)


# --- Sentry -------------------------------------------------------------------------------


def test_sentry_ends_after_one_full_loop():
    # Sentry(left) = F1 -> F2 (2 steps) -> M1 (ceil 1.80 = 2) -> F1 (2): six steps from F1
    sc = frozen()
    sc.place("blue1", *point("bF1"))
    results = [sc.step({"blue1": "Sentry(left)"})]
    visited = [sc.position("blue1")]
    while not results[-1].done[0]:
        results.append(sc.step())
        visited.append(sc.position("blue1"))
    assert len(results) == 6
    np.testing.assert_allclose(visited[-1], point("bF1"))
    for name in ("bF2", "bM1"):
        assert any(np.allclose(v, point(name)) for v in visited), name


def test_sentry_first_goes_to_its_first_point():
    sc = frozen()
    sc.place("blue1", *point("bB1"))
    n, _ = steps_until_done(sc, "blue1", "Sentry(left)")
    assert n == 3 + 6  # B1 -> F1 is 3, then the loop


# --- Pincer -------------------------------------------------------------------------------


def test_pincer_sends_role_i_to_p_i_then_to_p4():
    sc = frozen(flags=(0, 0))  # red flag at rB1: nobody captures on the way to rB2
    routes = {0: "rM1", 1: "rF3", 2: "rM2"}  # CTFConfig.pincer_routes[1], team-relative
    starts = [sc.position(r) for r in range(3)]
    seen = {r: [] for r in range(3)}
    ended = {}
    results = [sc.step({f"blue{r + 1}": "Pincer(rB2)" for r in range(3)})]
    while len(ended) < 3:
        for r in range(3):
            seen[r].append(sc.position(r))
            if results[-1].done[r] and r not in ended:
                ended[r] = len(results)
        if len(ended) == 3:
            break
        results.append(sc.step())
    for r in range(3):
        p_i, p4 = point(routes[r]), point("rB2")
        hit = [i for i, v in enumerate(seen[r]) if np.allclose(v, p_i)]
        assert hit, f"robot {r} never reached {routes[r]}"
        np.testing.assert_allclose(seen[r][ended[r] - 1], p4)
        expected = math.ceil(np.hypot(*(p_i - starts[r])) - 1e-9) + math.ceil(
            np.hypot(*(p4 - p_i)) - 1e-9)
        assert ended[r] == expected
        assert all(res.bits(r)["f"] for res in results[-1:])  # allies were on a Pincer


# --- Tag ----------------------------------------------------------------------------------


def test_tag_catches_an_intruder_within_range_in_own_territory():
    sc = frozen()
    sc.place("blue1", 5.0, -2.0)
    sc.place("red1", 5.0, -0.5)
    res = sc.step({"blue1": "Tag"})
    assert res.done[0]
    assert res.reward == pytest.approx(QUIET.tag_reward - QUIET.step_cost * 3)
    snap = sc.snapshot()
    assert snap.tagged[3] and snap.tags.tolist() == [1, 0]
    np.testing.assert_allclose(snap.pos[3], QUIET.home_positions()[3])  # red1 went home
    assert snap.out[3] == QUIET.out_steps


@pytest.mark.parametrize(
    "intruder, why",
    [((5.0, 0.5), "the target is in its own territory"),
     ((5.0, -0.3), "the target is beyond the far range")],
)
def test_tag_without_an_intruder_ends_at_once(intruder, why):
    sc = frozen()
    sc.place("blue1", 5.0, -4.5 if "far" in why else -0.2)
    sc.place("red1", *intruder)
    before = sc.position("blue1")
    res = sc.step({"blue1": "Tag"})
    assert res.done[0], why
    assert res.reward == pytest.approx(-QUIET.step_cost * 3), why
    np.testing.assert_allclose(sc.position("blue1"), before)
    assert not sc.snapshot().tagged.any()


def test_tag_pursues_until_in_range_and_stops_at_its_time_limit():
    sc = frozen()
    sc.place("blue1", 5.0, -4.4)
    sc.place("red1", 5.0, -0.5)  # 3.9 away: caught after three steps
    results = sc.run({"blue1": "Tag"})
    assert len(results) == 3 and sc.snapshot().tags[0] == 1
    assert sum(r.reward for r in results) == pytest.approx(QUIET.tag_reward - 9 * QUIET.step_cost)
    short = ctf.version2(noise=0.0, tag_steps=2)
    sc = frozen(short)
    sc.place("blue1", 5.0, -4.4)
    sc.place("red1", 5.0, -0.5)
    results = sc.run({"blue1": "Tag"})
    assert len(results) == 2 and results[-1].done[0]
    assert all(r.reward == pytest.approx(-3.0) for r in results)  # nobody was caught
    assert not sc.snapshot().tagged.any()


def test_opponents_tag_only_in_their_own_territory():
    sc = frozen()
    sc.state[0][3, sim.I_OUT] = 0  # unfreeze red1 (DL: it guards x <= 3) and make it tag
    sc.place("red1", 2.0, 0.5)
    sc.place("blue1", 2.0, -0.4)  # close, but in blue territory
    sc.force("red1", "Tag")
    sc.freeze("blue1")
    res = sc.step()
    assert not sc.snapshot().tagged[0] and res.reward == pytest.approx(-3.0)
    sc.place("blue1", 2.0, 1.3)  # now an intruder
    sc.force("red1", "Tag")
    res = sc.step()
    snap = sc.snapshot()
    assert snap.tagged[0] and snap.tags.tolist() == [0, 1]
    assert res.reward == pytest.approx(-QUIET.tagged_penalty - 3.0)
    assert res.done[0]  # the tagged robot's macro-action ended


def test_tagged_robot_goes_home_and_is_out_of_action():
    sc = frozen()
    sc.state[0][3, sim.I_OUT] = 0
    sc.place("red1", 2.0, 1.5)
    sc.place("blue1", 2.0, 2.0)
    sc.force("red1", "Tag")
    sc.step({"blue1": "Move(rB1)"})
    home = QUIET.home_positions()[0]
    np.testing.assert_allclose(sc.position("blue1"), home)
    for _ in range(QUIET.out_steps):  # frozen, whatever it is told
        res = sc.step({"blue1": "Move(bF1)"})
        np.testing.assert_allclose(sc.position("blue1"), home)
        assert not res.done[0]
    sc.step()
    assert not np.allclose(sc.position("blue1"), home)  # moving again


@pytest.mark.parametrize("cooldown", [0, 2, 4])
def test_a_tagger_sits_out_its_cooldown_where_it_made_the_catch(cooldown):
    """``tag_cooldown``: after a catch the tagger stays put and cannot tag for that many
    steps, so a second intruder right behind the first gets through; 0 is the old rule."""
    config = ctf.version2(noise=0.0, tag_cooldown=cooldown)
    sc = frozen(config)
    sc.place("blue1", 5.0, -2.0)
    sc.place("red1", 5.0, -0.5)
    sc.place("red2", 5.5, -0.5)  # a second intruder, also in reach
    sc.state[0][4, sim.I_OUT] = 0
    sc.freeze("red2")  # it stands still (frozen), but can be tagged
    sc.step({"blue1": "Tag"})
    snap = sc.snapshot()
    assert snap.tagged.tolist()[3:5] == [True, False]
    assert snap.out[0] == cooldown  # the tagger's own out-of-action count
    caught_at = sc.position("blue1")
    for k in range(cooldown):  # frozen where it is, whatever it is told
        res = sc.step({"blue1": "Tag"})
        np.testing.assert_allclose(sc.position("blue1"), caught_at)
        assert not sc.snapshot().tagged.any(), k
        assert not res.done[0]
    sc.step({"blue1": "Tag"})  # free again: the second intruder is caught
    assert sc.snapshot().tagged[4]


def test_the_tag_cooldown_is_checked():
    from stratagem.errors import ConfigError

    with pytest.raises(ConfigError, match="tag_cooldown must lie in"):
        ctf.CTFConfig(tag_cooldown=-1)


# --- capture, rewards ---------------------------------------------------------------------


def test_capture_ends_the_game_with_plus_500():
    sc = frozen(flags=(0, 1))
    sc.place("blue2", 5.0, 3.2)
    res = sc.step({"blue2": "Move(rB2)"})
    assert res.terminal and sc.snapshot().captured.tolist() == [True, False]
    assert res.reward == pytest.approx(QUIET.capture_reward - 3 * QUIET.step_cost)


def test_losing_the_flag_ends_the_game_with_minus_500():
    sc = frozen(flags=(2, 0))
    sc.state[0][4, sim.I_OUT] = 0
    sc.place("red2", 9.0, -3.7)
    sc.force("red2", "Move(enemy.B3)")
    res = sc.step()
    assert res.terminal and sc.snapshot().captured.tolist() == [False, True]
    assert res.reward == pytest.approx(-QUIET.captured_penalty - 3 * QUIET.step_cost)


def test_per_step_costs_add_up():
    for n_blue in (3, 2):
        cfg = ctf.version2(noise=0.0, n_blue=n_blue, horizon=40)
        d = ctf.make_domain(cfg, opponent="E1")  # defenders never leave their territory
        idle = ctf.scripted_controller(d, "idle")
        for episode in range(3):
            tr = trace(d, idle, seed=1, episode=episode)
            assert len(tr.rewards) == 40
            assert tr.total == pytest.approx(-n_blue * cfg.step_cost * 40)


# --- macro-observations -------------------------------------------------------------------


def test_bit_a_is_where_the_robot_ends():
    sc = frozen()
    _, res = steps_until_done(sc, "blue2", "Move(rF3)")
    assert res[-1].bits(1)["a"]
    _, res = steps_until_done(sc, "blue2", "Move(bF3)")
    assert not res[-1].bits(1)["a"]


def test_bit_b_enemy_flag_in_sight():
    for flag, seen in ((1, True), (0, False)):
        sc = frozen(flags=(0, flag))
        _, res = steps_until_done(sc, "blue2", "Move(rF3)")  # rF3 is 3 from rB2
        assert res[-1].bits(1)["b"] is seen


def test_bit_b_is_collected_over_the_macro_action():
    sc = frozen(flags=(0, 1))
    sc.place("blue2", *point("rF3"))
    _, res = steps_until_done(sc, "blue2", "Move(bF3)")  # starts in sight, ends out of it
    assert res[-1].bits(1)["b"]


def test_bits_c_and_d_opponent_close_and_further_away():
    sc = frozen()
    sc.place("red2", 5.0, -2.0)  # frozen intruder by blue2's path to bF3
    _, res = steps_until_done(sc, "blue2", "Move(bF3)")
    assert res[-1].bits(1)["c"] and res[-1].bits(1)["d"]
    sc = frozen()
    sc.place("red2", 7.8, -2.0)  # 2.8 from the path: far but not close
    _, res = steps_until_done(sc, "blue2", "Move(bF3)")
    assert not res[-1].bits(1)["c"] and res[-1].bits(1)["d"]


def test_bit_e_ally_in_the_vicinity_and_quiet_bits():
    sc = frozen()
    sc.place("blue2", 9.0, -4.0)
    sc.place("blue3", 9.0, -1.0)  # allies far away, nobody near
    _, res = steps_until_done(sc, "blue1", "Move(bB1)")
    assert res[-1].obs[0] == 0
    assert ctf.obs_names(QUIET)[res[-1].obs[0]] == "a0b0c0d0e0f0"
    sc = frozen()
    sc.place("blue2", 2.5, -4.0)
    sc.place("blue3", 9.0, -1.0)
    _, res = steps_until_done(sc, "blue1", "Move(bB1)")
    assert res[-1].bits(0) == dict(a=False, b=False, c=False, d=False, e=True, f=False)


def test_bit_f_ally_executing_a_pincer():
    sc = frozen()
    sc.place("blue1", *point("bB1"))
    sc.step({"blue2": "Pincer(rB2)", "blue1": "Move(bB1)"})
    res = sc.step({"blue1": "Move(bB1)"})  # blue1's one-step action, while blue2 pincers
    assert res.done[0] and res.bits(0)["f"]


@pytest.mark.parametrize("config, letters", [(QUIET, "abcdef"), (ctf.CTFConfig(), "abcdefg")])
def test_observation_names_spell_the_bits(config, letters):
    names = ctf.obs_names(config)
    n = 1 << len(letters)
    assert len(names) == n and len(set(names)) == n
    for o in (0, 1, 2, 37, n - 1):
        bits = ctf.obs_bits(o, config)
        assert names[o] == "".join(f"{c}{int(bits[c])}" for c in letters)
        assert sum(int(bits[c]) << j for j, c in enumerate(letters)) == o


def test_noise_flips_bits_b_to_f_at_the_configured_rate():
    """Same seed with and without noise: same game (noise draws are always made), so the
    XOR of the two observation streams is exactly the flips."""
    rate = 0.05
    clean = ctf.make_domain(ctf.version2(noise=0.0), opponent="E1")
    noisy = ctf.make_domain(ctf.version2(noise=rate), opponent="E1")
    team = ctf.scripted_controller(clean, "middle-flag")
    flips = np.zeros(6)
    count = 0
    for episode in range(300):
        a = trace(clean, team, seed=5, episode=episode)
        b = trace(noisy, team, seed=5, episode=episode)
        np.testing.assert_array_equal(a.snapshots, b.snapshots)
        mask = a.done
        x = (a.obs ^ b.obs)[mask]
        count += x.size
        flips += [((x >> j) & 1).sum() for j in range(6)]
    assert flips[0] == 0  # bit a is noise-free
    assert count > 2000
    for j in range(1, 6):
        z = (flips[j] - rate * count) / math.sqrt(count * rate * (1 - rate))
        assert abs(z) < 4.5, (j, flips[j], count)


def test_an_opponent_rules_out_exactly_the_candidates_in_sight_at_any_distance():
    """What a red robot learns of our flag matches a brute-force check of every candidate's
    distance (the sensing skips the candidates when the nearest row is out of sight: that
    shortcut must never change what is seen), sight's edge included."""
    domain = ctf.make_domain(opponent="E1")
    cfg = domain.info["config"]
    points = cfg.own_points()  # blue's: (x, -depth)
    labels = cfg.point_labels()
    rng = np.random.default_rng(11)
    edge = [(5.0, cfg.sight_range - cfg.front_depth),  # F3 exactly at sight range
            (5.0, cfg.sight_range - cfg.front_depth + 1e-9), (5.0, cfg.sight_range - 2.0 + 1e-6)]
    spots = edge + [(float(x), float(y)) for x, y in zip(rng.uniform(0, cfg.width, 200),
                                                         rng.uniform(-cfg.half_depth, 3.0, 200),
                                                         strict=True)]
    for i, (x, y) in enumerate(spots):
        sc = Scenario(domain, seed=i)
        sc.set_flags(blue="F3" if i < len(edge) else int(rng.integers(len(labels))))
        r = sc.robot("red1")
        sc.state[0][r, sim.I_CAND] = (1 << len(labels)) - 1  # nothing ruled out yet
        sc.state[0][r, sim.I_KNOWN] = -1
        sc.place("red1", x, y)
        flag = int(sc.state[2][sim.G_FLAG_BLUE])
        d2 = (points[:, 0] - x) ** 2 + (points[:, 1] - y) ** 2
        seen = d2 <= cfg.sight_range ** 2 + 1e-9
        cand = int(sc.state[0][r, sim.I_CAND])
        for c in range(len(labels)):
            if c != flag:
                assert bool((cand >> c) & 1) == (not seen[c]), (x, y, labels[c])
        known = int(sc.state[0][r, sim.I_KNOWN])
        assert (known == flag) == (seen[flag] or bin(cand).count("1") == 1), (x, y, known)
        if i < len(edge):  # F3 exactly at sight range is seen, a micron further it is not
            assert (known == labels.index("F3")) == (i == 0), (i, known)
