"""Episodes of Python domains, in worker processes or as Ray tasks (DESIGN.md §5, §10).

``stratagem.engine.simulate`` hands a ``PythonDomain`` here. The N x E
(sample, episode) pairs of a call are split into chunks of consecutive pairs;
each chunk runs in a worker process of a ``PythonPool`` (or in this process,
with one worker), or as a Ray task with a ``RayBackend``. Episode e of sample i
resets the simulator with the seed ``stream_key(seed, iteration, i, e)``
(``i`` is 0 with common random numbers) -- the stream of the numba engine --
and writes its own slot of the result, so a seed gives the same numbers for 1,
2 or N workers and on Ray.

One episode is ``stratagem.domains.python_episode.run_episode``: the engine's
event loop (``kernel_template``) at the level of simulator calls. A stochastic
controller draws its start node, each node's macro-action and each next node
from ``random.Random`` seeded by the episode's key.

Every call of the simulator is checked (``stratagem.domains.python_sim``); an
episode that runs past the domain's ``time_limit`` is stopped by a timer in the
process running it and, as a backstop, the parent gives a chunk
``time_limit x episodes + CHUNK_SLACK_S`` seconds before it ends the workers.
Either way the run stops with a ``PythonDomainError`` naming the episode; a
G-DICE run checkpointed up to the last whole iteration resumes from there.

Ctrl-C: the run loop's interrupt checks (``engine.simulate.interrupt_check``) run between
two in-process episodes and every ``POLL_S`` while a pool's workers run, so a long
iteration stops within about a second after Ctrl-C (one episode, the run loop's grace
and the exit: ``benchmarks/bench_ctrl_c.py`` measures it), as the numba kernels do.

Workers are spawned: each re-runs the top level of the script that started the
pool (multiprocessing's ``spawn`` start method). A script that starts the pool
from code outside an ``if __name__ == "__main__":`` block would have every
worker start a pool of its own; ``check_main_guard`` refuses that before any
worker is started, with a ``PoolStartError`` that names the script's line; so
are a main module that is no file (``python - < script.py``) and, from a
notebook or ``python -c``, a domain whose code lives in ``__main__``.
"""

from __future__ import annotations

import atexit
import os
import pickle
import signal
import sys
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures import TimeoutError as FutureTimeout
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from typing import NamedTuple

import numpy as np

from stratagem import limits
from stratagem.controller import Controller, ControllerDistribution, SampleBatch
from stratagem.domains.pool_guard import (  # noqa: F401 (re-exported)
    PoolStartError,
    _guarded_lines,
    check_main_guard,
    main_guard_problem,
)
from stratagem.domains.python_episode import (
    _Counting,
    _Stochastic,
    _Tables,
    episode_seed,
    run_episode,
)
from stratagem.domains.python_sim import PythonDomainError, env_for
from stratagem.engine.backends import LocalBackend, RayBackend
from stratagem.engine.domain import Domain
from stratagem.engine.simulate import SimResult, check_interrupts, simulate_local
from stratagem.errors import ConfigError

WORKERS_ENV = "STRATAGEM_WORKERS"  # default worker count of Python-domain episodes (1: this process)
CHUNKS_PER_WORKER = 4  # chunks per worker and call, for load balance
CHUNK_SLACK_S = 60.0  # parent-side grace on top of time_limit x episodes per chunk
LOCAL_CHUNK = 8  # in-process episodes between two progress-bar updates (numbers do not depend on it)
POLL_S = 0.25  # a pool's wait for its workers wakes this often to run the interrupt checks


# --- chunks: what a worker process or a Ray task runs ----------------------------------

