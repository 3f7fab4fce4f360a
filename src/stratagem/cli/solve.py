"""``stratagem solve FILE --nodes K``: G-DICE on a tabular Dec-POMDP (``runs.tabular.solve``)."""

from __future__ import annotations

from typing import Any

from stratagem.cli import output
from stratagem.runs.specs import SolveSpec

SPEC = SolveSpec
FLOW = "stratagem.runs.tabular:solve"
PROGRESS = True  # --quiet; progress lines and bars unless --quiet / --json
GDICE_HELP = {"n_nodes": "controller nodes per agent (required for a new run)",
              "iterations": "G-DICE iterations (on --resume a larger value extends the run)"}


def show(out: dict[str, Any]) -> None:
    """The result as text."""
    print(f"best joint controller ({output.count(out['nodes'], 'node')} per agent) after "
          f"{output.count(out['iterations'], 'G-DICE iteration')} ({out['train_seconds']:.1f} s):")
    print(f"  value, Monte Carlo ({output.count(out['final_episodes'], 'fresh episode')}): "
          f"{output.pm(out['value_mc'], out['stderr_mc'])}")
    output.print_polish(out)
    output.print_exact(out)
    output.print_run(out, "config.toml, metrics.jsonl, controller.json, result.json, checkpoint")
