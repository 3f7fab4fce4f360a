"""The opponents' field of view (``CTFConfig.opponent_fov``): an opponent notices our robots
only within half the view's angle of its heading, the direction of its last move.

Hand-built situations on the version-3 game without noise: red1 plays DL (it guards the
left flank, x <= 3) and is the only opponent in action; our robots stand still unless told.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from stratagem.domains import ctf
from stratagem.domains.ctf import sim
from stratagem.domains.ctf.scenario import Scenario
from stratagem.errors import ConfigError

RED1 = 3  # robot index of red1 (three of ours first)


@functools.cache
def domain(fov: float) -> ctf.Domain:
    return ctf.make_domain(ctf.CTFConfig(noise=0.0, opponent_fov=fov), opponent="E1")


def scene(fov: float) -> Scenario:
    """Every robot frozen but red1; flags on the back rows, far from where the tests play."""
    sc = Scenario(domain(fov))
    for r in range(6):
        if r != RED1:
            sc.freeze(r)
    sc.set_flags(blue="B1", red="B3")
    return sc


def senses(sc: Scenario, bit: int) -> bool:
    return bool((sc.state[0][RED1, sim.I_SENSE] >> bit) & 1)


@pytest.mark.parametrize(
    "fov, angle, seen",
    [(90.0, 40.0, True), (90.0, 50.0, False), (180.0, 85.0, True), (180.0, 95.0, False),
     (270.0, 130.0, True), (270.0, 140.0, False), (360.0, 180.0, True), (200.0, 0.0, True)],
)
def test_an_opponent_notices_a_robot_only_inside_its_view(fov, angle, seen):
    """blue1 two units from red1 at ``angle`` degrees off red1's heading, inside DL's zone
    and in red's territory: the near, intruder and in-zone bits follow the view."""
    sc = scene(fov)
    sc.place("red1", 2.0, 4.0)
    sc.face("red1", 0.0, -1.0)  # towards the boundary
    a = math.radians(angle)
    sc.place("blue1", 2.0 - 2.0 * math.sin(a), 4.0 - 2.0 * math.cos(a))
    for bit in (sim.C_ENEMY_NEAR, sim.C_INTRUDER, sim.C_INTRUDER_IN_ZONE):
        assert senses(sc, bit) == seen, (bit, fov, angle)
    assert not senses(sc, sim.C_ENEMY_CLOSE)  # two units: near, not close


def test_a_robot_close_behind_an_opponent_is_not_close_to_it():
    sc = scene(180.0)
    sc.place("red1", 2.0, 3.0)
    sc.place("blue1", 2.0, 2.0)  # one unit behind: within close range and tag range
    sc.face("red1", 0.0, 1.0)
    assert not senses(sc, sim.C_ENEMY_CLOSE) and not senses(sc, sim.C_ENEMY_NEAR)
    sc.face("red1", 0.0, -1.0)
    assert senses(sc, sim.C_ENEMY_CLOSE) and senses(sc, sim.C_ENEMY_NEAR)


@pytest.mark.parametrize("fov, facing, tagged", [
    (180.0, (0.0, 1.0), False),  # the intruder is behind it: the Tag has no target
    (180.0, (0.0, -1.0), True),
    (360.0, (0.0, 1.0), True),  # all around: today's game
])
def test_an_opponents_tag_pursues_only_what_it_sees(fov, facing, tagged):
    sc = scene(fov)
    sc.place("red1", 2.0, 3.0)
    sc.place("blue1", 2.0, 1.8)  # 1.2 away, inside DL's zone, in red's territory
    sc.face("red1", *facing)
    sc.force("red1", "Tag")
    sc.step()
    assert bool(sc.snapshot().tagged[0]) == tagged


@pytest.mark.parametrize("facing, chased", [((0.0, 1.0), False), ((0.0, -1.0), True)])
def test_a_carrier_behind_an_opponent_is_not_chased(facing, chased):
    """Our carrier 1.8 from red1 (within chase range, outside tag range), 34 degrees off
    heading (0, -1): unseen it is neither sensed nor pursued; seen, red1 turns towards it,
    closes in and catches it in one step."""
    sc = scene(120.0)
    sc.place("red1", 6.0, 3.0)  # outside DL's zone: only the carrier rule makes it chase
    sc.place("blue1", 5.0, 1.5)
    sc.give_flag("blue1")
    sc.face("red1", *facing)
    assert senses(sc, sim.C_CARRIER_NEAR) == chased
    sc.force("red1", "Tag")
    sc.step()
    snap = sc.snapshot()
    assert bool(snap.tagged[0]) == chased
    if chased:  # the carrier dropped the flag; the pursuit turned red1 towards it
        assert sc.state[2][sim.G_HOLD_RED] == -1
        np.testing.assert_allclose(sc.heading("red1"), np.array([-1.0, -1.5]) / math.hypot(1, 1.5))
    else:
        np.testing.assert_allclose(sc.heading("red1"), facing)


