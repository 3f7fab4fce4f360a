"""What the commands print: the ``--json`` object, notes on stderr, numbers as text."""

from __future__ import annotations

import json
import sys
from typing import Any

from stratagem.runs import rundir
from stratagem.runs.session import note  # noqa: F401 - the one way to print a note

PROG = "stratagem"


def emit_json(obj: dict[str, Any]) -> None:
    """The one JSON object of ``--json`` (non-finite numbers become null)."""
    sys.stdout.write(json.dumps(rundir.json_safe(obj)) + "\n")
    sys.stdout.flush()


def say(message: str) -> None:
    """A progress line on stdout (not under ``--json`` / ``--quiet``)."""
    print(message, flush=True)


def fmt(x: float | None) -> str:
    """A value with 4 decimals (6 significant digits when large); ``n/a`` for None."""
    if x is None:
        return "n/a"
    return f"{x:.4f}" if abs(x) < 1e6 else f"{x:.6g}"


def pm(mean: float, se: float) -> str:
    """``mean ± se``."""
    return f"{fmt(mean)} ± {fmt(se)}"


def print_polish(out: dict[str, Any]) -> None:
    """What polish changed (nothing printed when it was off)."""
    p = out.get("polish")
    if p:
        print(f"  polish: {fmt(p['value_before'])} -> {fmt(p['value_after'])} "
              f"({p.get('scored', 'exact')}, {p.get('evaluations', '?')} evaluations)")


def print_exact(out: dict[str, Any]) -> None:
    """The exact values of a tabular result (or why they were skipped)."""
    if out["value_exact"] is None:
        if "exact_skipped" in out:
            print(f"  exact value: skipped ({out['exact_skipped']})")
        return
    print(f"  value, exact (horizon {out['horizon']}): {fmt(out['value_exact'])}")
    if out["value_exact_infinite"] is not None:
        print(f"  value, exact (infinite horizon, discount {out['discount']:g}): "
              f"{fmt(out['value_exact_infinite'])}")
    if out.get("upper_bound_mdp") is not None:
        inf = out.get("upper_bound_mdp_infinite")
        print(f"  upper bound, fully observable MDP: {fmt(out['upper_bound_mdp'])}"
              + (f" (infinite horizon: {fmt(inf)})" if inf is not None else "")
              + "; no controller of any size beats it")


def print_comparisons(name: str, rows: dict[str, dict]) -> None:
    """Baselines as ``label: mean ± se (NAME ahead by z s.e.)``."""
    width = max((len(k) for k in rows), default=0)
    for label, r in rows.items():
        verdict = (f"{name} ahead by {r['z']:.1f} s.e." if r["z"] > 0 else
                   f"{name} behind by {-r['z']:.1f} s.e.")
        print(f"  {label + ':':<{width + 1}} {pm(r['mean'], r['stderr'])}  ({verdict})")


def print_optimised(out: dict[str, Any], headline: str, value: str, files: str) -> None:
    """What an optimising command found: ``headline``, the value (``value``: on which
    episodes), the baselines, the run directory and the controller."""
    print(headline)
    print(f"  {value}: {pm(out['value_mc'], out['stderr_mc'])}")
    print_polish(out)
    print_comparisons(out["name"], out["compare"])
    print_run(out, files)


def print_run(out: dict[str, Any], files: str) -> None:
    """The closing lines of an optimising command: the run directory and the controller."""
    print(f"run directory: {out['run_dir']} ({files})")
    print(f"controller: {out['controller_path']}")


def one_line(exc: BaseException) -> str:
    """An exception's message on one line."""
    text = str(exc) or type(exc).__name__
    return " ".join(text.split())
