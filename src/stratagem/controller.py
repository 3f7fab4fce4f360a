"""Finite-state controllers over macro-actions (DESIGN.md §3; paper Section III).

Agent k's controller has ``n_nodes`` nodes. A *deterministic* joint controller
is three integer tables: ``action[k, q]`` (the macro-action node q emits, Moore
style), ``next[k, q, o]`` (the node after macro-observation o) and ``start[k]``.
A *distribution* over controllers (what G-DICE optimises, and a stochastic
policy in its own right) holds ``p_action[k, q, a]``, ``p_next[k, q, o, q']`` and
``p_start[k, q]``, with boolean masks of the same shapes marking the entries
that may be non-zero: an unavailable macro-action, a padded observation or a
frozen table entry (fusion freezes outputs) is a mask, never a special case.

Agents with fewer actions or observations than the largest are padded; the
padding is masked out. Controllers are saved as versioned JSON
(``stratagem.controller/1``, see ``stratagem.controller_io``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stratagem.errors import ValidationError


class _AgentsNodes:
    """``n_agents`` and ``n_nodes``: the first two axes of the table named ``_LEAD``."""

    _LEAD = "action"

    @property
    def n_agents(self) -> int:
        """Number of agents."""
        return int(getattr(self, self._LEAD).shape[0])

    @property
    def n_nodes(self) -> int:
        """Nodes per agent."""
        return int(getattr(self, self._LEAD).shape[1])


@dataclass(kw_only=True)
class Labels:
    """The names and records a controller file gives a controller (keyword-only fields)."""

    agent_names: tuple[str, ...] = ()
    action_names: tuple[tuple[str, ...], ...] = ()  # per agent
    obs_names: tuple[tuple[str, ...], ...] = ()  # per agent
    node_owner: np.ndarray | None = None  # (agents, nodes) int64 stratagem index (fused)
    stratagem_names: tuple[str, ...] = ()  # names of the fused stratagems
    meta: dict = field(default_factory=dict)  # domain, value, provenance


@dataclass
class Controller(_AgentsNodes, Labels):
    """A deterministic joint finite-state controller (one FSC per agent)."""

    action: np.ndarray  # (agents, nodes) int64
    next: np.ndarray  # (agents, nodes, obs) int64
    start: np.ndarray  # (agents,) int64

    @property
    def n_obs(self) -> int:
        """Observation columns of the transition table (padded)."""
        return int(self.next.shape[2])

    def batch(self) -> SampleBatch:
        """This controller as a batch of one sample, for the engine."""
        return SampleBatch(self.action[None].copy(), self.next[None].copy(), self.start[None].copy())

    def check(self, n_actions: int | None = None) -> Controller:
        """Raise ``ValidationError`` unless every table entry is in range."""
        k, q = self.action.shape
        if self.next.shape[:2] != (k, q) or self.start.shape != (k,):
            raise ValidationError(
                f"controller tables disagree: action {self.action.shape}, next {self.next.shape}, "
                f"start {self.start.shape}; expected (agents, nodes), (agents, nodes, obs), (agents,)"
            )
        if self.next.size and (self.next.min() < 0 or self.next.max() >= q):
            raise ValidationError(f"controller next-node entries must lie in [0, {q})")
        if self.start.min() < 0 or self.start.max() >= q:
            raise ValidationError(f"controller start nodes must lie in [0, {q})")
        if self.action.min() < 0 or (n_actions is not None and self.action.max() >= n_actions):
            raise ValidationError(f"controller actions must lie in [0, {n_actions})")
        return self


@dataclass
class SampleBatch:
    """N deterministic joint controllers stacked (sample i of every agent pairs up)."""

    action: np.ndarray  # (N, agents, nodes) int64
    next: np.ndarray  # (N, agents, nodes, obs) int64
    start: np.ndarray  # (N, agents) int64

    def __len__(self) -> int:
        return int(self.action.shape[0])

    def take(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The tables of sample i."""
        return self.action[i], self.next[i], self.start[i]

    def slice(self, lo: int, hi: int) -> SampleBatch:
        """Samples lo..hi-1 (for chunked backends)."""
        return SampleBatch(self.action[lo:hi], self.next[lo:hi], self.start[lo:hi])


