"""The on-robot executor: run one agent's finite-state controller (DESIGN.md §3).

This is the piece that runs on a robot, e.g. inside a ROS 2 node. It needs only
the standard library and numpy (never numba or matplotlib). It follows the
controller of paper Section III: a node emits a macro-action; when that
macro-action ends, the robot reports its macro-observation and moves to the
next node, which emits the next macro-action. Usage::

    from stratagem.executor import AgentExecutor

    robot = AgentExecutor.from_file("team.json", agent="R1", seed=7)
    macro = robot.reset()                # the first macro-action, e.g. "Move(p3)"
    while mission_running():
        run_until_done(macro)            # your implementation of the macro-action
        obs = macro_observation()        # a name from the file, or its index
        macro = robot.act(obs)           # "mine ended and I saw obs: what now?"
        log(robot.current_node, robot.current_stratagem)

The executor is ready as soon as it is built (it resets itself): ``current_action``
is the first macro-action. ``reset()`` starts a new episode and returns it again.
A deterministic controller is followed exactly; a stochastic one (a controller
distribution used as a policy) draws the start node, each node's macro-action on
entering the node and each next node from ``random.Random(seed)``, in that order,
as the engine's stochastic kernel does. ``TeamExecutor`` holds every agent of a
team, for simulation and tests.
"""

from __future__ import annotations

import hashlib
import os
import random
from bisect import bisect_right
from collections.abc import Sequence
from itertools import accumulate

import numpy as np

from stratagem.controller import Controller, ControllerDistribution
from stratagem.controller_io import load_controller
from stratagem.errors import ValidationError

Observation = int | str


class AgentExecutor:
    """One agent's controller, stepped one macro-observation at a time."""

    def __init__(self, controller: Controller | ControllerDistribution, agent: int | str,
                 seed: int | None = None):
        if not isinstance(controller, (Controller, ControllerDistribution)):
            raise ValidationError(f"expected a Controller or a ControllerDistribution, "
                                  f"got {type(controller).__name__}")
        k = _agent_index(controller, agent)
        self.agent = k  # index of this agent in the team
        self.agent_name = _agent_names(controller)[k]
        self.stochastic = isinstance(controller, ControllerDistribution)
        names = getattr(controller, "action_names", ())
        obs_names = getattr(controller, "obs_names", ())
        if self.stochastic:
            width_a, width_o = controller.p_action.shape[2], controller.p_next.shape[2]
        else:
            width_a, width_o = int(controller.action[k].max()) + 1, controller.next.shape[2]
        self.action_names = tuple(names[k]) if names else tuple(f"a{i}" for i in range(width_a))
        self.observation_names = (tuple(obs_names[k]) if obs_names
                                  else tuple(f"o{i}" for i in range(width_o)))
        self._obs_index = {name: i for i, name in enumerate(self.observation_names)}
        owner = getattr(controller, "node_owner", None)
        self._owner = None if owner is None else [int(x) for x in owner[k]]
        self._stratagems = tuple(getattr(controller, "stratagem_names", ()) or ())
        n_obs = len(self.observation_names)
        _check_tables(controller, k, self.agent_name, len(self.action_names), n_obs)
        if self.stochastic:  # cumulative rows, drawn by bisection
            self._start_cdf = _cdf(controller.p_start[k])
            self._action_cdf = [_cdf(row) for row in controller.p_action[k]]
            self._next_cdf = [[_cdf(row) for row in node[:n_obs]] for node in controller.p_next[k]]
        else:
            self._start = int(controller.start[k])
            self._action = [int(a) for a in controller.action[k]]
            self._next = [[int(q) for q in node[:n_obs]] for node in controller.next[k]]
        self.seed = seed
        self._rng = random.Random(seed)
        self.reset()

    @classmethod
    def from_file(cls, path: str | os.PathLike, agent: int | str,
                  seed: int | None = None) -> AgentExecutor:
        """Load a controller file (validated) and run agent ``agent`` of it."""
        return cls(load_controller(path), agent, seed)

    def reset(self) -> str:
        """Start an episode: go to the start node; return its macro-action's name."""
        if self.stochastic:
            self.current_node = _draw(self._rng, self._start_cdf)
        else:
            self.current_node = self._start
        self.decisions = 0  # macro-observations handled since the reset
        self._enter(self.current_node)
        return self.current_action

    def act(self, observation: Observation) -> str:
        """The current macro-action ended with ``observation``: move on, return the next one."""
        o = self.observation_index(observation)
        q = self.current_node
        if self.stochastic:
            q = _draw(self._rng, self._next_cdf[q][o])
        else:
            q = self._next[q][o]
        self.current_node = q
        self.decisions += 1
        self._enter(q)
        return self.current_action

    def _enter(self, node: int) -> None:
        if self.stochastic:
            self.action_index = _draw(self._rng, self._action_cdf[node])
        else:
            self.action_index = self._action[node]

    @property
    def current_action(self) -> str:
        """Name of the macro-action the agent is running now."""
        i = self.action_index
        return self.action_names[i] if i < len(self.action_names) else f"a{i}"

    @property
    def current_stratagem(self) -> str | None:
        """For a fused controller, the stratagem the current node belongs to; else None."""
        if self._owner is None:
            return None
        s = self._owner[self.current_node]
        return self._stratagems[s] if s < len(self._stratagems) else f"stratagem{s}"

    def observation_index(self, observation: Observation) -> int:
        """The index of an observation given by name or index; ``ValidationError`` if unknown."""
        if isinstance(observation, str):
            if observation not in self._obs_index:
                raise ValidationError(
                    f"agent {self.agent_name!r}: observation {observation!r} is not one of "
                    f"{list(self.observation_names)}"
                )
            return self._obs_index[observation]
        if isinstance(observation, (int, np.integer)) and not isinstance(observation, bool):
            o = int(observation)
            if not 0 <= o < len(self.observation_names):
                raise ValidationError(
                    f"agent {self.agent_name!r}: observation index {o} is not in "
                    f"[0, {len(self.observation_names)}); its observations are "
                    f"{list(self.observation_names)}"
                )
            return o
        raise ValidationError(
            f"agent {self.agent_name!r}: an observation is a name or an index, got "
            f"{type(observation).__name__} {observation!r}; its observations are "
            f"{list(self.observation_names)}"
        )


