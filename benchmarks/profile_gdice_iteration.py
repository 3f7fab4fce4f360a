"""Where one G-DICE iteration's time goes outside the scorer.

At ``bench_gdice.py``'s settings (2 agents, 3 nodes, 50 samples x 100 episodes x 100
steps) this runs the pieces of ``training.run_gdice``'s loop one after another, as
the loop does, and prints the median microseconds of each over ``--runs`` runs of
30 iterations: ``ask`` (sampling), the scorer, ``tell`` (ranking, update, entropy,
metrics), the history append and the metric line's JSON. With Monte Carlo scoring
the pieces after the scorer run with caches the simulation has cooled: they read
slower than after the exact scorer. Also the exact scorer's batch at 0 and at 100
steps of the horizon (its fixed part: the chain search and layout, the call).
Figures, not a test; CPU time is not separated (run it with the machine quiet)::

    .venv/bin/python benchmarks/profile_gdice_iteration.py --threads 1
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numba

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_engine import machine  # noqa: E402

from stratagem import gdice  # noqa: E402
from stratagem.domains.dpomdp import load_dpomdp, problem_path  # noqa: E402
from stratagem.engine.exact import exact_scorer  # noqa: E402
from stratagem.training import mc_scorer  # noqa: E402

PROBLEMS = ("dectiger", "recycling", "broadcastChannel")
ITERATIONS = 30
PIECES = ("ask", "score", "tell", "history", "json")


def pieces(domain, scorer, config, runs: int) -> dict[str, float]:
    """Median microseconds of each piece of the loop over ``runs`` x ``ITERATIONS``."""
    times: dict[str, list[float]] = {p: [] for p in PIECES}
    clock = time.perf_counter_ns
    for _ in range(runs):
        state = gdice.init(config, domain.n_agents, domain.n_actions, domain.n_obs,
                           domain.action_mask(), domain.obs_counts())
        for it in range(ITERATIONS + 1):
            t0 = clock()
            batch = gdice.ask(state, config)
            t1 = clock()
            values = scorer(batch, state.iteration)
            t2 = clock()
            state, row = gdice.tell(state, config, batch, values)
            t3 = clock()
            state.history = [*state.history, row]
            t4 = clock()
            json.dumps(row)
            t5 = clock()
            if it:  # the first iteration warms up
                for name, a, b in zip(PIECES, (t0, t1, t2, t3, t4), (t1, t2, t3, t4, t5),
                                      strict=True):
                    times[name].append((b - a) / 1e3)
    return {name: statistics.median(v) for name, v in times.items()}


def median_us(scorer, batch, repeats: int = 200) -> float:
    """Median microseconds of ``scorer(batch, 0)`` (after one call)."""
    scorer(batch, 0)
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        scorer(batch, 0)
        runs.append((time.perf_counter_ns() - t0) / 1e3)
    return statistics.median(runs)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args(argv)
    if args.threads:
        numba.set_num_threads(args.threads)
    print(f"profile_gdice_iteration: microseconds per piece (medians), "
          f"{numba.get_num_threads()} numba thread(s)")
    print(f"machine: {machine()}\n")
    print(f"{'problem':18s} {'scorer':12s} " + " ".join(f"{p:>9s}" for p in PIECES)
          + f" {'outside':>9s}  exact batch at 0 / 100 steps")
    for name in PROBLEMS:
        model = load_dpomdp(problem_path(name))
        domain = model.to_domain(horizon=100)
        config = gdice.GDiceConfig(n_nodes=3, n_samples=50, n_episodes=100)
        scorers = {"monte carlo": mc_scorer(domain, config),
                   "exact": exact_scorer(model, domain.discount, 100)}
        for label, scorer in scorers.items():
            r = pieces(domain, scorer, config, args.runs)
            outside = sum(v for k, v in r.items() if k != "score")
            extra = ""
            if label == "exact":
                state = gdice.init(config, domain.n_agents, domain.n_actions, domain.n_obs,
                                   domain.action_mask(), domain.obs_counts())
                batch = gdice.ask(state, config)
                fixed = [median_us(exact_scorer(model, domain.discount, h), batch)
                         for h in (0, 100)]
                extra = f"  {fixed[0]:.0f} / {fixed[1]:.0f} us"
            print(f"{name:18s} {label:12s} " + " ".join(f"{r[p]:9.1f}" for p in PIECES)
                  + f" {outside:9.1f}{extra}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
