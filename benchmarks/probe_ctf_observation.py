"""What is each observation bit worth to a stratagem? (the blind-gap diagnosis)

    .venv/bin/python benchmarks/probe_ctf_observation.py                  # C1 vs E1, reproduce's budget
    .venv/bin/python benchmarks/probe_ctf_observation.py --bits "" ag abcdg abcdefg --seeds 0 1
    .venv/bin/python benchmarks/probe_ctf_observation.py --opponent E2 --iterations 60
    .venv/bin/python benchmarks/probe_ctf_observation.py --bits "" abcdef --set tag_range=1.0 noise=0.05

For each set of observation bits (``make_domain(observed_bits=...)``: the robots see only
those bits, the rest read 0; ``""`` is reproduce's blind twin, ``abcdefg`` the normal
stratagem; the version-2 game, ``--set carry_home=0``, has no bit g) it trains a
stratagem against one opponent with G-DICE at the budget of
``ReproduceConfig().stratagem`` (one training seed per row, no polish), evaluates it on
the same ``--episodes`` common-random-number episodes of the full game, and prints each
one's mean and its paired difference with the first set (± one standard error).

A controller that sees fewer bits is a controller of the full game whose next node does
not depend on the others, so with a perfect optimiser every row is at least the first
(blind) one's. Two things can then make the normal stratagem lose to the blind one: the
bits are worth little in this game (rows with few bits reach the blind value), or G-DICE
does not find what they are worth over 64 noisy observations (rows with few bits beat
the full one). Not part of ``make bench``: it measures the domain, not speed.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_engine import ctf_changes, machine  # noqa: E402

from stratagem.domains.ctf import CTFConfig, make_domain  # noqa: E402
from stratagem.domains.ctf.configfile import load_domain_config  # noqa: E402
from stratagem.engine import simulate  # noqa: E402
from stratagem.errors import ConfigError  # noqa: E402
from stratagem.experiments.paper import ReproduceConfig  # noqa: E402
from stratagem.training import train  # noqa: E402

EVAL_ITERATION = 7  # evaluation stream (distinct from G-DICE's, selection's and final's)


def main(argv: list[str] | None = None) -> int:
    base = ReproduceConfig()
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bits", nargs="+", default=["", "ag", "abcdg", "abcdefg"],
                   help="observation bit sets, the first is the reference (default: '' ag abcdg "
                        "abcdefg; the version-2 game has no g)")
    p.add_argument("--opponent", default="E1", help="team tactic to train against (default E1)")
    p.add_argument("--seeds", nargs="+", type=int, default=[0], help="G-DICE seeds (default 0)")
    p.add_argument("--iterations", type=int, default=base.stratagem.iterations)
    p.add_argument("--nodes", type=int, default=base.stratagem.n_nodes,
                   help="controller nodes per robot (default: reproduce's)")
    p.add_argument("--episodes", type=int, default=5000, help="evaluation episodes per row")
    p.add_argument("--config", metavar="FILE.toml",
                   help="a domain config file: its game, tactics and team tactics (with "
                        "--bits abcdefg or the blind '' only)")
    p.add_argument("--set", nargs="+", default=[], metavar="FIELD=VALUE",
                   help="CTFConfig fields to change, e.g. tag_range=1.0 noise=0.05 (numbers)")
    args = p.parse_args(argv)
    try:
        changes = ctf_changes(args.set)
    except (ValueError, AttributeError) as exc:
        p.error(f"--set takes FIELD=NUMBER pairs of CTFConfig fields: {exc}")
    print(f"machine: {machine()}")
    spec = None
    try:
        ctf = CTFConfig(n_blue=base.team_size, n_red=base.team_size, **changes)
        if args.config:
            spec = load_domain_config(args.config).resize(base.team_size, base.horizon)
            spec = replace(spec, ctf=replace(spec.ctf, **changes))
            if any(bits not in ("", "abcdefg") for bits in args.bits):
                raise ConfigError("--config takes --bits abcdefg or '' (blind) only")
            spec.opponent(args.opponent)  # a name the file knows
    except ConfigError as exc:
        p.error(str(exc))
    cfg = replace(base.stratagem, iterations=args.iterations, n_nodes=args.nodes)
    print(f"{args.opponent}, {args.config or ''} {changes or 'default config'}, G-DICE {cfg.n_nodes} nodes, "
          f"{cfg.iterations} iterations x "
          f"{cfg.n_samples} samples x {cfg.n_episodes} episodes, crn={cfg.crn}; "
          f"{args.episodes} evaluation episodes\n")
    print("| seed | bits seen | mean | minus the first row | training s |")
    print("|---|---|---|---|---|")
    for seed in args.seeds:
        first = None
        for bits in args.bits:
            d = (spec.opponent(args.opponent, blind=not bits) if spec is not None else
                 make_domain(ctf, args.opponent, horizon=base.horizon, observed_bits=bits))
            t = time.perf_counter()
            c = train(d, replace(cfg, seed=seed), polish=None).controller
            seconds = time.perf_counter() - t
            # played in the game with those bits only: the same as the tied controller in
            # the full game (its next node ignores the other bits)
            r = simulate(d, c, args.episodes, seed=10_000 + seed, iteration=EVAL_ITERATION,
                         crn=True).returns[0]
            if first is None:
                first, diff = r, "-"
            else:
                dd = r - first
                diff = f"{dd.mean():+.1f} ± {dd.std(ddof=1) / np.sqrt(dd.size):.1f}"
            print(f"| {seed} | {bits or '(blind)'} | {r.mean():.1f} | {diff} | {seconds:.0f} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
