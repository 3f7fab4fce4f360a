"""Shared fixtures: the benchmark problems, loaded once per session.

Also: a suite started in the background by a shell without job control (``make test &``
in a script, ``nohup``) runs with SIGINT ignored, and every child it starts inherits
that, so the Ctrl-C tests' children could not be interrupted at all (two fresh-clone
runs failed so). The suite's own process gets Python's default handler back here; a
user's ``nohup stratagem ...`` still ignores Ctrl-C, as it should.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import signal
import tempfile
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[2] / "shared"
PROBLEMS = SHARED / "problems" / "dpomdp"

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

_RAY_DEPTH = [0]


@contextlib.contextmanager
def ray_turn():
    """Wait for this machine's turn to start Ray. Two Ray clusters started at once (two
    pytest workers of ``make test``'s ``-n auto``, or two checkouts' suites) starved each
    other's worker processes on 2 cores ("Failed to startup worker after retrying 5
    times"), so every test that starts Ray holds one machine-wide lock (re-entrant here)."""
    if _RAY_DEPTH[0]:
        _RAY_DEPTH[0] += 1
        try:
            yield
        finally:
            _RAY_DEPTH[0] -= 1
        return
    with open(Path(tempfile.gettempdir()) / "stratagem-tests-ray.lock", "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        _RAY_DEPTH[0] = 1
        try:
            yield
        finally:
            _RAY_DEPTH[0] = 0
            fcntl.flock(f, fcntl.LOCK_UN)


@pytest.fixture(autouse=True)
def _ray_turn(request):
    """Tests marked ``ray`` start a Ray cluster: one at a time (``ray_turn``)."""
    if request.node.get_closest_marker("ray") is None:
        yield
    else:
        with ray_turn():
            yield


@functools.cache
def load_problem(name: str, discount: float | None = None):
    """A TabularModel of a shipped benchmark problem (cached)."""
    from stratagem.domains.dpomdp import load_dpomdp, problem_path

    model = load_dpomdp(problem_path(name))
    return model if discount is None else model.with_discount(discount)


@pytest.fixture(scope="session")
def problem():
    """Fixture form of ``load_problem``."""
    return load_problem
