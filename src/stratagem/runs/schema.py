"""Versions of ``config.toml``: ``[run] schema``, and what an older run's missing settings were.

A run directory's ``config.toml`` stores every setting the run computes with, so that
``--resume`` goes on exactly as the run began. When a setting is added to the code, the
runs stored before it lack it; they resume with the value that reproduces how they ran
(``BEFORE``), which ``session.open_run`` fills in and reports, and the rewritten
``config.toml`` then holds it, at today's schema.

- schema 1: no ``schema`` key (every run before it was written). Its G-DICE table holds the
  fields that existed when the run was made; it has no ``[polish]`` table.
- schema 2: ``[run] schema = 2``; ``[polish]`` holds the whole ``PolishConfig`` of a run
  that polishes, ``[gdice]`` the whole ``GDiceConfig``.

A setting added later goes into ``BEFORE`` with the value that the code before it behaved
as, and ``SCHEMA`` goes up by one.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from stratagem.errors import ConfigError

SCHEMA = 2

# (config.toml table, key) -> its value for a run stored before the key existed, where
# that differs from today's default (any other missing key of an older run takes its
# default: a new field's default keeps the behaviour from before it).
BEFORE: dict[tuple[str, str], Any] = {
    ("gdice", "restart"): False,  # G-DICE had no collapse restart
    ("polish", "race"): False,  # the black-box polish screened every neighbour on all episodes
}


def version_of(doc: Mapping[str, Any], where: str) -> int:
    """The schema of a stored ``config.toml`` (1 when it has none); a newer one is refused."""
    value = doc.get("run", {}).get("schema", 1) if isinstance(doc.get("run"), Mapping) else 1
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{where}: [run] schema = {value!r} is not a schema version (1.."
                          f"{SCHEMA})")
    if value > SCHEMA:
        raise ConfigError(f"{where}: [run] schema = {value}: written by a newer stratagem than "
                          f"this one (schema {SCHEMA}); upgrade to resume it")
    return value


def before(section: str, key: str, default: Any) -> Any:
    """The value a run stored before ``[section] key`` existed computed with."""
    return BEFORE.get((section, key), default)
