"""``stratagem fuse STRATAGEM.json... --opponent-switching known|sampled`` (``runs.fuse``)."""

from __future__ import annotations

from typing import Any

from stratagem.cli import output
from stratagem.cli.solve import GDICE_HELP
from stratagem.runs.specs import FuseSpec

SPEC = FuseSpec
FLOW = "stratagem.runs.fuse:fuse"
PROGRESS = True  # --quiet; progress lines and bars unless --quiet / --json
GDICE_HELP = {"iterations": GDICE_HELP["iterations"]}


def show(out: dict[str, Any]) -> None:
    """The result as text."""
    m = out["weights_samples"]
    output.print_optimised(
        out, f"{out['name']}: {len(out['stratagem_names'])} stratagems fused, {out['nodes']} "
        f"nodes per agent, {out['iterations']} G-DICE iterations ({out['train_seconds']:.1f} s)",
        f"value on the {m} training weight{'s' if m > 1 else ''} ({out['final_episodes']} fresh "
        f"episodes each)", f"config.toml, {'weights.json, ' if out.get('weights_path') else ''}"
        "metrics.jsonl, controller.json, learning_curve.png, result.json, checkpoint")
