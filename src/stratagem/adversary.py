"""Opponents that switch tactics: the prior pi(u) over switching weights (paper Section IV).

Switching weights ``u: (opponents, S, S)`` give, for opponent k at each of its own
decision points, the probability ``u[k, s, s']`` of moving from (its part of)
team tactic s to that of s'. The simulator of a domain takes u as a parameter
(see ``stratagem.domains.ctf.make_domain``); this module draws u.

``SwitchingPrior`` is pi(u): every row ``u[k, s, :]`` is drawn from a Dirichlet
with concentration ``concentration`` on every tactic plus ``stay`` on s itself.
``stay = 0`` is the symmetric Dirichlet of DESIGN.md §7; a positive ``stay``
makes opponents keep a tactic for a while, so that switches are events a team
can detect (with stay = 14 and concentration = 1 over four tactics, an opponent
keeps its tactic with probability 15 / 18 = 0.83 on average at each decision point).
The default 14 is the capture-the-flag experiment's (``stratagem.experiments.paper``):
with 8, opponents reconsidering every 3 steps switched so often that knowing their
current tactic was worth nothing to the informed reference team (docs/experiments/2026-12-ctf-version-2.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stratagem import limits
from stratagem.errors import ConfigError

DEFAULT_STAY = 14.0  # pi(u)'s extra concentration on the current tactic (see above)


@dataclass(frozen=True)
class SwitchingPrior:
    """pi(u): a Dirichlet per row of the switching weights."""

    n_opponents: int  # opponents, each with its own weights
    n_tactics: int  # team tactics S the opponents switch between
    concentration: float = 1.0  # Dirichlet concentration on every tactic
    stay: float = DEFAULT_STAY  # extra concentration on keeping the current tactic

    def validate(self) -> SwitchingPrior:
        """Raise ``ConfigError`` for impossible settings."""
        if self.n_opponents < 1 or self.n_tactics < 1:
            raise ConfigError("switching prior needs at least one opponent and one tactic")
        if not self.concentration > 0:
            raise ConfigError(f"concentration must be > 0, got {self.concentration}")
        if not self.stay >= 0:
            raise ConfigError(f"stay must be >= 0, got {self.stay}")
        return self

    def alpha(self) -> np.ndarray:
        """``(S, S)`` Dirichlet parameters of the rows."""
        return np.full((self.n_tactics, self.n_tactics), float(self.concentration)) + np.diag(
            np.full(self.n_tactics, float(self.stay)))

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        """One u: ``(opponents, S, S)``."""
        self.validate()
        a = self.alpha()
        u = np.empty((self.n_opponents, self.n_tactics, self.n_tactics))
        for k in range(self.n_opponents):
            for s in range(self.n_tactics):
                u[k, s] = rng.dirichlet(a[s])
        return u

    def draw_many(self, m: int, rng: np.random.Generator) -> list[np.ndarray]:
        """u(1..m), i.i.d."""
        if m < 1:
            raise ConfigError(f"need at least one set of switching weights, got m = {m}")
        limits.check("MAX_WEIGHTS", m, "switching weights to draw:",
                     f"each becomes an opponent simulated every iteration, "
                     f"about {m * self.n_opponents * self.n_tactics ** 2 * 8 / 2**20:.0f} MiB "
                     f"of weights before any opponent is built")
        return [self.draw(rng) for _ in range(m)]

    def mean_stay_probability(self) -> float:
        """E[u[k, s, s]] under this prior."""
        a = self.alpha()
        return float(a[0, 0] / a[0].sum())


def stationary(n_opponents: int, n_tactics: int) -> np.ndarray:
    """u of an opponent that never switches (identity rows)."""
    return np.repeat(np.eye(n_tactics)[None], n_opponents, axis=0)
