"""``stratagem plot RUN_DIR``: remake a run's figures from its files (``runs.plot``)."""

from __future__ import annotations

import argparse

from stratagem.cli import options, output
from stratagem.runs.specs import PlotSpec


def add_arguments(p: argparse.ArgumentParser) -> None:
    """RUN_DIR, --out DIR, --json."""
    options.add_spec(p, PlotSpec)
    options.add_output_options(p, quiet=False)


def run(args: argparse.Namespace) -> int:
    """Draw, then list the figures (or the JSON object)."""
    from stratagem.runs.plot import plot

    out = plot(options.given(args, PlotSpec))
    if args.json:
        output.emit_json(out)
        return 0
    paths = out["figures"]
    print(f"{len(paths)} figure{'s' if len(paths) > 1 else ''} from {out['run_dir']}:")
    for p in paths:
        print(f"  {p}")
    return 0
