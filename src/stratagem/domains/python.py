"""Python domains: a black-box simulator given as a plain Python object (DESIGN.md §10).

The method needs only a simulator it can run (paper Section IV; its footnote:
"it is often easier to hand-code a simulator"). Besides numba domains
(``stratagem.domains.base``), a domain may be any Python object with two
methods, built in each worker process by a picklable ``factory``::

    class MyEnv:
        def reset(self, seed: int) -> None:
            '''Start an episode; every agent of our team then chooses a macro-action.'''
        def step(self, actions: dict[str, int]) -> Transition | tuple:
            '''Start ``actions[agent]`` (a macro-action index) for each agent whose
            macro-action ended (all of them after reset); run until at least one
            macro-action ends or the episode does.'''
            return observations, reward, done, steps

* ``observations: dict[str, int]`` -- the macro-observation of every agent whose
  macro-action ended on this step. Its keys are **who decides next**: exactly
  those agents get an entry in the next ``actions``; the others keep running.
  It must name at least one agent unless ``done``.
* ``reward: float`` -- the team reward of the primitive steps this call ran,
  discounted within the call (``sum_j discount**j * r_j``; with discount 1, the
  plain sum). The engine weighs it by ``discount**t``, t the primitive steps
  before the call, so the return is the one a numba domain would report.
* ``done: bool`` -- the episode ended (a terminal state).
* ``steps: int`` (optional, default 1) -- primitive steps the call ran; the
  horizon and the discount count them. The episode is also cut after the call
  that reaches ``horizon`` steps.
* ``reset(seed)`` must make the episode a function of ``seed`` alone (seed
  every random generator from it): the seed is the counter-based stream key of
  (seed, iteration, sample, episode) (``stratagem.engine.rng.stream_key``), so a
  run gives the same numbers with any number of worker processes or on Ray.
  The object is reused from episode to episode within one worker.
* ``snapshot() -> sequence of float`` (optional): a picture of the state, of
  length ``snapshot_size``, for traces and ``MacroActionParallelEnv.state()``.

Wrap it with ``python_domain(...)``: the result is a ``Domain`` (a subclass),
so G-DICE, polish, fusion, the evaluation matrix, the executor and the
PettingZoo adapter take it unchanged; ``stratagem.engine.simulate`` runs its
episodes in a pool of worker processes or as Ray tasks
(``stratagem.domains.python_pool``). Every step's output is checked: a simulator that
raises, returns malformed output or runs past ``time_limit`` seconds in one
episode stops the run with a ``PythonDomainError`` naming the domain, the
episode, the step and the agent. ``stratagem.integrations.macro_pettingzoo``
builds such a domain from any PettingZoo ``ParallelEnv``.

The four module-level functions at the bottom (``make_state``, ``reset``,
``step``, ``snapshot``) are the numba-domain interface over a Python domain,
in plain Python: ``Domain.module`` of a Python domain names this module, so
code that steps a domain one primitive step at a time (the PettingZoo adapter)
runs it as it runs any other.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np

from stratagem.domains.base import Domain
from stratagem.errors import ConfigError, StratagemError

MODULE = "stratagem.domains.python"
DEFAULT_TIME_LIMIT = 60.0  # seconds per episode before the run stops with an error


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


@dataclass(frozen=True)
class PythonDomain(Domain):
    """A ``Domain`` whose simulator is a Python object.

    ``params = (factory, time_limit, name, agent_names, obs_names)``: the last
    three let the primitive-step functions of this module check the output.
    """

    @property
    def runner(self):
        """The engine hands this domain's episodes to ``stratagem.domains.python_pool``."""
        from stratagem.domains import python_pool

        return python_pool

    @property
    def factory(self) -> Callable[[], PythonEnv]:
        """Builds the simulator object (called once per worker process)."""
        return self.params[0]

    @property
    def time_limit(self) -> float | None:
        """Seconds one episode may take before the run stops with an error (None: no limit)."""
        return self.params[1]


def python_domain(
    name: str,
    factory: Callable[[], PythonEnv],
    agent_names: tuple[str, ...],
    action_names: tuple[tuple[str, ...], ...],
    obs_names: tuple[tuple[str, ...], ...],
    horizon: int,
    discount: float = 1.0,
    *,
    time_limit: float | None = DEFAULT_TIME_LIMIT,
    reward_range: tuple[float, float] | None = None,
    snapshot_size: int = 1,
    info: dict | None = None,
    obs_features=None,
) -> PythonDomain:
    """A Python domain: ``factory()`` builds the simulator; names and counts as in ``Domain``
    (``obs_features``: as ``Domain.obs_features``, (agents, obs, F) bool, checked)."""
    if not callable(factory):
        raise ConfigError(f"python domain {name!r}: factory must be callable, got "
                          f"{type(factory).__name__}")
    agent_names = tuple(agent_names)
    action_names = tuple(tuple(a) for a in action_names)
    obs_names = tuple(tuple(o) for o in obs_names)
    for what, table in (("action_names", action_names), ("obs_names", obs_names)):
        if len(table) != len(agent_names) or any(len(row) == 0 for row in table):
            raise ConfigError(f"python domain {name!r}: {what} needs a non-empty list per agent "
                              f"({len(agent_names)} agents), got {len(table)} lists")
    if isinstance(horizon, int | float) and not isinstance(horizon, bool) and horizon < 1:
        raise ConfigError(f"python domain {name!r}: horizon must be at least 1, got {horizon}")
    if time_limit is not None and not float(time_limit) > 0:
        raise ConfigError(f"python domain {name!r}: time_limit must be > 0 seconds or None")
    if obs_features is not None:
        obs_features = np.asarray(obs_features)
        n_obs = max(len(o) for o in obs_names)
        if (obs_features.ndim != 3 or obs_features.shape[:2] != (len(agent_names), n_obs)
                or obs_features.dtype != bool):
            raise ConfigError(f"python domain {name!r}: obs_features must be a bool array of "
                              f"shape ({len(agent_names)}, {n_obs}, features), got "
                              f"{obs_features.dtype} {obs_features.shape}")
    return PythonDomain(
        name=name, module=MODULE,
        params=(factory, None if time_limit is None else float(time_limit), name, agent_names,
                obs_names),
        agent_names=agent_names, action_names=action_names, obs_names=obs_names,
        horizon=horizon, discount=discount, snapshot_size=int(snapshot_size),
        reward_range=reward_range, info=dict(info or {}), obs_features=obs_features,
    )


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


def env_for(domain: PythonDomain, key: str) -> PythonEnv:
    """The simulator object of ``domain`` in this process (built on first use)."""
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


# --- `train --domain MODULE:FACTORY` -------------------------------------------------


def load_domain_spec(spec: str, **kwargs: Any) -> Domain:
    """The domain ``FACTORY(**kwargs)`` of ``"MODULE:FACTORY"`` (numba or Python domain).

    MODULE is an importable module (``mypkg.sim``) or a ``.py`` file path
    (``examples/mpe_tag.py``), loaded by ``stratagem.domains.usercode``; the same as
    ``stratagem.domains.make(spec, **kwargs)`` without the recipe.
    """
    from stratagem.domains import registry, usercode

    usercode.split_spec(spec)
    return registry.make(spec, **kwargs)[0]
