"""Macro-actions over any PettingZoo ``ParallelEnv``: a Python domain (DESIGN.md §10).

``macro_domain`` turns a primitive-action ``ParallelEnv`` into a MacDec-POMDP
(paper Section III) that G-DICE, fusion and the rest plan for, given per agent:

* **ours** (``TeamAgent``): its macro-actions as *options* (Sutton, Precup &
  Singh 1999), each a ``MacroAction`` = a Python policy over the agent's raw
  observation plus a termination rule (a fixed length ``steps``, a predicate
  ``until(raw_obs, steps_run)``, or both: it ends at the first), and a
  macro-observation function ``observe(raw_obs_seen) -> int`` that reads the
  raw observations *collected over the macro-action* (from the one it started
  on to the one it ended on) and returns a small index into ``obs_names``;
* **opponents** (``Tactic`` or ``SwitchingTactics``): scripted policies over
  their raw observation. ``SwitchingTactics`` is E(u) of paper Section IV: every
  ``period`` primitive steps the opponent moves from tactic s to s' with
  probability ``u[s, s']`` (the same weights ``stratagem.adversary`` draws).

Every agent of the environment must be one or the other. The team reward of
a primitive step is ``team_reward(rewards)`` (default: the mean over our
agents' rewards). The episode ends when one of our agents terminates or is
truncated, or the environment has no agents left. The episode seed seeds the
environment (``env.reset(seed=...)``) and, through another stream, the
opponents' random choices. Everything here is cloudpickled to the worker
processes, so lambdas are fine; the environment is built there by ``env_fn``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stratagem.domains.python import DEFAULT_TIME_LIMIT, PythonDomain, Transition, python_domain
from stratagem.errors import ConfigError


@dataclass(frozen=True)
class MacroAction:
    """An option: a policy over the raw observation, run until its termination rule fires."""

    name: str
    policy: Callable[[Any], Any]  # raw observation -> primitive action of the environment
    steps: int | None = None  # ends after this many primitive steps
    until: Callable[[Any, int], bool] | None = None  # (raw obs, steps run) -> True ends it

    def __post_init__(self):
        if self.steps is None and self.until is None:
            raise ConfigError(f"macro-action {self.name!r} needs a termination rule: steps=N, "
                              "until=fn(obs, steps_run) or both")
        if self.steps is not None and (isinstance(self.steps, bool) or int(self.steps) < 1):
            raise ConfigError(f"macro-action {self.name!r}: steps must be >= 1, got {self.steps}")

    def ended(self, obs: Any, run: int) -> bool:
        """Whether it ends after ``run`` primitive steps, now seeing ``obs``."""
        return (self.steps is not None and run >= self.steps) or (
            self.until is not None and bool(self.until(obs, run)))


@dataclass(frozen=True)
class TeamAgent:
    """One of our agents: its macro-actions and its macro-observation function."""

    macro_actions: Sequence[MacroAction]
    observe: Callable[[Sequence[Any]], int]  # raw observations over the macro-action -> index
    obs_names: Sequence[str]  # names of the indices observe returns


@dataclass(frozen=True)
class Tactic:
    """A scripted opponent policy: (raw observation, numpy Generator) -> primitive action."""

    name: str
    policy: Callable[[Any, np.random.Generator], Any]


@dataclass(frozen=True)
class SwitchingTactics:
    """E(u): switch among ``tactics`` every ``period`` steps with probabilities ``u[s, s']``."""

    tactics: Sequence[Tactic]
    weights: np.ndarray  # (S, S) row-stochastic switching weights u
    period: int = 5  # primitive steps between the opponent's decision points
    start: int | None = None  # first tactic; None: uniform

    def __post_init__(self):
        u = np.asarray(self.weights, dtype=np.float64)
        s = len(self.tactics)
        if s < 1 or u.shape != (s, s) or np.any(u < 0) or not np.allclose(u.sum(axis=1), 1.0):
            raise ConfigError(f"switching weights must be a row-stochastic ({s}, {s}) array over "
                              f"the tactics {[t.name for t in self.tactics]}, got shape {u.shape}")
        if int(self.period) < 1:
            raise ConfigError(f"period must be >= 1 primitive steps, got {self.period}")
        object.__setattr__(self, "weights", u)


Opponent = Tactic | SwitchingTactics


def _switching(opp: Opponent) -> SwitchingTactics:
    if isinstance(opp, Tactic):
        return SwitchingTactics((opp,), np.ones((1, 1)), period=1, start=0)
    if isinstance(opp, SwitchingTactics):
        return opp
    raise ConfigError(f"an opponent is a Tactic or SwitchingTactics, got {type(opp).__name__}")


@dataclass
class MacroEnv:
    """The Python-domain simulator object over one ``ParallelEnv`` (built in each worker)."""

    env_fn: Callable[[], Any]
    ours: Mapping[str, TeamAgent]
    opponents: Mapping[str, SwitchingTactics]
    team_reward: Callable[[Mapping[str, float]], float] | None = None
    discount: float = 1.0
    env: Any = field(default=None, init=False)

    def __post_init__(self):
        self.env = self.env_fn()
        self._names = list(self.ours)

    def reset(self, seed: int) -> None:
        """Reset the environment with ``seed``; the opponents draw from a second stream of it."""
        obs, _ = self.env.reset(seed=int(seed))
        self._obs = dict(obs)
        self._rng = np.random.default_rng([int(seed), 1])
        self._t = 0
        self._tactic = {}
        for name, opp in self.opponents.items():
            s = len(opp.tactics)
            self._tactic[name] = int(self._rng.integers(s)) if opp.start is None else int(opp.start)
        self._running: dict[str, tuple[MacroAction, int, list]] = {}

    def step(self, actions: Mapping[str, int]) -> Transition:
        """Start the deciding agents' macro-actions; run primitive steps until one ends."""
        for name, a in actions.items():
            options = self.ours[name].macro_actions
            self._running[name] = (options[int(a)], 0, [self._obs[name]])
        reward, weight, steps = 0.0, 1.0, 0
        while True:
            prim = {name: ma.policy(self._obs[name]) for name, (ma, _, _) in self._running.items()}
            for name, opp in self.opponents.items():
                if self._t > 0 and self._t % opp.period == 0 and len(opp.tactics) > 1:
                    u = opp.weights[self._tactic[name]]
                    self._tactic[name] = int(self._rng.choice(len(u), p=u))
                prim[name] = opp.tactics[self._tactic[name]].policy(self._obs[name], self._rng)
            obs, rewards, terms, truncs, _ = self.env.step(prim)
            self._obs.update(obs)
            r = self.team_reward(rewards) if self.team_reward else float(
                np.mean([rewards[n] for n in self._names]))
            reward += weight * r
            weight *= self.discount
            steps += 1
            self._t += 1
            over = not self.env.agents or any(terms.get(n, False) or truncs.get(n, False)
                                              for n in self._names)
            if over:
                return Transition({}, reward, True, steps)
            ended = {}
            for name, (ma, run, seen) in self._running.items():
                seen.append(self._obs[name])
                self._running[name] = (ma, run + 1, seen)
                if ma.ended(self._obs[name], run + 1):
                    ended[name] = self.ours[name].observe(seen)
            if ended:
                return Transition(ended, reward, False, steps)

    def tactic(self, agent: str) -> str:
        """The name of the tactic ``agent`` (an opponent) runs now."""
        return self.opponents[agent].tactics[self._tactic[agent]].name


@dataclass(frozen=True)
class MacroEnvFactory:
    """Builds a ``MacroEnv`` (the picklable ``factory`` of the domain)."""

    env_fn: Callable[[], Any]
    ours: Mapping[str, TeamAgent]
    opponents: Mapping[str, SwitchingTactics]
    team_reward: Callable[[Mapping[str, float]], float] | None
    discount: float

    def __call__(self) -> MacroEnv:
        return MacroEnv(self.env_fn, self.ours, self.opponents, self.team_reward, self.discount)


def macro_domain(
    name: str,
    env_fn: Callable[[], Any],
    ours: Mapping[str, TeamAgent],
    opponents: Mapping[str, Opponent],
    *,
    horizon: int,
    discount: float = 1.0,
    team_reward: Callable[[Mapping[str, float]], float] | None = None,
    time_limit: float | None = DEFAULT_TIME_LIMIT,
    reward_range: tuple[float, float] | None = None,
    info: dict | None = None,
) -> PythonDomain:
    """A Python domain over the ParallelEnv ``env_fn()``: our agents' options, scripted opponents.

    The environment is built once here to check that every one of its agents is
    ours or an opponent.
    """
    if not ours:
        raise ConfigError(f"{name}: name at least one agent of ours")
    opponents = {a: _switching(o) for a, o in opponents.items()}
    env = env_fn()
    agents = list(getattr(env, "possible_agents", []))
    both = set(ours) & set(opponents)
    missing = [a for a in agents if a not in ours and a not in opponents]
    unknown = [a for a in [*ours, *opponents] if a not in agents]
    if both or missing or unknown:
        raise ConfigError(f"{name}: every agent of the environment {agents} must be ours or an "
                          f"opponent, once: both {sorted(both)}, neither {missing}, not in the "
                          f"environment {unknown}")
    close = getattr(env, "close", None)
    if callable(close):
        close()
    for agent, spec in ours.items():
        if not spec.macro_actions or not spec.obs_names:
            raise ConfigError(f"{name}: agent {agent!r} needs macro-actions and obs_names")
    factory = MacroEnvFactory(env_fn, dict(ours), opponents, team_reward, float(discount))
    return python_domain(
        name, factory, tuple(ours),
        tuple(tuple(m.name for m in spec.macro_actions) for spec in ours.values()),
        tuple(tuple(spec.obs_names) for spec in ours.values()),
        horizon, discount, time_limit=time_limit, reward_range=reward_range,
        info={"opponents": {a: [t.name for t in o.tactics] for a, o in opponents.items()},
              **(info or {})},
    )
