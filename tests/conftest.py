"""Shared fixtures: the benchmark problems, loaded once per session."""

from __future__ import annotations

import functools
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[2] / "shared"
PROBLEMS = SHARED / "problems" / "dpomdp"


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
