"""A Python domain's simulator object: its protocol, the check of what it returns, one
object per process, and the four domain functions over it (DESIGN.md §10).

``stratagem.domains.python`` describes the protocol in full and builds the domain
(``python_domain``); ``stratagem.domains.python_pool`` runs its episodes. Both use
what is here:

* ``PythonEnv`` and ``Transition``: what the simulator object offers and what its
  ``step`` returns; ``check_transition`` checks every such output and names the
  episode, the step and the agent in a ``PythonDomainError``;
* ``env_for``: the simulator object of a domain in this process, built once;
* ``make_state``, ``reset``, ``step``, ``snapshot``: the numba-domain interface
  (``stratagem.engine.domain``) in plain Python. ``Domain.module`` of a Python domain
  names this module, so code that steps a domain one primitive step at a time (the
  PettingZoo adapter, ``python_pool.trace``) runs it as it runs any other.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple, Protocol

import numpy as np

from stratagem.errors import StratagemError

MODULE = "stratagem.domains.python_sim"  # what Domain.module of a Python domain names


class PythonDomainError(StratagemError):
    """A Python domain raised, hung or returned malformed output (names episode, step, agent)."""


class Transition(NamedTuple):
    """What ``step`` returns (a plain tuple in this order works as well)."""

    observations: Mapping[str, int]  # macro-observation of each agent whose macro-action ended
    reward: float  # team reward of this call's primitive steps, discounted within the call
    done: bool  # the episode ended
    steps: int = 1  # primitive steps run by this call


class PythonEnv(Protocol):
    """The protocol a Python domain's simulator object follows (see the module docstring)."""

    def reset(self, seed: int) -> None:
        """Start an episode determined by ``seed``."""

    def step(self, actions: Mapping[str, int]) -> Transition:
        """Start the deciding agents' macro-actions; run until one ends or the episode does."""


# --- checking what a simulator returns -------------------------------------------------


def check_transition(domain: Any, out: Any, where: str) -> tuple[dict[int, int], float, bool, int]:
    """``step``'s output as (agent index -> observation, reward, done, steps), or a clear error.

    ``domain`` has ``agent_names`` and ``obs_names`` (a ``Domain``); ``where``
    names the episode and step for the message ("python domain 'x', episode 3
    of sample 0, step 7").
    """
    if not isinstance(out, tuple) or len(out) not in (3, 4):
        raise PythonDomainError(f"{where}: step must return (observations, reward, done[, steps]), "
                                f"got {type(out).__name__} {_show(out)}")
    observations, reward, done = out[0], out[1], out[2]
    steps = out[3] if len(out) == 4 else 1
    if not isinstance(observations, Mapping):
        raise PythonDomainError(f"{where}: observations must be a dict agent -> macro-observation "
                                f"index, got {type(observations).__name__} {_show(observations)}")
    index = {a: k for k, a in enumerate(domain.agent_names)}
    obs: dict[int, int] = {}
    for agent, o in observations.items():
        if agent not in index:
            raise PythonDomainError(f"{where}: observation for unknown agent {agent!r}; our agents "
                                    f"are {list(domain.agent_names)}")
        k = index[agent]
        if isinstance(o, np.ndarray) and o.shape == ():
            o = o.item()
        n = len(domain.obs_names[k])
        if isinstance(o, bool) or not isinstance(o, (int, np.integer)) or not 0 <= o < n:
            raise PythonDomainError(f"{where}, agent {agent!r}: macro-observation {_show(o)} is "
                                    f"not an index in [0, {n}) ({n} macro-observations)")
        obs[k] = int(o)
    if isinstance(reward, np.ndarray) and reward.shape == ():
        reward = reward.item()
    if isinstance(reward, bool) or not isinstance(reward, (int, float, np.integer, np.floating)) \
            or not math.isfinite(float(reward)):
        raise PythonDomainError(f"{where}: reward must be a finite number, got {_show(reward)}")
    if not isinstance(done, (bool, np.bool_)):
        raise PythonDomainError(f"{where}: done must be a bool, got {type(done).__name__} "
                                f"{_show(done)}")
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise PythonDomainError(f"{where}: steps must be a positive integer, got {_show(steps)}")
    if not done and not obs:
        raise PythonDomainError(f"{where}: no agent's macro-action ended and the episode is not "
                                "done; step must run until one ends (nobody would decide next)")
    return obs, float(reward), bool(done), int(steps)