@dataclass
class ControllerDistribution(_AgentsNodes):
    """Per-agent categorical distributions over FSC tables; also a stochastic policy."""

    _LEAD = "p_action"

    p_action: np.ndarray  # (agents, nodes, actions) float64
    p_next: np.ndarray  # (agents, nodes, obs, nodes) float64
    p_start: np.ndarray  # (agents, nodes) float64
    mask_action: np.ndarray  # (agents, nodes, actions) bool
    mask_next: np.ndarray  # (agents, nodes, obs, nodes) bool
    mask_start: np.ndarray  # (agents, nodes) bool

    @classmethod
    def uniform(
        cls,
        n_agents: int,
        n_nodes: int,
        n_actions: int,
        n_obs: int,
        action_mask: np.ndarray | None = None,  # (agents, actions) available macro-actions
        obs_counts: np.ndarray | None = None,  # (agents,) real observation counts
        learn_start: bool = False,
    ) -> ControllerDistribution:
        """Uniform over the allowed entries; start node fixed at 0 unless ``learn_start``."""
        k, q, a, o = n_agents, n_nodes, n_actions, n_obs
        mask_action = np.ones((k, q, a), dtype=bool)
        if action_mask is not None:
            mask_action &= np.asarray(action_mask, dtype=bool)[:, None, :]
        mask_next = np.ones((k, q, o, q), dtype=bool)
        if obs_counts is not None:
            for agent, count in enumerate(np.asarray(obs_counts)):
                # padded observations never occur; keep them pointing at node 0
                mask_next[agent, :, count:, 1:] = False
        mask_start = np.zeros((k, q), dtype=bool)
        if learn_start:
            mask_start[:] = True
        else:
            mask_start[:, 0] = True
        dist = cls(
            mask_action.astype(float), mask_next.astype(float), mask_start.astype(float),
            mask_action, mask_next, mask_start,
        )
        return dist.normalised()

    def normalised(self) -> ControllerDistribution:
        """Zero the masked-out entries and renormalise every row."""
        def norm(p, m):
            p = np.where(m, p, 0.0)
            s = p.sum(axis=-1, keepdims=True)
            if np.any(s <= 0):
                raise ValidationError("a distribution row has no allowed entry (all masked out)")
            return p / s

        return ControllerDistribution(
            norm(self.p_action, self.mask_action), norm(self.p_next, self.mask_next),
            norm(self.p_start, self.mask_start), self.mask_action, self.mask_next, self.mask_start,
        )

    def sample(self, n: int, rng: np.random.Generator) -> SampleBatch:
        """Draw n deterministic joint controllers (independently per table row)."""
        from stratagem.tables import draw_tables

        tables = (self.p_action, self.p_next, self.p_start)
        u = [rng.random((n, *p.shape[:-1], 1)) for p in tables]  # the draws of ``_draw``
        return SampleBatch(*draw_tables(
            *(np.ascontiguousarray(p, dtype=np.float64) for p in tables), *u))

    def mode(self) -> SampleBatch:
        """The most likely deterministic controller, as a batch of one."""
        return SampleBatch(
            self.p_action.argmax(-1)[None], self.p_next.argmax(-1)[None], self.p_start.argmax(-1)[None]
        )

    def cdfs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cumulative tables for the stochastic-policy kernel."""
        return (
            np.ascontiguousarray(np.cumsum(self.p_action, axis=-1)),
            np.ascontiguousarray(np.cumsum(self.p_next, axis=-1)),
            np.ascontiguousarray(np.cumsum(self.p_start, axis=-1)),
        )

    def entropy(self) -> float:
        """Mean entropy (nats) of the rows of p_action and p_next."""
        from stratagem.tables import PAIRWISE_BLOCK, entropy, positive_or_one

        pa, pn = self.p_action, self.p_next
        if all(p.dtype == np.float64 and p.size and p.flags.c_contiguous
               and p.shape[-1] <= PAIRWISE_BLOCK and p.size // p.shape[-1] <= PAIRWISE_BLOCK
               for p in (pa, pn)):
            # the same numbers in one compiled pass (numpy's logs, numpy's pairwise sums);
            # one np.log call for both tables (each element's log is the same either way)
            logs = positive_or_one(pa, pn)
            np.log(logs, out=logs)
            return float(entropy(pa, logs[:pa.size], pn, logs[pa.size:]))

        def ent(p):
            # the numbers of -where(p > 0, p log p, 0) with zeros not sent to the log
            # (which needed np.errstate, the dearest part of a G-DICE update)
            pos = p > 0
            h = np.where(pos, p * np.log(np.where(pos, p, 1.0)), 0.0).sum(-1)
            return float(-h.mean())  # mean(-h) == -mean(h): negation is exact

        return 0.5 * (ent(self.p_action) + ent(self.p_next))


def _draw(p: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """n draws from every row of p: returns (n, *p.shape[:-1]) int64.

    The numbers of ``cdf = cumsum(p)``, ``u = rng.random((n, *rows, 1)) * cdf[..., -1:]``,
    ``min((cdf <= u).sum(-1), C - 1)``: the same uniforms, the lookup compiled
    (``tables.draw_rows``).
    """
    from stratagem.tables import draw_rows

    rows = p.shape[:-1]
    u = rng.random((n, *rows, 1))
    flat = np.ascontiguousarray(p, dtype=np.float64).reshape(-1, p.shape[-1])
    return draw_rows(flat, u.reshape(n, -1)).reshape((n, *rows))


def frequencies(tables: np.ndarray, size: int) -> np.ndarray:
    """Empirical frequency of each value in ``tables (n, ...)``: shape (..., size)."""
    onehot = np.zeros((*tables.shape, size))
    np.put_along_axis(onehot, tables[..., None], 1.0, axis=-1)
    return onehot.mean(axis=0)
