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
- schema 3: ``[train] blind`` (a stratagem trained with every observation 0); runs before
  it trained seeing.

A setting added later goes into ``ADDED`` with the schema that first stores it (and into
``BEFORE`` with the value the code before it behaved as, where that is not its default),
and ``SCHEMA`` goes up by one. A run of a schema that stores a setting and lacks it was
edited: it is refused.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from stratagem.errors import ConfigError

SCHEMA = 3

# (config.toml table, key) -> its value for a run stored before the key existed, where
# that differs from today's default (any other missing key of an older run takes its
# default: a new field's default keeps the behaviour from before it).
BEFORE: dict[tuple[str, str], Any] = {
    ("gdice", "restart"): False,  # G-DICE had no collapse restart
    ("polish", "race"): False,  # the black-box polish screened every neighbour on all episodes
}


# (config.toml table, key) -> the schema that first stored it; every other setting is
# stored from schema 2 on (schema 1 stored the G-DICE fields of its day and no polish)
ADDED: dict[tuple[str, str], int] = {
    ("train", "blind"): 3,
}


def stored_since(section: str, key: str) -> int:
    """The first schema whose config.toml holds ``[section] key``."""
    return ADDED.get((section, key), 2)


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
