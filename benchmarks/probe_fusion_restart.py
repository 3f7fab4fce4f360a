"""Does G-DICE's collapse restart help fusion? (a diagnosis of Figure 4)

    .venv/bin/python benchmarks/probe_fusion_restart.py RUN_DIR [RUN_DIR ...]

Each RUN_DIR is one master seed's `stratagem reproduce` directory (for `--seeds N`,
its `seedS/` sub-directories). With the stratagems that run kept (`selection.json`),
it trains C(w) against the run's known E(u) for each of its fusion seeds twice, with
and without restarts (reproduce's fusion budget otherwise), and prints C(w) without
minus with restarts on the same evaluation episodes (common random numbers, ± one
standard error), per fusion seed, then the mean over the master seeds given with a
95% t-interval. Fusion's prior starts below the collapse entropy, so a restart there
is a restart from the uniform distribution (docs/ctf.md, "Fusion without restarts").
Not part of ``make bench``: it measures the optimiser, not speed.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_engine import machine  # noqa: E402

from stratagem.controller_io import load_controller  # noqa: E402
from stratagem.engine import simulate  # noqa: E402
from stratagem.evaluation import EVAL_ITERATION  # noqa: E402
from stratagem.experiments.paper import ReproduceConfig, _domains  # noqa: E402
from stratagem.fusion import fuse  # noqa: E402


def _kept(d: Path):
    chosen = json.loads((d / "selection.json").read_text())["chosen"]
    return load_controller(d / chosen / "controller.json")


def probe(run_dir: Path, episodes: int) -> float:
    """Print one master seed's rows; return its mean over fusion seeds."""
    master = int(tomllib.loads((run_dir / "config.toml").read_text())["reproduce"]["seed"])
    config = ReproduceConfig(seed=master)
    _, known, *_ = _domains(config)
    stratagems = [_kept(run_dir / "stratagems" / f"C{j}") for j in range(1, 5)]
    names = [f"C{j}" for j in range(1, 5)]
    diffs = []
    for s in range(config.seeds):
        rets = {}
        for restart in (True, False):
            cfg = replace(config.fusion, seed=master * 1000 + s, restart=restart)
            c = fuse(stratagems, [known], cfg, names=names, switch_prior=config.switch_prior)
            rets[restart] = simulate(known, c.controller, episodes, seed=master,
                                     iteration=EVAL_ITERATION, crn=True).returns[0]
        d = rets[False] - rets[True]
        diffs.append(d.mean())
        print(f"master seed {master}, fusion seed {s}: with {rets[True].mean():+.1f}, without "
              f"{rets[False].mean():+.1f}, without - with {d.mean():+.1f} ± "
              f"{d.std(ddof=1) / np.sqrt(d.size):.1f}", flush=True)
    return float(np.mean(diffs))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="reproduce run directories")
    parser.add_argument("--episodes", type=int, default=20000, help="evaluation episodes")
    args = parser.parse_args()
    print(machine())
    per = [probe(d, args.episodes) for d in args.runs]
    if len(per) > 1:
        m, se = np.mean(per), np.std(per, ddof=1) / np.sqrt(len(per))
        t = stats.t.ppf(0.975, len(per) - 1)
        print(f"over {len(per)} master seeds: without - with {m:+.1f} [{m - t * se:+.1f}, "
              f"{m + t * se:+.1f}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
