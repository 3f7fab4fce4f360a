"""``stratagem plot RUN_DIR``: remake a run's figures from its files (``runs.plot``)."""

from __future__ import annotations

from typing import Any

from stratagem.runs.specs import PlotSpec

SPEC = PlotSpec
FLOW = "stratagem.runs.plot:plot"


def show(out: dict[str, Any]) -> None:
    """The result as text."""
    paths = out["figures"]
    print(f"{len(paths)} figure{'s' if len(paths) > 1 else ''} from {out['run_dir']}:")
    for p in paths:
        print(f"  {p}")