def _sendable(domain: Domain) -> tuple[object, str]:
    """What goes to the workers for ``domain``, and its cache key there.

    A domain built by ``load_domain_spec`` (every ``--domain MODULE:FACTORY``) is
    sent as its recipe, (spec, keyword arguments), and rebuilt in the worker by
    importing the user's module; any other domain object itself, through the
    pool's own transport (multiprocessing between this process and the workers
    it started, or Ray), which needs module-level functions. stratagem never
    loads serialized bytes itself.
    """
    key = f"{os.getpid()}-{id(domain)}-{domain.name}"
    recipe = domain.info.get("recipe") if isinstance(domain.info, dict) else None
    if recipe is not None:
        return _Recipe(*recipe), key
    try:
        sent = pickle.dumps(domain)  # only a check that the transport will accept it
    except Exception as err:
        raise ConfigError(f"python domain {domain.name!r} cannot be sent to worker processes: "
                          f"{type(err).__name__}: {err}; build it from module-level functions "
                          "and classes, load it with load_domain_spec('module:factory'), or run "
                          "with one worker") from err
    main = sys.modules.get("__main__")
    if b"__main__" in sent and not getattr(main, "__file__", None):
        raise PoolStartError(
            f"python domain {domain.name!r} uses code defined in this interactive session "
            f"(the __main__ module: a notebook, the Python prompt or python -c), which worker "
            f"processes cannot import. Put the simulator and its factory in a module file and "
            f"import them (or load them with load_domain_spec('file.py:factory')), or run with "
            f"one worker (workers=1 runs episodes in this process)")
    return domain, key


class _Recipe(NamedTuple):
    """(spec, kwargs) of ``load_domain_spec``: how a worker builds the domain itself."""

    spec: str
    kwargs: dict


_BUILT: dict[str, tuple[bytes, Domain]] = {}  # key -> (pickled recipe, its domain)


def _domain_of(sent, key: str) -> Domain:
    """The domain of a chunk: itself, or the one its recipe builds (once per worker).

    The cached domain is reused only for the same recipe: a key (the sender's ``id``) can
    come back for another domain once the first is gone."""
    if not isinstance(sent, _Recipe):
        return sent
    recipe = pickle.dumps(sent)  # its arguments may be arrays, which == cannot compare
    cached = _BUILT.get(key)
    if cached is not None and cached[0] == recipe:
        return cached[1]
    from stratagem.domains.registry import load_domain_spec

    domain = load_domain_spec(sent.spec, **sent.kwargs)
    _BUILT.clear()  # a worker serves one domain at a time
    _BUILT[key] = (recipe, domain)
    return domain


