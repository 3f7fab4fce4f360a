"""Engine throughput: primitive steps per second of the batch evaluator (DESIGN.md §5).

For Dec-Tiger and the recycling robots with random 3-node joint controllers,
this prints the steps per second of ``stratagem.engine.simulate`` with 1 and 2
numba threads (after a warm-up call, best of ``REPEATS``; for 1 thread also per
second of CPU time, which other processes on a shared machine disturb least), of the plain-Python
reference evaluator ``stratagem.engine.reference`` on a smaller batch in the
same process, their ratio, and the machine. The targets are printed next to the
figures. It also checks that the two evaluators agree on the controllers both
ran. A second baseline is printed for context: the engine's own code run by the
Python interpreter (``NUMBA_DISABLE_JIT=1`` in a subprocess), which shows what
compiling buys; the target is judged against the hand-written reference, the
stronger baseline. Takes well under a minute::

    .venv/bin/python benchmarks/bench_engine.py            # report
    .venv/bin/python benchmarks/bench_engine.py --check    # exit 1 if a target is missed
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time

import numba
import numpy as np

from stratagem.controller import ControllerDistribution
from stratagem.domains.dpomdp import load_dpomdp, problem_path
from stratagem.engine import simulate
from stratagem.engine.reference import reference_returns

PROBLEMS = ("dectiger", "recycling")
N_NODES = 3  # nodes per agent of every random controller
N_CONTROLLERS = 100  # joint controllers per engine call
N_EPISODES = 1000  # episodes per controller
HORIZON = 100  # primitive steps per episode
REPEATS = 3  # timed engine calls per thread count (the best is reported)
THREADS = (1, 2)  # numba thread counts to time
REF_CONTROLLERS = 5  # controllers the plain-Python reference runs
REF_EPISODES = 200  # episodes per controller for the reference
TARGET_STEPS = 100e6  # steps/s wanted from the engine with 2 threads (was 50 M)
TARGET_RATIO = 200.0  # engine (2 threads) / reference speed wanted
BUSY_LOAD = 0.5  # 1-minute load average above which the figures are flagged as disturbed


def cpu_model() -> str:
    """The CPU's model name, from /proc/cpuinfo where there is one."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def ctf_changes(items: list[str]) -> dict:
    """``--set FIELD=NUMBER ...`` of the capture-the-flag probes as ``CTFConfig`` changes,
    each number cast to the field's type (``ValueError`` or ``AttributeError`` if bad)."""
    from stratagem.domains.ctf import CTFConfig

    base = CTFConfig()
    return {k: type(getattr(base, k))(float(v)) for k, v in (i.split("=", 1) for i in items)}


def machine() -> str:
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (f"{platform.platform()} | CPU {cpu_model()} | {os.cpu_count()} CPUs ({usable} usable)"
            f" | Python {platform.python_version()} | numba {numba.__version__}"
            f" (max {numba.config.NUMBA_NUM_THREADS} threads) | numpy {np.__version__}"
            + (f" | load {os.getloadavg()[0]:.2f}" if hasattr(os, "getloadavg") else ""))


def report_end(missed: list[str]) -> None:
    """The closing lines of a benchmark: the targets it missed and the load at the end."""
    if missed:
        print("\nmissed targets: " + "; ".join(missed))
    warning = busy_warning()
    if warning:
        print(warning.replace("before starting", "at the end"))


def busy_warning() -> str:
    """A warning when other processes hold the CPUs (the figures would read low)."""
    if not hasattr(os, "getloadavg"):
        return ""
    load = os.getloadavg()[0]
    if load < BUSY_LOAD:
        return ""
    return (f"WARNING: load average {load:.2f} before starting: other processes are using the "
            f"CPUs, so the figures (the 2-thread ones most) may read low")


def fmt(rate: float) -> str:
    return f"{rate / 1e6:8.2f} M/s"


UNJITTED = """
import time, numpy as np, warnings
warnings.simplefilter("ignore")  # uint64 wrap-around warnings of the interpreted hash
from stratagem.controller import ControllerDistribution
from stratagem.domains.dpomdp import load_dpomdp, problem_path
from stratagem.engine import simulate
model = load_dpomdp(problem_path({name!r}))
domain = model.to_domain(horizon={horizon})
dist = ControllerDistribution.uniform(model.n_agents, {nodes}, domain.n_actions, domain.n_obs,
                                      action_mask=domain.action_mask(),
                                      obs_counts=domain.obs_counts())
batch = dist.sample(5, np.random.default_rng(0))
t0 = time.perf_counter()
steps = simulate(domain, batch, 20, seed=2).steps
print(steps / (time.perf_counter() - t0))
"""


def unjitted_rate(name: str) -> float | None:
    """Steps/s of the engine's own code with numba switched off (None if it fails)."""
    import subprocess

    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    code = UNJITTED.format(name=name, horizon=HORIZON, nodes=N_NODES)
    try:
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                             text=True, timeout=300, check=True)
        return float(out.stdout.strip().splitlines()[-1])
    except (subprocess.SubprocessError, ValueError, IndexError):
        return None


