"""Tabular Dec-POMDPs as arrays (DESIGN.md §6), and their simulator functions.

A Dec-POMDP (Bernstein et al. 2000) is ``(I, S, {A_i}, {O_i}, T, O, R, gamma, b0)``.
Joint actions and joint observations are flattened with the *last agent varying
fastest*, as in MADP. In the MacDec-POMDP view every macro-action of a tabular
model is a primitive action lasting one step, so every agent decides every step.

The simulator charges the expected immediate reward ``R[s, a]``; a model read
from a file with rewards ``R(s, a, s', o)`` has them averaged under ``T`` and
``O`` by the parser, which leaves every controller's value unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from stratagem.engine.domain import Domain
from stratagem.engine.rng import categorical_cdf, uniform
from stratagem.errors import ValidationError

MODULE = "stratagem.domains.tabular"


@dataclass(frozen=True)
class TabularModel:
    """A finite Dec-POMDP. Shapes use S states, JA joint actions, JO joint observations."""

    agent_names: tuple[str, ...]
    state_names: tuple[str, ...]
    action_names: tuple[tuple[str, ...], ...]  # per agent
    obs_names: tuple[tuple[str, ...], ...]  # per agent
    T: np.ndarray  # (S, JA, S)  P(s' | s, a)
    O: np.ndarray  # (JA, S, JO) P(o | a, s')
    R: np.ndarray  # (S, JA)     expected immediate reward
    b0: np.ndarray  # (S,)        initial state distribution
    discount: float = 1.0
    name: str = "tabular"
    source: str | None = field(default=None, compare=False)  # file it came from

    @property
    def n_agents(self) -> int:
        """Number of agents."""
        return len(self.agent_names)

    @property
    def n_states(self) -> int:
        """Number of states."""
        return len(self.state_names)

    @property
    def n_actions(self) -> tuple[int, ...]:
        """Actions per agent."""
        return tuple(len(a) for a in self.action_names)

    @property
    def n_obs(self) -> tuple[int, ...]:
        """Observations per agent."""
        return tuple(len(o) for o in self.obs_names)

    def joint_action(self, actions: np.ndarray) -> np.ndarray:
        """Flatten individual actions ``(..., agents)`` to joint indices (last agent fastest)."""
        return np.ravel_multi_index(tuple(np.moveaxis(np.asarray(actions), -1, 0)), self.n_actions)

    def split_joint_obs(self) -> np.ndarray:
        """``(JO, agents) int64``: the individual observations of every joint observation."""
        grid = np.unravel_index(np.arange(int(np.prod(self.n_obs))), self.n_obs)
        return np.stack(grid, axis=1).astype(np.int64)

    def validate(self, atol: float = 1e-6) -> TabularModel:
        """Check shapes and that every distribution sums to one; raise ``ValidationError``."""
        where = self.source or self.name
        s, ja, jo = self.n_states, int(np.prod(self.n_actions)), int(np.prod(self.n_obs))
        expected = {"T": (s, ja, s), "O": (ja, s, jo), "R": (s, ja), "b0": (s,)}
        for key, shape in expected.items():
            arr = getattr(self, key)
            if arr.shape != shape:
                raise ValidationError(f"{where}: {key} has shape {arr.shape}, expected {shape}")
            if not np.all(np.isfinite(arr)):
                raise ValidationError(f"{where}: {key} holds NaN or infinite entries")
        for key in ("T", "O", "b0"):
            arr = getattr(self, key)
            if np.any(arr < -atol):
                idx = tuple(int(i) for i in np.argwhere(arr < -atol)[0])
                raise ValidationError(f"{where}: {key}{list(idx)} is negative ({arr[idx]:g})")
        self._check_rows("start distribution b0", self.b0[None, :], where, atol)
        for a in range(ja):
            self._check_rows(f"T for joint action {self._ja_name(a)}", self.T[:, a, :], where, atol,
                             row_names=self.state_names, row_kind="from state")
            self._check_rows(f"O for joint action {self._ja_name(a)}", self.O[a], where, atol,
                             row_names=self.state_names, row_kind="in end state")
        if not 0.0 <= self.discount <= 1.0:
            raise ValidationError(f"{where}: discount {self.discount} is outside [0, 1]")
        return self

    def _ja_name(self, a: int) -> str:
        parts = np.unravel_index(a, self.n_actions)
        return "(" + ", ".join(self.action_names[k][int(i)] for k, i in enumerate(parts)) + ")"

    @staticmethod
    def _check_rows(what, rows, where, atol, row_names=None, row_kind=""):
        sums = rows.sum(axis=-1)
        bad = np.flatnonzero(np.abs(sums - 1.0) > atol)
        if bad.size:
            i = int(bad[0])
            row = f" {row_kind} {row_names[i]}" if row_names is not None else ""
            raise ValidationError(
                f"{where}: {what}{row} sums to {sums[i]:.6g}, expected 1 "
                f"(load with --no-validate to use it anyway)"
            )

    def row_warnings(self, atol: float = 1e-3, near: float = 0.05) -> list[str]:
        """Rows that sum to nearly one, off by more than ``atol`` (0.99, 1.01): likely typos.

        ``validate`` refuses them; a model loaded without validation gets these
        as warnings instead (one message per table, naming the first such row).
        """
        where = self.source or self.name
        out = []
        tables = [("start distribution b0", self.b0[None, :], None, "")]
        tables += [(f"T for joint action {self._ja_name(a)}", self.T[:, a, :], self.state_names,
                    "from state") for a in range(self.T.shape[1])]
        tables += [(f"O for joint action {self._ja_name(a)}", self.O[a], self.state_names,
                    "in end state") for a in range(self.O.shape[0])]
        for what, rows, names, kind in tables:
            off = np.abs(rows.sum(axis=-1) - 1.0)
            bad = np.flatnonzero((off > atol) & (off <= near))
            if bad.size:
                i = int(bad[0])
                row = f" {kind} {names[i]}" if names is not None else ""
                out.append(f"{where}: {what}{row} sums to {rows[i].sum():.6g}, close to but not "
                           f"1: a typo?")
        return out

    def with_discount(self, discount: float) -> TabularModel:
        """The same model with another discount factor."""
        from dataclasses import replace

        return replace(self, discount=float(discount))

    def to_domain(self, horizon: int, discount: float | None = None) -> Domain:
        """The simulator view of this model, for the engine (horizon checked, ``stratagem.limits``)."""
        from stratagem import limits

        limits.check_horizon(horizon)
        gamma = self.discount if discount is None else float(discount)
        mult = np.ones(self.n_agents, dtype=np.int64)
        for k in range(self.n_agents - 2, -1, -1):
            mult[k] = mult[k + 1] * self.n_actions[k + 1]
        params = (
            _draw_table(self.T, "T", self.source or self.name),  # (S, JA, S)
            _draw_table(self.O, "O", self.source or self.name),  # (JA, S, JO)
            np.ascontiguousarray(self.R, dtype=np.float64),  # (S, JA)
            np.ascontiguousarray(np.cumsum(self.b0)),  # (S,)
            self.split_joint_obs(),  # (JO, agents)
            mult,  # (agents,)
        )
        r_lo, r_hi = float(self.R.min()), float(self.R.max())
        steps = horizon if gamma == 1.0 else (1 - gamma**horizon) / (1 - gamma)
        return Domain(
            name=self.name,
            module=MODULE,
            params=params,
            agent_names=self.agent_names,
            action_names=self.action_names,
            obs_names=self.obs_names,
            horizon=int(horizon),
            discount=gamma,
            snapshot_size=1,
            reward_range=(r_lo * steps, r_hi * steps),
            info={"model": self},
        )


def _draw_table(p: np.ndarray, what: str, where: str) -> np.ndarray:
    """Cumulative rows of ``p`` for ``_count_draw``: every entry but the last is the
    running maximum of the cumulative sums; the last is the row's sum.

    For rows of non-negative entries that is the plain cumulative sum (adding a
    non-negative float never decreases a sum). A model loaded without validation may
    hold small negative entries; the running maximum keeps its draws equal to
    ``categorical_cdf`` on the plain cumulative sums (the first ``j`` with ``u <
    cdf[j]`` is the first with ``u < max(cdf[:j + 1])``). Non-finite sums have no
    meaningful draw and are refused.
    """
    cdf = np.cumsum(np.asarray(p, dtype=np.float64), axis=-1)
    if not np.all(np.isfinite(cdf)):
        raise ValidationError(f"{where}: {what} holds NaN or infinite entries (or sums): it "
                              f"cannot be simulated")
    if cdf.shape[-1] > 1:
        cdf[..., :-1] = np.maximum.accumulate(cdf[..., :-1], axis=-1)
    return np.ascontiguousarray(cdf)


@njit(cache=True, inline="always")
def _count_draw(rng, cdf):
    """``categorical_cdf(rng, cdf)`` without data-dependent branches (a ``_draw_table`` row).

    The index drawn is the number of ``j < n - 1`` with ``u >= cdf[j]``, which for
    finite entries non-decreasing up to ``n - 1`` is the linear search's first ``j``
    with ``u < cdf[j]``: the same index from the same uniform. The search mispredicts
    a branch on most random draws (Dec-Tiger's observations, its state after an
    open); the count does not, and so lets ``kernel_template.evaluate`` overlap its
    two episodes (1 thread, CPU time, 100 random 3-node controllers x 1000 episodes x
    100 steps, two episodes per loop: Dec-Tiger 35 -> 75 M steps/s, recycling 55 ->
    73 M with the count instead of the search). ``u >= c`` counts faster than ``not
    u < c`` or ``j -= u < c`` there (75 against 68 M).
    """
    n = cdf.shape[0]
    u = uniform(rng) * cdf[n - 1]
    j = 0
    for k in range(n - 1):
        j += np.int64(u >= cdf[k])
    return j


# --- simulator functions (the Domain interface of stratagem.engine.domain) -------------


@njit(cache=True)
def make_state(params):
    """One episode's state: the current state index."""
    return np.zeros(1, dtype=np.int64)


@njit(cache=True)
def reset(params, state, rng):
    """Draw s0 from b0."""
    state[0] = categorical_cdf(rng, params[3])


@njit(cache=True, inline="always")
def step(params, state, actions, started, obs, done, rng):
    """One primitive step: every agent's action ends and it observes."""
    t_cdf, o_cdf, rewards, _, split, mult = params
    ja = 0
    for k in range(actions.shape[0]):
        ja += actions[k] * mult[k]
    ja = np.uintp(ja)  # unsigned indices: numba adds no negative-index wrap-around
    s = np.uintp(state[0])
    reward = rewards[s, ja]
    s_next = np.uintp(_count_draw(rng, t_cdf[s, ja]))
    jo = np.uintp(_count_draw(rng, o_cdf[ja, s_next]))
    for k in range(actions.shape[0]):
        obs[k] = split[jo, k]
        done[k] = True
    state[0] = s_next
    return reward, False


@njit(cache=True)
def snapshot(params, state, out):
    """The state index."""
    out[0] = state[0]