class TeamExecutor:
    """Every agent's executor, for simulating a team (``None``: that agent is still busy)."""

    def __init__(self, controller: Controller | ControllerDistribution, seed: int | None = None):
        n = controller.n_agents
        self.agents = [AgentExecutor(controller, k, agent_seed(seed, k)) for k in range(n)]

    @classmethod
    def from_file(cls, path: str | os.PathLike, seed: int | None = None) -> TeamExecutor:
        """Load a controller file (validated) and run all of its agents."""
        return cls(load_controller(path), seed)

    def reset(self) -> list[str]:
        """Reset every agent; return their first macro-actions."""
        return [a.reset() for a in self.agents]

    def act(self, observations: Sequence[Observation | None]) -> list[str]:
        """Advance the agents whose macro-action ended (a non-None observation)."""
        if len(observations) != len(self.agents):
            raise ValidationError(f"expected {len(self.agents)} observations (one per agent, "
                                  f"None for a busy agent), got {len(observations)}")
        for agent, obs in zip(self.agents, observations, strict=True):
            if obs is not None:
                agent.act(obs)
        return self.current_actions

    @property
    def current_actions(self) -> list[str]:
        """Every agent's current macro-action name."""
        return [a.current_action for a in self.agents]

    @property
    def action_indices(self) -> list[int]:
        """Every agent's current macro-action index."""
        return [a.action_index for a in self.agents]

    @property
    def current_nodes(self) -> list[int]:
        """Every agent's current controller node."""
        return [a.current_node for a in self.agents]

    @property
    def current_stratagems(self) -> list[str | None]:
        """Every agent's current stratagem (fused controllers), else Nones."""
        return [a.current_stratagem for a in self.agents]


def agent_seed(seed: int | None, agent: int) -> int | None:
    """The seed ``TeamExecutor(seed=seed)`` gives agent ``agent`` (independent streams)."""
    if seed is None:
        return None
    digest = hashlib.sha256(f"stratagem.executor:{seed}:{agent}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


def _agent_names(controller) -> tuple[str, ...]:
    names = tuple(getattr(controller, "agent_names", ()) or ())
    return names or tuple(f"agent{k}" for k in range(controller.n_agents))


def _agent_index(controller, agent: int | str) -> int:
    names = _agent_names(controller)
    if isinstance(agent, str):
        if agent not in names:
            raise ValidationError(f"no agent named {agent!r} in the controller (agents: "
                                  f"{list(names)})")
        return names.index(agent)
    if isinstance(agent, (int, np.integer)) and not isinstance(agent, bool):
        if not 0 <= int(agent) < len(names):
            raise ValidationError(f"agent index {int(agent)} is not in [0, {len(names)})")
        return int(agent)
    raise ValidationError(f"an agent is a name or an index, got {type(agent).__name__}")


def _check_tables(c, k: int, name: str, n_actions: int, n_obs: int) -> None:
    """Refuse tables an executor could not follow (files are checked on load already)."""
    where = f"agent {name!r}"
    if isinstance(c, ControllerDistribution):
        rows = [("p_start", c.p_start[k][None]), ("p_action", c.p_action[k, :, :n_actions]),
                ("p_next", c.p_next[k, :, :n_obs].reshape(-1, c.n_nodes))]
        for label, table in rows:
            if not np.all(np.isfinite(table)) or np.any(table < 0):
                raise ValidationError(f"{where}: {label} holds negative or non-finite entries")
            if np.any(table.sum(axis=-1) <= 0):
                raise ValidationError(f"{where}: a row of {label} has no probability mass")
        if np.any(c.p_action[k, :, n_actions:] > 0):
            raise ValidationError(f"{where}: p_action puts mass on actions beyond its "
                                  f"{n_actions} names")
        return
    q = c.n_nodes
    if c.action[k].min() < 0 or c.action[k].max() >= n_actions:
        raise ValidationError(f"{where}: macro-action indices must lie in [0, {n_actions})")
    if not 0 <= c.start[k] < q:
        raise ValidationError(f"{where}: start node {int(c.start[k])} is not in [0, {q})")
    real = c.next[k, :, :n_obs]
    if real.size and (real.min() < 0 or real.max() >= q):
        raise ValidationError(f"{where}: next-node entries must lie in [0, {q})")


def _cdf(row) -> list[float]:
    return list(accumulate(float(p) for p in row))


def _draw(rng: random.Random, cdf: list[float]) -> int:
    """An index drawn from a cumulative row (the last entry is the total mass)."""
    return min(bisect_right(cdf, rng.random() * cdf[-1]), len(cdf) - 1)
