"""The macro-action wrapper's pieces one at a time (``stratagem.integrations.macro_pettingzoo``):
its checks and their messages, the opponents' switching clock and random stream, and what
one call of the simulator sums and ends on. Worked by hand on small environments."""

from __future__ import annotations

import numpy as np
import pytest

from stratagem.errors import ConfigError
from stratagem.integrations import macro_pettingzoo as MP
from stratagem.integrations.macro_pettingzoo import (
    MacroAction,
    SwitchingTactics,
    Tactic,
    TeamAgent,
    macro_domain,
)
from test_macro_pettingzoo import R1, R2, Clock

A, B = Tactic("A", lambda o, rng: 0), Tactic("B", lambda o, rng: 1)


# --- SwitchingTactics and the opponents' forms ---------------------------------------------

@pytest.mark.parametrize("tactics, weights, period, why", [
    ((), np.ones((0, 0)), 5, "weights"),                     # no tactic at all
    ((A, B), np.eye(3), 5, "weights"),                        # the wrong shape alone
    ((A, B), [[1.5, -0.5], [0.0, 1.0]], 5, "weights"),       # a negative entry, rows sum to 1
    ((A, B), [[0.5, 0.4], [0.0, 1.0]], 5, "weights"),        # a row summing to 0.9
    ((A, B), [[0.5, 0.5], [0.0, 1.0]], 0, "period"),
])
def test_switching_weights_and_period_are_checked_one_condition_at_a_time(tactics, weights,
                                                                          period, why):
    with pytest.raises(ConfigError) as info:
        SwitchingTactics(tactics, weights, period=period)
    if why == "weights":
        shape = np.asarray(weights).shape
        s = len(tactics)
        assert str(info.value) == (f"switching weights must be a row-stochastic ({s}, {s}) "
                                   f"array over the tactics {[t.name for t in tactics]}, got "
                                   f"shape {shape}")
    else:
        assert str(info.value) == "period must be >= 1 primitive steps, got 0"


def test_valid_weights_with_zeros_and_ones_are_kept_as_floats():
    st = SwitchingTactics((A, B), [[0, 1], [1, 0]], period=1)
    assert st.weights.dtype == np.float64 and st.weights.tolist() == [[0.0, 1.0], [1.0, 0.0]]
    SwitchingTactics((A, B, Tactic("C", lambda o, rng: 2)),
                     [[0.2, 0.3, 0.5], [1, 0, 0], [0, 0.5, 0.5]])


def test_a_single_tactic_is_an_opponent_that_never_switches_and_starts_in_it():
    st = MP._switching(A)
    assert st.tactics == (A,) and st.weights.tolist() == [[1.0]]
    assert st.period == 1 and st.start == 0
    same = SwitchingTactics((A, B), np.eye(2))
    assert MP._switching(same) is same
    with pytest.raises(ConfigError) as info:
        MP._switching("A")
    assert str(info.value) == "an opponent is a Tactic or SwitchingTactics, got str"


# --- macro_domain's checks and what it hands on ---------------------------------------------

class ClosingClock(Clock):
    closed = 0

    def close(self):
        ClosingClock.closed += 1


def test_macro_domain_names_what_is_wrong():
    with pytest.raises(ConfigError) as info:
        macro_domain("clock", Clock, {}, {"e": A}, horizon=5)
    assert str(info.value) == "clock: name at least one agent of ours"
    cases = [({"r1": R1, "r2": R2, "e": R1}, {"e": A}, "both ['e'], neither [], not in the "
              "environment []"),
             ({"r1": R1}, {"e": A}, "both [], neither ['r2'], not in the environment []"),
             ({"r1": R1, "r2": R2, "x": R1}, {"e": A}, "both [], neither [], not in the "
              "environment ['x']")]
    for ours, opponents, detail in cases:
        with pytest.raises(ConfigError) as info:
            macro_domain("clock", Clock, ours, opponents, horizon=5)
        assert str(info.value) == ("clock: every agent of the environment ['r1', 'r2', 'e'] "
                                   f"must be ours or an opponent, once: {detail}")
    no_actions = TeamAgent([], R1.observe, R1.obs_names)
    no_names = TeamAgent(R1.macro_actions, R1.observe, [])
    for bad in (no_actions, no_names):  # each missing part alone
        with pytest.raises(ConfigError) as info:
            macro_domain("clock", Clock, {"r1": bad, "r2": R2}, {"e": A}, horizon=5)
        assert str(info.value) == "clock: agent 'r1' needs macro-actions and obs_names"


