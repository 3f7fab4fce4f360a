"""``stratagem problems``: the built-in problems (names usable wherever a FILE is expected)."""

from __future__ import annotations

from typing import Any

SPEC = None
FLOW = "stratagem.runs.tabular:problems"


def show(out: dict[str, Any]) -> None:
    """The problems as a table."""
    rows = out["problems"]
    width = max((len(r["name"]) for r in rows), default=4)
    print(f"{'name':<{width}}  agents  states  actions  observations  discount")
    for r in rows:
        if r["valid"]:
            acts = ",".join(map(str, r["actions"]))
            obs = ",".join(map(str, r["observations"]))
            print(f"{r['name']:<{width}}  {r['agents']:>6}  {r['states']:>6}  {acts:>7}  "
                  f"{obs:>12}  {r['discount']:>8g}")
        else:
            print(f"{r['name']:<{width}}  not a valid model (a syntax test; loads with "
                  f"--no-validate)")
