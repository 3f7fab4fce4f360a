"""Capture-the-flag simulation speed: primitive steps per second with 1 and 2 numba threads.

Runs ``n_controllers`` random ``n_nodes``-node joint controllers (3v3 by default)
for ``n_episodes`` episodes each against E1, after a warm-up call that compiles
(or loads) the kernel, and prints the machine, steps/s per thread count and the
speed-up. Usage::

    .venv/bin/python benchmarks/bench_ctf.py [--controllers 100] [--episodes 200]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numba
import numpy as np

from stratagem.controller import ControllerDistribution
from stratagem.domains import ctf
from stratagem.engine import simulate


def steps_per_second(domain, batch, n_episodes: int, threads: int, repeats: int) -> float:
    """Best-of-``repeats`` primitive steps per second with ``threads`` numba threads."""
    numba.set_num_threads(threads)
    best = 0.0
    for rep in range(repeats):
        t0 = time.perf_counter()
        result = simulate(domain, batch, n_episodes, seed=rep)
        dt = time.perf_counter() - t0
        best = max(best, result.steps / dt)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controllers", type=int, default=100, help="random joint controllers")
    parser.add_argument("--episodes", type=int, default=200, help="episodes per controller")
    parser.add_argument("--nodes", type=int, default=5, help="nodes per controller")
    parser.add_argument("--opponent", default="E1", help="team tactic of the opposition")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per thread count")
    args = parser.parse_args()

    domain = ctf.make_domain(opponent=args.opponent)
    dist = ControllerDistribution.uniform(
        domain.n_agents, args.nodes, domain.n_actions, domain.n_obs
    )
    batch = dist.sample(args.controllers, np.random.default_rng(0))
    t0 = time.perf_counter()
    warm = simulate(domain, batch, 2, seed=123)
    print(f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, numba {numba.__version__} (max {numba.config.NUMBA_NUM_THREADS}"
          " threads)")
    print(f"domain: {domain.name}, {args.controllers} random {args.nodes}-node joint controllers "
          f"x {args.episodes} episodes (warm-up {time.perf_counter() - t0:.2f} s, "
          f"{warm.steps} steps)")
    rates = {}
    for threads in (1, 2):
        if threads > numba.config.NUMBA_NUM_THREADS:
            continue
        rates[threads] = steps_per_second(domain, batch, args.episodes, threads, args.repeats)
        print(f"{threads} thread(s): {rates[threads] / 1e6:.2f} M primitive steps/s")
    if 1 in rates and 2 in rates:
        print(f"speed-up 2 vs 1 threads: {rates[2] / rates[1]:.2f}x")


if __name__ == "__main__":
    main()
