"""The contract's fixtures: ``case``, one parameter per domain of ``catalogue.cases()``.

The list is read when the tests are collected, so a domain registered before that
(``stratagem.domains.register``) gets every promise. ``KNOWN_FAILURES`` marks a
promise a domain is known to break as a strict ``xfail`` (with the values it
failed with), so a fix shows as an unexpected pass.
"""

from __future__ import annotations

import pytest

from contract import catalogue, checks

CASES = catalogue.cases()
KNOWN_FAILURES: dict[tuple[str, str], str] = {}  # (test function, case id) -> reason


@pytest.fixture(scope="package", autouse=True)
def _contract_session():
    """``contract-coin`` registered while the contract runs; the shared pools stopped after."""
    with catalogue.coin_registered():
        yield
    checks.close_pools()


@pytest.fixture(params=CASES, ids=[c.id for c in CASES])
def case(request) -> catalogue.Case:
    """One domain of the contract (skipped where a module it needs is not installed)."""
    c: catalogue.Case = request.param
    if c.needs is not None:
        pytest.importorskip(c.needs, reason=f"{c.id} needs {c.needs} (not installed)")
    reason = KNOWN_FAILURES.get((request.function.__name__, c.id))
    if reason is not None:
        request.node.add_marker(pytest.mark.xfail(strict=True, reason=reason))
    return c
