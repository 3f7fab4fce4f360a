"""``stratagem reproduce [--quick]``: the paper's experiments (``runs.reproduce``)."""

from __future__ import annotations

from typing import Any

from stratagem.runs.specs import ReproduceSpec

SPEC = ReproduceSpec
FLOW = "stratagem.runs.reproduce:reproduce"
PROGRESS = True  # --quiet; progress lines and bars unless --quiet / --json


def show(out: dict[str, Any]) -> None:
    """The result as text."""
    kind = ("quick run: small budgets, the shapes are not expected to hold"
            if out["quick"] else "full run")
    if "checks_held" in out:  # --seeds N
        n = out["n_seeds"]
        print(f"which of the paper's result shapes held, over master seeds "
              f"{out['seeds'][0]}..{out['seeds'][-1]} ({kind}):")
        for name, k in out["checks_held"].items():
            print(f"  {k} of {n}: {name}")
        print(f"{out['seconds']:.0f} s; summary: {out['report']}")
        return
    print(f"which of the paper's result shapes held ({kind}):")
    for name, ok in out["checks"].items():
        print(f"  [{'x' if ok else ' '}] {name}")
    print(f"{out['held']} of {out['total']} held (master seed {out['seed']}); "
          f"{out['seconds']:.0f} s")
    fit = out.get("fitness") or {}
    if fit:
        ok = fit.get("fit")
        ok = all(ok.values()) if isinstance(ok, dict) else bool(ok)
        print(f"domain fit for the paper's claim: {'yes' if ok else 'no'} "
              f"(blind gap {_num(fit.get('blind_gap'))} ± {_num(fit.get('blind_gap_se'))}, "
              f"switch before the end {_num(fit.get('switch_before_end_fraction'))}, informed "
              f"minus best stratagem {_num(fit.get('informed_minus_best_stratagem'))} ± "
              f"{_num(fit.get('informed_minus_best_stratagem_se'))}; see the report)")
    print(f"report: {out['report']}")


def _num(x) -> str:
    return "-" if x is None else f"{x:.3g}"
