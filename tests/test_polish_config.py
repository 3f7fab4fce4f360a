"""``PolishConfig.validate`` at every edge (the smallest value each field takes, the
largest it refuses, the wrong types, the exact message naming the field) and
``polish()``'s argument checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stratagem.errors import ConfigError
from stratagem.polish import PolishConfig

NON_NEGATIVE_INT = ("restarts", "max_evaluations", "seed", "sideways", "kick", "pair_limit",
                    "insert_limit")
AT_LEAST = {"episodes": 2, "confirm_episodes": 2, "candidates": 1, "confirm_ratio": 1}
NON_NEGATIVE_FLOAT = ("rel_tol", "z", "max_work", "mc_share")


def _refused(message: str, **change) -> None:
    with pytest.raises(ConfigError) as err:
        PolishConfig(**change).validate()
    assert str(err.value) == message


@pytest.mark.parametrize("name", NON_NEGATIVE_INT)
def test_non_negative_integers(name):
    assert PolishConfig(**{name: 0}).validate() is not None
    for bad in (-1, 1.5, True):
        _refused(f"polish {name} must be a non-negative integer, got {bad!r}", **{name: bad})


@pytest.mark.parametrize("name, least", AT_LEAST.items())
def test_counts_with_a_least_value(name, least):
    PolishConfig(**{name: least}).validate()
    for bad in (least - 1, 2.5):
        _refused(f"polish {name} must be an integer >= {least}, got {bad!r}", **{name: bad})


@pytest.mark.parametrize("name", ["node_moves", "race"])
def test_switches_are_true_or_false(name):
    PolishConfig(**{name: np.bool_(True)}).validate()
    _refused(f"polish {name} must be true or false, got 1", **{name: 1})


def test_race_first_at_least_two():
    PolishConfig(race_first=2).validate()
    for bad in (1, 2.5):
        _refused(f"polish race_first must be an integer >= 2, got {bad!r}", race_first=bad)


def test_race_keep_strictly_between_zero_and_one():
    for ok in (1e-9, 0.5, 0.999):
        PolishConfig(race_keep=ok).validate()
    for bad in (0, 0.0, 1, 1.0, 1.5, True, "0.5"):
        _refused(f"polish race_keep must be a number in (0, 1), got {bad!r}", race_keep=bad)


@pytest.mark.parametrize("name", NON_NEGATIVE_FLOAT)
def test_non_negative_finite_numbers(name):
    for ok in (0, 0.0, 2):
        PolishConfig(**{name: ok}).validate()
    for bad in (-1e-12, math.inf, math.nan, True, "1"):
        _refused(f"polish {name} must be a finite number >= 0, got {bad!r}", **{name: bad})


def test_polish_needs_one_scorer_and_reads_only_with_returns():
    from stratagem import polish

    space = polish.Space.uniform(1, 2, 2, 2)
    start = (np.zeros((1, 2), np.int64), np.zeros((1, 2, 2), np.int64), np.zeros(1, np.int64))
    score = lambda b, i: np.zeros(len(b))  # noqa: E731
    returns = lambda b, s, n: np.zeros((len(b), n))  # noqa: E731
    both = ("polish needs exactly one of scorer= (deterministic) or returns= (black box, "
            "per-episode returns)")
    for kw in ({}, {"scorer": score, "returns": returns}):
        with pytest.raises(ConfigError) as err:
            polish.polish(start, space, **kw)
        assert str(err.value) == both
    with pytest.raises(ConfigError) as err:
        polish.polish(start, space, scorer=score, reads=lambda b, s, n: None)
    assert str(err.value) == "polish: reads= goes with returns= (the black-box screening)"
