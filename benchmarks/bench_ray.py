"""Ray overhead: one G-DICE iteration of capture the flag on Ray against local threads.

Both backends evaluate the same 50 sampled 3v3 joint controllers x 50 episodes
(the scoring step of one G-DICE iteration) with the same seed; the script checks
that they give identical returns and prints the wall time of each and the ratio
(Ray / local). Ray runs a local runtime with as many CPUs as the machine has,
started before the timing (startup is reported separately), with a warm-up call
so workers have loaded the cached kernel.

    python benchmarks/bench_ray.py
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np


def main() -> None:
    try:
        import ray  # noqa: F401
    except ImportError:
        print("bench_ray: Ray is not installed (pip install 'stratagem[ray]'); skipped")
        return
    from stratagem import gdice
    from stratagem.domains import ctf
    from stratagem.engine import simulate
    from stratagem.engine.backends import RayBackend

    domain = ctf.make_domain(opponent="E1")
    config = gdice.GDiceConfig(n_nodes=5, n_samples=50, n_elites=5, n_episodes=50)
    state = gdice.init(config, domain.n_agents, domain.n_actions, domain.n_obs,
                       domain.action_mask(), domain.obs_counts())
    batch = gdice.ask(state, config)

    simulate(domain, batch, 2, seed=0)  # compile / load the kernel
    t0 = time.perf_counter()
    backend = RayBackend(num_cpus=os.cpu_count())
    startup = time.perf_counter() - t0
    simulate(domain, batch, 2, seed=0, backend=backend)  # warm the workers

    def best_of(fn, repeats=5):
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t)
        return min(times), out

    t_local, local = best_of(lambda: simulate(domain, batch, config.n_episodes, seed=1))
    t_ray, remote = best_of(lambda: simulate(domain, batch, config.n_episodes, seed=1,
                                             backend=backend))
    same = np.array_equal(local.returns, remote.returns)
    backend.shutdown()
    print("== Ray overhead: one G-DICE iteration of capture the flag (3v3, 50 samples x 50 episodes)")
    print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs, python {platform.python_version()}")
    print(f"local threads: {t_local * 1e3:8.1f} ms  ({local.steps / t_local / 1e6:.1f} M steps/s)")
    print(f"ray (local runtime, {os.cpu_count()} CPUs): {t_ray * 1e3:8.1f} ms")
    print(f"ratio ray / local: {t_ray / t_local:.2f}x   (ray startup, once: {startup:.1f} s)")
    print(f"identical returns on both backends: {same}")


if __name__ == "__main__":
    main()
