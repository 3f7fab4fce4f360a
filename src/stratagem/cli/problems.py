"""``stratagem problems``: the built-in problems (names usable wherever a FILE is expected)."""

from __future__ import annotations

import argparse
from typing import Any

from stratagem.cli import options, output
from stratagem.errors import StratagemError


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Only ``--json``."""
    options.add_output_options(p, quiet=False)


def problems() -> list[dict[str, Any]]:
    """One row per built-in problem: its sizes and discount, or why it does not validate."""
    from stratagem.domains.dpomdp import builtin_problems, load_dpomdp, problem_path

    rows = []
    for name in builtin_problems():
        path = problem_path(name)
        row: dict[str, Any] = {"name": name, "path": str(path)}
        try:
            m = load_dpomdp(path)
            row.update(agents=m.n_agents, states=m.n_states, actions=list(m.n_actions),
                       observations=list(m.n_obs), discount=float(m.discount), valid=True)
        except StratagemError as exc:
            row.update(valid=False, error=output.one_line(exc))
        rows.append(row)
    return rows


def run(args: argparse.Namespace) -> int:
    """Print the table (or the JSON object)."""
    rows = problems()
    if args.json:
        output.emit_json({"command": "problems", "problems": rows})
        return 0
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
    return 0
