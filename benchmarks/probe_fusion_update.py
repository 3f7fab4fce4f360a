"""Fusion with other G-DICE settings: value and detection against a reproduce run's own C(w).

    .venv/bin/python benchmarks/probe_fusion_update.py RUN_DIR '{"update": "read", "share_rows": 2}' [SEED]

RUN_DIR is a full ``stratagem reproduce --seed 1`` run directory (the master seed is fixed
at 1 below; change ``ReproduceConfig(seed=1)`` for another). The script fuses that run's
chosen stratagems against its known u with reproduce's fusion settings changed by the
JSON object, at fusion seed SEED (default 0), then plays the run's own C(w) of that seed
and the new one on the same 20000 episodes: their paired difference, and each one's
detection share against its placebo. Not part of ``make bench``: it measures the search.
"""
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from stratagem.controller_io import load_controller
from stratagem.domains.ctf.detection import detection
from stratagem.domains.ctf.measure import measure
from stratagem.experiments.config import ReproduceConfig
from stratagem.experiments.paper import _domains
from stratagem.fusion import fuse

EPISODES = 20000


def main(argv: list[str]) -> int:
    run, variant = Path(argv[0]), json.loads(argv[1])
    seed = int(argv[2]) if len(argv) > 2 else 0
    cfg = ReproduceConfig(seed=1)
    _, known_domain, _, _, weights = _domains(cfg)
    assert np.allclose(np.load(run / "switching_weights.npz")["known"], weights[0]), \
        "the run's known u is not master seed 1's"
    stratagems = []
    for j in range(4):
        d = run / "stratagems" / f"C{j + 1}"
        chosen = json.loads((d / "selection.json").read_text())["chosen"]
        stratagems.append(load_controller(d / chosen / "controller.json"))
    base = load_controller(run / "fusion" / "known" / f"seed{seed}" / "controller.json")
    t = time.perf_counter()
    res = fuse(stratagems, [known_domain], replace(cfg.fusion, seed=seed, **variant),
               names=["C1", "C2", "C3", "C4"], switch_prior=cfg.switch_prior)
    print(f"variant {variant}: trained in {time.perf_counter() - t:.0f} s, value {res.value:.1f}")
    mb = measure(known_domain, base, EPISODES, seed=123, iteration=7, trace=True)
    mv = measure(known_domain, res.controller, EPISODES, seed=123, iteration=7, trace=True)
    d = mv.returns - mb.returns
    print(f"value on {EPISODES} common episodes: base {mb.returns.mean():.1f}, variant "
          f"{mv.returns.mean():.1f}, variant - base {d.mean():+.1f} ± "
          f"{d.std(ddof=1) / np.sqrt(EPISODES):.1f}")
    for name, m in (("base", mb), ("variant", mv)):
        det = detection(m)
        print(f"{name}: detection share {det.share:.3f} placebo {det.placebo_share:.3f} "
              f"difference {det.difference:+.4f} ± {det.se:.4f} (pairs {det.pairs}, never "
              f"{det.never_fraction:.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
