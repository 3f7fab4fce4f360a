"""Domains broken on purpose, each in one way, for ``test_contract_can_fail.py``.

Module-level factories, as a user writes them: registered by name, their Python
simulators are rebuilt in worker processes from ``contract.broken:FACTORY``.
"""

from __future__ import annotations

import random
from dataclasses import replace

from contract.catalogue import TABULAR_HORIZON, CoinEnv, coin_domain
from stratagem.domains import make
from stratagem.engine.domain import Domain

SEEDLESS = "contract-broken-seedless"  # its episodes ignore the seed (breaks promise 1)
OVERCLAIMED = "contract-broken-range"  # its returns leave its reward_range (breaks promise 7)


class SeedlessCoin(CoinEnv):
    """The coin game whose ``reset`` ignores its seed: every episode is the same one."""

    def reset(self, seed: int) -> None:
        """Start the one episode there is (the seed is dropped: the bug)."""
        self.rng = random.Random(0)
        self.left = [0, 0]


def make_seedless() -> Domain:
    """The coin game with ``SeedlessCoin`` as its simulator."""
    return coin_domain(SEEDLESS, SeedlessCoin, 0.7, 0.05, 8, 0.95)


def make_overclaimed() -> Domain:
    """Dec-Tiger claiming one step's reward bounds as an episode's: its returns leave them."""
    domain = make("dectiger", horizon=TABULAR_HORIZON)[0]
    model = domain.info["model"]
    return replace(domain, reward_range=(float(model.R.min()), float(model.R.max())))
