"""``stratagem fuse STRATAGEM.json... --opponent-switching known|sampled`` (``runs.fuse``)."""

from __future__ import annotations

import argparse

from stratagem.cli import options, output
from stratagem.cli.solve import GDICE_HELP
from stratagem.runs.specs import FuseSpec


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The stratagems, fusion options, the game, G-DICE (no --nodes), run, backend, output."""
    options.add_spec(p, FuseSpec, gdice_help={"iterations": GDICE_HELP["iterations"]})
    options.add_output_options(p)


def run(args: argparse.Namespace) -> int:
    """Fuse, then print the value next to each stratagem alone (or the JSON object)."""
    from stratagem.runs.fuse import fuse

    quiet = args.quiet or args.json
    out = fuse(options.given(args, FuseSpec), say=None if quiet else output.say,
               progress=not quiet)
    if args.json:
        output.emit_json(out)
        return 0
    m = out["weights_samples"]
    print(f"{out['name']}: {len(out['stratagem_names'])} stratagems fused, {out['nodes']} nodes "
          f"per agent, {out['iterations']} G-DICE iterations ({out['train_seconds']:.1f} s)")
    print(f"  value on the {m} training weight{'s' if m > 1 else ''} "
          f"({out['final_episodes']} fresh episodes each): "
          f"{output.pm(out['value_mc'], out['stderr_mc'])}")
    output.print_comparisons(out["name"], out["compare"])
    output.print_run(out, "config.toml, weights.json, metrics.jsonl, controller.json, "
                          "learning_curve.png, result.json, checkpoint")
    return 0
