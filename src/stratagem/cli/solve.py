"""``stratagem solve FILE --nodes K``: G-DICE on a tabular Dec-POMDP (``runs.tabular.solve``)."""

from __future__ import annotations

import argparse

from stratagem.cli import options, output
from stratagem.runs.specs import SolveSpec

GDICE_HELP = {"n_nodes": "controller nodes per agent (required for a new run)",
              "iterations": "G-DICE iterations (on --resume a larger value extends the run)"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """FILE, the G-DICE options, --score, run directory, backend and output options."""
    options.add_spec(p, SolveSpec, gdice_help=GDICE_HELP)
    options.add_output_options(p)


def run(args: argparse.Namespace) -> int:
    """Solve, then print the best controller's values (or the JSON object)."""
    from stratagem.runs.tabular import solve

    quiet = args.quiet or args.json
    out = solve(options.given(args, SolveSpec), say=None if quiet else output.say,
                progress=not quiet)
    if args.json:
        output.emit_json(out)
        return 0
    print(f"best joint controller ({out['nodes']} nodes per agent) after {out['iterations']} "
          f"G-DICE iterations ({out['train_seconds']:.1f} s):")
    print(f"  value, Monte Carlo ({out['final_episodes']} fresh episodes): "
          f"{output.pm(out['value_mc'], out['stderr_mc'])}")
    output.print_exact(out)
    output.print_run(out, "config.toml, metrics.jsonl, controller.json, result.json, checkpoint")
    return 0
