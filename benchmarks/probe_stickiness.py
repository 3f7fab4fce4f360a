"""Does following the opponents' tactic pay when they switch less often? The informed team
under stickier switching weights.

    .venv/bin/python benchmarks/probe_stickiness.py RUN_DIR                     # stay 14 50 200
    .venv/bin/python benchmarks/probe_stickiness.py RUN_DIR --stay 14 100 --episodes 5000
    .venv/bin/python benchmarks/probe_stickiness.py RUN_DIR --together      # one draw a team

Detection (``stratagem.domains.ctf.detection``) asks whether a team's robots enter the
stratagem answering the opponents' new tactic after a switch. Even the informed team that
knows the tactic and learns its answers for the return barely does so at reproduce's
switching prior: with several switches a game, the stratagem of the moment is rarely the
best answer. This probe takes a reproduction's four stratagems, draws the known switching
weights u from the run's prior with the run's master seed but another ``stay`` (pi(u)'s
extra concentration on keeping the current tactic), learns the informed team's answers
as ``reproduce`` does (on ``--answer-episodes`` of their own stream), and prints per stay:
the switches a game, what answering is worth (learned answers minus the same team told
only the start, paired), and the learned-answers team's detection against its placebo.
It trains no fusion and changes nothing in the run directory. Not part of ``make bench``.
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
from probe_detection_targets import ANSWERS_ITERATION, CHECK_ITERATION  # noqa: E402 (its streams)

from stratagem.adversary import SwitchingPrior  # noqa: E402
from stratagem.domains.ctf import make_domain, with_switching  # noqa: E402
from stratagem.domains.ctf.answers import learn_answers  # noqa: E402
from stratagem.domains.ctf.detection import DEFAULT_WINDOW, detection  # noqa: E402
from stratagem.domains.ctf.measure import measure_informed, stay_answers  # noqa: E402
from stratagem.engine.rng import Draw  # noqa: E402
from stratagem.experiments.paper import TACTIC_NAMES  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--stay", type=float, nargs="+", default=[14.0, 50.0, 200.0])
    parser.add_argument("--episodes", type=int, default=5000, help="common episodes (5000)")
    parser.add_argument("--answer-episodes", type=int, default=None,
                        help="episodes the answers are learned on (default: the run's)")
    parser.add_argument("--together", action="store_true",
                        help="the opposing team switches as one (CTFConfig.switch_together: "
                             "its first robot draws from u[0] for all)")
    args = parser.parse_args(argv)
    print(machine())
    run = reproduction.load(args.run_dir)
    config, stratagems = run.config, run.stratagems
    n_answer = args.answer_episodes or config.answer_episodes
    ep, seed = args.episodes, config.seed
    mode = "the team switches together" if args.together else "each opponent on its own"
    print(f"{args.run_dir}, master seed {seed}, {mode}: {ep} common episodes of E(u) (stream "
          f"{CHECK_ITERATION}); answers learned on {n_answer}; detection window "
          f"{DEFAULT_WINDOW} steps\n")
    print("| stay | switches a game (mean) | first switch (median step) | game (median) "
          "| learned answers | told only the start | answering is worth | detection minus "
          "placebo (share / placebo) | s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for stay in args.stay:
        t0 = time.perf_counter()
        prior = SwitchingPrior(config.team_size, len(TACTIC_NAMES), config.concentration, stay)
        u = prior.draw(np.random.default_rng([config.seed, Draw.SWITCHING_WEIGHTS]))
        if args.together:
            game = replace(config.ctf(), switch_together=True)
            known = make_domain(game, "E1", switching=u, initial_tactic=-1,
                                horizon=config.horizon)
        else:
            known = with_switching(run.known, u)
        learned = learn_answers(known, stratagems, n_answer, seed, ANSWERS_ITERATION)
        answered = measure_informed(known, stratagems, ep, seed, CHECK_ITERATION,
                                    answers=learned.answers, trace=True)
        start_only = measure_informed(known, stratagems, ep, seed, CHECK_ITERATION,
                                      answers=stay_answers(stratagems))
        diff = answered.returns - start_only.returns
        det = detection(answered)
        first = answered.first_switch[answered.first_switch >= 0]
        print(f"| {stay:g} | {answered.n_switches.mean():.2f} | "
              f"{np.median(first) if first.size else float('nan'):.0f} | "
              f"{np.median(answered.lengths):.0f} | {answered.returns.mean():.1f} | "
              f"{start_only.returns.mean():.1f} | {diff.mean():+.1f} ± "
              f"{diff.std(ddof=1) / np.sqrt(diff.size):.1f} | {det.difference:+.3f} ± "
              f"{det.se:.3f} ({det.share:.3f} / {det.placebo_share:.3f}) | "
              f"{time.perf_counter() - t0:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
