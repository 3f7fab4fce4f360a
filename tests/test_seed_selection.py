"""reproduce keeps the training seed that does best on common validation episodes."""

from __future__ import annotations

import json

import numpy as np

from conftest import load_problem
from stratagem.controller import Controller
from stratagem.controller_io import save_controller
from stratagem.engine import simulate
from stratagem.engine.rng import Stream
from stratagem.experiments.paper import ReproduceConfig, _train_seeds


def _controller(action: int, n_obs: int = 2) -> Controller:
    """Dec-Tiger, one node: both agents repeat one action."""
    return Controller(np.full((2, 1), action, np.int64), np.zeros((2, 1, n_obs), np.int64),
                      np.zeros(2, np.int64))


def test_the_seed_kept_is_the_best_on_common_validation_episodes_not_its_own_value(tmp_path):
    domain = load_problem("dectiger").to_domain(10, 0.9)
    # listen (-2 a step) is far better than opening a door blindly (-50 on average);
    # the runs' own values say the opposite, as a lucky fresh stream could
    stored = {0: (1, 100.0), 1: (0, -40.0), 2: (2, 90.0)}  # seed: (action, its own value)
    for s, (action, value) in stored.items():
        d = tmp_path / f"seed{s}"
        d.mkdir()
        save_controller(d / "controller.json", _controller(action))
        (d / "result.json").write_text(json.dumps({"value": value}))
        (d / "metrics.jsonl").write_text(json.dumps({"elite_mean": value}) + "\n")

    def never(*args):
        raise AssertionError("a finished seed is not trained again")

    config = ReproduceConfig(seeds=3, select_episodes=300, seed=4)
    best, curves = _train_seeds("test", tmp_path, config, never, False, [domain, domain])
    assert best.action[0, 0] == 0 and curves == [[100.0], [-40.0], [90.0]]
    sel = json.loads((tmp_path / "selection.json").read_text())
    assert sel["chosen"] == "seed1" and sel["episodes_per_domain"] == 150
    want = [float(simulate(domain, _controller(a), 150, seed=4, iteration=int(Stream.VALIDATE),
                           crn=True).returns[0].mean()) for a, _ in stored.values()]
    np.testing.assert_allclose(sel["values"], want)
