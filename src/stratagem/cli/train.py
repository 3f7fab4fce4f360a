"""``stratagem train --domain ctf --opponent NAME``: a stratagem (``runs.train``)."""

from __future__ import annotations

import argparse

from stratagem.cli import options, output
from stratagem.cli.solve import GDICE_HELP
from stratagem.runs.specs import TrainSpec


def add_arguments(p: argparse.ArgumentParser) -> None:
    """--domain, --opponent, --name, the game, G-DICE, run, backend and output options."""
    options.add_spec(p, TrainSpec, gdice_help={"iterations": GDICE_HELP["iterations"]})
    options.add_output_options(p)


def run(args: argparse.Namespace) -> int:
    """Train, then print the value next to the baselines (or the JSON object)."""
    from stratagem.runs.train import train

    quiet = args.quiet or args.json
    out = train(options.given(args, TrainSpec), say=None if quiet else output.say,
                progress=not quiet)
    if args.json:
        output.emit_json(out)
        return 0
    name = out["name"]
    print(f"{name} against {out['opponent']} ({out['nodes']} nodes per agent, "
          f"{out['iterations']} G-DICE iterations, {out['train_seconds']:.1f} s):")
    print(f"  value ({out['final_episodes']} fresh episodes): "
          f"{output.pm(out['value_mc'], out['stderr_mc'])}")
    output.print_comparisons(name, out["compare"])
    output.print_run(out, "config.toml, metrics.jsonl, controller.json, learning_curve.png, "
                          "result.json, checkpoint")
    return 0
