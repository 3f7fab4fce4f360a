"""Seconds per G-DICE iteration, Monte Carlo and exact scoring.

The settings are those of the public Python port of G-DICE that the issue compared
against: 2 agents, 3 nodes per agent, 50 samples x 100 episodes x 100 steps, on
Dec-Tiger, the recycling robots and the broadcast channel. For each problem and
scorer this runs ``ITERATIONS`` iterations of ``training.run_gdice`` into a
temporary run directory (metrics and checkpoints as a real run writes them, with
the default checkpoint policy) after one warm-up iteration, and prints

- seconds per iteration (median over the iterations, and the run's mean including
  the checkpoint always written at its end),
- the share of the iteration spent outside the scorer (sampling, the update,
  metrics, checkpoints), the "overhead": the median over iterations, and over the
  whole run including its final checkpoint ("all"); the summary line adds the
  median share by CPU time (the same split of ``time.process_time``), which a
  busy machine's preemptions disturb less than the wall clock,
- for Monte Carlo, primitive steps simulated per second of scoring,
- CPU seconds per iteration (all threads of the process, so with 2 threads it
  includes the time OpenMP workers spin while waiting): the median over iterations
  and the run's mean with its final checkpoint; with ``--threads 1`` the median is
  the figure least disturbed by other processes on a shared machine, and the
  ratio of the two scorers' medians is printed as well,
- the old exact scorer for comparison (scipy, one controller at a time, as it was
  before the batched one),
- the ratio against the port's 1.34 s per iteration: a RECORDED figure
  (measured once with the port's numpy path and 2 worker processes on this machine
  kind), not a run made here.

The targets are printed beside the figures. Takes about a minute::

    .venv/bin/python benchmarks/bench_gdice.py
    .venv/bin/python benchmarks/bench_gdice.py --threads 1 --iterations 10
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_engine import busy_warning, machine, report_end  # noqa: E402

from stratagem import gdice  # noqa: E402
from stratagem.domains.dpomdp import load_dpomdp, problem_path  # noqa: E402
from stratagem.engine.exact import exact_scorer, exact_value  # noqa: E402
from stratagem.training import mc_scorer, run_gdice  # noqa: E402

PROBLEMS = ("dectiger", "recycling", "broadcastChannel")
N_NODES = 3
N_SAMPLES = 50
N_EPISODES = 100
HORIZON = 100
ITERATIONS = 30  # timed iterations per problem and scorer
OLD_EXACT_ITERATIONS = 3  # the old per-controller exact scorer is slow: fewer iterations
PORT_SECONDS = 1.34  # RECORDED once: the Python port, numpy path, 2 processes; not run here
TARGET_MC_SECONDS = 5e-3
TARGET_EXACT_SPEEDUP = 10.0
TARGET_OVERHEAD = 0.05


def old_exact_scorer(model, discount, horizon):
    """The exact scorer as it was before the batched scorer: scipy, one controller at a time."""

    def score(batch, iteration):
        return np.array([exact_value(model, batch.take(i), discount, horizon)
                         for i in range(len(batch))])

    return score


class Timed:
    """A scorer wrapper that records the seconds (wall and CPU) spent inside the scorer, per call."""

    def __init__(self, scorer):
        self.scorer, self.seconds, self.cpu = scorer, [], []

    def __call__(self, batch, iteration):
        t0, c0 = time.perf_counter(), time.process_time()
        out = self.scorer(batch, iteration)
        self.seconds.append(time.perf_counter() - t0)
        self.cpu.append(time.process_time() - c0)
        return out


def time_run(scorer, domain, iterations: int, seed: int = 0) -> dict:
    """Run ``iterations`` G-DICE iterations (after one untimed warm-up); the figures.

    An iteration's time runs from the end of the previous one (``on_iteration``) to
    its own end, so it holds sampling, scoring, the update, metrics and any
    checkpoint written in between; its overhead is that time less the scorer's.
    """
    config = gdice.GDiceConfig(n_nodes=N_NODES, n_samples=N_SAMPLES, n_episodes=N_EPISODES,
                               iterations=iterations + 1, seed=seed)
    state = gdice.init(config, domain.n_agents, domain.n_actions, domain.n_obs,
                       domain.action_mask(), domain.obs_counts())
    with tempfile.TemporaryDirectory() as tmp:
        warm = gdice.GDiceConfig(**{**config.to_dict(), "iterations": 1})
        state = run_gdice(scorer, state, warm, run_dir=Path(tmp), progress=False)
        timed = Timed(scorer)
        per_iteration, cpu_per_iteration = [], []
        marks = [time.perf_counter(), time.process_time()]
        t_start = marks[0]
        cpu_start = marks[1]

        def tick(_state):
            now, cpu_now = time.perf_counter(), time.process_time()
            per_iteration.append(now - marks[0])
            cpu_per_iteration.append(cpu_now - marks[1])
            marks[0], marks[1] = now, cpu_now

        state = run_gdice(timed, state, config, run_dir=Path(tmp), progress=False,
                          on_iteration=tick)
        total = time.perf_counter() - t_start  # with the final checkpoint
        cpu = time.process_time() - cpu_start
    overheads = [1.0 - sc / it for sc, it in zip(timed.seconds, per_iteration, strict=True)]
    cpu_overheads = [1.0 - sc / it for sc, it in zip(timed.cpu, cpu_per_iteration, strict=True)
                     if it > 0]
    return {"median": statistics.median(per_iteration), "mean": total / iterations,
            "score": statistics.median(timed.seconds),
            "overhead": statistics.median(overheads),
            "overhead_cpu": statistics.median(cpu_overheads) if cpu_overheads else float("nan"),
            "overhead_all": 1.0 - sum(timed.seconds) / total, "best": state.best_value,
            "cpu": cpu / iterations, "cpu_median": statistics.median(cpu_per_iteration)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=ITERATIONS)
    parser.add_argument("--threads", type=int, default=None,
                        help="numba threads (default: numba's, usually every core)")
    args = parser.parse_args(argv)
    if args.threads:
        numba.set_num_threads(args.threads)
    print("bench_gdice: seconds per G-DICE iteration, Monte Carlo and exact scoring")
    print(f"machine: {machine()}")
    print(f"numba threads used: {numba.get_num_threads()}")
    warning = busy_warning()
    if warning:
        print(warning)
    print(f"settings: 2 agents, {N_NODES} nodes, {N_SAMPLES} samples x {N_EPISODES} episodes x "
          f"{HORIZON} steps; {args.iterations} iterations after a warm-up, into a run directory "
          f"(default checkpoint policy)")
    print(f"port: {PORT_SECONDS} s per iteration is the figure RECORDED once for the "
          f"public Python G-DICE port (numpy, 2 processes), not a run made here\n")
    missed = []
    header = (f"{'problem':18s} {'scorer':14s} {'s/iter (med)':>12s} {'(mean, all)':>13s} "
              f"{'overhead (med)':>14s} {'(all)':>7s} {'steps/s':>10s} {'x port':>8s} "
              f"{'CPU/iter (med)':>14s} {'(mean, all)':>11s}")
    print(header)
    for name in PROBLEMS:
        model = load_dpomdp(problem_path(name))
        domain = model.to_domain(horizon=HORIZON)
        config = gdice.GDiceConfig(n_nodes=N_NODES, n_samples=N_SAMPLES, n_episodes=N_EPISODES)
        rows = {
            "monte carlo": (mc_scorer(domain, config), args.iterations),
            "exact": (exact_scorer(model, domain.discount, HORIZON), args.iterations),
            "exact (old)": (old_exact_scorer(model, domain.discount, HORIZON),
                            OLD_EXACT_ITERATIONS),
        }
        figures = {}
        for label, (scorer, iterations) in rows.items():
            r = time_run(scorer, domain, iterations)
            figures[label] = r
            steps = (f"{N_SAMPLES * N_EPISODES * HORIZON / r['score'] / 1e6:8.1f} M"
                     if label == "monte carlo" else f"{'-':>10s}")
            print(f"{name:18s} {label:14s} {r['median'] * 1e3:9.2f} ms {r['mean'] * 1e3:10.2f} ms "
                  f"{r['overhead'] * 100:13.1f}% {r['overhead_all'] * 100:6.1f}% {steps} "
                  f"{PORT_SECONDS / r['median']:7.0f}x {r['cpu_median'] * 1e3:11.2f} ms "
                  f"{r['cpu'] * 1e3:8.2f} ms", flush=True)
        mc, ex, old = figures["monte carlo"], figures["exact"], figures["exact (old)"]
        speedup = mc["median"] / ex["median"]
        print(f"{'':18s} exact vs monte carlo {speedup:.1f}x (target >= {TARGET_EXACT_SPEEDUP:.0f}x"
              f" {'ok' if speedup >= TARGET_EXACT_SPEEDUP else 'MISSED'}); exact vs the old exact "
              f"{old['median'] / ex['median']:.0f}x; monte carlo {mc['median'] * 1e3:.2f} ms "
              f"(target <= {TARGET_MC_SECONDS * 1e3:.0f} ms "
              f"{'ok' if mc['median'] <= TARGET_MC_SECONDS else 'MISSED'}); overhead "
              f"{mc['overhead'] * 100:.1f}% (target < {TARGET_OVERHEAD * 100:.0f}% "
              f"{'ok' if mc['overhead'] < TARGET_OVERHEAD else 'MISSED'}; by CPU time "
              f"{mc['overhead_cpu'] * 100:.1f}%); CPU time per iteration "
              f"(medians) monte carlo / exact {mc['cpu_median'] / ex['cpu_median']:.1f}x")
        if speedup < TARGET_EXACT_SPEEDUP:
            missed.append(f"{name}: exact only {speedup:.1f}x faster than monte carlo")
        if mc["median"] > TARGET_MC_SECONDS:
            missed.append(f"{name}: monte carlo {mc['median'] * 1e3:.2f} ms per iteration")
        if mc["overhead"] >= TARGET_OVERHEAD:
            missed.append(f"{name}: overhead {mc['overhead'] * 100:.1f}%")
    report_end(missed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
