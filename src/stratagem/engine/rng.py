"""Counter-based random numbers for the numba kernels (DESIGN.md §5).

Every episode owns one random stream whose start is a hash of
``(seed, iteration, sample, episode)``, so the numbers an episode sees do not
depend on which thread runs it, how many threads there are, or which backend
(local threads, Ray) evaluates it. The stream itself is SplitMix64 (Steele,
Lea & Flood 2014): a 64-bit counter advanced by the golden-ratio increment and
passed through a strong bit mixer. A stream is a ``uint64`` array of length 1
(``rng: np.ndarray  # (1,) uint64``) that the domain functions advance in place.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np
from numba import njit, uint64


class Stream(IntEnum):
    """What each simulation stream is for: the ``iteration`` of ``stream_key``.

    G-DICE's training iterations use 0, 1, 2, ...; the purposes below sit at the
    top of the int32 range, apart from them and from each other. Two paths that
    should see the same episodes use the same member.
    """

    FINAL = 2**31 - 1  # re-scoring a run's best controller (value_mc), its baselines, `evaluate`
    EVALUATE = 2**31 - 2  # saved controllers: evaluate-matrix cells, stratagem.evaluate, render
    SELECT = 2**31 - 3  # choosing the returned controller among candidates (training._select)
    VALIDATE = 2**31 - 4  # choosing among training seeds on common episodes (reproduce)
    ANSWERS = 2**31 - 5  # learning the informed team's answers to switches (reproduce's fitness)
    POLISH = 2**30 + 1  # the black-box polish's k-th screening or confirmation: POLISH + k


class Draw(IntEnum):
    """What each numpy stream ``np.random.default_rng([seed, purpose])`` is for.

    (G-DICE's own sampling draws from ``default_rng([seed, iteration, 0])``, see
    ``stratagem.gdice``.)
    """

    SWITCHING_WEIGHTS = 1  # u of E(u) (the first draw) and u(1..m) of C(w-hat) (the next m)
    UNSEEN_WEIGHTS = 2  # unseen switching weights: Table 3, evaluate-matrix --unseen
    RANDOM_BASELINES = 3  # the random controllers a trained stratagem is compared with
    BOOTSTRAP = 17  # resampling of paired episodes for a ratio's interval (reproduce's fitness)


FUSION_SEED_STRIDE = 7919  # fusion's scorer simulates training weights j on seed + stride * j


_GOLDEN = uint64(0x9E3779B97F4A7C15)
_M1 = uint64(0xBF58476D1CE4E5B9)
_M2 = uint64(0x94D049BB133111EB)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53


@njit(cache=True, inline="always")
def mix64(z: np.uint64) -> np.uint64:
    """SplitMix64's finaliser: a bijective avalanche of 64 bits."""
    z = (z ^ (z >> uint64(30))) * _M1
    z = (z ^ (z >> uint64(27))) * _M2
    return z ^ (z >> uint64(31))


@njit(cache=True)
def stream_key(seed: int, iteration: int, sample: int, episode: int) -> np.uint64:
    """The start of the stream of (seed, iteration, sample, episode)."""
    h = mix64(uint64(seed) + _GOLDEN)
    h = mix64(h ^ (uint64(iteration) + _GOLDEN))
    h = mix64(h ^ (uint64(sample) + _GOLDEN * uint64(3)))
    h = mix64(h ^ (uint64(episode) + _GOLDEN * uint64(5)))
    return h


@njit(cache=True, inline="always")
def next_u64(rng: np.ndarray) -> np.uint64:
    """Advance the stream and return 64 random bits."""
    rng[0] += _GOLDEN
    return mix64(rng[0])


@njit(cache=True, inline="always")
def uniform(rng: np.ndarray) -> float:
    """A float uniform in [0, 1)."""
    return float(next_u64(rng) >> uint64(11)) * _TO_UNIT


@njit(cache=True, inline="always")
def randint(rng: np.ndarray, n: int) -> int:
    """An integer uniform in [0, n) (n >= 1)."""
    return min(int(uniform(rng) * n), n - 1)


@njit(cache=True, inline="always")
def bernoulli(rng: np.ndarray, p: float) -> bool:
    """True with probability p."""
    return uniform(rng) < p


@njit(cache=True, inline="always")
def categorical_cdf(rng: np.ndarray, cdf: np.ndarray) -> int:
    """Draw an index from a cumulative distribution row (last entry ~1)."""
    u = uniform(rng) * cdf[cdf.shape[0] - 1]
    n = cdf.shape[0]
    for j in range(n - 1):
        if u < cdf[j]:
            return j
    return n - 1


def new_stream(seed: int, iteration: int = 0, sample: int = 0, episode: int = 0) -> np.ndarray:
    """A stream array for use from Python (tests, the plain-Python reference)."""
    return np.array([stream_key(seed, iteration, sample, episode)], dtype=np.uint64)
