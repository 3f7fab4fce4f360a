"""The ``Domain`` record, kept importable from here; the engine owns it
(``stratagem.engine.domain``), and domains implement it."""

from stratagem.engine.domain import Domain

__all__ = ["Domain"]
