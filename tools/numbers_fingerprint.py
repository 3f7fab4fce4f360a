"""Fingerprints of the numbers a speed change must not move.

Prints one hash per item: simulations (tabular problems, common random numbers,
the stochastic kernel), exact values (finite and infinite horizon, repeated
controllers), G-DICE runs with Monte Carlo and exact scoring (with collapse
restarts, and with the entropy floor; the distribution, the best sample and the
whole metric history but its timings) and ``train``; capture the flag's kernels on
both games and an asymmetric one. Run it on two trees and compare::

    PYTHONPATH=old/src python tools/numbers_fingerprint.py > old.txt
    PYTHONPATH=new/src python tools/numbers_fingerprint.py > new.txt
    diff old.txt new.txt   # no output: the same numbers, to the bit

``--quick`` runs 8 G-DICE iterations instead of 40; ``--ctf`` only capture the flag's
kernels; ``--measure`` only its measurements that read the opponents' hidden state
(``domains.ctf.measure``: plain, fused and informed teams, traced); both flags, both.
"""

from __future__ import annotations

import hashlib
import json
import sys

import numpy as np

from stratagem import gdice
from stratagem.controller import Controller, ControllerDistribution, SampleBatch
from stratagem.domains.dpomdp import load_dpomdp, problem_path
from stratagem.engine import simulate, simulate_stochastic
from stratagem.engine.exact import exact_scorer, exact_values
from stratagem.training import mc_scorer, run_gdice, train

MAIN = ("dectiger", "recycling", "broadcastChannel")  # the problems: everything
OTHERS = ("prisoners", "2generals", "relay4", "GridSmall", "wirelessDelay", "Grid3x3corners",
          "Mars", "boxPushingUAI07", "dectiger_skewed")  # 1 to 256 states: simulation, exact


def digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def uniform(model, domain, nodes):
    return ControllerDistribution.uniform(model.n_agents, nodes, domain.n_actions, domain.n_obs,
                                          domain.action_mask(), domain.obs_counts())


def gdice_run(model, domain, scorer_kind, restart, iterations):
    cfg = gdice.GDiceConfig(n_nodes=3, n_samples=50, n_episodes=100, iterations=iterations,
                            seed=11, restart=restart, collapse_entropy=0.9, stall_iterations=2,
                            entropy_floor=0.0 if restart else 0.05)
    scorer = (mc_scorer(domain, cfg) if scorer_kind == "mc"
              else exact_scorer(model, domain.discount, domain.horizon))
    st = gdice.init(cfg, domain.n_agents, domain.n_actions, domain.n_obs, domain.action_mask(),
                    domain.obs_counts())
    st = run_gdice(scorer, st, cfg, progress=False)
    history = json.dumps([{k: v for k, v in r.items() if k != "seconds"} for r in st.history])
    return digest(st.dist.p_action, st.dist.p_next, st.dist.p_start, st.best_action,
                  st.best_next, st.best_start,
                  np.array([st.best_value, st.threshold, st.restarts]),
                  np.frombuffer(history.encode(), dtype=np.uint8))


def main() -> None:
    iterations = 8 if "--quick" in sys.argv else 40
    out = {}
    if "--ctf" in sys.argv or "--measure" in sys.argv:
        found = ctf_fingerprints() if "--ctf" in sys.argv else {}
        found.update(measure_fingerprints() if "--measure" in sys.argv else {})
        for key, value in found.items():
            print(f"{key:45s} {value}")
        return
    for name in MAIN:
        model = load_dpomdp(problem_path(name))
        d = model.to_domain(horizon=100)
        dist = uniform(model, d, 3)
        b = dist.sample(7, np.random.default_rng(1))
        r1 = simulate(d, b, 33, seed=3, iteration=5)
        r2 = simulate(d, b, 20, seed=4, crn=True)
        out[f"{name} sim"] = digest(r1.returns, r1.lengths, r2.returns, r2.lengths)
        out[f"{name} stoch"] = digest(simulate_stochastic(d, dist, 101, seed=2).returns)
        out[f"{name} exact"] = digest(exact_values(model, b, d.discount, 100),
                                      exact_values(model, b, 0.9, None))
        for kind in ("mc", "exact"):
            for restart in (True, False):
                out[f"{name} gdice {kind} restart={restart}"] = gdice_run(model, d, kind,
                                                                          restart, iterations)
        cfg = gdice.GDiceConfig(n_nodes=3, n_samples=20, n_episodes=20, iterations=5, seed=2,
                                final_episodes=200)
        res = train(d, cfg)
        out[f"{name} train"] = digest(res.controller.action, res.controller.next,
                                      res.controller.start, np.array([res.value, res.stderr]))
    pick = np.array([0, 1, 2, 0, 3, 4, 1, 5, 6, 7, 8, 9, 10, 11, 0])  # repeats: grouped values
    for name in OTHERS:
        model = load_dpomdp(problem_path(name))
        d = model.to_domain(horizon=30)
        for q in (2, 3):
            b = uniform(model, d, q).sample(12, np.random.default_rng(q))
            rep = SampleBatch(b.action[pick], b.next[pick], b.start[pick])
            r = simulate(d, b, 9, seed=3, iteration=5)
            out[f"{name} q={q} sim"] = digest(r.returns, r.lengths)
            out[f"{name} q={q} exact"] = digest(
                exact_values(model, rep, d.discount, 30), exact_values(model, rep, 0.9, None),
                exact_values(model, rep, 0.5, 7), exact_values(model, b.slice(0, 3), 0.95, None))
    out.update(ctf_fingerprints())
    for key, value in out.items():
        print(f"{key:45s} {value}")