def test_a_robot_faces_the_way_it_last_moved_and_the_enemy_after_a_respawn():
    sc = scene(360.0)
    for r in range(3):
        np.testing.assert_allclose(sc.heading(r), [0.0, 1.0])  # at the start: the enemy
    for r in range(3, 6):
        np.testing.assert_allclose(sc.heading(r), [0.0, -1.0])
    sc.state[0][0, sim.I_OUT] = 0  # blue1 moves now
    sc.place("blue1", 1.0, -4.0)
    start = sc.position("blue1")
    sc.step({"blue1": "Move(bF3)"})
    way = sc.position("blue1") - start
    np.testing.assert_allclose(sc.heading("blue1"), way / np.linalg.norm(way))
    target = point("bF3")
    np.testing.assert_allclose(sc.heading("blue1"), (target - start) / np.linalg.norm(target - start))
    sc.face("blue1", -1.0, 0.0)
    sc.place("red1", 2.0, 3.0)
    sc.place("blue1", 2.0, 2.0)  # an intruder in DL's zone, red1 facing it
    sc.force("red1", "Tag")
    sc.step()
    assert sc.snapshot().tagged[0]
    np.testing.assert_allclose(sc.heading("blue1"), [0.0, 1.0])  # respawned facing the enemy


def point(name: str) -> np.ndarray:
    config = domain(360.0).info["config"]
    return config.points()[config.point_names().index(name)]


def test_our_robots_see_all_around_whatever_the_opponents_view():
    """The view is the opponents': our Tag catches an intruder behind the tagger."""
    sc = scene(60.0)
    sc.freeze("red1")
    sc.state[0][0, sim.I_OUT] = 0
    sc.place("blue1", 5.0, -2.0)
    sc.face("blue1", 0.0, -1.0)  # away from the intruder
    sc.place("red1", 5.0, -0.8)  # red1, frozen, stands in our territory behind blue1
    sc.step({"blue1": "Tag"})
    assert sc.snapshot().tagged[RED1]


@pytest.mark.parametrize("bad", [0.0, -10.0, 360.5, float("nan")])
def test_the_field_of_view_is_checked(bad):
    with pytest.raises(ConfigError, match="opponent_fov must"):
        ctf.CTFConfig(opponent_fov=bad)


def test_a_full_view_is_the_game_without_one():
    """A view of 360 degrees skips the test (the old game's numbers, to the bit)."""
    assert domain(360.0).params[0][sim.PF_FOV_COS] < -1.0
    assert domain(180.0).params[0][sim.PF_FOV_COS] == pytest.approx(0.0, abs=1e-12)


# --- games stored before the field existed -------------------------------------------------


def test_a_stored_game_without_the_field_is_played_as_it_was(monkeypatch):
    """A game stored whole (a run's config.toml, a controller's meta) that lacks a field
    added since takes the value it was played with; a file a user writes takes today's
    default; a stored value is kept."""
    from stratagem.domains.ctf import config as ctf_config
    from stratagem.domains.ctf.configfile import parse_domain_config

    monkeypatch.setitem(ctf_config.STORED_BEFORE, "opponent_fov", 270.0)  # unlike the default
    doc = {"ctf": {"speed": 1.0}}
    assert parse_domain_config(doc, "stored", stored=True).ctf.opponent_fov == 270.0
    assert parse_domain_config(doc, "a user's file").ctf.opponent_fov == (
        ctf.CTFConfig().opponent_fov)
    kept = {"ctf": {"opponent_fov": 90.0}}
    assert parse_domain_config(kept, "stored", stored=True).ctf.opponent_fov == 90.0
    assert ctf_config.stored_game({"x": 1}) == {"opponent_fov": 270.0, "x": 1}


def test_the_version2_game_and_its_file_see_all_around():
    from stratagem.runs.ctf import load_config

    assert ctf.version2().opponent_fov == 360.0
    assert load_config("ctf-v2.toml").ctf == ctf.version2()


def test_the_all_around_file_is_todays_game_with_the_old_view():
    from stratagem.runs.ctf import load_config

    assert load_config("ctf-all-around").ctf == ctf.CTFConfig(opponent_fov=360.0)
    assert ctf.CTFConfig().opponent_fov < 360.0  # today's opponents do not see behind them


def test_a_controller_made_before_the_view_replays_in_its_own_game():
    """A controller file's meta.domain_config is a game stored whole: without the field it
    was made for opponents that saw all around, and it is played so; a train run's stored
    [domain] table too (the registry's recipe)."""
    from types import SimpleNamespace

    from stratagem.domains.ctf.configfile import DomainSpec
    from stratagem.domains.registry import _ctf
    from stratagem.runs.ctf import game

    doc = DomainSpec(ctf.CTFConfig()).to_doc()
    del doc["ctf"]["opponent_fov"]
    old = SimpleNamespace(meta={"domain_config": doc}, n_agents=3)
    assert game({}, [("old.json", old)]).ctf.opponent_fov == 360.0
    assert _ctf("E1", game=doc).info["config"].opponent_fov == 360.0
    doc["ctf"]["opponent_fov"] = 90.0
    assert game({}, [("new.json", old)]).ctf.opponent_fov == 90.0
