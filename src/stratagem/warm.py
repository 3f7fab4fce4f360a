"""Compile the simulation kernels of the built-in commands before their first use.

numba compiles a jitted function the first time it runs and keeps the result on disk
(``cache=True``: next to the sources, and ``~/.cache/stratagem/kernels`` for the rollout
kernels), so only the first run on a machine pays for it. On a fresh 2-core machine
that is about 75 s of one core for capture the flag's kernels (the rollout loop, read
counting, the traced and regime loops, detection) and G-DICE's tables: the first
``make demo`` took 114 s, the next ones 29-41 s. ``make install`` runs ``python -m
stratagem.warm`` once after installing (55 s on 2 idle cores), so that a new user's
first command does not.

Two processes compile at once (a core each): one runs a reproduction of the paper's
experiments on a budget too small to mean anything, in a temporary folder, which reaches
every kernel ``reproduce`` uses; the other compiles the kernels that reproduction reaches
last (the informed and traced loops, detection) and those of the tabular problems
(``solve``). Nothing is kept but numba's cache; the numbers of later runs do not depend on
it. ``--quiet`` prints nothing; the exit code is 1 if a part failed (``make install``
goes on: those kernels then compile on first use).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from multiprocessing import get_context
from pathlib import Path


def _reproduction() -> str:
    """A reproduction on a tiny budget (every kernel of ``reproduce``, ``render``, plots)."""
    from stratagem.experiments.config import ReproduceConfig
    from stratagem.experiments.paper import reproduce

    q = ReproduceConfig.quick()
    config = replace(
        q, seeds=1,
        stratagem=replace(q.stratagem, n_nodes=2, iterations=2, n_samples=6, n_elites=2,
                          n_episodes=4, final_episodes=10, tied_iterations=2),
        fusion=replace(q.fusion, iterations=2, n_samples=6, n_elites=2, n_episodes=4,
                       final_episodes=10),
        polish=replace(q.polish, restarts=0, insert_limit=10),
        n_training_weights=2, n_unseen_weights=2, eval_episodes=40, select_episodes=20,
        answer_episodes=20)
    with tempfile.TemporaryDirectory(prefix="stratagem-warm-") as tmp:
        reproduce(config, Path(tmp) / "run", progress=False, quick=True)
    return "capture the flag (reproduce)"


def _late_kernels() -> str:
    """The kernels a reproduction reaches last, and those of the tabular problems."""
    import numpy as np

    from stratagem import gdice
    from stratagem.domains import ctf, make
    from stratagem.domains.ctf import detection, measure
    from stratagem.engine import simulate, trace
    from stratagem.training import train

    u = ctf.sample_switching_weights(3, 4, 1.0, np.random.default_rng(0))
    domain = ctf.make_domain(opponent="E1", switching=u)
    team = ctf.scripted_controller(domain, "sweep")
    measured = measure.measure_informed(domain, [team, team], 4, 0, 0, match=[0, 1, 0, 1],
                                        trace=True)
    detection.detection(measured)
    trace(domain, team, seed=0, episode=0)
    config = gdice.GDiceConfig(n_nodes=2, iterations=2, n_samples=6, n_elites=2, n_episodes=4,
                               final_episodes=10, seed=0)
    tiger, _ = make("dectiger")
    train(tiger, config, progress=False)
    simulate(tiger, train(tiger, replace(config, crn=True), progress=False).controller,
             n_episodes=4, seed=0)
    return "informed and traced loops, detection, tabular problems"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m stratagem.warm",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--quiet", action="store_true", help="print nothing")
    args = parser.parse_args(argv)
    say = (lambda *_: None) if args.quiet else (lambda s: print(s, flush=True))
    say("compiling the simulation kernels (once per machine, about a minute on 2 cores)")
    t0 = time.perf_counter()
    failed = 0
    with ProcessPoolExecutor(max_workers=2, mp_context=get_context("spawn")) as pool:
        for fut in [pool.submit(_reproduction), pool.submit(_late_kernels)]:
            try:
                say(f"  compiled: {fut.result()} ({time.perf_counter() - t0:.0f} s)")
            except Exception as exc:  # noqa: BLE001 - reported; the kernels compile on first use
                failed = 1
                print(f"stratagem.warm: a part failed ({type(exc).__name__}: {exc}); its "
                      f"kernels will compile on first use instead", file=sys.stderr)
    return failed


if __name__ == "__main__":
    sys.exit(main())
