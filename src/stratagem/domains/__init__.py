"""The domains: capture the flag (``ctf``), tabular Dec-POMDPs (``tabular``, ``dpomdp``) and
Python simulators (``python``), all reachable by name through one registry
(``stratagem.domains.registry``): ``make``, ``register``, ``registered``, ``Recipe``."""

from __future__ import annotations

from typing import Any

_REGISTRY = ("make", "register", "unregister", "registered", "Recipe")

__all__ = list(_REGISTRY)


def __getattr__(name: str) -> Any:
    """``make`` and the rest of the registry, imported on first use."""
    if name in _REGISTRY:
        from stratagem.domains import registry

        return getattr(registry, name)
    raise AttributeError(f"module 'stratagem.domains' has no attribute {name!r}")
