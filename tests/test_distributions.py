"""Sampled distributions against their expected moments (issue 15, class 2).

Shapes and row sums do not catch a prior that uses one row's parameters for every
row, or an update applied to one table of three: these tests use parameters that
differ from row to row and from table to table, and compare every row.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from stratagem import gdice
from stratagem.adversary import SwitchingPrior, stationary
from stratagem.controller import ControllerDistribution, SampleBatch, frequencies
from stratagem.errors import ConfigError


def tell(state, config, batch, values):
    """``gdice.tell``'s next state, whether it returns the state or (state, metrics)."""
    out = gdice.tell(state, config, batch, values)
    return out[0] if isinstance(out, tuple) else out


# --- pi(u): a Dirichlet per row --------------------------------------------------------

def test_prior_parameters_by_hand():
    p = SwitchingPrior(n_opponents=2, n_tactics=3, concentration=0.5, stay=3.0)
    assert p.alpha() == pytest.approx(np.array([[3.5, 0.5, 0.5], [0.5, 3.5, 0.5], [0.5, 0.5, 3.5]]))
    assert p.mean_stay_probability() == pytest.approx(3.5 / 4.5)
    assert SwitchingPrior(1, 4, 1.0, 14.0).mean_stay_probability() == pytest.approx(15 / 18)  # docstring
    assert SwitchingPrior(1, 4, 1.0, 8.0).mean_stay_probability() == pytest.approx(0.75)
    assert SwitchingPrior(1, 4, 2.0, 0.0).mean_stay_probability() == pytest.approx(0.25)
    assert SwitchingPrior(2, 1, 0.3, 5.0).mean_stay_probability() == 1.0  # one tactic: always kept


@pytest.mark.parametrize("n_opponents, n_tactics, concentration, stay",
                         [(2, 3, 0.5, 3.0), (3, 4, 2.0, 1.0), (1, 2, 1.0, 0.0)])
def test_every_row_of_u_has_its_dirichlet_mean_and_variance(n_opponents, n_tactics, concentration,
                                                            stay):
    prior = SwitchingPrior(n_opponents, n_tactics, concentration, stay)
    n = 3000
    us = np.stack(prior.draw_many(n, np.random.default_rng(11)))  # (n, K, S, S)
    assert us.shape == (n, n_opponents, n_tactics, n_tactics)
    assert np.all(us >= 0) and np.allclose(us.sum(-1), 1.0)
    a = prior.alpha()
    a0 = a.sum(-1, keepdims=True)
    mean = a / a0  # (S, S) expected row s
    var = a * (a0 - a) / (a0**2 * (a0 + 1))
    se = np.sqrt(var / n)
    for k in range(n_opponents):
        got = us[:, k].mean(0)
        assert np.all(np.abs(got - mean) < 5 * se + 1e-12), (k, got, mean)
        got_var = us[:, k].var(0, ddof=1)
        assert np.all(np.abs(got_var - var) < 0.15 * var + 1e-9), (k, got_var, var)
    # the opponents' weights are drawn independently of each other
    if n_opponents > 1:
        assert not np.allclose(us[:, 0], us[:, 1])
        corr = np.corrcoef(us[:, 0, 0, 0], us[:, 1, 0, 0])[0, 1]
        assert abs(corr) < 0.1


def test_draw_uses_the_given_generator_only():
    prior = SwitchingPrior(2, 3, 0.7, 2.0)
    one = prior.draw(np.random.default_rng(4))
    assert np.array_equal(one, prior.draw(np.random.default_rng(4)))
    assert not np.array_equal(one, prior.draw(np.random.default_rng(5)))
    many = prior.draw_many(3, np.random.default_rng(4))
    assert np.array_equal(many[0], one) and not np.array_equal(many[1], one)
    single = prior.draw_many(1, np.random.default_rng(4))
    assert len(single) == 1 and np.array_equal(single[0], one)


@pytest.mark.parametrize("changes, match", [
    ({"n_opponents": 0}, "^switching prior needs at least one opponent and one tactic$"),
    ({"n_tactics": 0}, "^switching prior needs at least one opponent and one tactic$"),
    ({"concentration": 0.0}, "concentration must be > 0, got 0.0"),
    ({"stay": -1.0}, "stay must be >= 0, got -1.0"),
])
def test_impossible_priors_are_refused(changes, match):
    prior = SwitchingPrior(**{"n_opponents": 2, "n_tactics": 3, **changes})
    with pytest.raises(ConfigError, match=match):
        prior.draw(np.random.default_rng(0))
    assert SwitchingPrior(1, 1, 0.1, 0.0).validate().n_tactics == 1  # the edges are fine
    with pytest.raises(ConfigError, match="at least one set of switching weights, got m = 0"):
        SwitchingPrior(1, 2).draw_many(0, np.random.default_rng(0))


def test_stationary_weights_never_switch():
    u = stationary(3, 4)
    assert u.shape == (3, 4, 4)
    for k in range(3):
        assert np.array_equal(u[k], np.eye(4))


# --- controller distributions: samples follow every row of every table ---------------------

