"""A PettingZoo ``ParallelEnv`` over any stratagem domain, at the macro-action level.

``MacroActionParallelEnv(domain)`` exposes a MacDec-POMDP (paper Section III;
DESIGN.md §1, §5) to PettingZoo's parallel API. It is generic: it calls the
domain module's numba functions (``make_state``, ``reset``, ``step``,
``snapshot``; see ``stratagem.engine.domain``) from Python one primitive step at
a time, so capture the flag, a tabular ``.dpomdp`` model or your own domain all
work. The opponents run inside the domain, as in training. Install with
``pip install 'stratagem[pettingzoo]'``::

    from stratagem.domains import ctf
    from stratagem.integrations.pettingzoo import MacroActionParallelEnv

    env = MacroActionParallelEnv(ctf.make_domain(opponent="E1"), seed=0)
    observations, infos = env.reset()
    while env.agents:
        actions = {a: env.action_space(a).sample(mask=infos[a]["action_mask"])
                   for a in env.agents if infos[a]["mac_done"]}
        observations, rewards, terminations, truncations, infos = env.step(actions)

Semantics (the engine's event-driven loop, ``stratagem.engine.kernel_template``):

* **Agents** are the domain's ``agent_names`` (our team; the opponents are part
  of the environment). A cooperative team: every agent gets the same reward.
* **Spaces**: ``observation_space(agent)`` is ``Discrete(n_obs)`` (macro-observation
  indices of that agent), ``action_space(agent)`` ``Discrete(n_actions)`` (its
  macro-actions). With ``pad_actions=True`` every action space is the padded
  ``Discrete(domain.n_actions)`` (one shape for parameter sharing) and the action
  mask marks the indices that exist for that agent (``domain.action_mask()``).
* ``reset()`` returns observation ``0`` for every agent -- a neutral placeholder:
  no macro-action has ended yet, a controller starts in its start node without
  reading it (in capture the flag, 0 is ``a0b0c0d0e0f0``, "nothing seen") -- and
  ``infos[agent]["mac_done"] = True`` for every agent: all choose their first
  macro-action.
* ``step(actions)`` starts ``actions[agent]`` (an index, or a macro-action name)
  for every agent whose ``mac_done`` was True; **the actions of busy agents
  (``mac_done`` False) are ignored** (they may be left out), since a macro-action
  runs until it ends. It then runs primitive steps until at least one agent's
  macro-action ends, or the episode ends (a terminal state: ``terminations``; the
  horizon: ``truncations``). After the last step ``env.agents`` is empty and
  ``mac_done`` is what the domain reported on that step (there is no next decision).
* **Rewards**: the team reward of those primitive steps, *discounted as the
  engine discounts*, by ``domain.discount ** t`` at primitive step t of the
  episode (absolute time, not time since the decision). So the rewards of an
  episode sum to exactly the return ``stratagem.engine.simulate`` scores;
  ``infos[agent]["undiscounted_reward"]`` has the plain sum (capture the flag's
  default discount is 1, where both agree).
* **Observations**: the macro-observation of an agent whose macro-action ended
  on the last primitive step; a busy agent keeps its last one.
* ``infos[agent]``: ``mac_done`` (bool: the agent chooses at the next ``step``),
  ``action_mask`` (``np.int8`` over its action space), ``primitive_steps`` (steps
  run by this ``step``), ``t`` (primitive steps since the reset),
  ``macro_action`` (the index it ran last; -1 after the reset) and
  ``undiscounted_reward``.
* **Random streams**: episode e after ``reset(seed=s)`` (e = 0, 1, ... counting
  resets; ``options={"episode": e}`` jumps to one) draws from the engine's stream
  ``(s, iteration 0, sample 0, e)``, so a deterministic controller driven through
  this env replays episode e of ``simulate(domain, controller, n, seed=s)``
  exactly. Other ``options`` keys are ignored.
* ``state()`` is the domain's snapshot row (a global state for centralised
  critics); ``render()`` with ``render_mode="ansi"`` returns a text line per agent.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
    from pettingzoo import ParallelEnv
except ImportError as err:  # the tests check this message in a subprocess
    raise ImportError(
        "stratagem.integrations.pettingzoo needs PettingZoo and Gymnasium, which are not "
        f"installed ({err}); install the extra: pip install 'stratagem[pettingzoo]'"
    ) from err

from stratagem.engine.domain import Domain
from stratagem.engine.rng import new_stream
from stratagem.errors import ValidationError

_FUNCTIONS = ("make_state", "reset", "step", "snapshot")


class MacroActionParallelEnv(ParallelEnv):
    """A stratagem domain as a PettingZoo parallel environment over macro-actions.

    observation: ``int`` in ``Discrete(n_obs)``, the agent's macro-observation index
    action: ``int`` in ``Discrete(n_actions)`` (or a macro-action name), read only
        where ``infos[agent]["mac_done"]``
    reward: ``float``, the team's discounted reward over the primitive steps run
    state: ``(snapshot_size,) float64``, the domain's snapshot
    """

    metadata = {"name": "stratagem_macro_action_v0", "render_modes": ["ansi"],
                "is_parallelizable": True}

    def __init__(self, domain: Domain, seed: int | None = None, *, pad_actions: bool = False,
                 render_mode: str | None = None):
        if not isinstance(domain, Domain):
            raise ValidationError(f"expected a stratagem Domain, got {type(domain).__name__}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValidationError(f"render_mode {render_mode!r} is not one of "
                                  f"{[None, *self.metadata['render_modes']]}")
        self.domain = domain
        self.render_mode = render_mode
        self.pad_actions = bool(pad_actions)
        self._fns = importlib.import_module(domain.module)
        missing = [f for f in _FUNCTIONS if not hasattr(self._fns, f)]
        if missing:
            raise ValidationError(f"domain module {domain.module!r} lacks {missing} (a domain "
                                  "module holds make_state, reset, step, snapshot)")
        self.possible_agents = list(domain.agent_names)
        self.agents: list[str] = []
        widths = [domain.n_actions if self.pad_actions else len(names)
                  for names in domain.action_names]
        mask = domain.action_mask().astype(np.int8)  # (agents, padded actions)
        self._masks = [mask[k, :w].copy() for k, w in enumerate(widths)]
        self.action_spaces = {a: spaces.Discrete(w) for a, w in zip(self.possible_agents, widths,
                                                                     strict=True)}
        self.observation_spaces = {a: spaces.Discrete(len(o))
                                   for a, o in zip(self.possible_agents, domain.obs_names,
                                                   strict=True)}
        self.state_space = spaces.Box(-np.inf, np.inf, (domain.snapshot_size,), np.float64)
        self._index = {a: k for k, a in enumerate(self.possible_agents)}
        self._action_index = [{name: i for i, name in enumerate(names)}
                              for names in domain.action_names]
        self.stream_seed = _check_seed(seed) if seed is not None else _fresh_seed()
        self.episode = -1  # index of the current episode in the seed's stream
        self._next_episode = 0
        self._state = None
        self.t = 0  # primitive steps since the reset
        self.episode_return = 0.0  # discounted return so far

    def observation_space(self, agent: str) -> spaces.Discrete:
        """``Discrete(n_obs)`` of ``agent`` (the same object every call)."""
        return self.observation_spaces[self._agent(agent)]

    def action_space(self, agent: str) -> spaces.Discrete:
        """``Discrete(n_actions)`` of ``agent`` (the same object every call)."""
        return self.action_spaces[self._agent(agent)]

    def reset(self, seed: int | None = None, options: Mapping[str, Any] | None = None):
        """Start an episode; returns neutral observations (0) and infos with ``mac_done``."""
        if seed is not None:
            self.stream_seed = _check_seed(seed)
            self._next_episode = 0
            for k, agent in enumerate(self.possible_agents):
                self.action_spaces[agent].seed(self.stream_seed + k)
        episode = self._next_episode
        if options and "episode" in options:
            episode = _check_seed(options["episode"], what="options['episode']")
        self.episode, self._next_episode = episode, episode + 1
        d, n = self.domain, self.domain.n_agents
        self._rng = new_stream(self.stream_seed, 0, 0, episode)
        self._state = self._fns.make_state(d.params)
        self._fns.reset(d.params, self._state, self._rng)
        self._act = np.zeros(n, dtype=np.int64)  # (agents,) macro-action each agent runs
        self._started = np.ones(n, dtype=np.bool_)  # (agents,) chosen just now
        self._obs = np.zeros(n, dtype=np.int64)  # (agents,) written by the domain where done
        self._done = np.zeros(n, dtype=np.bool_)  # (agents,) written by the domain every step
        self._ready = np.ones(n, dtype=np.bool_)  # (agents,) needs a macro-action at next step
        self._last_obs = np.zeros(n, dtype=np.int64)  # (agents,) last macro-observation
        self._weight = 1.0
        self.t = 0
        self.episode_return = 0.0
        self.agents = list(self.possible_agents)
        return self._observations(), self._infos(0, 0.0)

    def step(self, actions: Mapping[str, Any]):
        """Start the ready agents' macro-actions, run until one ends or the episode does."""
        if not self.agents:
            raise ValidationError("the episode is over (or never started): call reset() first")
        unknown = [a for a in actions if a not in self._index]
        if unknown:
            raise ValidationError(f"actions for unknown agents {unknown}; agents are "
                                  f"{self.possible_agents}")
        for k, agent in enumerate(self.possible_agents):
            if self._ready[k]:
                if agent not in actions:
                    raise ValidationError(
                        f"agent {agent!r} ended its macro-action (mac_done) and needs a new one, "
                        "but actions has no entry for it")
                self._act[k] = self._checked_action(k, agent, actions[agent])
                self._started[k] = True
            else:
                self._started[k] = False  # busy: its entry, if any, is ignored
        d, fns = self.domain, self._fns
        discounted = undiscounted = 0.0
        steps = 0
        terminal = False
        while True:
            reward, terminal = fns.step(d.params, self._state, self._act, self._started,
                                        self._obs, self._done, self._rng)
            discounted += self._weight * reward
            undiscounted += reward
            self._weight *= d.discount
            self.t += 1
            steps += 1
            if terminal or self.t >= d.horizon or self._done.any():
                break
            self._started[:] = False
        self.episode_return += discounted
        self._ready[:] = self._done
        self._last_obs[self._done] = self._obs[self._done]
        terminal = bool(terminal)
        truncated = not terminal and self.t >= d.horizon
        observations = self._observations()
        infos = self._infos(steps, undiscounted)
        rewards = {a: float(discounted) for a in self.agents}
        terminations = {a: terminal for a in self.agents}
        truncations = {a: truncated for a in self.agents}
        if terminal or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The domain's snapshot of the current state, ``(snapshot_size,) float64``."""
        if self._state is None:
            raise ValidationError("no state yet: call reset() first")
        out = np.zeros(self.domain.snapshot_size, dtype=np.float64)
        self._fns.snapshot(self.domain.params, self._state, out)
        return out

    def render(self) -> str | None:
        """With ``render_mode="ansi"``: the time, return and each agent's macro-action."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='ansi'")
            return None
        if self._state is None:
            return "(not reset)"
        d = self.domain
        lines = [f"{d.name} episode {self.episode} t={self.t}/{d.horizon} "
                 f"return={self.episode_return:g}"]
        for k, agent in enumerate(self.possible_agents):
            act = "-" if self.t == 0 else d.action_names[k][self._act[k]]
            obs = d.obs_names[k][self._last_obs[k]]
            state = "deciding" if self._ready[k] else "busy"
            lines.append(f"  {agent}: {act} ({state}), last observation {obs}")
        return "\n".join(lines)

    def close(self) -> None:
        """Nothing to release."""

    # --- helpers -------------------------------------------------------------------------

    def _agent(self, agent: str) -> str:
        if agent not in self._index:
            raise ValidationError(f"no agent {agent!r}; agents are {self.possible_agents}")
        return agent

    def _checked_action(self, k: int, agent: str, value: Any) -> int:
        names = self.domain.action_names[k]
        if isinstance(value, str):
            if value not in self._action_index[k]:
                raise ValidationError(f"agent {agent!r}: macro-action {value!r} is not one of its "
                                      f"{len(names)} macro-actions (e.g. {list(names[:4])})")
            return self._action_index[k][value]
        if isinstance(value, np.ndarray) and value.shape == ():
            value = value.item()
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
            raise ValidationError(f"agent {agent!r}: an action is an index or a macro-action name, "
                                  f"got {type(value).__name__} {value!r}")
        a = int(value)
        if not 0 <= a < len(self._masks[k]) or not self._masks[k][a]:
            raise ValidationError(f"agent {agent!r}: action {a} is not available (it has "
                                  f"{len(names)} macro-actions, indices 0..{len(names) - 1})")
        return a

    def _observations(self) -> dict[str, int]:
        return {a: int(self._last_obs[k]) for k, a in enumerate(self.possible_agents)}

    def _infos(self, steps: int, undiscounted: float) -> dict[str, dict[str, Any]]:
        return {
            a: {"mac_done": bool(self._ready[k]), "action_mask": self._masks[k].copy(),
                "primitive_steps": steps, "t": self.t,
                "macro_action": int(self._act[k]) if self.t else -1,
                "undiscounted_reward": float(undiscounted)}
            for k, a in enumerate(self.possible_agents)
        }


def _check_seed(seed: Any, what: str = "seed") -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValidationError(f"{what} must be a non-negative integer, got {seed!r}")
    return int(seed)


def _fresh_seed() -> int:
    return int(np.random.SeedSequence().entropy % (2**63))
