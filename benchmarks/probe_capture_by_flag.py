"""Where is the enemy flag when a stratagem captures it? (the diagonal diagnosis)

    .venv/bin/python benchmarks/probe_capture_by_flag.py RUN_DIR [--episodes 600]

For each chosen stratagem C_j of a ``reproduce`` run directory, played against its own
tactic E_j on ``--episodes`` traced episodes of a stream no training or reproduce number
uses, it prints, per point the enemy flag was drawn on: the episodes, the share in which
our team carried it home, and how many of our robots were tagged per game. A stratagem
whose captures all fall on a few points is a fixed tour of those points, not a search
for the flag. Not part of ``make bench``: it measures the domain and the search, not speed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from reproduction import load  # noqa: E402

from stratagem.domains import ctf  # noqa: E402
from stratagem.domains.ctf import sim  # noqa: E402
from stratagem.engine import trace  # noqa: E402

SEED = 321  # the traced episodes' seed (no reproduce stream uses it)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", type=Path, help="a reproduce run directory")
    p.add_argument("--episodes", type=int, default=600, help="traced episodes per stratagem")
    args = p.parse_args(argv)
    run = load(args.run_dir)
    game = run.known.info.config
    labels = game.point_labels()
    print(f"{args.run_dir}: {args.episodes} episodes per stratagem, seed {SEED}\n")
    print("| stratagem | mean | flag point: episodes, captured share, ours tagged per game |")
    print("|---|---|---|")
    for j, c in enumerate(run.stratagems, start=1):
        d = ctf.make_domain(game, opponent=f"E{j}", horizon=run.config.horizon)
        by: dict[str, list[tuple[int, int]]] = {}
        total = []
        for e in range(args.episodes):
            t = trace(d, c, seed=SEED, episode=e)
            o = ctf.episode_outcome(d, t.snapshots)
            by.setdefault(labels[int(t.snapshots[0, sim.G_FLAG_RED])], []).append(
                (o["blue_captured"], o["red_tags"]))
            total.append(t.total)
        cells = "; ".join(f"{k} {len(v)}, {np.mean([a for a, _ in v]):.2f}, "
                          f"{np.mean([b for _, b in v]):.1f}" for k, v in sorted(by.items()))
        print(f"| C{j} vs E{j} | {np.mean(total):.1f} | {cells} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
