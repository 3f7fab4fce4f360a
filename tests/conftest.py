"""Shared fixtures: the benchmark problems, loaded once per session.

Also: a suite started in the background by a shell without job control (``make test &``
in a script, ``nohup``) runs with SIGINT ignored, and every child it starts inherits
that, so the Ctrl-C tests' children could not be interrupted at all (two fresh-clone
runs failed so). The suite's own process gets Python's default handler back here; a
user's ``nohup stratagem ...`` still ignores Ctrl-C, as it should.
"""

from __future__ import annotations

import functools
import signal
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[2] / "shared"
PROBLEMS = SHARED / "problems" / "dpomdp"

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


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
