"""How reliable is the black-box search? C1 against E1 and its blind twin over G-DICE seeds.

    .venv/bin/python benchmarks/probe_search.py                       # seeds 0-9, racing polish
    .venv/bin/python benchmarks/probe_search.py --seeds 0 1 --polish race=false
    .venv/bin/python benchmarks/probe_search.py --iterations 40 --set carry_home=0
    .venv/bin/python benchmarks/probe_search.py --nodes 6 --no-blind --seeds 0 1 2
    .venv/bin/python benchmarks/probe_search.py --opponents E1 E2 E3 E4 --no-blind \
        --check-moves 20000 --check-sample 10                   # 40 trainings, 400 moves

For each G-DICE seed it trains, at the budget of ``ReproduceConfig().stratagem`` (or
``--iterations``) and with the polish given by ``--polish FIELD=VALUE`` changes of
``PolishConfig``, the observing stratagem C1 against E1 and its blind twin (every
observation 0, as reproduce's fitness control), then plays both on the same
``--episodes`` common-random-number validation episodes of the full game (a stream that
neither training nor reproduce uses). It prints per seed: both means, their paired
difference (the blind gap) with its standard error, and what the polish did; then the
min / median / max / s.d. of C1's validation value over the seeds, the share of trainings
whose polish accepted a move (in any climb, restarts included; the column "observing
climb" is the steps of C1's climb over every observation's row and whether its result
came from a restart), and, with ``--check-moves N``, every accepted move replayed
against the controller it replaced on N fresh paired episodes (a move is *worse* when
the difference is below 0 by more than 2 standard errors; ``--check-sample K`` replays a
uniform random sample of K of each training's accepted moves, so that the share of worse
moves is estimated, with its binomial interval, where replaying all would take hours).
``--opponents`` trains the stratagem of each tactic named (C_j against E_j; the blind
twin only for E1, as reproduce); the share of trainings whose polish *changed* the
controller (its final controller differs from G-DICE's) is printed beside the share that
accepted any move. Not part of ``make bench``: it measures the search, not speed.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_engine import machine  # noqa: E402

from stratagem import polish, training  # noqa: E402
from stratagem.controller import SampleBatch  # noqa: E402
from stratagem.domains.ctf import CTFConfig, make_domain  # noqa: E402
from stratagem.engine import simulate  # noqa: E402
from stratagem.experiments.paper import ReproduceConfig  # noqa: E402
from stratagem.training import train  # noqa: E402

VALIDATION_ITERATION = 11  # episodes no training, selection or reproduce stream uses
MOVE_CHECK_ITERATION = 2**29  # fresh streams (past training, below the polish) replaying moves


def _parse(pairs: list[str], cls, what: str, p: argparse.ArgumentParser) -> dict:
    out = {}
    names = {f.name: f for f in fields(cls)}
    for item in pairs:
        key, _, raw = item.partition("=")
        if key not in names:
            p.error(f"{what}: no field {key!r} (fields: {', '.join(names)})")
        default = getattr(cls(), key)
        if isinstance(default, bool):
            if raw.lower() not in ("true", "false", "1", "0"):
                p.error(f"{what} {key} takes true or false, got {raw!r}")
            out[key] = raw.lower() in ("true", "1")
        else:
            try:
                out[key] = type(default)(float(raw)) if isinstance(default, int) else float(raw)
            except ValueError:
                p.error(f"{what} {key} takes a number, got {raw!r}")
    return out


def _spy_changes(changed: list) -> None:
    """Record, per polish, whether its final controller differs from the one it started at."""
    original = training._climbs

    def climbs(start, *args, **kwargs):
        out = original(start, *args, **kwargs)
        changed.append(any(not np.array_equal(a, b) for a, b in zip(start, out["tables"],
                                                                     strict=True)))
        return out

    training._climbs = climbs


def _spy_moves(moves: list) -> None:
    """Record every accepted paired confirmation (candidate, incumbent, how it was played)."""
    original = polish._Paired.confirmed

    def confirmed(self, cand, inc):
        ok, a, b = original(self, cand, inc)
        if ok:
            moves.append((self.returns, cand, inc))
        return ok, a, b

    polish._Paired.confirmed = confirmed


def main(argv: list[str] | None = None) -> int:
    base = ReproduceConfig()
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", nargs="+", type=int, default=list(range(10)))
    p.add_argument("--iterations", type=int, default=base.stratagem.iterations)
    p.add_argument("--nodes", type=int, default=base.stratagem.n_nodes,
                   help="nodes per robot (default: reproduce's)")
    p.add_argument("--episodes", type=int, default=5000, help="validation episodes")
    p.add_argument("--polish", nargs="*", default=[], metavar="FIELD=VALUE")
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                   help="CTFConfig fields to change (carry_home=0: the version-2 game)")
    p.add_argument("--check-moves", type=int, default=0, metavar="N",
                   help="replay each accepted move on N fresh paired episodes (e.g. 20000)")
    p.add_argument("--check-sample", type=int, default=0, metavar="K",
                   help="replay a random sample of K accepted moves per training (0: all)")
    p.add_argument("--opponents", nargs="+", default=["E1"],
                   help="train C_j against each E_j named (default E1)")
    p.add_argument("--no-blind", action="store_true", help="no blind twin")
    args = p.parse_args(argv)
    pconfig = replace(polish.DEFAULT, **_parse(args.polish, polish.PolishConfig, "--polish", p))
    game = CTFConfig(**{**_parse(args.set, CTFConfig, "--set", p),
                        "n_blue": base.team_size, "n_red": base.team_size})
    cfg = replace(base.stratagem, iterations=args.iterations, n_nodes=args.nodes,
                  tied_iterations=min(base.stratagem.tied_iterations, args.iterations))
    print(f"machine: {machine()}")
    kind = "carry-home" if game.carry_home else "version-2"
    print(f"C_j vs E_j for {' '.join(args.opponents)}, {kind} game, G-DICE "
          f"{cfg.n_nodes} nodes x {cfg.iterations} iterations x {cfg.n_samples} samples x "
          f"{cfg.n_episodes} episodes; polish {args.polish or 'default'}; "
          f"{args.episodes} validation episodes\n")
    blind = make_domain(game, "E1", horizon=base.horizon, blind=True)
    moves: list = []
    _spy_moves(moves)
    changed: list = []
    _spy_changes(changed)
    print("| tactic | seed | C_j | blind twin | C_j - blind | accepted moves (C_j / blind) | "
          "polish changed C_j | C_j's observing climb: steps | s |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows, checked, picked = [], [], []
    sampler = np.random.default_rng(2026)
    for opponent, seed in [(o, s) for o in args.opponents for s in args.seeds]:
        full = make_domain(game, opponent, horizon=base.horizon)
        t = time.perf_counter()
        first = len(moves)
        c1 = train(full, replace(cfg, seed=seed), polish=pconfig)
        c1_moves = len(moves) - first
        c1_changed = changed[-1]
        own = list(range(first, len(moves)))
        if args.check_sample and len(own) > args.check_sample:
            own = sorted(sampler.choice(own, size=args.check_sample, replace=False).tolist())
        picked += own
        second = (c1.polish or {}).get("second_phase", {})
        r1 = simulate(full, c1.controller, args.episodes, seed=10_000 + seed,
                      iteration=VALIDATION_ITERATION, crn=True).returns[0]
        if args.no_blind or opponent != "E1":
            rb, b_steps = np.full_like(r1, np.nan), "-"
        else:
            first = len(moves)
            b = train(blind, replace(cfg, seed=seed), polish=pconfig).controller
            b_steps = len(moves) - first
            nxt = np.repeat(b.next[:, :, :1], b.next.shape[2], axis=2)
            rb = simulate(full, SampleBatch(b.action[None], nxt[None], b.start[None]),
                          args.episodes, seed=10_000 + seed, iteration=VALIDATION_ITERATION,
                          crn=True).returns[0]
        d = r1 - rb
        rows.append((r1.mean(), rb.mean(), d.mean(), d.std(ddof=1) / np.sqrt(d.size),
                     c1_moves, c1_changed, opponent))
        print(f"| {opponent} | {seed} | {r1.mean():.1f} | {rb.mean():.1f} | {d.mean():+.1f} ± "
              f"{rows[-1][3]:.1f} | {c1_moves} / {b_steps} | {'yes' if c1_changed else 'no'} | "
              f"{second.get('steps', '-')}"
              f"{' (restart)' if second.get('from_restart') else ''} | "
              f"{time.perf_counter() - t:.0f} |", flush=True)
    print()
    for opponent in args.opponents:
        v = [r[0] for r in rows if r[6] == opponent]
        print(f"C_j vs {opponent}: validation value over {len(v)} seeds: min {min(v):.1f}, "
              f"median {statistics.median(v):.1f}, max {max(v):.1f}, s.d. "
              f"{statistics.stdev(v) if len(v) > 1 else float('nan'):.1f}")
    e1 = [r for r in rows if r[6] == "E1"]
    if not args.no_blind and e1:
        held = sum(r[2] > 5 * r[3] for r in e1)
        print(f"blind gap > 5 s.e. at {held} of {len(e1)} seeds; mean gap "
              f"{np.mean([r[2] for r in e1]):+.1f}")
    print(f"trainings whose polish accepted a move: {sum(r[4] > 0 for r in rows)} of "
          f"{len(rows)}; whose polish changed the controller: {sum(r[5] for r in rows)} of "
          f"{len(rows)}")
    if args.check_moves:
        for k in picked:
            returns, cand, inc = moves[k]
            both = SampleBatch(np.stack([cand[0], inc[0]]), np.stack([cand[1], inc[1]]),
                               np.stack([cand[2], inc[2]]))
            r = returns(both, MOVE_CHECK_ITERATION + k, args.check_moves)
            dd = r[0] - r[1]
            checked.append((dd.mean(), dd.std(ddof=1) / np.sqrt(dd.size)))
        worse = sum(m < -2 * se for m, se in checked)
        n = len(checked)
        lo, hi = (stats.binomtest(worse, n).proportion_ci(0.95) if n else (math.nan, math.nan))
        print(f"accepted moves replayed on {args.check_moves} fresh episodes: {n} of "
              f"{len(moves)} accepted, worse by > 2 s.e.: {worse} ({worse / max(n, 1):.1%}, "
              f"95% interval [{lo:.1%}, {hi:.1%}]); better by > 2 s.e.: "
              f"{sum(m > 2 * se for m, se in checked)}; mean gain "
              f"{np.mean([m for m, _ in checked]) if checked else float('nan'):+.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