def run_chunk(domain, key: str, kind: str, tables: tuple, lo: int, hi: int, n_episodes: int,
              seed: int, iteration: int, crn: bool, offset: int,
              between: Callable[[], None] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Episodes ``lo..hi-1`` (flat index ``i * n_episodes + e``) of a call.

    ``domain`` is the domain (sent by the pool's transport); ``kind`` is ``"batch"`` (tables:
    action, next, start of the N samples) or ``"stochastic"`` (tables: the three
    cumulative distributions). ``between`` runs after each episode (in this process: the
    interrupt checks; it may raise).
    """
    domain = _domain_of(domain, key)
    env = env_for(domain, key)
    returns = np.empty(hi - lo, dtype=np.float64)
    lengths = np.empty(hi - lo, dtype=np.int64)
    policies: dict[int, object] = {}
    for j in range(lo, hi):
        i, e = divmod(j, n_episodes)
        if kind == "batch":
            if i not in policies:
                policies = {i: _Tables(tables[0][i], tables[1][i], tables[2][i])}
            policy = policies[i]
        else:
            policy = policies.setdefault(0, _Stochastic(*tables))
        sample = 0 if crn else offset + i
        where = (f"python domain {domain.name!r}, episode {e} of sample {offset + i} (seed {seed}, "
                 f"iteration {iteration})")
        returns[j - lo], lengths[j - lo] = run_episode(
            env, domain, policy, episode_seed(seed, iteration, sample, e), where)
        if between is not None:
            between()
    return returns, lengths


def _piece(kind: str, tables: tuple, lo: int, hi: int, n_episodes: int) -> tuple:
    """(tables, lo, hi) of one chunk: only its samples' tables, indices relative to them.

    ``run_chunk`` then gets ``offset = lo // n_episodes``, the global index of its first sample.
    """
    if kind != "batch":
        return tables, lo, hi
    first, last = lo // n_episodes, (hi - 1) // n_episodes + 1
    shift = first * n_episodes
    return tuple(t[first:last] for t in tables), lo - shift, hi - shift


# --- the pool -------------------------------------------------------------------------


class PythonPool:
    """Worker processes for Python-domain episodes; also a backend for numba domains.

    ``workers=1`` runs episodes in this process. A numba domain handed to this
    backend runs on the local numba threads, as without a backend.
    """

    name = "pool"

    def __init__(self, workers: int | None = None, progress: bool = False,
                 chunks_per_worker: int = CHUNKS_PER_WORKER):
        workers = default_workers() if workers is None else workers
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ConfigError(f"workers must be a positive integer, got {workers!r}")
        limits.check_workers(workers)
        self.workers = workers
        self.progress = bool(progress)
        self.chunks_per_worker = int(chunks_per_worker)
        self._executor: ProcessPoolExecutor | None = None

    def simulate(self, domain, batch: SampleBatch, n_episodes: int, seed: int, iteration: int,
                 crn: bool) -> SimResult:
        """The backend interface: Python domains here, numba domains on local threads."""
        if domain.runner is None:  # a numba domain: the kernels
            return simulate_local(domain, batch, n_episodes, seed, iteration, crn)
        return simulate(domain, batch, n_episodes, seed, iteration, crn, backend=self)

    def run(self, domain: Domain, kind: str, tables: tuple, total: int, n_episodes: int,
            seed: int, iteration: int, crn: bool) -> tuple[np.ndarray, np.ndarray]:
        """Flat (returns, lengths) of ``total`` episodes, chunked over the workers."""
        n_chunks = (max(1, -(-total // LOCAL_CHUNK)) if self.workers == 1
                    else min(total, self.workers * self.chunks_per_worker))
        bounds = np.linspace(0, total, n_chunks + 1).astype(int).tolist()
        pieces = [(lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True) if hi > lo]
        returns = np.empty(total, dtype=np.float64)
        lengths = np.empty(total, dtype=np.int64)
        with _Bar(self.progress, f"episodes of {domain.name}", total) as bar:
            if self.workers == 1:
                key = f"local-{id(domain.factory)}"
                for lo, hi in pieces:
                    returns[lo:hi], lengths[lo:hi] = run_chunk(
                        domain, key, kind, tables, lo, hi, n_episodes, seed, iteration, crn, 0,
                        check_interrupts)  # Ctrl-C: a long iteration stops within an episode
                    bar.advance(hi - lo)
                return returns, lengths
            sent, key = _sendable(domain)
            executor = self._pool()
            futures = {executor.submit(run_chunk, sent, key, kind,
                                       *_piece(kind, tables, lo, hi, n_episodes), n_episodes,
                                       seed, iteration, crn, lo // n_episodes if kind == "batch" else 0):
                       (lo, hi) for lo, hi in pieces}
            limit = None
            if domain.time_limit is not None:
                longest = max(hi - lo for lo, hi in pieces)
                limit = domain.time_limit * longest * len(pieces) / self.workers + CHUNK_SLACK_S
            try:
                for fut in _completed(futures, limit):
                    lo, hi = futures[fut]
                    returns[lo:hi], lengths[lo:hi] = fut.result()
                    bar.advance(hi - lo)
            except FutureTimeout:
                self._kill()
                raise PythonDomainError(
                    f"python domain {domain.name!r}: worker processes stopped answering for "
                    f"{limit:.0f} s (past the per-episode time limit of {domain.time_limit:g} s "
                    "times the episodes of a chunk); they were ended") from None
            except BrokenProcessPool as err:
                self._kill()
                raise PythonDomainError(
                    f"python domain {domain.name!r}: a worker process died while running episodes "
                    f"(a crashed simulator, out of memory, or a worker that could not import what "
                    f"the domain needs): {err}") from None
            except KeyboardInterrupt:  # Ctrl-C: the chunks still running are of no use
                self._kill()
                raise
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise
        return returns, lengths

    def _pool(self) -> ProcessPoolExecutor:
        if self._executor is None:
            check_main_guard()
            self._executor = ProcessPoolExecutor(max_workers=self.workers,
                                                 mp_context=get_context("spawn"),
                                                 initializer=_worker_init)
        return self._executor

    def _kill(self) -> None:
        executor, self._executor = self._executor, None
        if executor is None:
            return
        for proc in list(getattr(executor, "_processes", {}).values()):
            proc.terminate()
        executor.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        """Stop the worker processes (a later call starts new ones)."""
        executor, self._executor = self._executor, None
        if executor is not None:
            executor.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> PythonPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _worker_init() -> None:
    """Workers leave Ctrl-C to the parent (which ends them when it drops the iteration)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def default_workers() -> int:
    """Worker count from ``STRATAGEM_WORKERS`` (default 1: episodes run in this process)."""
    raw = os.environ.get(WORKERS_ENV, "1")
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise ConfigError(f"{WORKERS_ENV}={raw!r}: expected a positive integer")
    limits.check_workers(n, WORKERS_ENV)
    return n


_DEFAULT: dict[int, PythonPool] = {}


def default_pool() -> PythonPool:
    """The shared pool of ``default_workers()`` workers (closed at exit)."""
    n = default_workers()
    if n not in _DEFAULT:
        _DEFAULT[n] = PythonPool(n)
    return _DEFAULT[n]


@atexit.register
def _close_default() -> None:
    for pool in _DEFAULT.values():
        pool.close()


class _Bar:
    """A rich progress bar over episodes, as the training loop's; silent when disabled or
    when stderr is not a terminal."""

    def __init__(self, enabled: bool, label: str, total: int):
        self.enabled, self.label, self.total = enabled, label, total
        self._progress = None

    def __enter__(self):
        if self.enabled:
            from rich.console import Console
            from rich.errors import LiveError
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            console = Console(stderr=True)
            if not console.is_terminal:  # a bar that erases itself only leaves blank lines
                return self  # in a log file
            progress = Progress(TextColumn("{task.description}"), BarColumn(),
                                MofNCompleteColumn(), TimeElapsedColumn(),
                                console=console, transient=True)
            try:
                progress.__enter__()
            except LiveError:  # another bar is live (G-DICE's): it shows the progress
                return self
            self._progress = progress
            self._task = progress.add_task(self.label, total=self.total)
        return self

    def advance(self, n: int) -> None:
        if self._progress is not None:
            self._progress.update(self._task, advance=n)

    def __exit__(self, *exc):
        if self._progress is not None:
            self._progress.__exit__(*exc)
        return False


def _completed(futures, limit: float | None):
    """The futures as they finish (``as_completed``), waking every ``POLL_S`` to run the
    interrupt checks, so that Ctrl-C stops a long wait within about a second;
    ``FutureTimeout`` once ``limit`` seconds have passed with some still running."""
    deadline = None if limit is None else time.monotonic() + limit
    pending = set(futures)
    while pending:
        wait_s = POLL_S if deadline is None else min(POLL_S, max(0.0, deadline - time.monotonic()))
        done, pending = wait(pending, timeout=wait_s, return_when=FIRST_COMPLETED)
        yield from done
        check_interrupts()
        if pending and deadline is not None and time.monotonic() >= deadline:
            raise FutureTimeout()


# --- the engine's entry points for Python domains -------------------------------------


def _runner(backend):
    """(run function) for the backend: a PythonPool, a RayBackend or the default pool."""
    if backend is None:
        return default_pool().run
    if isinstance(backend, PythonPool):
        return backend.run
    if isinstance(backend, RayBackend):
        return lambda *args: _run_ray(backend, *args)
    if isinstance(backend, LocalBackend):
        return default_pool().run
    raise ConfigError(f"backend {getattr(backend, 'name', backend)!r} cannot run a python domain "
                      "(use a PythonPool, the Ray backend or none)")


def _run_ray(backend, domain, kind, tables, total, n_episodes, seed, iteration, crn):
    sent, key = _sendable(domain)
    n_chunks = min(total, backend.chunks)
    bounds = np.linspace(0, total, n_chunks + 1).astype(int).tolist()
    args = [(sent, key, kind, *_piece(kind, tables, lo, hi, n_episodes), n_episodes, seed,
             iteration, crn, lo // n_episodes if kind == "batch" else 0)
            for lo, hi in zip(bounds[:-1], bounds[1:], strict=True) if hi > lo]
    parts = backend.run_tasks(run_chunk, args)
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def simulate(domain: Domain, batch: SampleBatch, n_episodes: int, seed: int = 0,
             iteration: int = 0, crn: bool = False, backend=None) -> SimResult:
    """``stratagem.engine.simulate`` for a Python domain (checked by the caller)."""
    n = len(batch)
    tables = (np.asarray(batch.action, dtype=np.int64), np.asarray(batch.next, dtype=np.int64),
              np.asarray(batch.start, dtype=np.int64))
    r, ln = _runner(backend)(domain, "batch", tables, n * n_episodes, n_episodes, int(seed),
                             int(iteration), bool(crn))
    return SimResult(r.reshape(n, n_episodes), ln.reshape(n, n_episodes))


def simulate_stochastic(domain: Domain, dist: ControllerDistribution, n_episodes: int,
                        seed: int = 0, iteration: int = 0, backend=None) -> SimResult:
    """``stratagem.engine.simulate_stochastic`` for a Python domain."""
    tables = dist.cdfs()
    r, ln = _runner(backend)(domain, "stochastic", tables, n_episodes, n_episodes, int(seed),
                             int(iteration), True)
    return SimResult(r[None], ln[None])


def count_reads(domain: Domain, batch: SampleBatch, n_episodes: int, seed: int,
                iteration: int, crn: bool, offset: int) -> tuple[np.ndarray, np.ndarray]:
    """``engine.simulate.count_reads`` for a Python domain: (entries, reads), run here.

    The episodes of ``simulate`` with the same arguments (sample i of ``batch`` being
    sample ``offset + i``), in this process: G-DICE counts only its elites' episodes.
    """
    key = f"local-{id(domain.factory)}"
    env = env_for(domain, key)
    entries = np.zeros(batch.action.shape, dtype=np.int64)
    reads = np.zeros(batch.next.shape, dtype=np.int64)
    for i in range(len(batch)):
        policy = _Counting(batch.action[i], batch.next[i], batch.start[i])
        sample = 0 if crn else offset + i
        for e in range(n_episodes):
            where = (f"python domain {domain.name!r}, episode {e} of sample {offset + i} (seed "
                     f"{seed}, iteration {iteration}, counting reads)")
            run_episode(env, domain, policy, episode_seed(seed, iteration, sample, e), where)
        entries[i], reads[i] = policy.entries, policy.reads
    return entries, reads


def episode_return(domain: Domain, controller: Controller, seed: int = 0, episode: int = 0,
                   iteration: int = 0) -> tuple[float, int]:
    """Episode ``episode`` of sample 0 of ``simulate``, run here (for checks and replays)."""
    key = f"local-{id(domain.factory)}"
    r, ln = run_chunk(domain, key, "batch", tuple(t[None] for t in (controller.action,
                      controller.next, controller.start)), episode, episode + 1, episode + 1,
                      seed, iteration, False, 0)
    return float(r[0]), int(ln[0])


def trace(domain: Domain, controller: Controller, seed: int = 0, episode: int = 0,
          iteration: int = 0):
    """``stratagem.engine.trace`` for a Python domain: one episode, primitive step by step.

    Run here through the primitive-step functions of ``stratagem.domains.python``
    (a simulator call of s steps shows as s rows, its reward on the first), so it
    is episode ``episode`` of sample 0 of ``simulate`` with that seed.
    """
    from stratagem.domains import python_sim as steps_of
    from stratagem.engine.rng import new_stream
    from stratagem.engine.simulate import Trace

    n, horizon, params = domain.n_agents, domain.horizon, domain.params
    snaps = np.zeros((horizon + 1, domain.snapshot_size))
    acts, nodes_t, obss = (np.zeros((horizon, n), dtype=np.int64) for _ in range(3))
    starts, dones = (np.zeros((horizon, n), dtype=np.bool_) for _ in range(2))
    rewards = np.zeros(horizon)
    state = steps_of.make_state(params)
    steps_of.reset(params, state, new_stream(seed, iteration, 0, episode))
    node = controller.start.astype(np.int64).copy()
    act = controller.action[np.arange(n), node].astype(np.int64)
    started = np.ones(n, dtype=np.bool_)
    obs, done = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.bool_)
    t = 0
    while t < horizon:
        steps_of.snapshot(params, state, snaps[t])
        reward, terminal = steps_of.step(params, state, act, started, obs, done, None)
        acts[t], nodes_t[t], starts[t], dones[t], obss[t], rewards[t] = act, node, started, done, obs, reward
        t += 1
        if terminal:
            break
        for k in range(n):
            started[k] = bool(done[k])
            if done[k]:
                node[k] = controller.next[k, node[k], obs[k]]
                act[k] = controller.action[k, node[k]]
    steps_of.snapshot(params, state, snaps[t])
    return Trace(snaps[: t + 1], acts[:t], nodes_t[:t], starts[:t], dones[:t], obss[:t], rewards[:t])