def random_distribution(seed: int, k=2, q=3, a=4, o=3, learn_start=True) -> ControllerDistribution:
    """Rows that differ everywhere, some entries masked out."""
    rng = np.random.default_rng(seed)
    base = ControllerDistribution.uniform(k, q, a, o, action_mask=np.array([[1, 1, 1, 1], [1, 0, 1, 1]]),
                                          obs_counts=np.array([3, 2]), learn_start=learn_start)
    return ControllerDistribution(
        rng.dirichlet(np.full(a, 0.8), size=(k, q)), rng.dirichlet(np.full(q, 0.8), size=(k, q, o)),
        rng.dirichlet(np.full(q, 0.8), size=k), base.mask_action, base.mask_next, base.mask_start,
    ).normalised()


def test_samples_follow_every_row_of_all_three_tables():
    dist = random_distribution(3)
    n = 4000
    batch = dist.sample(n, np.random.default_rng(8))
    for table, p, size in [(batch.action, dist.p_action, 4), (batch.next, dist.p_next, 3),
                           (batch.start, dist.p_start, 3)]:
        f = frequencies(table, size)
        assert f.shape == p.shape
        se = np.sqrt(p * (1 - p) / n)
        assert np.all(np.abs(f - p) <= 5 * se + 1e-12)
        assert np.all(f[p == 0] == 0)  # masked entries are never drawn
    # rows are drawn independently: agent 0's and agent 1's start nodes are uncorrelated
    assert abs(np.corrcoef(batch.start[:, 0], batch.start[:, 1])[0, 1]) < 0.1


def test_frequencies_and_entropy_by_hand():
    tables = np.array([[0, 2], [2, 2], [1, 2], [0, 0]])  # 4 samples of 2 entries
    assert frequencies(tables, 3) == pytest.approx(np.array([[0.5, 0.25, 0.25], [0.25, 0.0, 0.75]]))
    p_action = np.array([[[0.5, 0.5], [1.0, 0.0]]])  # entropies log 2 and 0
    p_next = np.array([[[[0.25, 0.75], [0.5, 0.5]], [[1.0, 0.0], [1.0, 0.0]]]])
    ones = np.ones_like
    d = ControllerDistribution(p_action, p_next, np.array([[1.0, 0.0]]), ones(p_action, bool),
                               ones(p_next, bool), ones(p_next[..., 0, 0], bool))
    h_next = -(0.25 * math.log(0.25) + 0.75 * math.log(0.75)) + math.log(2)
    assert d.entropy() == pytest.approx(0.5 * (math.log(2) / 2 + h_next / 4))


# --- G-DICE's update, with the entropy floor, on all three tables --------------------------

def one_elite_batch(dist: ControllerDistribution, seed: int) -> tuple[SampleBatch, np.ndarray]:
    batch = dist.sample(6, np.random.default_rng(seed))
    values = np.array([3.0, -1.0, 7.0, 0.5, 2.0, -4.0])  # sample 2 is the one elite
    return batch, values


@pytest.mark.parametrize("alpha, floor", [(1.0, 0.2), (0.3, 0.1), (0.6, 0.0)])
def test_update_mixes_elites_and_the_uniform_floor_into_every_table(alpha, floor):
    dist = random_distribution(5)
    config = gdice.GDiceConfig(n_nodes=3, n_samples=6, n_elites=1, alpha=alpha, entropy_floor=floor,
                               learn_start=True)
    state = gdice.GDiceState(dist=dist)
    batch, values = one_elite_batch(dist, 9)
    new = tell(state, config, batch, values).dist
    elite = [t[2] for t in (batch.action, batch.next, batch.start)]
    for name, p, mask, chosen in [("p_action", dist.p_action, dist.mask_action, elite[0]),
                                  ("p_next", dist.p_next, dist.mask_next, elite[1]),
                                  ("p_start", dist.p_start, dist.mask_start, elite[2])]:
        size = p.shape[-1]
        onehot = np.eye(size)[chosen]
        uniform = mask / mask.sum(-1, keepdims=True)
        want = (1 - floor) * ((1 - alpha) * p + alpha * onehot) + floor * uniform
        want = np.where(mask, want, 0.0)
        want /= want.sum(-1, keepdims=True)
        got = getattr(new, name)
        assert got == pytest.approx(want, abs=1e-12), name
        if floor > 0:  # every allowed entry keeps at least its share of the floor
            assert np.all(got[mask] >= floor * uniform[mask] - 1e-12), name


def test_the_floor_keeps_the_start_row_alive_when_the_start_is_learnt():
    dist = ControllerDistribution.uniform(3, 4, 2, 2, learn_start=True)
    config = gdice.GDiceConfig(n_nodes=4, n_samples=6, n_elites=1, alpha=1.0, entropy_floor=0.4,
                               learn_start=True)
    batch, values = one_elite_batch(dist, 2)
    new = tell(gdice.GDiceState(dist=dist), config, batch, values).dist
    for p in (new.p_action, new.p_next, new.p_start):
        assert p.min() == pytest.approx(0.4 / p.shape[-1])
        assert p.max() == pytest.approx(0.6 + 0.4 / p.shape[-1])
