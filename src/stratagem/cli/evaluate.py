"""``stratagem evaluate FILE CONTROLLER.json``: a saved controller's values (``runs.tabular``)."""

from __future__ import annotations

from typing import Any

from stratagem.cli import output
from stratagem.runs.specs import EvaluateSpec

SPEC = EvaluateSpec
FLOW = "stratagem.runs.tabular:evaluate"


def show(out: dict[str, Any]) -> None:
    """The result as text."""
    print(f"{out['controller_path']} on {out['_model']} (horizon {out['horizon']}, discount "
          f"{out['discount']:g}):")
    print(f"  value, Monte Carlo ({output.count(out['episodes'], 'episode')}, seed {out['seed']}): "
          f"{output.pm(out['value_mc'], out['stderr_mc'])}")
    output.print_exact(out)
