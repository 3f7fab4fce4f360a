"""``stratagem train --domain ctf --opponent NAME``: a stratagem (``runs.train``)."""

from __future__ import annotations

from typing import Any

from stratagem.cli import output
from stratagem.cli.solve import GDICE_HELP
from stratagem.runs.specs import TrainSpec

SPEC = TrainSpec
FLOW = "stratagem.runs.train:train"
PROGRESS = True  # --quiet; progress lines and bars unless --quiet / --json
GDICE_HELP = {"iterations": GDICE_HELP["iterations"]}


def show(out: dict[str, Any]) -> None:
    """The result as text."""
    output.print_optimised(
        out, f"{out['name']} against {out['opponent']} ({output.count(out['nodes'], 'node')} per agent, "
        f"{output.count(out['iterations'], 'G-DICE iteration')}, {out['train_seconds']:.1f} s):",
        f"value ({output.count(out['final_episodes'], 'fresh episode')})", "config.toml, metrics.jsonl, "
        "controller.json, learning_curve.png, result.json, checkpoint")
