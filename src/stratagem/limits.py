"""Checked limits on every size that multiplies work or memory.

A horizon of 10**9, a million switching-weight draws or an episode index of
10**20 used to hang, eat gigabytes or crash with a traceback. Each such size
now has a limit, checked in the library function that would do the work,
before any allocation; the error says the value, the limit, what it would
cost, and how to raise the limit: an environment variable (read at each check,
so ``STRATAGEM_MAX_HORIZON=1000000 stratagem evaluate ...`` works without a
flag), or the module constant in Python. Standard library only.

=====================  ==========================  ===========  ==========================
limit                  environment variable        default      checked in
=====================  ==========================  ===========  ==========================
horizon                STRATAGEM_MAX_HORIZON       100000       engine.simulate (simulate,
                                                                simulate_stochastic, trace),
                                                                TabularModel.to_domain
simulated steps/call   STRATAGEM_MAX_STEPS         10**11       engine.simulate
weights draws          STRATAGEM_MAX_WEIGHTS       10000        SwitchingPrior.draw_many,
                                                                fusion.fuse, evaluate_matrix
worker processes       STRATAGEM_MAX_WORKERS       64           PythonPool, --workers,
                                                                STRATAGEM_WORKERS
input file bytes       STRATAGEM_MAX_INPUT_BYTES   256 MiB      inputfile.read_bytes: every
                                                                file a command reads
=====================  ==========================  ===========  ==========================

Hard limits, not configurable: seeds and episode indices must fit the 63 bits
of the random streams' int64 arguments (``check_stream_index``).
"""

from __future__ import annotations

import operator
import os

from stratagem.errors import ConfigError

MAX_HORIZON = 100_000  # primitive steps per episode (CTF's own MAX_STEPS is the same)
MAX_STEPS = 10**11  # worst-case primitive steps of one simulate call (~30 min at 50 M steps/s)
MAX_WEIGHTS = 10_000  # switching weights drawn / opponents built for one command
MAX_WORKERS = 64  # worker processes of one pool (each a Python process of 50 MB and more)
MAX_INPUT_BYTES = 256 * 2**20  # one input file (config, model, controller, metrics, TOML)
MAX_REWARD = 1e9  # |reward| of one step in a model file (not configurable): returns stay finite
MAX_INDEX = 2**63 - 1  # seeds and episode indices: the kernels take int64
STEPS_PER_SECOND = 5e7  # rough kernel speed, only for the cost shown in messages

_ENV = {"MAX_HORIZON": "STRATAGEM_MAX_HORIZON", "MAX_STEPS": "STRATAGEM_MAX_STEPS",
        "MAX_WEIGHTS": "STRATAGEM_MAX_WEIGHTS", "MAX_WORKERS": "STRATAGEM_MAX_WORKERS",
        "MAX_INPUT_BYTES": "STRATAGEM_MAX_INPUT_BYTES"}


def limit(name: str) -> int:
    """The current value of limit ``name`` ("MAX_HORIZON", ...): the environment's, else ours."""
    env = _ENV[name]
    raw = os.environ.get(env)
    if raw is None or not raw.strip():
        return int(globals()[name])
    try:
        value = int(float(raw)) if raw.strip().lower() not in ("inf", "none") else 2**63 - 1
    except ValueError:
        raise ConfigError(f"{env}={raw!r} is not a number (a limit, e.g. {env}="
                          f"{globals()[name]})") from None
    if value < 1:
        raise ConfigError(f"{env}={raw!r} must be a positive integer")
    return value


def how_to_raise(name: str) -> str:
    """The sentence saying how to change limit ``name``."""
    return (f"set the environment variable {_ENV[name]} to raise it (or "
            f"stratagem.limits.{name} in Python)")


def check(name: str, value: int, what: str, cost: str = "") -> None:
    """``ConfigError`` if ``value`` exceeds limit ``name``; ``what`` names the value."""
    cap = limit(name)
    if value > cap:
        extra = f" ({cost})" if cost else ""
        raise ConfigError(f"{what} {value} is more than the limit {cap}{extra}; "
                          f"{how_to_raise(name)}")


def _check_count(name: str, given, what: str, cost: str) -> None:
    """A count must be a positive integer no larger than the limit ``name``."""
    value = _integer(given)
    if value is None or value < 1:
        raise ConfigError(f"{what} must be a positive integer, got {given!r}")
    check(name, value, what, cost)


def check_horizon(horizon: int, where: str = "horizon") -> None:
    """A horizon must be a positive integer no larger than the horizon limit."""
    _check_count("MAX_HORIZON", horizon, where,
                 "each episode may run that many primitive steps; a snapshot per step is kept "
                 "when an episode is recorded")


def check_steps(n_pairs: int, horizon: int, what: str = "simulation") -> None:
    """The worst-case work of ``n_pairs`` episodes of ``horizon`` steps, against the step limit."""
    steps = int(n_pairs) * int(horizon)
    seconds = steps / STEPS_PER_SECOND
    check("MAX_STEPS", steps, f"{what}: {n_pairs} episodes x horizon {horizon} = up to",
          f"primitive steps, about {_duration(seconds)} at {STEPS_PER_SECOND:.0e} steps/s")


def check_workers(workers: int, what: str = "workers") -> None:
    """A worker count must be a positive integer no larger than the worker limit."""
    _check_count("MAX_WORKERS", workers, what,
                 "each is a Python process of 50 MB and more, started at once")


def check_stream_index(value: int, what: str) -> None:
    """Seeds and episode indices index 64-bit random streams: [0, 2**63 - 1]."""
    value = _integer(value)
    if value is None:
        raise ConfigError(f"{what} must be an integer")
    if not 0 <= value <= MAX_INDEX:
        raise ConfigError(f"{what} {value} is outside [0, 2**63 - 1] (the random streams are "
                          f"indexed by 64-bit integers)")


def _integer(value) -> int | None:
    """``value`` as an int if it is an integer (numpy ones included, bools not), else None."""
    if isinstance(value, bool):
        return None
    try:
        return operator.index(value)
    except TypeError:
        return None


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.0f} h"
    return f"{seconds / 86400:.0f} days"
