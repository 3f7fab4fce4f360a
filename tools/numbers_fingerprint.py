"""Fingerprints of the numbers a speed change must not move (issue 14).

Prints one hash per item: simulations (tabular problems, common random numbers,
the stochastic kernel), exact values (finite and infinite horizon, repeated
controllers), G-DICE runs with Monte Carlo and exact scoring (with collapse
restarts, and with the entropy floor; the distribution, the best sample and the
whole metric history but its timings) and ``train``. Run it on two trees and
compare::

    PYTHONPATH=old/src python tools/numbers_fingerprint.py > old.txt
    PYTHONPATH=new/src python tools/numbers_fingerprint.py > new.txt
    diff old.txt new.txt   # no output: the same numbers, to the bit

``--quick`` runs 8 G-DICE iterations instead of 40.
"""

from __future__ import annotations

import hashlib
import json
import sys

import numpy as np

from stratagem import gdice
from stratagem.controller import ControllerDistribution, SampleBatch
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
    for key, value in out.items():
        print(f"{key:45s} {value}")


if __name__ == "__main__":
    main()
