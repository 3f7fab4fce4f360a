"""The range checks of spec fields, on values: one validation step for every source.

A spec field names its check in ``opt(parse=...)``. The command line parses the
text to a number and applies the check (``stratagem.cli.options.PARSERS``);
``--resume`` applies the same check to each value ``config.toml`` stores
(``check_stored``), so an edited ``discount = 5.0`` or ``backend = "gpu"`` is
refused, naming the file, line, table and key, before any work.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import fields
from typing import Any

SEED_MAX = 2**63 - 1


def int_at_least(low: int, high: int | None = None) -> Callable[..., int]:
    """An integer check: at least ``low``, at most ``high``."""

    def check(value: Any, shown: str | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"expected an integer, got {shown or repr(value)}")
        if value < low:
            what = "a positive integer" if low == 1 else f"an integer >= {low}"
            raise ValueError(f"must be {what}, got {value}")
        if high is not None and value > high:
            raise ValueError(f"must be at most {high}, got {value}")
        return value

    return check


def float_in(low: float, high: float, low_open: bool, high_open: bool) -> Callable[..., float]:
    """A number check: finite and inside the interval."""
    interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"

    def check(value: Any, shown: str | None = None) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"expected a number, got {shown or repr(value)}")
        value = float(value)
        ok = math.isfinite(value) and (value > low if low_open else value >= low) and (
            value < high if high_open else value <= high)
        if not ok:
            raise ValueError(f"must lie in {interval}, got {shown or value}")
        return value

    return check


def update_rule(value: Any, shown: str | None = None) -> str:
    """A G-DICE update rule's name."""
    from stratagem.gdice import UPDATES

    if value not in UPDATES:
        raise ValueError(f"expected one of {', '.join(UPDATES)}, got {value!r}")
    return value


# check name (a spec field's ``parse``) -> check of a value
CHECKS: dict[str, Callable[..., Any]] = {
    "positive_int": int_at_least(1),
    "nonneg_int": int_at_least(0),
    "count2": int_at_least(2),
    "seed": int_at_least(0, SEED_MAX),
    "alpha": float_in(0.0, 1.0, low_open=True, high_open=False),
    "share": float_in(0.0, 1.0, low_open=True, high_open=False),
    "open_share": float_in(0.0, 1.0, low_open=True, high_open=True),
    "discount": float_in(0.0, 1.0, low_open=False, high_open=False),
    "floor": float_in(0.0, 1.0, low_open=False, high_open=True),
    "positive_float": float_in(0.0, math.inf, low_open=True, high_open=True),
    "nonneg_float": float_in(0.0, math.inf, low_open=False, high_open=True),
    "switch_prior": float_in(0.0, 1.0, low_open=False, high_open=True),
    "update": update_rule,
}


def check_value(meta: Mapping[str, Any], value: Any, is_bool: bool = False) -> None:
    """``ValueError`` unless ``value`` passes the field's check and is one of its choices."""
    if is_bool:
        if not isinstance(value, bool):
            raise ValueError(f"expected true or false, got {value!r}")
        return
    check = CHECKS.get(meta.get("parse") or "")
    if check is not None:
        check(value)
    choices = meta.get("choices")
    if choices and value not in choices:
        raise ValueError(f"expected one of {', '.join(map(str, choices))}, got {value!r}")


def check_stored(cls: type, doc: Mapping[str, Any], where: str, text: str | None) -> None:
    """Every value a run's ``config.toml`` (``doc``) stores for a field of ``cls``, or of its
    G-DICE fields, or the thread count and backend, passes the field's own check; else a
    ``ConfigError`` naming ``where:line: [table] key``."""
    from stratagem.runs.specs import Simulation, nested_fields
    from stratagem.tomlfile import Locator

    at = Locator(where, text)
    places = []  # (section, key, metadata, is_bool)
    for f in fields(cls):
        meta = f.metadata
        if meta.get("stored", True):
            places.append((meta.get("section") or cls.SECTION, meta.get("key") or f.name, meta,
                           f.type in ("bool", bool)))
    for f in nested_fields(cls):
        places.append((f.metadata["section"], f.metadata["key"], f.metadata,
                       f.type in ("bool", bool)))
    for f in fields(Simulation):  # not stored settings, but written beside them
        if f.name in ("threads", "backend"):
            places.append((cls.SECTION, f.name, f.metadata, False))
    for section, key, meta, is_bool in places:
        table = doc.get(section)
        if not isinstance(table, Mapping) or key not in table:
            continue
        try:
            check_value(meta, table[key], is_bool)
        except ValueError as exc:
            raise at.error((section,), key, f"{exc} (the run's stored setting; was the file "
                                            f"edited?)") from None
