"""The price of a Python domain: episodes/s on the MPE example, and one domain written both ways.

1. ``examples/mpe_tag.py`` (mpe2's simple_tag, 40 primitive steps an episode):
   8 sampled joint controllers x 25 episodes (a G-DICE iteration's scoring) with
   a ``PythonPool`` of 1 worker (this process) and of 2 worker processes; the
   script checks the returns are identical and prints episodes/s and the
   speed-up (a target of >= 1.7x on 2 free cores).
2. Dec-Tiger (horizon 15) as the numba domain ``stratagem.domains.tabular``
   and as the Python domain ``stratagem.domains.python_tabular``, one worker:
   primitive steps/s of each.

    python benchmarks/bench_python_domain.py

Timings are the best of 3 after a warm-up call (the pool's workers started, the
kernel compiled). The load average is printed: on a shared machine the 2-worker
figure is only as good as the second core is free.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def best_of(fn, repeats=3):
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def bench_mpe() -> None:
    try:
        import mpe2  # noqa: F401
    except ImportError:
        print("MPE part skipped: mpe2 is not installed (pip install 'stratagem[mpe]')")
        return
    sys.path.insert(0, str(ROOT / "examples"))
    import mpe_tag

    from stratagem.controller import ControllerDistribution
    from stratagem.domains.python_pool import PythonPool
    from stratagem.engine import simulate

    domain = mpe_tag.make_domain("flee")
    dist = ControllerDistribution.uniform(domain.n_agents, 3, domain.n_actions, domain.n_obs,
                                          domain.action_mask(), domain.obs_counts())
    batch = dist.sample(8, np.random.default_rng(0))
    n_episodes = 25
    results = {}
    for workers in (1, 2):
        with PythonPool(workers) as pool:
            simulate(domain, batch, 1, seed=9, backend=pool)  # start the workers, build the env
            seconds, res = best_of(lambda pool=pool: simulate(domain, batch, n_episodes, seed=1,
                                                              backend=pool))
        results[workers] = (seconds, res)
    same = np.array_equal(results[1][1].returns, results[2][1].returns)
    total = len(batch) * n_episodes
    print(f"== MPE simple_tag (examples/mpe_tag.py), {len(batch)} controllers x {n_episodes} "
          f"episodes, {domain.horizon} steps each")
    for workers, (seconds, _) in results.items():
        print(f"{workers} worker{'s' if workers > 1 else ' '}: {total / seconds:7.1f} episodes/s "
              f"({seconds:.2f} s)")
    print(f"speed-up 2 vs 1 workers: {results[1][0] / results[2][0]:.2f}x (target >= 1.7x on "
          f"2 free cores); identical returns: {same}")


def bench_both_ways() -> None:
    from stratagem.controller import ControllerDistribution
    from stratagem.domains.dpomdp import load_dpomdp, problem_path
    from stratagem.domains.python_tabular import tabular_python_domain
    from stratagem.engine import simulate

    model = load_dpomdp(problem_path("dectiger"))
    numba_domain = model.to_domain(horizon=15)
    python_domain = tabular_python_domain(model, horizon=15)
    dist = ControllerDistribution.uniform(2, 3, numba_domain.n_actions, numba_domain.n_obs)
    batch = dist.sample(10, np.random.default_rng(0))
    simulate(numba_domain, batch, 2)  # compile / load the kernel
    t_numba, r_numba = best_of(lambda: simulate(numba_domain, batch, 20_000, seed=1))
    t_python, r_python = best_of(lambda: simulate(python_domain, batch, 200, seed=1))
    s_numba, s_python = r_numba.steps / t_numba, r_python.steps / t_python
    print("== Dec-Tiger, horizon 15, 10 controllers: the same domain written both ways")
    print(f"numba  (stratagem.domains.tabular, {os.cpu_count()} threads): {s_numba / 1e6:8.2f} M steps/s")
    print(f"python (stratagem.domains.python_tabular, 1 worker):  {s_python / 1e6:8.4f} M steps/s")
    print(f"numba / python: {s_numba / s_python:,.0f}x")


def main() -> None:
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("?",) * 3
    print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs, python "
          f"{platform.python_version()}, load average {load[0]:.1f} (shared machines give "
          "lower multi-worker figures)")
    bench_mpe()
    bench_both_ways()


if __name__ == "__main__":
    main()
