"""Batch simulation of joint controllers on a domain: the engine's Python face.

``simulate`` scores N deterministic joint controllers over E episodes each, in
parallel over the N x E (sample, episode) pairs, on the chosen backend.
``simulate_stochastic`` runs a controller distribution as a stochastic policy;
``trace`` records one episode step by step for replays and tests.

Sizes are checked before any work (``stratagem.limits``): the horizon, the
worst-case steps of the call, seeds and episode indices. A long local call is
run in chunks of samples (each chunk keeps its samples' global stream indices,
so the numbers are those of one call) so that Ctrl-C is seen between chunks,
within about a second; ``interrupt_check`` lets a caller stop between chunks too.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from stratagem import limits
from stratagem.controller import Controller, ControllerDistribution, SampleBatch
from stratagem.engine.domain import Domain
from stratagem.engine.kernel import kernels_for
from stratagem.engine.rng import Stream
from stratagem.errors import ValidationError

FINAL_ITERATION = int(Stream.FINAL)  # fresh re-evaluations, never used by training
MAX_SIMULATIONS = 2**28  # (sample, episode) pairs of one call: 16 bytes of results each
CHUNK_STEPS = 2 * 10**7  # worst-case primitive steps per kernel call (well under a second)
_INTERRUPT_CHECKS: list[Callable[[], None]] = []  # called between chunks (may raise)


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


def _check_size(n: int, n_episodes: int, domain: Domain | None = None, seed: int = 0) -> None:
    """Refuse a call whose results alone would not fit in memory (before allocating them),
    or whose horizon, worst-case work or seed is beyond the limits (``stratagem.limits``)."""
    if n * n_episodes > MAX_SIMULATIONS:
        raise ValidationError(
            f"{n} controllers x {n_episodes} episodes = {n * n_episodes} simulations in one "
            f"call, more than MAX_SIMULATIONS = {MAX_SIMULATIONS} (stratagem.engine.simulate); "
            f"use fewer samples or episodes")
    limits.check_stream_index(seed, "seed")
    if domain is not None:
        limits.check_horizon(domain.horizon, f"{domain.name}: horizon")
        limits.check_steps(n * n_episodes, int(domain.horizon))


def check_interrupts() -> None:
    """Run the active ``interrupt_check`` functions (between two chunks of any simulation:
    the numba kernels here, a Python domain's episodes in ``domains.python_pool``)."""
    for check in tuple(_INTERRUPT_CHECKS):
        check()


@contextlib.contextmanager
def interrupt_check(fn: Callable[[], None]) -> Iterator[None]:
    """While active, ``fn()`` runs between the chunks of every local ``simulate`` (it may raise,
    e.g. ``KeyboardInterrupt``, to stop a long call; the chunks done are discarded)."""
    _INTERRUPT_CHECKS.append(fn)
    try:
        yield
    finally:
        _INTERRUPT_CHECKS.remove(fn)


def _kernel_call(fn, *args):
    """``fn(*args)``; a Ctrl-C that numba reports as a ``SystemError`` becomes ``KeyboardInterrupt``.

    A SIGINT arriving while a compiled kernel calls back into Python (numba
    unpickles constants on entry) surfaces as "returned a result with an
    exception set", the ``KeyboardInterrupt`` buried in its causes.
    """
    try:
        return fn(*args)
    except SystemError as exc:
        cause = exc
        while cause is not None:
            if isinstance(cause, KeyboardInterrupt):
                raise KeyboardInterrupt from None
            cause = cause.__cause__ or cause.__context__
        raise


def _chunk_samples(n: int, n_episodes: int, horizon: int) -> int:
    """Samples per kernel call: at most ``CHUNK_STEPS`` worst-case steps (at least one sample)."""
    return max(1, min(n, CHUNK_STEPS // max(1, n_episodes * max(1, horizon))))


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
    _check_size(len(batch), n_episodes, domain, seed)
    if domain.runner is not None:  # a Python simulator: worker processes or Ray tasks
        return domain.runner.simulate(domain, batch, n_episodes, seed, iteration, crn, backend)
    if backend is not None:
        return backend.simulate(domain, batch, n_episodes, seed, iteration, crn)
    return simulate_local(domain, batch, n_episodes, seed, iteration, crn, offset=0)


def simulate_local(domain, batch, n_episodes, seed, iteration, crn, offset=0) -> SimResult:
    """Run the kernel in this process (numba threads). ``offset``: global index of batch[0].

    A batch whose worst case exceeds ``CHUNK_STEPS`` steps runs in chunks of
    samples, each with its global offset, so the results are those of one call.
    """
    kern = kernels_for(domain.module)
    n = len(batch)
    action = np.ascontiguousarray(batch.action, dtype=np.int64)
    nxt = np.ascontiguousarray(batch.next, dtype=np.int64)
    start = np.ascontiguousarray(batch.start, dtype=np.int64)
    step = _chunk_samples(n, int(n_episodes), int(domain.horizon))
    if step >= n:
        r, ln = _kernel_call(
            kern.evaluate, domain.params, action, nxt, start,
            int(n_episodes), int(domain.horizon), float(domain.discount),
            int(seed), int(iteration), bool(crn), int(offset),
        )
        return SimResult(r.reshape(n, n_episodes), ln.reshape(n, n_episodes))
    returns = np.empty((n, n_episodes), dtype=np.float64)
    lengths = np.empty((n, n_episodes), dtype=np.int64)
    for lo in range(0, n, step):
        hi = min(n, lo + step)
        r, ln = _kernel_call(
            kern.evaluate, domain.params, action[lo:hi], nxt[lo:hi], start[lo:hi],
            int(n_episodes), int(domain.horizon), float(domain.discount),
            int(seed), int(iteration), bool(crn), int(offset) + lo,
        )
        returns[lo:hi] = r.reshape(hi - lo, n_episodes)
        lengths[lo:hi] = ln.reshape(hi - lo, n_episodes)
        check_interrupts()
    return SimResult(returns, lengths)


@dataclass
class Reads:
    """What a batch's episodes looked up (``count_reads``)."""

    entries: np.ndarray  # (N, agents, nodes) times each node was entered (the start included)
    reads: np.ndarray  # (N, agents, nodes, obs) times each next-node row was read


def count_reads(domain: Domain, batch: SampleBatch, n_episodes: int, seed: int = 0,
                iteration: int = 0, crn: bool = False, offset: int = 0) -> Reads:
    """Count the node entries and next-node look-ups of ``simulate``'s episodes.

    The same arguments give the same episodes as ``simulate`` (sample i of ``batch`` is
    sample ``offset + i`` of the batch those episodes were scored in, which matters only
    without ``crn``). A Python simulator's episodes are run again in this process.
    """
    _check_batch(domain, batch)
    if n_episodes < 1:
        raise ValidationError(f"n_episodes must be at least 1, got {n_episodes}")
    _check_size(len(batch), n_episodes, domain, seed)
    if domain.runner is not None:  # a Python simulator replays them in this process
        return Reads(*domain.runner.count_reads(domain, batch, int(n_episodes), int(seed),
                                                int(iteration), bool(crn), int(offset)))
    kern = kernels_for(domain.module)
    entries, reads = _kernel_call(
        kern.count_reads, domain.params,
        np.ascontiguousarray(batch.action, dtype=np.int64),
        np.ascontiguousarray(batch.next, dtype=np.int64),
        np.ascontiguousarray(batch.start, dtype=np.int64),
        int(n_episodes), int(domain.horizon), float(domain.discount), int(seed), int(iteration),
        bool(crn), int(offset))
    return Reads(entries, reads)


def simulate_stochastic(
    domain: Domain, dist: ControllerDistribution, n_episodes: int, seed: int = 0, iteration: int = 0,
    backend=None,
) -> SimResult:
    """Run a controller distribution as a stochastic policy for ``n_episodes`` episodes."""
    if dist.n_agents != domain.n_agents:
        raise ValidationError(
            f"controller has {dist.n_agents} agents, domain {domain.name!r} has {domain.n_agents}"
        )
    _check_size(1, n_episodes, domain, seed)
    if domain.runner is not None:  # ``backend`` matters only here (numba: local threads)
        return domain.runner.simulate_stochastic(domain, dist, n_episodes, seed, iteration, backend)
    kern = kernels_for(domain.module)
    a_cdf, n_cdf, s_cdf = dist.cdfs()
    r, ln = _kernel_call(
        kern.evaluate_stochastic, domain.params, a_cdf, n_cdf, s_cdf, int(n_episodes), int(domain.horizon),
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
    limits.check_stream_index(seed, "seed")
    limits.check_stream_index(episode, "episode index")
    limits.check_horizon(domain.horizon, f"{domain.name}: horizon")
    if domain.runner is not None:
        return domain.runner.trace(domain, controller, seed, episode, iteration)
    kern = kernels_for(domain.module)
    snaps, acts, nodes, starts, dones, obs, rewards, t = _kernel_call(
        kern.trace, domain.params,
        np.ascontiguousarray(controller.action, dtype=np.int64),
        np.ascontiguousarray(controller.next, dtype=np.int64),
        np.ascontiguousarray(controller.start, dtype=np.int64),
        int(domain.horizon), float(domain.discount), int(seed), int(iteration), int(episode),
        int(domain.snapshot_size),
    )
    return Trace(snaps[: t + 1], acts[:t], nodes[:t], starts[:t], dones[:t], obs[:t], rewards[:t])
