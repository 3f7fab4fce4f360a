"""The guarantee of stratagem fusion: the paper's Lemmas 1-3 and Theorem 1 (Section V).

Notation as in the paper: ``m`` training switching weights u(1..m) drawn i.i.d.
from pi(u); ``delta`` in (0, 1) the failure probability; ``kl`` the divergence
D_KL(q(w; theta) || p(w)) between G-DICE's sampling distribution and the
uniform distribution over the optimal set; ``eps`` the Assumption-1 bound
epsilon_{h, delta} on that divergence, where h = O(n r (r - 1) k^2) is the number
of inter-controller weights. All terms assume returns rescaled to [0, 1] (the
paper's closing Remark): use ``rescale`` with the domain's return bounds.
"""

from __future__ import annotations

import math

from stratagem.errors import ConfigError


def _check(m: int, delta: float) -> None:
    if not (isinstance(m, int) and m >= 1):
        raise ConfigError(f"m (number of training switching weights) must be >= 1, got {m!r}")
    if not 0.0 < delta < 1.0:
        raise ConfigError(f"delta must lie in (0, 1), got {delta!r}")


def lemma1_gap(kl: float, m: int, delta: float) -> float:
    """Eq. (5): L(q) <= L_hat(q) + sqrt((KL(q||p) + log(4m/delta)) / (2m - 1))."""
    _check(m, delta)
    return math.sqrt((kl + math.log(4 * m / delta)) / (2 * m - 1))


def lemma2_gap(eps: float, m: int, delta: float) -> float:
    """Eq. (6): L(q) <= L_hat(q) + sqrt((eps_{h,delta/2} + log(8m/delta)) / (2m - 1))."""
    _check(m, delta)
    return math.sqrt((eps + math.log(8 * m / delta)) / (2 * m - 1))


def lemma3_gap(m: int, delta: float) -> float:
    """Eq. (9): L_hat(q) <= L(w*) + sqrt(log(1/delta) / (2m)) (Hoeffding)."""
    _check(m, delta)
    return math.sqrt(math.log(1 / delta) / (2 * m))


def theorem1_gap(eps: float, m: int, delta: float) -> float:
    """Eq. (12): L(q) <= L(w*) + 2 sqrt((eps_{h,delta/4} + log(16m/delta)) / (2m - 1))."""
    _check(m, delta)
    return 2.0 * math.sqrt((eps + math.log(16 * m / delta)) / (2 * m - 1))


def inter_controller_weights(n_agents: int, n_stratagems: int, n_nodes: int) -> int:
    """h = n r (r - 1) k^2: the inter-controller transitions of Lemma 2's proof."""
    return n_agents * n_stratagems * (n_stratagems - 1) * n_nodes**2


def rescale(value: float, low: float, high: float) -> float:
    """Map a return in [low, high] to [0, 1], as the paper's Remark prescribes."""
    if not high > low:
        raise ConfigError(f"return bounds must satisfy low < high, got [{low}, {high}]")
    return (value - low) / (high - low)


def min_weights_for_gap(gap: float, eps: float, delta: float, limit: int = 10**9) -> int:
    """The smallest m for which Theorem 1's gap is at most ``gap`` (binary search)."""
    if gap <= 0:
        raise ConfigError(f"gap must be positive, got {gap}")
    lo, hi = 1, 1
    while theorem1_gap(eps, hi, delta) > gap:
        hi *= 2
        if hi > limit:
            raise ConfigError(f"no m below {limit} reaches a gap of {gap}")
    while lo < hi:
        mid = (lo + hi) // 2
        if theorem1_gap(eps, mid, delta) <= gap:
            hi = mid
        else:
            lo = mid + 1
    return lo
