"""One episode of a Python domain, run in this process (DESIGN.md §10).

The event loop of the engine (``kernel_template``) at the level of simulator
calls, as ``stratagem.domains.python_pool`` runs it in each worker: every agent
whose macro-action ended reads its macro-observation, moves to its controller's
next node and starts that node's macro-action; the return is
``sum_t discount**t * r_t`` over primitive steps. Episode e of sample i resets
the simulator with ``episode_seed(seed, iteration, i, e)``, the engine's
``stream_key`` in plain Python. The policies are a deterministic joint
controller (``_Tables``; ``_Counting`` also counts the rows it reads) or a
controller distribution (``_Stochastic``, drawing from ``random.Random`` seeded
by the episode's key). Every simulator call is checked
(``stratagem.domains.python_sim.check_transition``); an episode that runs past
the domain's ``time_limit`` is stopped by a timer (``_Deadline``), and a return
outside the declared ``reward_range`` stops the run, each with a
``PythonDomainError`` naming the episode.
"""

from __future__ import annotations

import random
import signal
import threading
import time
from bisect import bisect_right

import numpy as np

from stratagem.domains.python_sim import PythonDomainError, check_transition
from stratagem.engine.domain import Domain

RETURN_RANGE_RTOL = 1e-9  # rounding allowed past reward_range, relative to its largest end

_MASK = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15


def _mix64(z: int) -> int:
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def episode_seed(seed: int, iteration: int, sample: int, episode: int) -> int:
    """``stratagem.engine.rng.stream_key`` in plain Python: the seed handed to ``reset``."""
    h = _mix64((seed + _GOLDEN) & _MASK)
    h = _mix64(h ^ ((iteration + _GOLDEN) & _MASK))
    h = _mix64(h ^ ((sample + _GOLDEN * 3) & _MASK))
    return _mix64(h ^ ((episode + _GOLDEN * 5) & _MASK))


# --- policies: what an agent does at the start and after each macro-observation ----------


class _Tables:
    """Deterministic joint controller i of a batch."""

    def __init__(self, action, nxt, start):
        self.action, self.next, self.start = action.tolist(), nxt.tolist(), start.tolist()

    def begin(self, key: int) -> tuple[list[int], list[int]]:
        nodes = list(self.start)
        return nodes, [self.action[k][q] for k, q in enumerate(nodes)]

    def advance(self, k: int, node: int, o: int) -> tuple[int, int]:
        q = self.next[k][node][o]
        return q, self.action[k][q]


class _Counting(_Tables):
    """``_Tables`` that counts its node entries and next-node look-ups (``count_reads``)."""

    def __init__(self, action, nxt, start):
        super().__init__(action, nxt, start)
        self.entries = np.zeros(np.shape(action), dtype=np.int64)
        self.reads = np.zeros(np.shape(nxt), dtype=np.int64)

    def begin(self, key: int) -> tuple[list[int], list[int]]:
        nodes, act = super().begin(key)
        for k, q in enumerate(nodes):
            self.entries[k, q] += 1
        return nodes, act

    def advance(self, k: int, node: int, o: int) -> tuple[int, int]:
        self.reads[k, node, o] += 1
        q, a = super().advance(k, node, o)
        self.entries[k, q] += 1
        return q, a


class _Stochastic:
    """A controller distribution used as a policy (cumulative rows, drawn by bisection)."""

    def __init__(self, a_cdf, n_cdf, s_cdf):
        self.a_cdf, self.n_cdf, self.s_cdf = a_cdf.tolist(), n_cdf.tolist(), s_cdf.tolist()
        self._u = random.random

    def begin(self, key: int) -> tuple[list[int], list[int]]:
        self._u = random.Random(key ^ 0x5DEECE66D).random
        nodes = [self._draw(row) for row in self.s_cdf]
        return nodes, [self._draw(self.a_cdf[k][q]) for k, q in enumerate(nodes)]

    def advance(self, k: int, node: int, o: int) -> tuple[int, int]:
        q = self._draw(self.n_cdf[k][node][o])
        return q, self._draw(self.a_cdf[k][q])

    def _draw(self, cdf: list[float]) -> int:
        return min(bisect_right(cdf, self._u() * cdf[-1]), len(cdf) - 1)


# --- one episode ---------------------------------------------------------------------


class _Timeout(BaseException):
    """Raised by the episode timer (a BaseException, so a simulator's ``except Exception`` lets it by)."""


class _Deadline:
    """A timer that interrupts an episode after ``limit`` seconds (main thread only)."""

    def __init__(self, limit: float | None):
        self.limit = limit
        self.armed = limit is not None and threading.current_thread() is threading.main_thread()
        self.start = 0.0

    def __enter__(self):
        self.start = time.monotonic()
        if self.armed:
            self._old = signal.signal(signal.SIGALRM, _alarm)
            signal.setitimer(signal.ITIMER_REAL, self.limit)
        return self

    def __exit__(self, *exc):
        if self.armed:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, self._old)
        return False

    def expired(self) -> bool:
        return self.limit is not None and time.monotonic() - self.start > self.limit


def _alarm(signum, frame):
    raise _Timeout()


def run_episode(env, domain: Domain, policy, key: int, where: str) -> tuple[float, int]:
    """One episode of ``policy`` on the simulator ``env``: (discounted return, primitive steps)."""
    names, horizon, gamma = domain.agent_names, domain.horizon, domain.discount
    calls = 0
    deciding: list[str] = list(names)
    phase = "in reset"  # where the episode is: "in reset", then "in step N"
    with _Deadline(domain.time_limit) as clock:
        try:
            try:
                env.reset(key)
            except Exception as err:
                raise PythonDomainError(f"{where}: reset raised {type(err).__name__}: {err}") from err
            if clock.expired():
                raise _Timeout()
            nodes, act = policy.begin(key)
            t, total, weight = 0, 0.0, 1.0
            while t < horizon:
                phase = f"in step {calls} (agents deciding: {deciding})"
                here = f"{where}, step {calls}"
                actions = {a: act[names.index(a)] for a in deciding}
                try:
                    out = env.step(actions)
                except PythonDomainError:
                    raise
                except Exception as err:
                    raise PythonDomainError(f"{here} (agents deciding: {deciding}): step raised "
                                            f"{type(err).__name__}: {err}") from err
                obs, reward, done, steps = check_transition(domain, out, here)
                calls += 1
                total += weight * reward
                weight *= gamma**steps
                t += steps
                if clock.expired():
                    raise _Timeout()
                if done:
                    break
                deciding = [names[k] for k in sorted(obs)]
                for k, o in obs.items():
                    nodes[k], act[k] = policy.advance(k, nodes[k], o)
        except _Timeout:
            raise PythonDomainError(
                f"{where}: the episode ran past the time limit of {domain.time_limit:g} s, {phase}"
                "; a hung simulator? raise time_limit in python_domain(...) if episodes are just "
                "long") from None
    _check_return(domain, total, where)
    return total, min(t, horizon)


def _check_return(domain: Domain, total: float, where: str) -> None:
    """An episode's return inside the domain's declared ``reward_range`` (the bounds Theorem 1
    rescales by), up to rounding; else a clear error."""
    if domain.reward_range is None:
        return
    lo, hi = (float(x) for x in domain.reward_range)
    slack = RETURN_RANGE_RTOL * max(1.0, abs(lo), abs(hi))
    if not lo - slack <= total <= hi + slack:
        raise PythonDomainError(
            f"{where}: the episode's return {total:.10g} lies outside the domain's reward_range "
            f"[{lo:g}, {hi:g}]; give python_domain(...) sound bounds of an episode's return, "
            "or reward_range=None")