def ctf_fingerprints() -> dict[str, str]:
    """Capture the flag: both games, every team tactic, a switching E(u), an asymmetric 2 v 3
    game; deterministic batches (with and without common random numbers), the stochastic
    kernel, the read counts and one recorded episode each."""
    from stratagem.adversary import SwitchingPrior
    from stratagem.domains import ctf
    from stratagem.engine import count_reads, trace

    out = {}
    u = SwitchingPrior(3, 4, 1.0, 14.0).draw(np.random.default_rng(5))
    games = {"v3": ctf.CTFConfig(), "v2": ctf.version2(),
             "v3 2v3": ctf.CTFConfig(n_blue=2, n_red=3, noise=0.05, tag_range=1.2)}
    for gname, cfg in games.items():
        domains = {e: ctf.make_domain(cfg, e) for e in ("E1", "E2", "E3", "E4")}
        if cfg.n_red == 3:
            domains["E(u)"] = ctf.make_domain(cfg, "E1", switching=u, initial_tactic=-1)
        for oname, d in domains.items():
            dist = ControllerDistribution.uniform(d.n_agents, 4, d.n_actions, d.n_obs,
                                                  d.action_mask(), d.obs_counts())
            b = dist.sample(6, np.random.default_rng(3))
            r1 = simulate(d, b, 41, seed=3, iteration=5)
            r2 = simulate(d, b, 30, seed=4, crn=True)
            reads = count_reads(d, b, 17, seed=6, iteration=2)
            tr = trace(d, Controller(action=b.action[0], next=b.next[0], start=b.start[0]),
                       seed=8, episode=3)
            out[f"ctf {gname} {oname} sim"] = digest(r1.returns, r1.lengths, r2.returns,
                                                     r2.lengths)
            out[f"ctf {gname} {oname} stoch"] = digest(
                simulate_stochastic(d, dist, 61, seed=2).returns)
            out[f"ctf {gname} {oname} reads+trace"] = digest(
                reads.entries, reads.reads, tr.snapshots, tr.actions, tr.nodes, tr.obs,
                tr.rewards)
    return out


def measure_fingerprints() -> dict[str, str]:
    """Capture the flag's measurements that read the opponents' hidden state
    (``domains.ctf.measure``): a plain and a fused controller, the informed team with its
    default, stay and random answers, traced and not, on both games and a 2 v 3 game, each
    against a switching E(u); every field of the result."""
    from dataclasses import fields

    from stratagem.adversary import SwitchingPrior
    from stratagem.domains import ctf
    from stratagem.domains.ctf import measure

    def whole(m) -> str:
        return digest(*[np.asarray(getattr(m, f.name)) for f in fields(m)
                        if getattr(m, f.name) is not None])

    out = {}
    u = SwitchingPrior(3, 4, 1.0, 3.0).draw(np.random.default_rng(7))
    games = {"v3": ctf.CTFConfig(), "v2": ctf.version2(),
             "v3 2v3": ctf.CTFConfig(n_blue=2, n_red=3, noise=0.05, tag_range=1.2)}
    for gname, cfg in games.items():
        d = ctf.make_domain(cfg, "E1", switching=u, initial_tactic=-1)
        dist = ControllerDistribution.uniform(d.n_agents, 3, d.n_actions, d.n_obs,
                                              d.action_mask(), d.obs_counts())
        b = dist.sample(4, np.random.default_rng(11))
        parts = [Controller(action=b.action[i], next=b.next[i], start=b.start[i])
                 for i in range(4)]
        rng = np.random.default_rng(13)
        action, nxt, owner, entry = measure.informed_tables(parts)
        cross = rng.random(nxt.shape) < 0.2  # some edges into other stratagems' nodes
        nxt = np.where(cross, rng.integers(0, nxt.shape[1], nxt.shape), nxt)
        fused = Controller(action=action, next=nxt, start=entry[1], node_owner=owner)
        out[f"measure {gname} plain"] = whole(measure.measure(d, parts[0], 37, 3, 5))
        out[f"measure {gname} plain trace"] = whole(measure.measure(d, parts[2], 23, 4, 1,
                                                                    trace=True))
        out[f"measure {gname} fused trace"] = whole(measure.measure(d, fused, 41, 5, 2,
                                                                    match=[3, 2, 1, 0],
                                                                    trace=True))
        # an answer toward stratagem t: -1 (its own edge) or one of t's three nodes
        pick = rng.integers(-1, 3, (d.n_agents, 12, 4))
        random_answers = np.where(pick < 0, -1, 3 * np.arange(4)[None, None, :] + pick)
        for aname, answers in (("start", None), ("stay", measure.stay_answers(parts)),
                               ("random", random_answers)):
            out[f"measure {gname} informed {aname}"] = whole(measure.measure_informed(
                d, parts, 43, 6, 3, answers=answers, trace=aname != "stay"))
    return out


if __name__ == "__main__":
    main()