def test_macro_domain_closes_its_check_environment_and_hands_every_setting_on():
    ClosingClock.closed = 0
    d = macro_domain("clock", ClosingClock, {"r1": R1, "r2": R2}, {"e": A}, horizon=7)
    assert ClosingClock.closed == 1  # the environment built for the check is closed
    assert d.name == "clock" and d.discount == 1.0 and d.horizon == 7
    assert d.info["opponents"] == {"e": ["A"]}
    d = macro_domain("clock", Clock, {"r1": R1, "r2": R2},
                     {"e": SwitchingTactics((A, B), np.eye(2))}, horizon=7, discount=0.5,
                     time_limit=3.0, reward_range=(-1.0, 2.0), info={"note": 1})
    assert d.discount == 0.5 and d.time_limit == 3.0 and d.reward_range == (-1.0, 2.0)
    assert d.info["opponents"] == {"e": ["A", "B"]} and d.info["note"] == 1
    env = d.factory()
    assert env.discount == 0.5 and env.team_reward is None

    def total(rewards):
        return sum(rewards.values())

    d = macro_domain("clock", Clock, {"r1": R1, "r2": R2}, {"e": A}, horizon=7,
                     team_reward=total)
    assert d.factory().team_reward is total


# --- the opponents' clock and random stream -------------------------------------------------

class Recorder(Clock):
    """The clock, recording the opponent's primitive actions and its own reset seeds."""

    def reset(self, seed=None, options=None):
        self.seeds = [*getattr(self, "seeds", []), seed]
        return super().reset(seed, options)


def _env(opponent, ours=None, team_reward=None, discount=1.0, env_fn=Recorder):
    return MP.MacroEnvFactory(env_fn, ours or {"r1": R1, "r2": R2}, {"e": MP._switching(opponent)},
                              team_reward, discount)()


def test_a_switching_opponent_decides_every_period_steps_after_the_first():
    """u swaps A and B for sure; period 2; start A: steps 0, 1 A; 2, 3 B; 4 A. (Two calls:
    r1's 'short' ends after 3 steps, then r2's 'long' after 5.)"""
    swap = SwitchingTactics((A, B), [[0, 1], [1, 0]], period=2, start=0)
    env = _env(swap)
    env.reset(3)
    env.step({"r1": 0, "r2": 0})  # r1 'short' ends after 3 steps
    env.step({"r1": 0})           # 2 more: r2's 'long' ends at 5
    assert [a["e"] for a in env.env.log] == [0, 0, 1, 1, 0]
    assert env.tactic("e") == "A" and env.env.seeds == [3]
    swap3 = SwitchingTactics((A, B), [[0, 1], [1, 0]], period=3, start=1)
    env = _env(swap3)
    env.reset(3)
    env.step({"r1": 0, "r2": 0})
    env.step({"r1": 0})
    assert [a["e"] for a in env.env.log] == [1, 1, 1, 0, 0]
    assert env.tactic("e") == "A"
    env = _env(SwitchingTactics((A, B), [[0, 1], [1, 0]], period=1, start=0))
    env.reset(3)
    env.step({"r1": 0, "r2": 0})
    assert [a["e"] for a in env.env.log] == [0, 1, 0]  # a decision after every step


def test_the_starting_tactic_is_drawn_from_the_seeds_second_stream():
    free = SwitchingTactics((A, B), np.eye(2), period=2)  # never switches once started
    starts = set()
    for seed in range(12):
        env = _env(free)
        env.reset(seed)
        want = int(np.random.default_rng([seed, 1]).integers(2))
        assert env._tactic["e"] == want
        starts.add(want)
    assert starts == {0, 1}


def test_an_opponent_sees_its_observation_and_draws_from_the_episode_stream():
    """One tactic that never switches: it draws nothing to start or switch, so its draws
    are the stream's first numbers, one per primitive step; and it sees the clock."""
    seen = []

    def policy(obs, rng):
        seen.append((obs, float(rng.random())))
        return 0

    env = _env(Tactic("P", policy))
    env.reset(5)
    env.step({"r1": 0, "r2": 0})
    want = np.random.default_rng([5, 1]).random(3)
    assert [o for o, _ in seen] == [0, 1, 2]
    np.testing.assert_array_equal([x for _, x in seen], want)


