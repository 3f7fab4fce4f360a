"""One table of random-stream purposes (``engine.rng.Stream``): paths that should see
the same episodes see them. ``render --episode N`` draws the episode that ``evaluate``
(and every evaluate-matrix cell) counted as episode N."""

from __future__ import annotations

import json

import numpy as np
import pytest

import stratagem
from stratagem import cli
from stratagem.controller_io import save_controller
from stratagem.domains import ctf
from stratagem.engine import trace
from stratagem.engine.rng import Draw, Stream


def test_every_purpose_has_its_own_stream():
    assert len({int(s) for s in Stream}) == len(Stream)
    assert len({int(d) for d in Draw}) == len(Draw)
    assert min(Stream) > 2**30  # far above any G-DICE training iteration


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    # E2's attacker carries our flag home in some games, so the episodes differ (against E1's
    # three defenders a sweep that never carries the flag home scores the same every time)
    domain = stratagem.ctf_domain(opponent="E2")
    path = tmp_path_factory.mktemp("streams") / "sweep.json"
    save_controller(path, ctf.scripted_controller(domain, "sweep"))
    return domain, path


def test_render_draws_the_episode_evaluate_counted(sweep, tmp_path, capsys):
    domain, path = sweep
    returns = stratagem.evaluate(domain, path, episodes=12, seed=5).returns[0]
    assert np.unique(returns).size > 1  # the episodes differ, so the index matters
    for n in (0, 7):
        code = cli.main(["render", str(path), "--opponent", "E2", "--seed", "5", "--episode",
                         str(n), "--out", str(tmp_path / f"e{n}.png"), "--json"])
        out, err = capsys.readouterr()
        assert code == 0, err
        assert json.loads(out)["return"] == pytest.approx(returns[n])


def test_api_render_traces_the_evaluation_stream(sweep):
    domain, path = sweep
    c = stratagem.load_controller(path)
    returns = stratagem.evaluate(domain, c, episodes=4, seed=2).returns[0]
    rec = trace(domain, c, seed=2, episode=3, iteration=Stream.EVALUATE)
    assert rec.total == pytest.approx(returns[3])