def bench_problem(name: str) -> dict:
    """Time the engine and the reference on one problem; return the figures."""
    t0 = time.perf_counter()
    model = load_dpomdp(problem_path(name))
    parse = time.perf_counter() - t0
    domain = model.to_domain(horizon=HORIZON)
    dist = ControllerDistribution.uniform(
        model.n_agents, N_NODES, domain.n_actions, domain.n_obs,
        action_mask=domain.action_mask(), obs_counts=domain.obs_counts(),
    )
    batch = dist.sample(N_CONTROLLERS, np.random.default_rng(0))
    t0 = time.perf_counter()
    simulate(domain, batch.slice(0, 2), 10, seed=1)  # compile, or load numba's cache
    first_call = time.perf_counter() - t0

    engine = {}
    cpu_rate = None
    result = None
    for threads in THREADS:
        if threads > numba.config.NUMBA_NUM_THREADS:
            continue
        numba.set_num_threads(threads)
        best = best_cpu = math.inf
        for _ in range(REPEATS):
            t0, c0 = time.perf_counter(), time.process_time()
            result = simulate(domain, batch, N_EPISODES, seed=2)
            best = min(best, time.perf_counter() - t0)
            best_cpu = min(best_cpu, time.process_time() - c0)
        engine[threads] = result.steps / best
        if threads == 1:
            cpu_rate = result.steps / best_cpu
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)

    t0 = time.perf_counter()
    ref_means, ref_se = [], []
    for i in range(REF_CONTROLLERS):
        returns = reference_returns(model, *batch.take(i), REF_EPISODES, HORIZON,
                                    domain.discount, seed=i)
        ref_means.append(sum(returns) / len(returns))
        ref_se.append(float(np.std(returns, ddof=1)) / math.sqrt(len(returns)))
    ref_rate = REF_CONTROLLERS * REF_EPISODES * HORIZON / (time.perf_counter() - t0)
    z = max(abs(ref_means[i] - result.mean[i]) / max(math.hypot(ref_se[i], result.stderr[i]),
                                                     1e-12)
            for i in range(REF_CONTROLLERS))
    return {"name": name, "parse": parse, "first_call": first_call, "engine": engine, "cpu_rate": cpu_rate,
            "reference": ref_rate,
            "z": z, "unjitted": unjitted_rate(name)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if a target is missed")
    args = parser.parse_args(argv)
    print("bench_engine: batch evaluator vs plain-Python reference")
    print(f"machine: {machine()}")
    warning = busy_warning()
    if warning:
        print(warning)
    print(f"engine: {N_CONTROLLERS} random {N_NODES}-node joint controllers x {N_EPISODES} "
          f"episodes x horizon {HORIZON}, best of {REPEATS}; reference: {REF_CONTROLLERS} x "
          f"{REF_EPISODES} episodes")
    missed = []
    for name in PROBLEMS:
        r = bench_problem(name)
        print(f"\n{name}  (parse {r['parse']:.2f} s; first call, compile or cache load: "
              f"{r['first_call']:.2f} s)")
        for threads, rate in r["engine"].items():
            target = ""
            if threads == 2:
                ok = rate >= TARGET_STEPS
                target = f"target >= {TARGET_STEPS / 1e6:.0f} M/s  {'ok' if ok else 'MISSED'}"
                if not ok:
                    missed.append(f"{name} engine {rate / 1e6:.1f} M steps/s < "
                                  f"{TARGET_STEPS / 1e6:.0f} M")
            if threads == 1 and r["cpu_rate"]:
                target = (f"(per second of CPU time: {fmt(r['cpu_rate'])}, the figure least "
                          f"disturbed by other processes)")
            print(f"  engine    {threads} thread{'s' if threads > 1 else ' '}  "
                  f"{fmt(rate)}   {target}")
        print(f"  reference 1 thread   {fmt(r['reference'])}")
        best_threads = max(r["engine"])
        ratio = r["engine"][best_threads] / r["reference"]
        ok = ratio >= TARGET_RATIO
        print(f"  ratio engine ({best_threads} threads) / reference  {ratio:8.1f}x   "
              f"target >= {TARGET_RATIO:.0f}x  {'ok' if ok else 'MISSED'}")
        if 1 in r["engine"]:
            print(f"  ratio per thread (engine 1 thread / reference)  "
                  f"{r['engine'][1] / r['reference']:8.1f}x")
        if r["unjitted"]:
            print(f"  the engine's code uncompiled (NUMBA_DISABLE_JIT=1)  {fmt(r['unjitted'])}   "
                  f"engine ({best_threads} threads) is "
                  f"{r['engine'][best_threads] / r['unjitted']:.0f}x that")
        print(f"  agreement engine vs reference on {REF_CONTROLLERS} controllers: "
              f"max |z| = {r['z']:.2f}")
        if not ok:
            missed.append(f"{name} ratio {ratio:.1f}x < {TARGET_RATIO:.0f}x")
    report_end(missed)
    return 1 if (args.check and missed) else 0


if __name__ == "__main__":
    sys.exit(main())
