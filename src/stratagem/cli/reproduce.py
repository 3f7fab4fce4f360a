"""``stratagem reproduce [--quick]``: the paper's experiments (``runs.reproduce``)."""

from __future__ import annotations

from typing import Any

from stratagem.runs.specs import ReproduceSpec

SPEC = ReproduceSpec
FLOW = "stratagem.runs.reproduce:reproduce"
PROGRESS = True  # --quiet; progress lines and bars unless --quiet / --json


def show(out: dict[str, Any]) -> None:
    """The result as text."""
    kind = ("quick run: small budgets, the shapes are not expected to hold"
            if out["quick"] else "full run")
    print(f"which of the paper's result shapes held ({kind}):")
    for name, ok in out["checks"].items():
        print(f"  [{'x' if ok else ' '}] {name}")
    print(f"{out['held']} of {out['total']} held; {out['seconds']:.0f} s")
    print(f"report: {out['report']}")
