"""One Python-domain episode's parts (``stratagem.domains.python_episode``), by hand: the
return's range check at its exact edges, the episode timer, the counting and stochastic
policies, and the messages of a failing or hung simulator."""

from __future__ import annotations

import random
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from stratagem.domains import python_episode as PE
from stratagem.domains.python_sim import PythonDomainError

RT = PE.RETURN_RANGE_RTOL


@pytest.mark.parametrize("lo, hi, total, ok", [
    (-3.0, 5.0, 5.0 + RT * 5.0, True),           # the slack is relative to the largest end
    (-3.0, 5.0, -3.0 - RT * 5.0, True),          # exactly at both edges
    (-3.0, 5.0, 5.0 + 1.2 * RT * 5.0, False),
    (-3.0, 5.0, -3.0 - 1.2 * RT * 5.0, False),
    (-3.0, 5.0, -3.0, True), (-3.0, 5.0, 5.0, True),
    (-0.5, 0.5, 0.5 + 0.9 * RT, True),           # small ends: a slack of at least RT
    (-0.5, 0.5, 0.5 + 1.5 * RT, False),
    (-8.0, 2.0, -8.0 - 7 * RT, True),            # the lower end the largest
    (-2.0, 8.0, 8.0 + 7 * RT, True),             # the upper end the largest
])
def test_an_episodes_return_is_checked_against_reward_range_with_relative_slack(lo, hi, total,
                                                                               ok):
    d = SimpleNamespace(reward_range=(lo, hi))
    if ok:
        PE._check_return(d, total, "here")
        return
    with pytest.raises(PythonDomainError) as info:
        PE._check_return(d, total, "here")
    assert str(info.value) == (f"here: the episode's return {total:.10g} lies outside the "
                               f"domain's reward_range [{lo:g}, {hi:g}]; give python_domain(...) "
                               "sound bounds of an episode's return, or reward_range=None")


def test_no_reward_range_checks_nothing():
    PE._check_return(SimpleNamespace(reward_range=None), 1e300, "here")


# --- the timer ----------------------------------------------------------------------------

def test_the_timer_is_armed_only_with_a_limit_in_the_main_thread(monkeypatch):
    assert PE._Deadline(1.0).armed is True and PE._Deadline(None).armed is False
    seen = []
    worker = threading.Thread(target=lambda: seen.append(PE._Deadline(1.0).armed))
    worker.start()
    worker.join()
    assert seen == [False]
    clock = iter([10.0, 10.5, 10.5000001])
    monkeypatch.setattr(PE.time, "monotonic", lambda: next(clock))
    d = PE._Deadline(0.5)
    assert d.start == 0.0
    d.armed = False  # no signal: only the clock is under test
    with d:
        assert d.start == 10.0
        assert not d.expired()  # exactly the limit: not past it
        assert d.expired()
    assert not PE._Deadline(None).expired()


class _Sim:
    """A simulator whose reset or step can sleep; one agent 'a' with two observations."""

    def __init__(self, reset_sleep=0.0, step_sleep=0.0, fail=None):
        self.reset_sleep, self.step_sleep, self.fail = reset_sleep, step_sleep, fail
        self.calls = 0

    def reset(self, seed):
        if self.fail == "reset":
            raise OSError("no device")
        time.sleep(self.reset_sleep)

    def step(self, actions):
        self.calls += 1
        if self.calls > 1:
            time.sleep(self.step_sleep)
        return {"a": 0}, 1.0, False


def _domain(limit):
    return SimpleNamespace(agent_names=("a",), obs_names=(("o0", "o1"),), horizon=50,
                           discount=1.0, time_limit=limit, reward_range=None)


def _policy():
    one = np.zeros((1, 1), np.int64)
    return PE._Tables(one, np.zeros((1, 1, 2), np.int64), np.zeros(1, np.int64))


def test_a_failing_reset_and_a_hung_simulator_are_named_with_where_they_were():
    with pytest.raises(PythonDomainError) as info:
        PE.run_episode(_Sim(fail="reset"), _domain(None), _policy(), 7, "ep 3")
    assert str(info.value) == "ep 3: reset raised OSError: no device"
    tail = ("; a hung simulator? raise time_limit in python_domain(...) if episodes are just "
            "long")
    with pytest.raises(PythonDomainError) as info:
        PE.run_episode(_Sim(reset_sleep=0.3), _domain(0.05), _policy(), 7, "ep 3")
    assert str(info.value) == "ep 3: the episode ran past the time limit of 0.05 s, in reset" + tail
    with pytest.raises(PythonDomainError) as info:
        PE.run_episode(_Sim(step_sleep=0.3), _domain(0.05), _policy(), 7, "ep 3")
    assert str(info.value) == ("ep 3: the episode ran past the time limit of 0.05 s, in step 1 "
                               "(agents deciding: ['a'])" + tail)
    total, steps = PE.run_episode(_Sim(), _domain(None), _policy(), 7, "ep 3")
    assert (total, steps) == (50.0, 50)


# --- the policies ----------------------------------------------------------------------------

def test_the_counting_policy_counts_entries_and_reads_in_integers():
    action = np.array([[0, 1], [1, 0]])
    nxt = np.array([[[1, 0], [1, 1]], [[0, 0], [1, 0]]])
    p = PE._Counting(action, nxt, np.array([0, 1]))
    assert p.entries.dtype == np.int64 and p.reads.dtype == np.int64
    assert p.begin(5) == ([0, 1], [0, 0])
    p.begin(6)
    assert p.advance(0, 0, 0) == (1, 1)  # agent 0 at node 0 sees 0 -> node 1
    assert p.advance(0, 1, 1) == (1, 1)
    assert p.advance(1, 1, 0) == (1, 0)
    assert p.advance(0, 0, 0) == (1, 1)  # the same read again
    assert p.entries.tolist() == [[2, 3], [0, 3]]
    reads = np.zeros((2, 2, 2), np.int64)
    reads[0, 1, 1] = reads[1, 1, 0] = 1
    reads[0, 0, 0] = 2
    np.testing.assert_array_equal(p.reads, reads)


def test_the_stochastic_policy_draws_from_its_episodes_stream_by_bisection():
    a_cdf = np.array([[[0.5, 1.0], [0.1, 1.0]]])  # one agent, two nodes, two actions
    n_cdf = np.array([[[[0.5, 1.0], [0.5, 1.0]], [[0.5, 1.0], [0.5, 1.0]]]])
    s_cdf = np.array([[0.5, 1.0]])
    p = PE._Stochastic(a_cdf, n_cdf, s_cdf)
    assert p._u is random.random  # before any episode: Python's generator
    nodes, act = p.begin(1234)
    u = random.Random(1234 ^ 0x5DEECE66D).random
    q = 0 if u() < 0.5 else 1
    assert nodes == [q] and act == [0 if u() < a_cdf[0, q, 0] else 1]
    p._u = lambda: 0.75
    assert p._draw([1.0, 2.0]) == 1  # an unnormalised row: 0.75 x 2 = 1.5
    assert p._draw([1.0, 4.0]) == 1 and p._draw([3.5, 4.0]) == 0
    p._u = lambda: 1.0  # the top end (rounding of u x total): the last entry, never past it
    assert p._draw([1.0, 2.0, 3.0]) == 2
