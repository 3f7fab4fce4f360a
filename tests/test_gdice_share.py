"""G-DICE's read update with evidence shared across observation rows (share_rows)."""

from __future__ import annotations

import numpy as np
import pytest

from stratagem import gdice
from stratagem.errors import ConfigError


def _example():
    """1 agent, 2 nodes, 3 real observations; elite A reads node 0 after observations 0
    and 1 (next node 1 both times), elite B after observation 0 (next node 0); nobody
    reads node 1. Every row of p is (0.5, 0.5)."""
    p = np.full((1, 2, 3, 2), 0.5)
    choices = np.zeros((2, 1, 2, 3), int)
    choices[0, 0, 0, :2] = 1
    read = np.zeros((2, 1, 2, 3), bool)
    read[0, 0, 0, :2] = True
    read[1, 0, 0, 0] = True
    return p, choices, read, np.ones((1, 3), bool)


def test_shared_rows_by_hand():
    """kappa 1: node 0's pooled choice m = (1/3, 2/3) from 3 reads; row 0 (2 reads,
    counts (1, 1)) -> (4/9, 5/9); row 1 (1 read, counts (0, 1)): r = (1/6, 5/6), w = 2/3
    -> (5/18, 13/18); row 2 (no read): w = 1/3 toward m -> (4/9, 5/9); node 1 stays p."""
    p, choices, read, real = _example()
    got = gdice.shared_read_frequency(p, choices, read, real, 1.0)
    np.testing.assert_allclose(got[0, 0], [[4 / 9, 5 / 9], [5 / 18, 13 / 18], [4 / 9, 5 / 9]])
    np.testing.assert_allclose(got[0, 1], p[0, 1])
    np.testing.assert_allclose(got.sum(-1), 1.0)


def test_no_sharing_is_the_read_update():
    p, choices, read, real = _example()
    rng = np.random.default_rng(3)
    p = rng.dirichlet(np.ones(2), size=(1, 2, 3))
    np.testing.assert_array_equal(gdice.shared_read_frequency(p, choices, read, real, 0.0),
                                  gdice.read_frequency(p, choices, read))


def test_more_sharing_pulls_an_unread_row_closer_to_its_node():
    p, choices, read, real = _example()
    m = np.array([1 / 3, 2 / 3])
    dist = [np.abs(gdice.shared_read_frequency(p, choices, read, real, k)[0, 0, 2] - m).sum()
            for k in (0.5, 1.0, 4.0, 50.0)]
    assert all(b < a for a, b in zip(dist, dist[1:], strict=False))


def test_padded_observations_do_not_share():
    p, choices, read, real = _example()
    real = np.array([[True, True, False]])  # observation 2 is padding
    read[1, 0, 0, 2] = True
    choices[1, 0, 0, 2] = 1
    got = gdice.shared_read_frequency(p, choices, read, real, 1.0)
    np.testing.assert_allclose(got[0, 0, 2], gdice.read_frequency(p, choices, read)[0, 0, 2])
    # the pooled choice is over the real rows only: (1, 2) / 3 as before
    np.testing.assert_allclose(got[0, 0, 0], [4 / 9, 5 / 9])


@pytest.mark.parametrize("changes, match", [
    ({"share_rows": -1.0}, "share_rows must be a finite number"),
    ({"share_rows": float("nan")}, "share_rows must be a finite number"),
    ({"share_rows": 2.0}, "share_rows needs update='read'"),
])
def test_bad_share_rows_is_refused(changes, match):
    with pytest.raises(ConfigError, match=match):
        gdice.GDiceConfig(**changes).validate()


def test_a_training_with_shared_rows_runs_and_differs():
    from conftest import load_problem
    from stratagem import training

    domain = load_problem("dectiger").to_domain(20, 0.9)
    base = gdice.GDiceConfig(n_nodes=3, iterations=6, n_samples=20, n_elites=4, n_episodes=20,
                             final_episodes=50, update="read", seed=2)
    plain = training.train(domain, base, polish=None)
    shared = training.train(domain, gdice.GDiceConfig(**{**base.to_dict(), "share_rows": 3.0}),
                            polish=None)
    assert not np.allclose(plain.state.dist.p_next, shared.state.dist.p_next)
