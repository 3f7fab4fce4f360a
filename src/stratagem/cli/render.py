"""``stratagem render CONTROLLER.json --opponent NAME --out FILE.gif|.png`` (``runs.replay``)."""

from __future__ import annotations

from typing import Any

from stratagem.runs.specs import RenderSpec

SPEC = RenderSpec
FLOW = "stratagem.runs.replay:render"


def show(out: dict[str, Any]) -> None:
    """The result as text."""
    o = out["outcome"]
    print(f"{out['path']}: {out['name']} against {out['opponent']} on {out['domain']}, episode "
          f"{out['episode']} (seed {out['seed']}): return {out['return']:.0f} over {o['steps']} "
          f"steps; we captured {o['blue_captured']}, they captured {o['red_captured']}; "
          f"tags {o['blue_tags']} by us, {o['red_tags']} by them")
    if "stratagem_share" in out:
        shares = ", ".join(f"{n} {100 * v:.0f}%" for n, v in out["stratagem_share"].items())
        print(f"  time in each stratagem (robot-steps): {shares}")
