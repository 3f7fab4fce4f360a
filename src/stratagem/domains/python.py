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

The protocol's types, the check of every step's output, the simulator object of
each process and the numba-domain interface over it (``make_state``, ``reset``,
``step``, ``snapshot``: ``Domain.module`` of a Python domain names that module)
live in ``stratagem.domains.python_sim``, which both this module and the worker
pool build on; ``PythonDomainError``, ``Transition``, ``PythonEnv`` and
``check_transition`` are importable from here too, as is ``load_domain_spec``
(``stratagem.domains.registry``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from stratagem.domains.base import Domain
from stratagem.domains.python_sim import (  # noqa: F401 - PythonEnv .. check_transition re-exported
    MODULE,
    PythonDomainError,
    PythonEnv,
    Transition,
    check_transition,
)
from stratagem.domains.registry import load_domain_spec  # noqa: F401 - re-exported
from stratagem.errors import ConfigError

DEFAULT_TIME_LIMIT = 60.0  # seconds per episode before the run stops with an error


@dataclass(frozen=True)
class PythonDomain(Domain):
    """A ``Domain`` whose simulator is a Python object.

    ``params = (factory, time_limit, name, agent_names, obs_names)``: the last
    three let the primitive-step functions (``stratagem.domains.python_sim``) check
    the output.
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
