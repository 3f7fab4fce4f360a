"""``stratagem render CONTROLLER.json --opponent NAME --out FILE.gif|.png`` (``runs.replay``)."""

from __future__ import annotations

import argparse

from stratagem.cli import options, output
from stratagem.runs.specs import RenderSpec


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The controller, --opponent, --seed, --episode, the game, --out, --threads, --json."""
    options.add_spec(p, RenderSpec)
    options.add_output_options(p, quiet=False)


def run(args: argparse.Namespace) -> int:
    """Draw the episode, then say what happened in it (or the JSON object)."""
    from stratagem.runs.replay import render

    out = render(options.given(args, RenderSpec))
    if args.json:
        output.emit_json(out)
        return 0
    o = out["outcome"]
    print(f"{out['path']}: {out['name']} against {out['opponent']} on {out['domain']}, episode "
          f"{out['episode']} (seed {out['seed']}): return {out['return']:.0f} over {o['steps']} "
          f"steps; we captured {o['blue_captured']}, they captured {o['red_captured']}; "
          f"tags {o['blue_tags']} by us, {o['red_tags']} by them")
    if "stratagem_share" in out:
        shares = ", ".join(f"{n} {100 * v:.0f}%" for n, v in out["stratagem_share"].items())
        print(f"  time in each stratagem (robot-steps): {shares}")
    return 0
