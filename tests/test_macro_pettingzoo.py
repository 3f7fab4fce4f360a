"""Macro-actions over a ParallelEnv (``stratagem.integrations.macro_pettingzoo``), by hand.

A clock environment with no randomness: after primitive step t every agent sees t and
our agents earn ``10 t + p`` (p their primitive action), so every reward says when it
was earned and by what. The scenarios below are worked out on paper: how long each
macro-action runs (a fixed length, a predicate, both: the first to fire), what the
macro-observation reads (the raw observations from the one the macro-action started on
to the one it ended on), and the discounting inside one call (``sum_j gamma**j r_j``,
j counted from the call's first step) and across calls (the engine's ``gamma**t``).
"""

from __future__ import annotations

import numpy as np
import pytest

from stratagem.controller import SampleBatch
from stratagem.engine import simulate
from stratagem.integrations.macro_pettingzoo import MacroAction, Tactic, TeamAgent, macro_domain

END = 12  # the clock truncates every agent after this many primitive steps


class Clock:
    """A ParallelEnv without randomness: obs t, rewards 10 t + primitive action."""

    possible_agents = ["r1", "r2", "e"]

    def reset(self, seed=None, options=None):
        self.t, self.agents, self.log = 0, list(self.possible_agents), []
        return dict.fromkeys(self.agents, 0), {a: {} for a in self.agents}

    def step(self, actions):
        self.log.append(dict(actions))
        self.t += 1
        obs = dict.fromkeys(self.agents, self.t)
        rewards = {"r1": 10.0 * self.t + actions["r1"], "r2": 10.0 * self.t + actions["r2"],
                   "e": -100.0}
        over = self.t >= END
        truncs = dict.fromkeys(self.agents, over)
        terms = dict.fromkeys(self.agents, False)
        if over:
            self.agents = []
        return obs, rewards, terms, truncs, {}


R1 = TeamAgent(
    [MacroAction("short", lambda o: 1, steps=3),
     MacroAction("to4", lambda o: 3, until=lambda o, run: o % 4 == 0),
     MacroAction("cap", lambda o: 4, steps=2, until=lambda o, run: o % 4 == 0)],
    observe=lambda seen: min(len(seen) - 1, 5),  # primitive steps the macro-action ran
    obs_names=[f"n{i}" for i in range(6)])
R2 = TeamAgent(
    [MacroAction("long", lambda o: 2, steps=5),
     MacroAction("both", lambda o: 0, steps=4, until=lambda o, run: run >= 2)],
    observe=lambda seen: seen[-1] % 3,  # the raw observation it ended on
    obs_names=["m0", "m1", "m2"])


def clock_domain(discount: float, horizon: int = 20):
    return macro_domain("clock", Clock, {"r1": R1, "r2": R2},
                        {"e": Tactic("idle", lambda o, rng: 0)}, horizon=horizon,
                        discount=discount)


def test_each_call_runs_until_the_first_macro_action_ends_discounted_within_the_call():
    env = clock_domain(0.5).factory()
    env.reset(seed=3)
    # 1: r1 short (3 steps), r2 long (5): steps 1-3, each paying 10 t + (1 + 2) / 2
    obs, reward, done, steps = env.step({"r1": 0, "r2": 0})
    assert (obs, steps, done) == ({"r1": 3}, 3, False)
    assert reward == pytest.approx(11.5 + 0.5 * 21.5 + 0.25 * 31.5)  # gamma**j from the call
    # 2: r1 starts short again, r2 runs on to its 5th step: steps 4-5
    obs, reward, done, steps = env.step({"r1": 0})
    assert (obs, steps) == ({"r2": 5 % 3}, 2)
    assert reward == pytest.approx(41.5 + 0.5 * 51.5)
    # 3: r2 starts "both" (ends at its 2nd step); r1 ends its 3rd step at t = 6
    obs, reward, done, steps = env.step({"r2": 1})
    assert (obs, steps, reward) == ({"r1": 3}, 1, pytest.approx(60.0 + 0.5))
    # 4: r1 starts "to4" (until the clock is a multiple of 4); r2 "both" ends at t = 7
    obs, reward, done, steps = env.step({"r1": 1})
    assert (obs, steps, reward) == ({"r2": 7 % 3}, 1, pytest.approx(70.0 + 1.5))
    # 5: r2 long again; r1 "to4" ends at t = 8, after 2 steps
    obs, reward, done, steps = env.step({"r2": 0})
    assert (obs, steps, reward) == ({"r1": 2}, 1, pytest.approx(80.0 + 2.5))
    # the primitive actions the environment received, step by step
    assert [(a["r1"], a["r2"], a["e"]) for a in env.env.log] == [
        (1, 2, 0), (1, 2, 0), (1, 2, 0), (1, 2, 0), (1, 2, 0), (1, 0, 0), (3, 0, 0), (3, 2, 0)]


