"""Hand-built capture-the-flag situations, stepped from Python (tests, tactic debugging).

``Scenario`` holds one episode's state and calls the simulator's own jitted
``reset`` / ``step`` (the functions the engine runs), so what it shows is what
the engine simulates. Place robots, fix the flags, freeze opponents, force a
macro-action, then step with our team's macro-actions::

    sc = Scenario(domain, seed=0)
    sc.set_flags(red=1)
    sc.freeze("red1"); sc.place("blue1", 5.0, 3.0)
    result = sc.step({"blue1": "Move(rB2)"})
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from stratagem.domains.ctf import sim
from stratagem.domains.ctf.domain import (
    CTFSnapshot,
    decode_snapshot,
    obs_bits,
    scripted_controller,
)
from stratagem.engine.domain import Domain
from stratagem.engine.rng import new_stream
from stratagem.errors import ValidationError


@dataclass
class StepResult:
    """What one primitive step returned."""

    reward: float  # team reward of the step
    terminal: bool  # the game ended
    done: np.ndarray  # (agents,) bool: our macro-action ended
    obs: np.ndarray  # (agents,) int: our macro-observation (valid where done)

    config: object = None  # the game's CTFConfig (which bits its observations have)

    def bits(self, agent: int) -> dict[str, bool]:
        """The observation bits of ``agent`` by letter (six, or seven under the carry rule)."""
        return obs_bits(int(self.obs[agent]), self.config)


class Scenario:
    """One episode of a CTF domain, with direct access to its state."""

    def __init__(self, domain: Domain, seed: int = 0, episode: int = 0):
        self.domain = domain
        self.params = domain.params
        self.names = domain.info.robots
        self.rng = new_stream(seed, 0, 0, episode)
        self.state = sim.make_state(self.params)
        sim.reset(self.params, self.state, self.rng)
        n = domain.n_agents
        # until told otherwise our robots idle: Move to the own back-row point by their start
        self.actions = scripted_controller(domain, "idle").action[:, 0].copy()
        self.started = np.ones(n, dtype=np.bool_)
        self.obs = np.zeros(n, dtype=np.int64)
        self.done = np.zeros(n, dtype=np.bool_)
        self._forced = np.zeros(n, dtype=bool)
        self.t = 0

    # --- looking -------------------------------------------------------------------------

    def robot(self, who: int | str) -> int:
        """Robot index of a name (``blue1``, ``red2``) or index."""
        if isinstance(who, str):
            if who not in self.names:
                raise ValidationError(f"robot {who!r} is not one of {list(self.names)}")
            return self.names.index(who)
        return int(who)

    def position(self, who: int | str) -> np.ndarray:
        """(x, y) of a robot."""
        r = self.robot(who)
        return self.state[1][r, : 2].copy()

    def snapshot(self) -> CTFSnapshot:
        """The current state, decoded."""
        row = np.zeros(self.domain.snapshot_size)
        sim.snapshot(self.params, self.state, row)
        return decode_snapshot(self.domain, row)

    def action_index(self, who: int | str, name: str) -> int:
        """Team-relative macro-action index of a name, absolute (``Move(rB2)``) or relative."""
        r = self.robot(who)
        team = 0 if r < self.domain.n_agents else 1
        info = self.domain.info
        absolute = self.domain.action_names[0] if team == 0 else info.red_action_names
        for names in (absolute, info.relative_action_names):
            if name in names:
                return names.index(name)
        raise ValidationError(f"{name!r} is not a macro-action; expected one of {absolute}")

    # --- changing ------------------------------------------------------------------------

    def _resense(self) -> None:
        ist, fst, g = self.state
        sim._sense(self.params[0], self.params[1], ist, fst, g)

    def place(self, who: int | str, x: float, y: float) -> None:
        """Put a robot at (x, y)."""
        r = self.robot(who)
        self.state[1][r, sim.F_X] = x
        self.state[1][r, sim.F_Y] = y
        self._resense()

    def face(self, who: int | str, dx: float, dy: float) -> None:
        """Turn a robot to face the direction (dx, dy) (what an opponent with a field of view
        notices; a robot faces the way it last moved)."""
        norm = float(np.hypot(dx, dy))
        if not norm > 0.0:
            raise ValidationError(f"a heading needs a direction, got ({dx}, {dy})")
        r = self.robot(who)
        self.state[1][r, sim.F_HX] = dx / norm
        self.state[1][r, sim.F_HY] = dy / norm
        self._resense()

    def heading(self, who: int | str) -> np.ndarray:
        """The unit direction a robot faces."""
        r = self.robot(who)
        return self.state[1][r, sim.F_HX: sim.F_HY + 1].copy()

    def freeze(self, who: int | str, steps: int = 10**9) -> None:
        """Keep a robot out of action (it neither moves nor decides nor tags) for ``steps``."""
        self.state[0][self.robot(who), sim.I_OUT] = steps
        self._resense()

    def set_flags(self, blue: int | str | None = None, red: int | str | None = None) -> None:
        """Put blue's / red's flag on one of its own vantage points: an index (0 = F1 ..
        K-1, point order F1.., M1.., B1..) or a label (``"B2"``)."""
        g = self.state[2]
        labels = self.domain.info["config"].point_labels()
        for key, value in ((sim.G_FLAG_BLUE, blue), (sim.G_FLAG_RED, red)):
            if value is None:
                continue
            if isinstance(value, str):
                if value not in labels:
                    raise ValidationError(f"flag point {value!r} is not one of {list(labels)}")
                value = labels.index(value)
            if not 0 <= int(value) < len(labels):
                raise ValidationError(f"flag point index {value} outside [0, {len(labels)})")
            g[key] = int(value)
        self._resense()

    def give_flag(self, who: int | str) -> None:
        """Make a robot the carrier of the enemy flag (the carry rule; it stays where it is)."""
        r = self.robot(who)
        key = sim.G_HOLD_RED if r < self.domain.n_agents else sim.G_HOLD_BLUE
        self.state[2][key] = r
        self._resense()

    def force(self, who: int | str, action: str) -> None:
        """Make a robot run ``action`` now (an opponent keeps its tactic state)."""
        r = self.robot(who)
        act = self.action_index(r, action)
        sim._begin(self.state[0], r, act)
        self.state[0][r, sim.I_NEEDDEC] = 0
        if r < self.domain.n_agents:
            self.actions[r] = act
            self._forced[r] = True

    # --- stepping ------------------------------------------------------------------------

    def step(self, actions: Mapping[str | int, str] | None = None) -> StepResult:
        """One primitive step; ``actions`` starts new macro-actions for some of our robots.

        A robot given nothing continues its macro-action; when that has ended it
        starts the same one again (as a one-node controller would).
        """
        n = self.domain.n_agents
        started = self.done.copy() if self.t else ~self._forced
        for who, name in (actions or {}).items():
            r = self.robot(who)
            if r >= n:
                raise ValidationError(f"{self.names[r]} is an opponent; use force() instead")
            self.actions[r] = self.action_index(r, name)
            started[r] = True
        self.started[:] = started
        reward, terminal = sim.step(self.params, self.state, self.actions, self.started,
                                    self.obs, self.done, self.rng)
        self.t += 1
        return StepResult(float(reward), bool(terminal), self.done.copy(), self.obs.copy(),
                          self.domain.info["config"])

    def run(self, actions: Mapping[str | int, str], max_steps: int = 200,
            until: str = "done") -> list[StepResult]:
        """Step with ``actions`` given once, until every named robot's macro-action ended
        once (``until="done"``) or the game ends; returns every step's result."""
        results = [self.step(actions)]
        robots = [self.robot(w) for w in actions]
        ended = set(int(r) for r in robots if results[-1].done[r])
        while not results[-1].terminal and len(results) < max_steps:
            if until == "done" and ended.issuperset(robots):
                break
            results.append(self.step())
            ended |= {int(r) for r in robots if results[-1].done[r]}
        return results
