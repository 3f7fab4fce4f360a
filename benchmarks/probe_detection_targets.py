"""Which switches does a team detect? Detection against its placebo, split by the stratagem
that answers the opponents' new tactic.

    .venv/bin/python benchmarks/probe_detection_targets.py RUN_DIR             # a reproduce run
    .venv/bin/python benchmarks/probe_detection_targets.py RUN_DIR --episodes 20000

``fitness``'s detection (``stratagem.domains.ctf.detection``) pools every (robot, real
switch) pair. This probe takes a reproduction's chosen C(w) (known u), the informed team
(the matching stratagem's start node at each switch) and the informed team with answers
learned as ``reproduce`` learns them, plays each on ``--episodes`` common episodes of
E(u) (a stream no training, selection or reproduce number uses), and prints, per target
stratagem C_j, the pairs, the share entering C_j within the window, the placebo share
(the switch times and targets of the next episode) and their difference. A team whose
answers to E_j do not enter C_j (because another stratagem answers E_j's field better,
or staying does) scores 0 there however well it plays: the split says whether fusion
fails to detect everywhere or only where the matching stratagem is not worth entering.
It changes nothing in the run directory. Not part of ``make bench``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import reproduction  # noqa: E402
from bench_engine import machine  # noqa: E402

from stratagem.domains.ctf.answers import learn_answers  # noqa: E402
from stratagem.domains.ctf.detection import DEFAULT_WINDOW, pair_delays  # noqa: E402
from stratagem.domains.ctf.measure import measure, measure_informed  # noqa: E402

CHECK_ITERATION = 14  # an evaluation stream no training, selection or reproduce stream uses
ANSWERS_ITERATION = 15  # the learned answers' own episodes


def by_target(measured, window: int, placebo_shift: int = 1) -> list[tuple[int, float, float]]:
    """Per target stratagem j: (real pairs, real share within ``window``, placebo share)."""
    n = measured.lengths.size
    match = np.asarray(measured.match, dtype=np.int64)
    out = []
    for shift in (0, placebo_shift):
        d = pair_delays(measured, shift)  # (E, V, agents)
        src = (np.arange(n) + shift) % n
        target = match[measured.team_switch_to[src]]  # (E, V): the target of each event
        out.append((d, np.broadcast_to(target[:, :, None], d.shape)))
    rows = []
    for j in range(int(match.max()) + 1):
        cells = []
        for d, target in out:
            pairs = (d >= -1) & (target == j)
            hits = pairs & (d >= 1) & (d <= window)
            cells.append((int(pairs.sum()), hits.sum() / max(pairs.sum(), 1)))
        rows.append((cells[0][0], float(cells[0][1]), float(cells[1][1])))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--episodes", type=int, default=5000,
                        help="common episodes (default 5000)")
    parser.add_argument("--window", type=int, default=DEFAULT_WINDOW)
    args = parser.parse_args(argv)
    print(machine())
    run = reproduction.load(args.run_dir)
    config, known, cw, stratagems = run.config, run.known, run.cw, run.stratagems
    t0 = time.perf_counter()
    ep, seed = args.episodes, config.seed
    learned = learn_answers(known, stratagems, config.answer_episodes, seed,
                            ANSWERS_ITERATION)
    teams = {
        "C(w)": measure(known, cw, ep, seed, CHECK_ITERATION, trace=True),
        "informed, start-node answers": measure_informed(known, stratagems, ep, seed,
                                                         CHECK_ITERATION, trace=True),
        "informed, learned answers": measure_informed(known, stratagems, ep, seed,
                                                      CHECK_ITERATION, answers=learned.answers,
                                                      trace=True),
    }
    print(f"{args.run_dir}, master seed {seed}: {ep} common episodes of E(u) (stream "
          f"{CHECK_ITERATION}), window {args.window} steps; {time.perf_counter() - t0:.0f} s\n")
    print("| team | mean | " + " | ".join(f"target C{j + 1}: pairs, share / placebo"
                                           for j in range(4)) + " |")
    print("|---|---|" + "---|" * 4)
    for name, m in teams.items():
        cells = [f"{p}, {s:.3f} / {q:.3f}" for p, s, q in by_target(m, args.window)]
        print(f"| {name} | {m.returns.mean():.1f} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
