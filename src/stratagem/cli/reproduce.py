"""``stratagem reproduce [--quick]``: the paper's experiments (``runs.reproduce``)."""

from __future__ import annotations

import argparse

from stratagem.cli import options, output
from stratagem.runs.specs import ReproduceSpec


def add_arguments(p: argparse.ArgumentParser) -> None:
    """--quick, run directory, backend and output options."""
    options.add_spec(p, ReproduceSpec)
    options.add_output_options(p)


def run(args: argparse.Namespace) -> int:
    """Reproduce, then print which of the paper's result shapes held (or the JSON object)."""
    from stratagem.runs.reproduce import reproduce

    quiet = args.quiet or args.json
    out = reproduce(options.given(args, ReproduceSpec), say=None if quiet else output.say,
                    progress=not quiet)
    if args.json:
        output.emit_json(out)
        return 0
    kind = ("quick run: small budgets, the shapes are not expected to hold"
            if out["quick"] else "full run")
    print(f"which of the paper's result shapes held ({kind}):")
    for name, ok in out["checks"].items():
        print(f"  [{'x' if ok else ' '}] {name}")
    print(f"{out['held']} of {out['total']} held; {out['seconds']:.0f} s")
    print(f"report: {out['report']}")
    return 0
