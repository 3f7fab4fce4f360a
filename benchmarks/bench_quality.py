"""Controller quality on the shipped problems: G-DICE alone, G-DICE + polish, polish from
random starts with the same number of evaluations, and the MDP upper bound.

For every shipped problem and node count, one ``training.train`` run (G-DICE
with the Monte Carlo scorer, then the default polish) gives G-DICE's value
(the polish's ``value_before``) and the polished value; values are exact
(``engine.exact``) at the run's discount and horizon where exact evaluation
fits, else Monte Carlo on fresh episodes (marked ``~``). "random polish" climbs
from uniform random controllers with as many controller evaluations as G-DICE
and its polish used together (a G-DICE evaluation is one sample on
``--episodes`` episodes; an exact polish evaluation one exact value). Prints
the machine and a Markdown table; rows not started within ``--max-seconds`` are listed
as not run (``run_all.py`` gives each script 600 s). Usage::

    .venv/bin/python benchmarks/bench_quality.py                 # small budget, 1-3 nodes
    .venv/bin/python benchmarks/bench_quality.py --nodes 1 2 3 4 5 --iterations 150 \\
        --samples 60 --episodes 200 --elites 6                    # the issue's budget
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from stratagem import gdice, polish, training
from stratagem.domains.dpomdp import load_dpomdp, problem_path
from stratagem.engine import FINAL_ITERATION, simulate
from stratagem.engine.exact import exact_scorer, exact_value
from stratagem.errors import ValidationError
from stratagem.upper_bound import mdp_upper_bound

PROBLEMS = ["2generals", "broadcastChannel", "dectiger", "dectiger_skewed", "GridSmall", "mabc",
            "prisoners", "recycling", "relay4", "wirelessDelay", "wirelessWithOverhead",
            "boxPushingUAI07", "Grid3x3corners", "Mars"]


def value_of(model, domain, tables) -> tuple[float, bool]:
    """Exact value where it fits, else a Monte Carlo mean on fresh episodes."""
    try:
        return exact_value(model, tables, domain.discount, domain.horizon), True
    except ValidationError:
        a, n, s = tables
        from stratagem.controller import SampleBatch

        r = simulate(domain, SampleBatch(a[None], n[None], s[None]), 2000,
                     iteration=FINAL_ITERATION)
        return float(r.mean[0]), False


def fmt(v: float, exact: bool) -> str:
    return f"{v:.3f}" if exact else f"~{v:.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", nargs="*", default=PROBLEMS)
    parser.add_argument("--nodes", nargs="*", type=int, default=[1, 2, 3])
    parser.add_argument("--iterations", type=int, default=30)
    parser.add_argument("--samples", type=int, default=40)
    parser.add_argument("--elites", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--horizon", type=int, default=100)
    parser.add_argument("--discount", type=float, default=0.9)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-seconds", type=float, default=400.0,
                        help="stop starting new rows after this many seconds")
    parser.add_argument("--no-restart", action="store_true", help="G-DICE without restarts")
    parser.add_argument("--grow", action="store_true",
                        help="each node count starts from the previous one's result "
                             "(training.train(incumbent=...)): more nodes never end below")
    args = parser.parse_args()
    print(f"machine: {platform.machine()} {platform.processor() or ''} {os.cpu_count()} cores, "
          f"python {platform.python_version()}")
    print(f"G-DICE: {args.iterations} iterations x {args.samples} samples x {args.episodes} "
          f"episodes, {args.elites} elites, restart={not args.no_restart}; horizon "
          f"{args.horizon}, discount {args.discount}; grow={args.grow}; polish: {polish.DEFAULT}")
    print()
    print("| problem | nodes | G-DICE | G-DICE + polish | random polish (same evals) | "
          "MDP bound | s G-DICE | s polish | s random |")
    print("|---|---|---|---|---|---|---|---|---|")
    t_all = time.perf_counter()
    skipped = []
    for name in args.problems:
        model = load_dpomdp(problem_path(name))
        domain = model.to_domain(args.horizon, args.discount)
        bound = mdp_upper_bound(model, args.discount, args.horizon)
        previous = None  # the last node count's controller (--grow)
        for q in args.nodes:
            if time.perf_counter() - t_all > args.max_seconds:
                skipped.append(f"{name}/{q}")
                continue
            config = gdice.GDiceConfig(n_nodes=q, iterations=args.iterations,
                                       n_samples=args.samples, n_elites=args.elites,
                                       n_episodes=args.episodes, final_episodes=500,
                                       seed=args.seed, restart=not args.no_restart)
            try:
                gdice.check_table_size(config, domain.n_agents, domain.n_actions, domain.n_obs)
            except Exception:
                skipped.append(f"{name}/{q}")
                continue
            result = training.train(domain, config, incumbent=previous if args.grow else None)
            previous = result.controller
            p = result.polish
            after, exact = value_of(model, domain, tuple(
                np.asarray(t) for t in (result.controller.action, result.controller.next,
                                        result.controller.start)))
            before = p["value_before"] if p["scored"] == "exact" else float("nan")
            evals = config.iterations * config.n_samples + p["evaluations"]
            t0 = time.perf_counter()
            rand_txt = "-"
            if p["scored"] == "exact":
                space = polish.Space.uniform(domain.n_agents, q, domain.n_actions, domain.n_obs,
                                             domain.action_mask(), domain.obs_counts())
                rnd = polish.polish(
                    space.random(np.random.default_rng(args.seed)), space,
                    polish.PolishConfig(restarts=10**6, kick=0, max_evaluations=evals,
                                        seed=args.seed),
                    scorer=exact_scorer(model, args.discount, args.horizon))
                rand_txt = fmt(rnd.value, True)
            t_rand = time.perf_counter() - t0
            before_txt = fmt(before, True) if p["scored"] == "exact" else "(mc polish)"
            print(f"| {name} | {q} | {before_txt} | {fmt(after, exact)} | {rand_txt} | "
                  f"{bound:.3f} | {result.seconds:.1f} | {p['seconds']:.1f} | {t_rand:.1f} |",
                  flush=True)
    if skipped:
        print(f"\nnot run (time limit --max-seconds or table size): {', '.join(skipped)}")
    print(f"\ntotal {time.perf_counter() - t_all:.0f} s")


if __name__ == "__main__":
    main()