def test_a_macro_action_with_both_rules_ends_at_the_first_and_the_episode_end_is_done():
    env = clock_domain(1.0).factory()
    env.reset(seed=0)
    # r2 "both" (4 steps, or until its 2nd): the predicate fires first, at t = 2
    assert env.step({"r1": 0, "r2": 1})[::3] == ({"r2": 2}, 2)
    # r2 long from t = 2 (ends at 7); r1 short ends its 3rd step at t = 3
    assert env.step({"r2": 0})[::3] == ({"r1": 3}, 1)
    # r1 "cap" (2 steps, or until the clock is a multiple of 4): the predicate, at t = 4
    assert env.step({"r1": 2})[::3] == ({"r1": 1}, 1)
    # "cap" again from t = 4: the length fires first, at t = 6
    assert env.step({"r1": 2})[::3] == ({"r1": 2}, 2)
    # r1 short from t = 6 (ends at 9); r2 long ends at t = 7, its 5th step
    assert env.step({"r1": 0})[::3] == ({"r2": 7 % 3}, 1)
    assert env.step({"r2": 0})[::3] == ({"r1": 3}, 2)
    # r1 short from 9 and r2 long from 7 would both end at 12, where the clock truncates:
    # the episode is done, nobody decides
    obs, reward, done, steps = env.step({"r1": 0})
    assert (obs, done, steps) == ({}, True, 3)
    assert reward == pytest.approx(sum(10 * t + 1.5 for t in (10, 11, 12)))
    assert [a["r1"] for a in env.env.log] == [1, 1, 1, 4, 4, 4, 1, 1, 1, 1, 1, 1]


def one_node(acts) -> SampleBatch:
    n = len(acts)
    return SampleBatch(np.array(acts, dtype=np.int64).reshape(1, n, 1),
                       np.zeros((1, n, 1, 6), dtype=np.int64), np.zeros((1, n), dtype=np.int64))


@pytest.mark.parametrize("discount", [1.0, 0.9, 0.5])
def test_an_episodes_return_is_every_primitive_step_discounted_from_the_start(discount):
    """r1 always short (ends at 3, 6, 9, 12), r2 always long (5, 10): calls of 3, 2, 1, 3,
    1 and 2 primitive steps; the return is sum_t gamma**(t-1) (10 t + 1.5), t = 1..12."""
    want = sum(discount ** (t - 1) * (10 * t + 1.5) for t in range(1, END + 1))
    res = simulate(clock_domain(discount), one_node((0, 0)), 2, seed=1)
    assert res.returns[0] == pytest.approx([want, want], rel=1e-12)
    assert res.lengths[0].tolist() == [END, END]
    # the horizon cuts the episode after the call that reaches it: 3 + 2 + 1 + 3 >= 7
    cut = simulate(clock_domain(discount, horizon=7), one_node((0, 0)), 1, seed=1)
    assert cut.returns[0, 0] == pytest.approx(
        sum(discount ** (t - 1) * (10 * t + 1.5) for t in range(1, 10)), rel=1e-12)
    assert cut.lengths[0, 0] == 7


def test_the_pettingzoo_adapter_hands_out_each_call_at_its_own_time():
    """Through ``MacroActionParallelEnv``: one step per decision, its primitive steps, its
    reward weighted by gamma**t at the call's first step; the rewards sum to the return."""
    pytest.importorskip("pettingzoo", reason="the pettingzoo extra (make install puts it in) is missing")
    from stratagem.integrations.pettingzoo import MacroActionParallelEnv

    gamma = 0.9
    env = MacroActionParallelEnv(clock_domain(gamma), seed=1)
    _, infos = env.reset()
    lengths, rewards = [], []
    while env.agents:
        acts = {a: 0 for a in env.agents if infos[a]["mac_done"]}
        _, rew, _, _, infos = env.step(acts)
        lengths.append(infos["r1"]["primitive_steps"])
        rewards.append(rew["r1"])
    assert lengths == [3, 2, 1, 3, 1, 2]
    starts = np.cumsum([0, *lengths[:-1]])
    per_call = [sum(gamma ** (t - 1 - s) * (10 * t + 1.5) for t in range(s + 1, s + n + 1))
                for s, n in zip(starts, lengths, strict=True)]
    assert rewards == pytest.approx([gamma ** s * r for s, r in zip(starts, per_call,
                                                                    strict=True)], rel=1e-12)
    assert sum(rewards) == pytest.approx(
        simulate(clock_domain(gamma), one_node((0, 0)), 1, seed=1).returns[0, 0], rel=1e-12)
