"""The Python simulator's checks and shims (``stratagem.domains.python_sim``), one at a time:
each refusal's exact message, the cache of simulator objects, and the primitive-step
interface (reset, step, snapshot) on a hand-written simulator."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from stratagem.domains import python_sim as PS
from stratagem.domains.python_sim import PythonDomainError, check_transition

D = SimpleNamespace(agent_names=("a", "b"), obs_names=(("o0", "o1"), ("o0", "o1", "o2")))
W = "python domain 'toy', episode with seed 3, step 4"


@pytest.mark.parametrize("out, message", [
    ([{"a": 0}, 1.0, False], "step must return (observations, reward, done[, steps]), got "
     "list [{'a': 0}, 1.0, False]"),
    (({"a": 0}, 1.0), "step must return (observations, reward, done[, steps]), got tuple "
     "({'a': 0}, 1.0)"),
    (([0], 1.0, False), "observations must be a dict agent -> macro-observation index, got "
     "list [0]"),
    (({"c": 0}, 1.0, False), "observation for unknown agent 'c'; our agents are ['a', 'b']"),
    (({"a": 2}, 1.0, False), "agent 'a': macro-observation 2 is not an index in [0, 2) (2 "
     "macro-observations)"),
    (({"a": 0}, np.array([1.0]), False), "reward must be a finite number, got array([1.])"),
    (({"a": 0}, float("inf"), False), "reward must be a finite number, got inf"),
    (({"a": 0}, 1.0, 0), "done must be a bool, got int 0"),
    (({"a": 0}, 1.0, False, True), "steps must be a positive integer, got True"),
    (({"a": 0}, 1.0, False, "2"), "steps must be a positive integer, got '2'"),
    (({"a": 0}, 1.0, False, 0), "steps must be a positive integer, got 0"),
    (({}, 1.0, False), "no agent's macro-action ended and the episode is not done; step must "
     "run until one ends (nobody would decide next)"),
])
def test_each_bad_transition_is_named_exactly(out, message):
    with pytest.raises(PythonDomainError) as info:
        check_transition(D, out, W)
    sep = ", " if message.startswith("agent ") else ": "
    assert str(info.value) == W + sep + message


def test_good_transitions_are_read_with_numpy_scalars_and_the_default_of_one_step():
    assert check_transition(D, ({"b": np.int64(2)}, np.array(2.5), np.bool_(False)), W) == (
        {1: 2}, 2.5, False, 1)
    assert check_transition(D, ({"a": np.array(1)}, 3, True, np.int64(4)), W) == (
        {0: 1}, 3.0, True, 4)
    assert check_transition(D, ({}, 0.0, True), W) == ({}, 0.0, True, 1)  # done: nobody decides


def test_long_values_are_cut_to_sixty_characters():
    assert PS._show("x" * 58) == repr("x" * 58)  # 60 characters with its quotes: whole
    cut = PS._show("x" * 59)
    assert cut == repr("x" * 59)[:57] + "..." and len(cut) == 60
    assert PS._show(list(range(5)), width=10) == "[0, 1, ..."


# --- the cache of simulator objects ----------------------------------------------------------

class Env:
    def reset(self, seed):
        self.seed = seed

    def step(self, actions):
        return {"a": 0}, 1.0, False


def test_a_factory_that_fails_or_builds_no_simulator_is_named(monkeypatch):
    monkeypatch.setattr(PS, "_ENVS", {})

    def boom():
        raise ValueError("boom")

    with pytest.raises(PythonDomainError) as info:
        PS._build("k", "toy", boom)
    assert str(info.value) == "python domain 'toy': its factory raised ValueError: boom"

    class NoStep:
        def reset(self, seed):
            pass

        step = None

    for cls, method in ((NoStep, "step"), (type("Bare", (), {}), "reset")):
        with pytest.raises(PythonDomainError) as info:
            PS._build("k", "toy", cls)
        assert str(info.value) == (f"python domain 'toy': the factory's object ({cls.__name__}) "
                                   f"has no {method}() method")
    assert PS._ENVS == {}


def test_the_cache_keeps_eight_objects_and_drops_the_least_recently_built(monkeypatch):
    monkeypatch.setattr(PS, "_ENVS", {})
    factories = [type(f"E{i}", (Env,), {}) for i in range(10)]
    for i in range(8):
        PS._build(f"k{i}", "toy", factories[i])
    first = PS._ENVS["k0"][1]
    assert PS._build("k0", "toy", factories[0]) is first  # the same factory: the same object
    PS._build("k0", "toy", factories[9])  # another factory under k0: rebuilt, now the newest
    assert isinstance(PS._ENVS["k0"][1], factories[9])
    PS._build("k8", "toy", factories[8])
    assert list(PS._ENVS) == ["k2", "k3", "k4", "k5", "k6", "k7", "k0", "k8"]
    PS._ENVS.clear()
    for i in range(3):
        PS._build(f"k{i}", "toy", factories[i])
    PS._build("k0", "toy", factories[9])  # rebuilt with room to spare: moved to the end
    assert list(PS._ENVS) == ["k1", "k2", "k0"]


def test_env_for_and_make_state_build_under_their_keys(monkeypatch):
    monkeypatch.setattr(PS, "_ENVS", {})
    d = SimpleNamespace(name="toy", factory=Env)
    env = PS.env_for(d, "run-1")
    assert PS._ENVS["run-1"] == (Env, env)
    state = PS.make_state((Env, None, "toy", ("a",), (("o0",),)))
    assert PS._ENVS[f"shim-{id(Env)}"][1] is state.env
    assert state.domain == PS._Spec("toy", ("a",), (("o0",),))
    assert (state.episode_seed, state.calls, state.pending, state.result) == (0, 0, 0, ({}, False))

    def boom():
        raise KeyError("x")

    with pytest.raises(PythonDomainError, match=r"^python domain 'named': its factory raised"):
        PS.env_for(SimpleNamespace(name="named", factory=boom), "run-2")
    with pytest.raises(PythonDomainError, match=r"^python domain 'named': its factory raised"):
        PS.make_state((boom, None, "named", ("a",), (("o0",),)))


# --- the primitive-step interface ------------------------------------------------------------

class Script(Env):
    """Two calls: the first runs 3 primitive steps (reward 6, agent a ends on 1), the second
    1 step and ends the episode."""

    def reset(self, seed):
        self.seed, self.calls = seed, 0

    def step(self, actions):
        self.calls += 1
        if self.calls == 1:
            return {"a": 1}, 6.0, False, 3
        return {}, 2.0, True

    def snapshot(self):
        return np.array([[1, 2], [3, 4]])


def _state(env_cls, monkeypatch):
    monkeypatch.setattr(PS, "_ENVS", {})
    return PS.make_state((env_cls, None, "toy", ("a", "b"), (("o0", "o1"), ("o0", "o1", "o2"))))


def test_a_call_of_several_steps_is_handed_out_step_by_step_reward_first(monkeypatch):
    state = _state(Script, monkeypatch)
    state.calls, state.pending, state.result = 5, 2, ({0: 1}, True)  # left from another episode
    PS.reset(None, state, np.array([17, 0]))
    assert state.env.seed == 17 and state.episode_seed == 17
    assert (state.calls, state.pending, state.result) == (0, 0, ({}, False))
    obs, done = np.zeros(2, np.int64), np.ones(2, bool)
    got = [PS.step(None, state, np.array([1, 0]), np.array([True, True]), obs, done, None)]
    assert not done.any()  # cleared at every step
    got.append(PS.step(None, state, np.array([0, 0]), np.array([False, False]), obs, done, None))
    got.append(PS.step(None, state, np.array([0, 0]), np.array([False, False]), obs, done, None))
    assert got == [(6.0, False), (0.0, False), (0.0, False)] and state.calls == 1
    assert done.tolist() == [True, False] and obs[0] == 1
    assert PS.step(None, state, np.array([0, 0]), np.array([True, False]), obs, done,
                   None) == (2.0, True)
    assert state.calls == 2 and not done.any()


def test_a_failing_reset_or_step_names_the_episode_and_the_deciding_agents(monkeypatch):
    class Fails(Env):
        def reset(self, seed):
            if seed == 9:
                raise RuntimeError("no reset")

        def step(self, actions):
            raise RuntimeError("no step")

    state = _state(Fails, monkeypatch)
    with pytest.raises(PythonDomainError) as info:
        PS.reset(None, state, np.array([9]))
    assert str(info.value) == ("python domain 'toy', episode with seed 9: reset raised "
                               "RuntimeError: no reset")
    PS.reset(None, state, np.array([4]))
    with pytest.raises(PythonDomainError) as info:
        PS.step(None, state, np.array([1, 2]), np.array([False, True]), np.zeros(2, np.int64),
                np.zeros(2, bool), None)
    assert str(info.value) == ("python domain 'toy', episode with seed 4, step 0 (agents "
                               "deciding: ['b']): step raised RuntimeError: no step")


def test_a_snapshot_is_the_simulators_picture_flattened_cut_or_padded_else_zeros(monkeypatch):
    state = _state(Script, monkeypatch)
    out = np.full(6, 7.0)
    PS.snapshot(None, state, out)
    assert out.tolist() == [1.0, 2.0, 3.0, 4.0, 0.0, 0.0]
    short = np.full(3, 7.0)
    PS.snapshot(None, state, short)
    assert short.tolist() == [1.0, 2.0, 3.0]
    plain = _state(Env, monkeypatch)
    out = np.full(4, 7.0)
    PS.snapshot(None, plain, out)
    assert out.tolist() == [0.0] * 4
