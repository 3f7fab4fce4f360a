"""The contract can fail: a domain broken in one way, registered by name, fails exactly the
promise it breaks and keeps the other six.

Each broken domain (``broken.py``) is registered with ``stratagem.domains.register``, is
then one of ``catalogue.cases()`` as any registered domain is, and every promise of
``checks.PROMISES`` is run on it directly; the test asserts which raise
``AssertionError``. Planted and caught:

* ``contract-broken-seedless``: the coin game whose ``reset`` drops its seed (every
  episode is the same one) fails only ``same_seed_same_episodes``;
* ``contract-broken-range``: Dec-Tiger declaring one step's reward bounds as an
  episode's ``reward_range`` fails only ``returns_within_reward_range``.
"""

from __future__ import annotations

import pytest

from contract import broken, catalogue, checks
from stratagem.domains import register, unregister


@pytest.mark.parametrize(("name", "factory", "fails"), [
    (broken.SEEDLESS, broken.make_seedless, "same_seed_same_episodes"),
    (broken.OVERCLAIMED, broken.make_overclaimed, "returns_within_reward_range"),
], ids=[broken.SEEDLESS, broken.OVERCLAIMED])
def test_a_broken_domain_fails_exactly_the_promise_it_breaks(name, factory, fails, tmp_path):
    register(name, factory)
    try:
        (case,) = [c for c in catalogue.cases() if c.id == name]  # registered: in the contract
        failed = {}
        for promise in checks.PROMISES:
            (tmp_path / promise.__name__).mkdir()
            try:
                promise(case, tmp_path / promise.__name__)
            except AssertionError as err:
                failed[promise.__name__] = str(err)
    finally:
        unregister(name)
    assert list(failed) == [fails], failed