# --- one call: the macro-actions' policies, the reward summed, the end ----------------------

def test_our_policies_see_their_observation_and_the_team_reward_is_ours_alone():
    looked = []
    watch = TeamAgent([MacroAction("w", lambda o: looked.append(o) or 0, steps=2)],
                      observe=lambda seen: 0, obs_names=["x"])
    env = _env(A, ours={"r1": watch, "r2": R2})
    env.reset(0)
    out = env.step({"r1": 0, "r2": 0})
    assert looked == [0, 1] and out.steps == 2
    # default: the mean over r1 and r2 (the opponent's -100 left out): (10 + 20) / 2 + ...
    assert out.reward == pytest.approx(((10 + 0) + (10 + 2)) / 2 + ((20 + 0) + (20 + 2)) / 2)
    env = _env(A, ours={"r1": watch, "r2": R2}, team_reward=lambda r: r["e"] + r["r1"])
    env.reset(0)
    assert env.step({"r1": 0, "r2": 0}).reward == pytest.approx((-100 + 10) + (-100 + 20))


def test_rewards_inside_one_call_are_discounted_from_its_first_step():
    env = _env(A, discount=0.5)
    env.reset(0)
    out = env.step({"r1": 0, "r2": 0})  # r1 'short': 3 steps; rewards 10 t + 1 and 10 t + 2
    r = [((10 * t + 1) + (10 * t + 2)) / 2 for t in (1, 2, 3)]
    assert out.steps == 3 and out.reward == pytest.approx(r[0] + 0.5 * r[1] + 0.25 * r[2])


class Ends(Clock):
    """The clock, ending after step 2 in the way named: one flag of one agent, or no agents."""

    def __init__(self, how):
        self.how = how

    def step(self, actions):
        obs, rewards, terms, truncs, info = super().step(actions)
        if self.t == 2:
            kind, agent = self.how
            if kind == "none":
                self.agents = []
            else:
                (terms if kind == "term" else truncs)[agent] = True
        return obs, rewards, terms, truncs, info


@pytest.mark.parametrize("how, over", [
    (("term", "r2"), True), (("trunc", "r1"), True), (("none", None), True),
    (("term", "e"), False), (("trunc", "e"), False),  # an opponent's end is not ours
])
def test_the_episode_ends_when_one_of_ours_ends_or_nobody_is_left(how, over):
    env = _env(A, env_fn=lambda: Ends(how))
    env.reset(0)
    out = env.step({"r1": 0, "r2": 0})  # 'short' would run 3 steps
    assert out.done is over and out.steps == (2 if over else 3)


def test_an_environment_that_lists_no_agents_has_none_of_ours():
    class Nameless:  # no possible_agents attribute
        def reset(self, seed=None, options=None):
            return {}, {}

    with pytest.raises(ConfigError) as info:
        macro_domain("bare", Nameless, {"r1": R1}, {}, horizon=5)
    assert str(info.value) == ("bare: every agent of the environment [] must be ours or an "
                               "opponent, once: both [], neither [], not in the environment "
                               "['r1']")


def test_a_macro_action_needs_a_termination_rule_and_a_positive_length():
    with pytest.raises(ConfigError) as info:
        MacroAction("idle", lambda o: 0)
    assert str(info.value) == ("macro-action 'idle' needs a termination rule: steps=N, "
                               "until=fn(obs, steps_run) or both")
    for steps in (0, -2, True, False):
        with pytest.raises(ConfigError) as info:
            MacroAction("go", lambda o: 0, steps=steps)
        assert str(info.value) == f"macro-action 'go': steps must be >= 1, got {steps}"
    assert MacroAction("go", lambda o: 0, steps=1).ended(None, 1)
    assert not MacroAction("go", lambda o: 0, steps=2).ended(None, 1)
    until = MacroAction("go", lambda o: 0, until=lambda o, run: o == 3)
    assert until.steps is None and until.ended(3, 1) and not until.ended(2, 9)
