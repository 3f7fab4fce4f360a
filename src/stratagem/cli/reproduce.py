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
        held = fit.get("fit") or {}
        print(f"game fit for the paper's claim: {'yes' if ok else 'no'} "
              f"({sum(map(bool, held.values()))} of {len(held)} thresholds; median game "
              f"{_num(fit.get('median_game_steps'))} steps, fastest capture-and-return "
              f"{_num(fit.get('fastest_capture_steps'))}, answering worth "
              f"{_num(fit.get('learned_answers_minus_start_only'))}, blind gap "
              f"{_num(fit.get('blind_gap'))} ± {_num(fit.get('blind_gap_se'))}, detection "
              f"minus placebo {_num(fit.get('detection_minus_placebo'))}, C(w) minus no-switch "
              f"{_num(fit.get('cw_minus_no_switch'))}; see the report)")
    print(f"report: {out['report']}")


def _num(x) -> str:
    return "-" if x is None else f"{x:.3g}"
