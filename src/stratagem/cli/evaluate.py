"""``stratagem evaluate FILE CONTROLLER.json``: a saved controller's values (``runs.tabular``)."""

from __future__ import annotations

import argparse

from stratagem.cli import options, output
from stratagem.runs.specs import EvaluateSpec


def add_arguments(p: argparse.ArgumentParser) -> None:
    """FILE, CONTROLLER.json, --episodes, --seed, model, backend and output options."""
    options.add_spec(p, EvaluateSpec)
    options.add_output_options(p, quiet=False)


def run(args: argparse.Namespace) -> int:
    """Evaluate, then print the Monte Carlo and exact values (or the JSON object)."""
    from stratagem.runs.tabular import evaluate

    out = evaluate(options.given(args, EvaluateSpec))
    model = out.pop("model")
    if args.json:
        output.emit_json(out)
        return 0
    print(f"{out['controller_path']} on {model} (horizon {out['horizon']}, discount "
          f"{out['discount']:g}):")
    print(f"  value, Monte Carlo ({out['episodes']} episodes, seed {out['seed']}): "
          f"{output.pm(out['value_mc'], out['stderr_mc'])}")
    output.print_exact(out)
    return 0
