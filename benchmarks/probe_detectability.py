"""Could a robot tell the opponents' tactics apart from what it sees? A diagnostic of
detection in capture the flag.

    .venv/bin/python benchmarks/probe_detectability.py RUN_DIR              # C(w) of a reproduce run
    .venv/bin/python benchmarks/probe_detectability.py RUN_DIR --controller stratagems/C1/seed0 --window 20

For each stationary team tactic E1..E4 it records ``--episodes`` episodes of a controller
of a ``reproduce`` run directory (default: the chosen seed of the known-u fusion, C(w)),
and for each robot the counts of the macro-observations it received at its decisions in
the first ``--window`` primitive steps. A multinomial naive Bayes observer (Laplace
smoothing), fitted on the first half of the episodes of two tactics, names the tactic
of each episode of the second half from one robot's counts alone; the table is its
held-out accuracy for every pair of tactics (0.5: the robot's observations say nothing
about which of the two it plays against; a tie counts half). It bounds nothing a
finite-state controller can do, but a high accuracy says the observations carry the
information that detection needs, so a fused controller that does not detect is a matter
of the search, not of the game. Not part of ``make bench``: it measures the game.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_engine import machine  # noqa: E402

from stratagem.controller_io import load_controller  # noqa: E402
from stratagem.domains.ctf import CTFConfig, make_domain  # noqa: E402
from stratagem.engine import trace  # noqa: E402

SEED = 77  # episodes of a stream the reproduction does not use for its numbers


def counts(controller, opponent: str, n_episodes: int, window: int, game: CTFConfig,
           horizon: int) -> np.ndarray:
    """(episodes, agents, observations) counts of each robot's observations at its
    decisions in the first ``window`` steps of each episode against ``opponent``."""
    domain = make_domain(game, opponent, horizon=horizon)
    out = np.zeros((n_episodes, controller.n_agents, controller.next.shape[2]))
    for e in range(n_episodes):
        tr = trace(domain, controller, seed=SEED, episode=e)
        t = min(len(tr.rewards), window)
        for k in range(controller.n_agents):
            decided = tr.done[:t, k]
            np.add.at(out[e, k], tr.obs[:t, k][decided], 1)
    return out


def held_out_accuracy(a: np.ndarray, b: np.ndarray) -> float:
    """Naive Bayes on the first half of each tactic's episodes, scored on the second."""
    h = len(a) // 2
    log_a = np.log(a[:h].sum(0) + 1) - np.log((a[:h].sum(0) + 1).sum())
    log_b = np.log(b[:h].sum(0) + 1) - np.log((b[:h].sum(0) + 1).sum())

    def right(x, mine, other):
        s, o = x @ mine, x @ other
        return ((s > o) + 0.5 * (s == o)).mean()

    return float((right(a[h:], log_a, log_b) + right(b[h:], log_b, log_a)) / 2)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path, help="a reproduce run directory")
    p.add_argument("--controller", default=None,
                   help="a folder of the run holding controller.json (default: the chosen "
                        "seed of fusion/known)")
    p.add_argument("--episodes", type=int, default=400, help="episodes per tactic")
    p.add_argument("--window", type=int, default=20, help="primitive steps looked at")
    args = p.parse_args(argv)
    where = args.controller
    if where is None:
        chosen = json.loads((args.run / "fusion" / "known" / "selection.json").read_text())
        where = f"fusion/known/{chosen['chosen']}"
    controller = load_controller(args.run / where / "controller.json")
    game, horizon = CTFConfig(), 100
    print(f"machine: {machine()}")
    print(f"{args.run}/{where}: {args.episodes} episodes per tactic (seed {SEED}), each "
          f"robot's observations in the first {args.window} steps\n")
    t0 = time.perf_counter()
    tactics = [f"E{s + 1}" for s in range(4)]
    data = {s: counts(controller, s, args.episodes, args.window, game, horizon)
            for s in tactics}
    for k in range(controller.n_agents):
        decisions = np.mean([data[s][:, k].sum(1).mean() for s in tactics])
        print(f"robot {k} ({decisions:.1f} decisions in the window on average): held-out "
              f"accuracy, tactic against tactic")
        print("| | " + " | ".join(tactics) + " |")
        print("|---|" + "---|" * len(tactics))
        for s in tactics:
            cells = [f"{held_out_accuracy(data[s][:, k], data[t][:, k]):.2f}" if t != s
                     else "-" for t in tactics]
            print(f"| {s} | " + " | ".join(cells) + " |")
        print()
    # the placebo: the same observer on the same episodes with the tactic labels shuffled
    # between each pair's episodes; it must come out near 0.5
    rng = np.random.default_rng(0)
    shuffled = []
    for k in range(controller.n_agents):
        for i, s in enumerate(tactics):
            for t in tactics[i + 1:]:
                both = np.concatenate([data[s][:, k], data[t][:, k]])
                both = both[rng.permutation(len(both))]
                shuffled.append(held_out_accuracy(both[:args.episodes], both[args.episodes:]))
    print(f"placebo (labels shuffled): held-out accuracy {np.mean(shuffled):.3f} on average, "
          f"{min(shuffled):.2f} to {max(shuffled):.2f} over the robot x pair cells")
    print(f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
