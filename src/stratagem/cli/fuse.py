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
        out, f"{out['name']}: {output.count(len(out['stratagem_names']), 'stratagem')} fused, "
        f"{output.count(out['nodes'], 'node')} per agent, "
        f"{output.count(out['iterations'], 'G-DICE iteration')} ({out['train_seconds']:.1f} s)",
        f"value on the {output.count(m, 'training weight')} "
        f"({output.count(out['final_episodes'], 'fresh episode')} each)",
        f"config.toml, {'weights.json, ' if out.get('weights_path') else ''}"
        "metrics.jsonl, controller.json, learning_curve.png, result.json, checkpoint")
