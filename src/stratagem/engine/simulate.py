"""Batch simulation of joint controllers on a domain: the engine's Python face.

``simulate`` scores N deterministic joint controllers over E episodes each, in
parallel over the N x E (sample, episode) pairs, on the chosen backend.
``simulate_stochastic`` runs a controller distribution as a stochastic policy;
``trace`` records one episode step by step for replays and tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stratagem.controller import Controller, ControllerDistribution, SampleBatch
from stratagem.domains.base import Domain
from stratagem.domains.python import PythonDomain
from stratagem.engine.kernel import kernels_for
from stratagem.errors import ValidationError

FINAL_ITERATION = 2**31 - 1  # stream index of fresh re-evaluations, never used by training
MAX_SIMULATIONS = 2**28  # (sample, episode) pairs of one call: 16 bytes of results each


@dataclass
class SimResult:
    """Per-episode returns and lengths of N controllers."""

    returns: np.ndarray  # (N, E) float64 discounted return of each episode
    lengths: np.ndarray  # (N, E) int64 primitive steps of each episode

    @property
    def mean(self) -> np.ndarray:
        """(N,) mean return."""
        return self.returns.mean(axis=1)

    @property
    def stderr(self) -> np.ndarray:
        """(N,) standard error of the mean return."""
        e = self.returns.shape[1]
        if e < 2:
            return np.zeros(self.returns.shape[0])
        return self.returns.std(axis=1, ddof=1) / np.sqrt(e)

    @property
    def steps(self) -> int:
        """Total primitive steps simulated."""
        return int(self.lengths.sum())


def _check_batch(domain: Domain, batch: SampleBatch) -> None:
    n, k, q = batch.action.shape
    if k != domain.n_agents:
        raise ValidationError(f"controller has {k} agents, domain {domain.name!r} has {domain.n_agents}")
    if batch.next.shape[:3] != (n, k, q) or batch.start.shape != (n, k):
        raise ValidationError("controller tables disagree in shape (action, next, start)")
    if batch.next.shape[3] < domain.n_obs:
        raise ValidationError(
            f"controller handles {batch.next.shape[3]} observations, domain {domain.name!r} "
            f"emits {domain.n_obs}"
        )
    if batch.action.max(initial=0) >= domain.n_actions or batch.action.min(initial=0) < 0:
        raise ValidationError(f"controller uses macro-action indices outside [0, {domain.n_actions})")
    if batch.next.max(initial=0) >= q or batch.start.max(initial=0) >= q:
        raise ValidationError(f"controller node indices outside [0, {q})")


def _check_size(n: int, n_episodes: int) -> None:
    """Refuse a call whose results alone would not fit in memory (before allocating them)."""
    if n * n_episodes > MAX_SIMULATIONS:
        raise ValidationError(
            f"{n} controllers x {n_episodes} episodes = {n * n_episodes} simulations in one "
            f"call, more than MAX_SIMULATIONS = {MAX_SIMULATIONS} (stratagem.engine.simulate); "
            f"use fewer samples or episodes")


def simulate(
    domain: Domain,
    batch: SampleBatch | Controller,
    n_episodes: int,
    seed: int = 0,
    iteration: int = 0,
    crn: bool = False,
    backend=None,
) -> SimResult:
    """Simulate every joint controller of ``batch`` for ``n_episodes`` episodes.

    Episode e of sample i uses the random stream (seed, iteration, i, e), or
    (seed, iteration, 0, e) with common random numbers (``crn``), so results do
    not depend on the thread count or the backend.
    """
    if isinstance(batch, Controller):
        batch = batch.batch()
    _check_batch(domain, batch)
    if n_episodes < 1:
        raise ValidationError(f"n_episodes must be at least 1, got {n_episodes}")
    _check_size(len(batch), n_episodes)
    if isinstance(domain, PythonDomain):  # a Python simulator: worker processes or Ray tasks
        from stratagem.engine import pool
        return pool.simulate(domain, batch, n_episodes, seed, iteration, crn, backend)
    if backend is not None:
        return backend.simulate(domain, batch, n_episodes, seed, iteration, crn)
    return simulate_local(domain, batch, n_episodes, seed, iteration, crn, offset=0)


def simulate_local(domain, batch, n_episodes, seed, iteration, crn, offset=0) -> SimResult:
    """Run the kernel in this process (numba threads). ``offset``: global index of batch[0]."""
    kern = kernels_for(domain.module)
    n = len(batch)
    r, ln = kern.evaluate(
        domain.params,
        np.ascontiguousarray(batch.action, dtype=np.int64),
        np.ascontiguousarray(batch.next, dtype=np.int64),
        np.ascontiguousarray(batch.start, dtype=np.int64),
        int(n_episodes), int(domain.horizon), float(domain.discount),
        int(seed), int(iteration), bool(crn), int(offset),
    )
    return SimResult(r.reshape(n, n_episodes), ln.reshape(n, n_episodes))


def simulate_stochastic(
    domain: Domain, dist: ControllerDistribution, n_episodes: int, seed: int = 0, iteration: int = 0,
    backend=None,
) -> SimResult:
    """Run a controller distribution as a stochastic policy for ``n_episodes`` episodes."""
    if dist.n_agents != domain.n_agents:
        raise ValidationError(
            f"controller has {dist.n_agents} agents, domain {domain.name!r} has {domain.n_agents}"
        )
    _check_size(1, n_episodes)
    if isinstance(domain, PythonDomain):  # ``backend`` matters only here (numba: local threads)
        from stratagem.engine import pool
        return pool.simulate_stochastic(domain, dist, n_episodes, seed, iteration, backend)
    kern = kernels_for(domain.module)
    a_cdf, n_cdf, s_cdf = dist.cdfs()
    r, ln = kern.evaluate_stochastic(
        domain.params, a_cdf, n_cdf, s_cdf, int(n_episodes), int(domain.horizon),
        float(domain.discount), int(seed), int(iteration),
    )
    return SimResult(r[None], ln[None])


@dataclass
class Trace:
    """One recorded episode (see ``kernel_template.trace``)."""

    snapshots: np.ndarray  # (T + 1, snapshot_size) state picture before each step, and at the end
    actions: np.ndarray  # (T, agents) macro-action run at each step
    nodes: np.ndarray  # (T, agents) controller node at each step
    started: np.ndarray  # (T, agents) macro-action chosen at this step
    done: np.ndarray  # (T, agents) macro-action ended at this step
    obs: np.ndarray  # (T, agents) macro-observation (valid where done)
    rewards: np.ndarray  # (T,) team reward of each step

    @property
    def total(self) -> float:
        """Undiscounted sum of rewards."""
        return float(self.rewards.sum())


def trace(
    domain: Domain, controller: Controller, seed: int = 0, episode: int = 0, iteration: int = 0
) -> Trace:
    """Record one episode; it is episode ``episode`` of sample 0 of ``simulate`` with that seed."""
    _check_batch(domain, controller.batch())
    if isinstance(domain, PythonDomain):
        from stratagem.engine import pool
        return pool.trace(domain, controller, seed, episode, iteration)
    kern = kernels_for(domain.module)
    snaps, acts, nodes, starts, dones, obs, rewards, t = kern.trace(
        domain.params,
        np.ascontiguousarray(controller.action, dtype=np.int64),
        np.ascontiguousarray(controller.next, dtype=np.int64),
        np.ascontiguousarray(controller.start, dtype=np.int64),
        int(domain.horizon), float(domain.discount), int(seed), int(iteration), int(episode),
        int(domain.snapshot_size),
    )
    return Trace(snaps[: t + 1], acts[:t], nodes[:t], starts[:t], dones[:t], obs[:t], rewards[:t])
