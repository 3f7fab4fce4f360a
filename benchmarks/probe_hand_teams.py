"""Can any team beat a defence? Two hand-made teams against the tactics (the game, not the search)

    .venv/bin/python benchmarks/probe_hand_teams.py                       # today's game
    .venv/bin/python benchmarks/probe_hand_teams.py --set tag_cooldown=6 tag_range=1.0

``rush``: the enemy flag is put on one point (``flag_weights`` one-hot, for both teams) and
every robot moves to it, then back to the own front point in front of it, again and
again: the share of episodes in which our team carries the flag home, per point, says
whether a defence can be beaten where the flag is known (against E1 only, which has no
attacker to race). ``tour``: every robot visits the enemy points together (the front
row left to right, then the deeper points), and a robot that carries the flag (bit g)
heads home: its mean return against E1..E4 on the game's own flag draw says what
searching for the flag costs. A trained stratagem below these teams shows the search
short; these teams below zero show the game hard. Not part of ``make bench``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_engine import ctf_changes, machine  # noqa: E402

from stratagem.controller import Controller  # noqa: E402
from stratagem.domains import ctf  # noqa: E402
from stratagem.engine import simulate, trace  # noqa: E402
from stratagem.errors import ConfigError  # noqa: E402

TOUR = ("F1", "F2", "F3", "F4", "F5", "M2", "B3", "B2", "B1", "M1")
BACK = {"F1": "F1", "F2": "F2", "F3": "F3", "F4": "F4", "F5": "F5", "M1": "F1", "M2": "F5",
        "B1": "F1", "B2": "F3", "B3": "F5"}  # the own front point a rusher falls back to
SEED = 5  # episodes of a stream no reproduce number uses


def team(domain, actions: list[str], carrier_home: str | None = None) -> Controller:
    """Every robot cycles through ``actions``; with ``carrier_home``, a robot whose
    observation says it carries the flag goes there next (an extra node)."""
    names = domain.action_names[0]
    n, q = domain.n_agents, len(actions)
    action = np.array([[names.index(a) for a in actions]] * n, dtype=np.int64)
    nxt = np.tile(((np.arange(q) + 1) % q)[None, :, None], (n, 1, domain.n_obs)).astype(np.int64)
    if carrier_home is not None:
        action = np.concatenate([action, np.full((n, 1), names.index(carrier_home))], axis=1)
        nxt = np.concatenate([nxt, np.zeros((n, 1, domain.n_obs), dtype=np.int64)], axis=1)
        carrying = (np.arange(domain.n_obs) >> 6) & 1 == 1  # bit g
        nxt[:, :q, carrying] = q
    return Controller(action=action, next=nxt, start=np.zeros(n, dtype=np.int64),
                      agent_names=domain.agent_names, action_names=domain.action_names,
                      obs_names=domain.obs_names)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=2000, help="episodes per number")
    p.add_argument("--set", nargs="+", default=[], metavar="FIELD=VALUE",
                   help="CTFConfig fields to change, e.g. tag_cooldown=6 (numbers)")
    args = p.parse_args(argv)
    try:
        changes = ctf_changes(args.set)
        base = ctf.CTFConfig(**changes)
    except (ValueError, AttributeError, ConfigError) as exc:
        p.error(f"--set takes FIELD=NUMBER pairs of CTFConfig fields: {exc}")
    print(f"machine: {machine()}")
    print(f"{changes or 'default config'}; {args.episodes} episodes per number\n")
    labels = base.point_labels()
    cells = []
    for i, x in enumerate(labels):
        weights = tuple(1.0 if j == i else 0.0 for j in range(len(labels)))
        d = ctf.make_domain(ctf.CTFConfig(**{**changes, "flag_weights": weights}),
                            opponent="E1", horizon=base.horizon)
        c = team(d, [f"Move(r{x})", f"Move(b{BACK[x]})"])
        caps = [ctf.episode_outcome(d, trace(d, c, seed=SEED, episode=e).snapshots)
                ["blue_captured"] for e in range(min(args.episodes, 400))]
        mean = float(np.mean(simulate(d, c, args.episodes, seed=SEED).returns))
        cells.append(f"{x} {np.mean(caps):.2f} ({mean:+.0f})")
    print("rush against E1, flag at the point: captured share (mean return)")
    print("  " + "; ".join(cells))
    row = []
    for opp in ("E1", "E2", "E3", "E4"):
        d = ctf.make_domain(base, opponent=opp, horizon=base.horizon)
        c = team(d, [f"Move(r{x})" for x in TOUR], carrier_home="Move(bF3)")
        row.append(f"{opp} {float(np.mean(simulate(d, c, args.episodes, seed=SEED).returns)):+.1f}")
    print("tour together, mean return: " + "; ".join(row))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
