"""Can a local search after fusion find a fused controller that detects switches?

    .venv/bin/python benchmarks/probe_fusion_polish.py RUN_DIR            # a reproduce run
    .venv/bin/python benchmarks/probe_fusion_polish.py RUN_DIR --evaluations 4000

Fusion's G-DICE leaves C(w) entering the stratagem that answers the opponents' new
tactic after a switch no more often than after a placebo switch (``fitness.
detection_minus_placebo`` near 0), though its robots' observations tell the tactics
apart (``probe_detectability.py``). This probe takes a reproduction's chosen C(w) (known
u), polishes it with the black-box polish ``train`` runs after G-DICE (racing, with the
bit moves of capture the flag's observation bits), restricted to the entries fusion's
prior allows, on the known-u opponent E(u), and then measures both controllers on the same
``--episodes`` common episodes of a stream neither fusion nor the polish used: the value
(paired difference, ± 1 s.e.), detection minus placebo, and C(w) minus its no-switch
control. It changes nothing in the run directory. Not part of ``make bench``.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import reproduction  # noqa: E402
from bench_engine import machine  # noqa: E402

from stratagem import polish  # noqa: E402
from stratagem.domains.ctf.detection import detection, no_switch_control  # noqa: E402
from stratagem.domains.ctf.measure import measure  # noqa: E402
from stratagem.engine import simulate  # noqa: E402
from stratagem.fusion import fusion_prior  # noqa: E402
from stratagem.training import crn_reads, crn_returns  # noqa: E402

CHECK_ITERATION = 13  # an evaluation stream no training, selection or reproduce stream uses


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--evaluations", type=int, default=4000,
                        help="the polish's budget of controller evaluations (default 4000)")
    parser.add_argument("--episodes", type=int, default=20000,
                        help="common episodes of the check (default 20000)")
    parser.add_argument("--seed", type=int, default=0, help="the polish's seed")
    args = parser.parse_args(argv)
    print(machine())
    run = reproduction.load(args.run_dir)
    config, known_domain, cw, stratagems = run.config, run.known, run.cw, run.stratagems
    cw_dir = run.cw_dir
    prior, owner = fusion_prior(stratagems, known_domain.n_actions, known_domain.obs_counts(),
                                config.switch_prior)
    space = polish.Space.of(prior)
    start = (cw.action.copy(), cw.next.copy(), cw.start.copy())
    space.check(start)
    pconfig = replace(config.polish, seed=args.seed, max_evaluations=args.evaluations,
                      node_moves=True, episodes=100, restarts=0)
    print(f"C(w) of {args.run_dir} ({cw_dir.name}), master seed {config.seed}; polish "
          f"{args.evaluations} evaluations x {pconfig.episodes} episodes, racing, bit moves")
    t0 = time.perf_counter()
    result = polish.polish(start, space, pconfig,
                           returns=crn_returns([known_domain], args.seed, None),
                           reads=crn_reads([known_domain], args.seed),
                           features=known_domain.obs_features)
    seconds = time.perf_counter() - t0
    a, n, s = result.tables
    polished = replace(cw, action=a, next=n, start=s)
    changed = int((n != cw.next).sum() + (a != cw.action).sum() + (s != cw.start).sum())
    print(f"polish: {result.steps} moves, {result.evaluations} evaluations, {changed} entries "
          f"changed, {seconds:.0f} s; its own estimate {result.value_before:.1f} -> "
          f"{result.value:.1f}")
    ep, seed = args.episodes, config.seed
    rows = {}
    for name, c in (("C(w)", cw), ("C(w) polished", polished)):
        m = measure(known_domain, c, ep, seed, CHECK_ITERATION, trace=True)
        frozen = simulate(known_domain, no_switch_control(c, stratagems), ep, seed=seed,
                          iteration=CHECK_ITERATION, crn=True).returns[0]
        rows[name] = (m, detection(m), frozen)
    (m0, d0, _), (m1, d1, _) = rows["C(w)"], rows["C(w) polished"]
    diff = m1.returns - m0.returns
    print(f"\n{ep} common episodes (stream {CHECK_ITERATION}):")
    print("| controller | mean | detection share / placebo | detection minus placebo | "
          "minus its no-switch control |")
    print("|---|---|---|---|---|")
    for name, (m, d, frozen) in rows.items():
        ns = m.returns - frozen
        print(f"| {name} | {m.returns.mean():.1f} | {d.share:.3f} / {d.placebo_share:.3f} | "
              f"{d.difference:+.4f} ± {d.se:.4f} | {ns.mean():+.1f} ± "
              f"{ns.std(ddof=1) / np.sqrt(ep):.1f} |")
    print(f"\npolished minus C(w): {diff.mean():+.1f} ± {diff.std(ddof=1) / np.sqrt(ep):.1f}; "
          f"detection minus placebo {d1.difference - d0.difference:+.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
