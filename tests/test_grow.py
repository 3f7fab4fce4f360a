"""Larger never worse: a smaller controller embedded plays exactly as before, and a
training that gets it as its incumbent ends at least as high (exact scores)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import load_problem
from stratagem import gdice, polish, training
from stratagem.engine.exact import exact_value
from stratagem.errors import ConfigError

DISCOUNT, HORIZON = 0.9, 30


@pytest.mark.parametrize("problem, nodes", [("dectiger_skewed", 2), ("broadcastChannel", 3),
                                            ("recycling", 1)])
def test_an_embedded_controller_has_the_value_of_the_original(problem, nodes):
    model = load_problem(problem)
    domain = model.to_domain(HORIZON, DISCOUNT)
    space = polish.Space.uniform(model.n_agents, nodes, max(model.n_actions), domain.n_obs,
                                 action_mask=domain.action_mask(),
                                 obs_counts=domain.obs_counts(), learn_start=True)
    for seed in range(4):
        small = space.random(np.random.default_rng(seed))
        want = exact_value(model, small, DISCOUNT, HORIZON)
        for n in (nodes, nodes + 1, nodes + 3):
            big = training.embed(small, n)
            assert big.action.shape == (1, model.n_agents, n)
            assert exact_value(model, big.take(0), DISCOUNT, HORIZON) == pytest.approx(
                want, abs=1e-9)
            # the start and the original nodes are as given
            np.testing.assert_array_equal(big.start[0], small[2])
            np.testing.assert_array_equal(big.next[0, :, :nodes], small[1])


def test_embed_refuses_what_does_not_fit():
    tables = (np.zeros((2, 3), int), np.zeros((2, 3, 2), int), np.zeros(2, int))
    with pytest.raises(ConfigError, match="3-node controller does not fit in 2 nodes"):
        training.embed(tables, 2)
    with pytest.raises(ConfigError, match="not one controller"):
        training.embed((tables[0], tables[1][:1], tables[2]), 4)


@pytest.mark.parametrize("problem, seed", [("dectiger", 0), ("dectiger_skewed", 3),
                                           ("recycling", 4), ("broadcastChannel", 1)])
def test_more_nodes_never_end_below_fewer(problem, seed):
    """A short G-DICE per size, polish off so that only the incumbent guards the order.
    Alone, these seeds end lower with more nodes (exact values, 1 / 2 / 3 nodes):
    dectiger -19.15 / -99.15 / -19.15, dectiger_skewed -19.15 / -19.15 / -102.07,
    recycling 12.65 / 21.65 / 20.05."""
    model = load_problem(problem)
    domain = model.to_domain(HORIZON, DISCOUNT)
    config = gdice.GDiceConfig(iterations=4, n_samples=20, n_elites=3, n_episodes=20,
                               final_episodes=50, seed=seed)
    results = training.train_sizes(domain, config, [1, 2, 3], polish=None)
    values = [exact_value(model, r.controller.batch().take(0), DISCOUNT, HORIZON)
              for r in results]
    assert [r.controller.n_nodes for r in results] == [1, 2, 3]
    assert all(b >= a - 1e-9 for a, b in zip(values, values[1:], strict=False))
    chosen = [r.controller.meta["selected"] for r in results[1:]]
    assert all(c in ("best-sample", "distribution-mode", "incumbent") for c in chosen)


def test_train_sizes_refuses_sizes_that_do_not_grow():
    domain = load_problem("dectiger").to_domain(HORIZON, DISCOUNT)
    for sizes in ([], [2, 2], [3, 2], [0, 1]):
        with pytest.raises(ConfigError, match="increasing node counts"):
            training.train_sizes(domain, gdice.GDiceConfig(), sizes)
