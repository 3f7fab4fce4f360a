"""``stratagem.limits`` line by line: each check's bound at its edge, its message word for
word, the environment's override and the duration shown in a cost (mutation-tested)."""

from __future__ import annotations

import numpy as np
import pytest

from stratagem import limits
from stratagem.errors import ConfigError


@pytest.fixture(autouse=True)
def _no_env(monkeypatch):
    for env in limits._ENV.values():
        monkeypatch.delenv(env, raising=False)


def _message(fn, *args) -> str:
    with pytest.raises(ConfigError) as info:
        fn(*args)
    return str(info.value)


@pytest.mark.parametrize("name", sorted(limits._ENV))
def test_a_limit_is_ours_unless_the_environment_sets_it(name, monkeypatch):
    env = limits._ENV[name]
    assert limits.limit(name) == getattr(limits, name)
    monkeypatch.setenv(env, "  ")  # blank: ours
    assert limits.limit(name) == getattr(limits, name)
    monkeypatch.setenv(env, "17")
    assert limits.limit(name) == 17
    monkeypatch.setenv(env, "2.9e1")
    assert limits.limit(name) == 29
    monkeypatch.setenv(env, "1")
    assert limits.limit(name) == 1
    for raw in ("inf", " None ", "INF"):
        monkeypatch.setenv(env, raw)
        assert limits.limit(name) == 2**63 - 1
    monkeypatch.setenv(env, "lots")
    assert _message(limits.limit, name) == (
        f"{env}='lots' is not a number (a limit, e.g. {env}={getattr(limits, name)})")
    for raw in ("0", "-3", "0.5"):
        monkeypatch.setenv(env, raw)
        assert _message(limits.limit, name) == f"{env}={raw!r} must be a positive integer"


def test_how_to_raise_names_the_variable_and_the_attribute():
    assert limits.how_to_raise("MAX_WORKERS") == (
        "set the environment variable STRATAGEM_MAX_WORKERS to raise it (or "
        "stratagem.limits.MAX_WORKERS in Python)")


def test_check_refuses_only_above_the_limit(monkeypatch):
    monkeypatch.setenv("STRATAGEM_MAX_STEPS", "100")
    limits.check("MAX_STEPS", 100, "work")  # at the limit: fine
    assert _message(limits.check, "MAX_STEPS", 101, "work") == (
        "work 101 is more than the limit 100; set the environment variable "
        "STRATAGEM_MAX_STEPS to raise it (or stratagem.limits.MAX_STEPS in Python)")
    assert _message(limits.check, "MAX_STEPS", 101, "work", "a cost") == (
        "work 101 is more than the limit 100 (a cost); set the environment variable "
        "STRATAGEM_MAX_STEPS to raise it (or stratagem.limits.MAX_STEPS in Python)")


@pytest.mark.parametrize(("fn", "name", "cap", "oks", "bads", "option", "cost"), [
    (limits.check_horizon, "MAX_HORIZON", 50, (1, 50, np.int64(7)),
     (0, -1, 2.5, True, "5", None), "horizon",
     "each episode may run that many primitive steps; a snapshot per step is kept when an "
     "episode is recorded"),
    (limits.check_workers, "MAX_WORKERS", 4, (1, 4, np.int32(2)), (0, -2, 1.5, False, "3"),
     "workers", "each is a Python process of 50 MB and more, started at once"),
], ids=["horizon", "workers"])
def test_a_count_limit_at_its_edges(fn, name, cap, oks, bads, option, cost, monkeypatch):
    """Positive integers up to the limit pass; anything else names what it was given."""
    monkeypatch.setenv(f"STRATAGEM_{name}", str(cap))
    for ok in oks:
        fn(ok)
    for bad in bads:
        assert _message(fn, bad, f"--{option}") == (
            f"--{option} must be a positive integer, got {bad!r}")
    assert _message(fn, cap + 1) == (
        f"{option} {cap + 1} is more than the limit {cap} ({cost}); set the environment "
        f"variable STRATAGEM_{name} to raise it (or stratagem.limits.{name} in Python)")


def test_check_steps_counts_pairs_times_horizon_and_shows_the_time(monkeypatch):
    monkeypatch.setenv("STRATAGEM_MAX_STEPS", "1000")
    limits.check_steps(10, 100)  # exactly the limit
    assert _message(limits.check_steps, 11, 100, "matrix") == (
        "matrix: 11 episodes x horizon 100 = up to 1100 is more than the limit 1000 "
        "(primitive steps, about 0 s at 5e+07 steps/s); set the environment variable "
        "STRATAGEM_MAX_STEPS to raise it (or stratagem.limits.MAX_STEPS in Python)")


@pytest.mark.parametrize("seconds, shown", [
    (0, "0 s"), (119.4, "119 s"), (120, "2 min"), (7199, "120 min"), (7200, "2 h"),
    (2 * 86400 - 1, "48 h"), (2 * 86400, "2 days"), (10 * 86400, "10 days"),
    (3.5 * 3600, "4 h"), (3.5 * 86400, "4 days"),  # exactly halfway: the divisor matters
])
def test_durations_change_unit_at_their_edges(seconds, shown):
    assert limits._duration(seconds) == shown


def test_stream_indices_are_64_bit_and_not_negative():
    for ok in (0, 2**63 - 1, np.uint8(3)):
        limits.check_stream_index(ok, "seed")
    for bad in (-1, 2**63):
        assert _message(limits.check_stream_index, bad, "seed") == (
            f"seed {bad} is outside [0, 2**63 - 1] (the random streams are indexed by "
            f"64-bit integers)")
    for bad in (1.0, True, "1", None):
        assert _message(limits.check_stream_index, bad, "--seed") == "--seed must be an integer"


def test_integers_are_integers_whatever_their_type():
    assert limits._integer(np.int64(5)) == 5 and type(limits._integer(np.int64(5))) is int
    assert limits._integer(True) is None and limits._integer(2.0) is None
    assert limits._integer("2") is None and limits._integer(-4) == -4
