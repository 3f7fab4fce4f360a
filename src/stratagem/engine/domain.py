"""The black-box simulator interface every domain implements (DESIGN.md §2, §5).

A domain is a Python module holding four numba-jitted functions, and a
``Domain`` record that names that module and carries the parameters the
functions read. The engine builds its kernels from the module, so a new domain
needs no new simulation loop (see ``docs/domains.md``)::

    make_state(params) -> state
        Allocate one episode's mutable state (an array or a tuple of arrays).
    reset(params, state, rng) -> None
        Draw the initial state in place; ``rng`` is a ``(1,) uint64`` stream
        advanced with the helpers of ``stratagem.engine.rng``.
    step(params, state, actions, started, obs, done, rng) -> (reward, terminal)
        Advance one primitive step. ``actions: (agents,) int64`` holds each
        agent's current macro-action, ``started: (agents,) bool`` is True where
        that macro-action was chosen just now. The function writes
        ``done: (agents,) bool`` (the macro-action of that agent ended on this
        step) and ``obs: (agents,) int64`` (its macro-observation, read only
        where ``done``), and returns the team reward of the step and whether
        the episode ended.
    snapshot(params, state, out) -> None
        Write a picture of the state into ``out: (snapshot_size,) float64``
        (used only by traces, replays and rendering).

A tabular Dec-POMDP is the case where every macro-action lasts one step; the
engine's exact evaluation reads such a model through ``TabularModel`` below
(``stratagem.domains.tabular.TabularModel`` implements it). The engine imports
nothing from ``stratagem.domains``: the domains implement what it defines here.

Compile them with ``@njit(cache=True)``; ``step`` with ``inline="always"`` too,
so numba optimises it together with the rollout loop (worth ~1.3x on small
domains). Use only ``stratagem.engine.rng`` for randomness.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class Domain:
    """A simulator the engine can run: the functions' module and their parameters."""

    name: str  # shown in reports and stored in controller files
    module: str  # importable module path holding make_state/reset/step/snapshot
    params: tuple  # numba-typable tuple handed to every domain function
    agent_names: tuple[str, ...]  # our team's agents, in order
    action_names: tuple[tuple[str, ...], ...]  # per agent: macro-action names
    obs_names: tuple[tuple[str, ...], ...]  # per agent: macro-observation names
    horizon: int  # primitive steps per episode
    discount: float  # per primitive step
    snapshot_size: int = 1  # length of one snapshot row
    reward_range: tuple[float, float] | None = None  # bounds of an episode's return, if known
    info: Any = field(default_factory=dict, compare=False)  # domain extras (ctf: a CTFInfo)
    # (agents, obs, F) bool: the features each macro-observation is made of (ctf: its bits),
    # or None; the polish moves the rows of one feature's value together (Space.bit_moves)
    obs_features: np.ndarray | None = field(default=None, compare=False, repr=False)
    # what rebuilds it, as a table (``stratagem.domains.make`` sets it: the registry's
    # ``Recipe.to_doc()``); a controller trained on it carries it, so later commands need
    # no --domain. None: a domain built by hand.
    recipe: dict | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        """The contract every domain meets, checked once when it is built: one list of
        macro-action and macro-observation names per agent, agents named once each, a whole
        horizon and a discount in [0, 1]."""
        from stratagem.errors import ConfigError

        where = f"domain {self.name!r}"
        names = tuple(self.agent_names)
        if not names or not all(isinstance(a, str) and a for a in names):
            raise ConfigError(f"{where}: agent_names must be non-empty strings, got {names!r}")
        repeated = sorted({a for a in names if names.count(a) > 1})
        if repeated:
            raise ConfigError(f"{where}: agent names must differ; {', '.join(map(repr, repeated))}"
                              f" named more than once in {list(names)}")
        for what in ("action_names", "obs_names"):
            table = getattr(self, what)
            if len(table) != len(names) or any(len(row) == 0 for row in table):
                raise ConfigError(f"{where}: {what} needs a non-empty list per agent "
                                  f"({len(names)} agents), got {len(table)} lists")
        h = self.horizon
        whole = (not isinstance(h, bool) and isinstance(h, int | np.integer | float | np.floating)
                 and np.isfinite(h) and float(h) == int(h))
        if not whole:  # its range is checked where it is used (stratagem.limits)
            raise ConfigError(f"{where}: horizon must be a whole number of steps, got {h!r}")
        d = self.discount
        if isinstance(d, bool) or not isinstance(d, int | float | np.integer | np.floating) \
                or not 0.0 <= float(d) <= 1.0:
            raise ConfigError(f"{where}: discount must lie in [0, 1], got {d!r}")
        object.__setattr__(self, "horizon", int(h))
        object.__setattr__(self, "discount", float(d))

    @property
    def runner(self) -> Any:
        """What runs this domain's episodes instead of the numba kernels (None: the kernels).

        A domain that is not four jitted functions (``stratagem.domains.python``)
        returns an object with ``simulate``, ``simulate_stochastic``, ``trace`` and
        ``count_reads`` taking the engine's arguments; the engine hands those calls to it.
        """
        return None

    @property
    def n_agents(self) -> int:
        """Number of agents in our team."""
        return len(self.agent_names)

    @property
    def n_actions(self) -> int:
        """Largest macro-action count over agents (tables are padded to it)."""
        return max(len(a) for a in self.action_names)

    @property
    def n_obs(self) -> int:
        """Largest macro-observation count over agents (tables are padded to it)."""
        return max(len(o) for o in self.obs_names)

    def action_mask(self) -> np.ndarray:
        """``(agents, actions) bool``: which padded action indices exist per agent."""
        mask = np.zeros((self.n_agents, self.n_actions), dtype=bool)
        for k, names in enumerate(self.action_names):
            mask[k, : len(names)] = True
        return mask

    def obs_counts(self) -> np.ndarray:
        """``(agents,) int``: macro-observation count per agent."""
        return np.array([len(o) for o in self.obs_names], dtype=np.int64)

    def with_params(self, params: tuple, **changes: Any) -> Domain:
        """The same domain with other parameters (e.g. other switching weights)."""
        from dataclasses import replace

        return replace(self, params=params, **changes)


class TabularModel(Protocol):
    """What the engine's exact evaluation and reference simulator read of a finite Dec-POMDP
    (implemented by ``stratagem.domains.tabular.TabularModel``)."""

    T: np.ndarray  # (S, JA, S)  P(s' | s, a)
    O: np.ndarray  # (JA, S, JO) P(o | a, s')
    R: np.ndarray  # (S, JA)     expected immediate reward
    b0: np.ndarray  # (S,)        initial state distribution
    discount: float  # per step

    @property
    def n_agents(self) -> int: ...  # noqa: D102

    @property
    def n_states(self) -> int: ...  # noqa: D102

    @property
    def n_actions(self) -> tuple[int, ...]: ...  # noqa: D102

    def joint_action(self, actions: np.ndarray) -> np.ndarray: ...  # noqa: D102

    def split_joint_obs(self) -> np.ndarray: ...  # noqa: D102