def _show(value: Any, width: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."


# --- building the simulator object, once per process and domain ------------------------

_ENVS: dict[str, tuple[Callable, PythonEnv]] = {}  # key -> (factory, its simulator object)
_MAX_ENVS = 8


def env_for(domain: Any, key: str) -> PythonEnv:
    """The simulator object of ``domain`` (a ``PythonDomain``: its name and factory) in this
    process (built on first use)."""
    return _build(key, domain.name, domain.factory)


def _build(key: str, name: str, factory: Callable[[], PythonEnv]) -> PythonEnv:
    """The cached object of ``key`` if ``factory`` built it (an ``id`` may be reused), else a new one."""
    cached = _ENVS.get(key)
    if cached is not None and cached[0] is factory:
        return cached[1]
    try:
        env = factory()
    except Exception as err:
        raise PythonDomainError(f"python domain {name!r}: its factory raised "
                                f"{type(err).__name__}: {err}") from err
    for method in ("reset", "step"):
        if not callable(getattr(env, method, None)):
            raise PythonDomainError(f"python domain {name!r}: the factory's object "
                                    f"({type(env).__name__}) has no {method}() method")
    _ENVS.pop(key, None)
    if len(_ENVS) >= _MAX_ENVS:
        _ENVS.pop(next(iter(_ENVS)))
    _ENVS[key] = (factory, env)
    return env


# --- the numba-domain interface, in Python (for one-step-at-a-time callers) ------------


class _Spec(NamedTuple):
    name: str
    agent_names: tuple[str, ...]
    obs_names: tuple[tuple[str, ...], ...]


class _State:
    """One episode of a Python domain seen one primitive step at a time."""

    def __init__(self, domain: _Spec, env: PythonEnv):
        self.domain, self.env = domain, env
        self.episode_seed = 0
        self.calls = 0  # step() calls of the simulator this episode
        self.pending = 0  # primitive steps of the last call still to hand out
        self.result: tuple[dict[int, int], bool] = ({}, False)


def make_state(params: tuple) -> _State:
    """The simulator object (built once per process) wrapped for primitive-step callers."""
    factory, _, name, agent_names, obs_names = params
    spec = _Spec(name, agent_names, obs_names)
    return _State(spec, _build(f"shim-{id(factory)}", name, factory))


def reset(params: tuple, state: _State, rng: np.ndarray) -> None:
    """Reset with the stream key in ``rng`` as the seed (the engine's episode seed)."""
    state.episode_seed = int(rng[0])
    state.calls, state.pending, state.result = 0, 0, ({}, False)
    try:
        state.env.reset(state.episode_seed)
    except Exception as err:
        raise PythonDomainError(f"python domain {state.domain.name!r}, episode with seed "
                                f"{state.episode_seed}: reset raised {type(err).__name__}: {err}") from err


def step(params, state: _State, actions, started, obs, done, rng) -> tuple[float, bool]:
    """One primitive step: a simulator call of s steps is handed out as s steps, reward first."""
    done[:] = False
    if state.pending == 0:
        names = state.domain.agent_names
        deciding = {names[k]: int(actions[k]) for k in range(len(names)) if started[k]}
        where = (f"python domain {state.domain.name!r}, episode with seed {state.episode_seed}, "
                 f"step {state.calls}")
        try:
            out = state.env.step(deciding)
        except PythonDomainError:
            raise
        except Exception as err:
            raise PythonDomainError(f"{where} (agents deciding: {list(deciding)}): step raised "
                                    f"{type(err).__name__}: {err}") from err
        ob, reward, terminal, steps = check_transition(state.domain, out, where)
        state.calls += 1
        state.pending, state.result = steps, (ob, terminal)
    else:
        reward = 0.0
    state.pending -= 1
    if state.pending > 0:
        return reward, False
    ob, terminal = state.result
    for k, o in ob.items():
        done[k] = True
        obs[k] = o
    return reward, terminal


def snapshot(params, state: _State, out: np.ndarray) -> None:
    """The simulator's ``snapshot()`` if it has one, else zeros."""
    picture = getattr(state.env, "snapshot", None)
    out[:] = 0.0
    if callable(picture):
        row = np.asarray(picture(), dtype=np.float64).ravel()[: out.shape[0]]
        out[: row.shape[0]] = row
