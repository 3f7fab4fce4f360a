"""The compiled G-DICE table work (``stratagem.tables``, issue 14) gives the numbers of the
numpy code it replaced, to the bit: the draws of ``ask``, the update of ``tell`` (with and
without the entropy floor), the entropy and its share of the uniform's."""

from __future__ import annotations

import numpy as np
import pytest

from stratagem import gdice
from stratagem.controller import ControllerDistribution, SampleBatch, _draw
from stratagem.errors import ValidationError

# --- the numpy forms as they were before issue 14 -----------------------------------------

def draw_before(p, n, rng):
    cdf = np.cumsum(p, axis=-1)
    u = rng.random((n, *p.shape[:-1], 1)) * cdf[..., -1:]
    idx = (cdf[None] <= u).sum(axis=-1)
    return np.minimum(idx, p.shape[-1] - 1).astype(np.int64)


def frequencies_before(tables, size):
    onehot = np.zeros((*tables.shape, size))
    np.put_along_axis(onehot, tables[..., None], 1.0, axis=-1)
    return onehot.mean(axis=0)


def normalised_before(p, m):
    p = np.where(m, p, 0.0)
    return p / p.sum(axis=-1, keepdims=True)


def update_before(dist, batch, elites, config):
    a = config.alpha
    mixed = [(1 - a) * dist.p_action + a * frequencies_before(batch.action[elites],
                                                              dist.p_action.shape[-1]),
             (1 - a) * dist.p_next + a * frequencies_before(batch.next[elites], dist.n_nodes),
             (1 - a) * dist.p_start + a * frequencies_before(batch.start[elites], dist.n_nodes)]
    masks = (dist.mask_action, dist.mask_next, dist.mask_start)
    if config.entropy_floor > 0:
        e = config.entropy_floor
        uni = [normalised_before(m.astype(float), m) for m in masks]
        mixed = [(1 - e) * p + e * u for p, u in zip(mixed, uni, strict=True)]
    return [normalised_before(p, m) for p, m in zip(mixed, masks, strict=True)]


def entropy_before(dist):
    def ent(p):
        with np.errstate(divide="ignore", invalid="ignore"):
            h = -np.where(p > 0, p * np.log(p), 0.0).sum(-1)
        return float(h.mean())

    return 0.5 * (ent(dist.p_action) + ent(dist.p_next))


def random_dist(rng, k, q, a, o, sparse=0.3):
    """A distribution with zero entries and masked ones (every row keeps one entry)."""
    allowed = rng.random((k, a)) > 0.3
    allowed[:, 0] = True  # every row keeps an allowed entry
    base = ControllerDistribution.uniform(k, q, a, o, action_mask=allowed,
                                          obs_counts=rng.integers(1, o + 1, k), learn_start=True)

    def table(mask):
        p = rng.dirichlet(np.ones(mask.shape[-1]), mask.shape[:-1])
        p[rng.random(p.shape) < sparse] = 0.0
        p[..., 0] += 1e-3
        return p

    return ControllerDistribution(table(base.mask_action), table(base.mask_next),
                                  table(base.mask_start), base.mask_action, base.mask_next,
                                  base.mask_start).normalised()


SHAPES = [(2, 3, 3, 2), (1, 1, 1, 1), (2, 7, 7, 2), (2, 8, 3, 2), (3, 9, 10, 4), (2, 13, 2, 3),
          (3, 9, 2, 6), (1, 130, 2, 1)]
# rows of 1 to 130 entries (numpy adds 8 and more pairwise; the compiled passes take up to
# 128, numpy the rest) and up to 162 rows (the same limit for the entropy's mean)


@pytest.mark.parametrize("shape", SHAPES)
def test_draws_are_those_of_the_numpy_form(shape):
    rng = np.random.default_rng(sum(shape))
    dist = random_dist(rng, *shape)
    for p in (dist.p_action, dist.p_next, dist.p_start):
        for seed in range(3):
            got = _draw(p, 40, np.random.default_rng([seed, 1, 0]))
            want = draw_before(p, 40, np.random.default_rng([seed, 1, 0]))
            assert got.dtype == np.int64 and np.array_equal(got, want)
    got = dist.sample(17, np.random.default_rng(5))
    gen = np.random.default_rng(5)
    want = [draw_before(p, 17, gen) for p in (dist.p_action, dist.p_next, dist.p_start)]
    assert all(np.array_equal(g, w) for g, w in zip(got.take(slice(None)), want, strict=True))


@pytest.mark.parametrize("floor", [0.0, 0.07])
@pytest.mark.parametrize("shape", SHAPES)
def test_the_update_is_that_of_the_numpy_form(shape, floor):
    rng = np.random.default_rng(len(shape) + int(100 * floor))
    dist = random_dist(rng, *shape)
    config = gdice.GDiceConfig(n_nodes=shape[1], n_samples=30, n_elites=7, alpha=0.23,
                               entropy_floor=floor)
    for seed in range(3):
        batch = dist.sample(30, np.random.default_rng(seed))
        elites = rng.permutation(30)[: 1 + seed * 3]
        got = gdice._update(dist, batch, elites, config)
        want = update_before(dist, batch, elites, config)
        for g, w in zip((got.p_action, got.p_next, got.p_start), want, strict=True):
            assert g.shape == w.shape and np.array_equal(g, w)
        dist = got


@pytest.mark.parametrize("shape", SHAPES)
def test_entropy_and_its_share_are_those_of_the_numpy_form(shape):
    dist = random_dist(np.random.default_rng(3), *shape, sparse=0.5)
    assert dist.entropy() == entropy_before(dist)
    uni = gdice._uniform_like(dist)
    assert gdice.relative_entropy(dist) == (0.0 if entropy_before(uni) <= 0 else
                                            float(entropy_before(dist) / entropy_before(uni)))


def test_the_uniform_entropy_is_remembered_per_masks():
    rng = np.random.default_rng(0)
    a, b = random_dist(rng, 2, 3, 4, 2), random_dist(rng, 2, 3, 4, 2)
    assert not np.array_equal(a.mask_action, b.mask_action)
    for d in (a, b, a, b):
        assert gdice._uniform_entropy(d) == gdice._uniform_like(d).entropy()
    c = ControllerDistribution(a.p_action, a.p_next, a.p_start, a.mask_action.copy(),
                               a.mask_next, a.mask_start)
    row = c.mask_action[0, 0]
    row[:] = not row.all()  # the same shapes, another mask (one entry or all): another entry
    row[0] = True
    assert gdice._uniform_entropy(c) == gdice._uniform_like(c).entropy()
    assert gdice._uniform_entropy(c) != gdice._uniform_entropy(a)


def test_an_update_that_empties_a_row_is_refused():
    dist = ControllerDistribution.uniform(1, 2, 2, 1)
    dist.mask_action[0, 1, :] = False  # no allowed action in node 1: nothing to normalise
    batch = SampleBatch(np.zeros((2, 1, 2), dtype=np.int64), np.zeros((2, 1, 2, 1), dtype=np.int64),
                        np.zeros((2, 1), dtype=np.int64))
    with pytest.raises(ValidationError, match="no allowed entry"):
        gdice._update(dist, batch, np.array([0]), gdice.GDiceConfig(n_nodes=2))


def test_draws_at_the_ends_of_the_unit_interval():
    """u = 0 skips leading zero-probability entries; u near 1 never passes the last entry."""
    from stratagem.tables import draw_rows

    p = np.array([[0.0, 0.0, 0.5, 0.5], [0.25, 0.25, 0.5, 0.0], [0.1, 0.2, 0.3, 0.4]])
    u = np.array([[0.0, 0.0, 0.0], [1 - 2**-53, 1 - 2**-53, 1 - 2**-53], [0.5, 0.5, 0.5]])
    cdf = np.cumsum(p, axis=-1)
    want = np.minimum((cdf[None] <= (u[..., None] * cdf[..., -1:])).sum(-1), 3)
    got = draw_rows(p, u)
    assert np.array_equal(got, want)
    assert got[0].tolist() == [2, 0, 0] and got[1].tolist() == [3, 2, 3]  # zeros never drawn


@pytest.mark.parametrize("n", list(range(1, 20)) + [31, 64, 100, 127, 128])
def test_the_compiled_sum_adds_as_numpy_does(n):
    from stratagem.tables import numpy_sum

    rng = np.random.default_rng(n)
    for _ in range(50):
        a = rng.random(n + 3) * 10.0 ** rng.uniform(-4, 4, n + 3)
        assert numpy_sum(a, 3, n) == a[3:].sum()


def rank_before(values, threshold, n_elites):
    """``tell``'s bookkeeping as numpy did it before the compiled ``rank_scores``."""
    order = np.argsort(-values, kind="stable")
    top = order[:n_elites]
    elites = top[values[top] >= threshold]
    return top, elites, float(values[top].mean()), float(values.mean())


@pytest.mark.parametrize("n", [1, 2, 7, 8, 9, 50, 127, 128, 129, 300])
def test_the_ranking_of_scores_is_that_of_the_numpy_form(n):
    """Ties (in sample order), the threshold's prefix and both means, for the compiled pass
    (up to 128 samples) and numpy's (more)."""
    rng = np.random.default_rng(n)
    for trial in range(30):
        values = rng.normal(0, 10.0 ** rng.uniform(-3, 3), n)
        if trial % 3 == 0:
            values = np.round(values)  # many ties
        if trial % 5 == 0:
            values[rng.random(n) < 0.3] = 0.0
            values[rng.random(n) < 0.3] = -0.0  # equal to 0.0: a tie, not an order
        n_elites = int(rng.integers(1, n + 1))
        threshold = (-np.inf if trial % 4 == 0 else float(rng.choice(values))
                     + float(rng.choice([-1e-9, 0.0, 1e-9])))
        finite, top, n_kept, elite_mean, sample_mean = gdice._rank(values, threshold, n_elites)
        want_top, want_elites, want_elite_mean, want_mean = rank_before(values, threshold,
                                                                       n_elites)
        assert finite and np.array_equal(top, want_top)
        assert np.array_equal(top[:n_kept], want_elites)
        assert elite_mean == want_elite_mean and sample_mean == want_mean


@pytest.mark.parametrize("n", [5, 200])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_the_ranking_refuses_a_score_that_is_not_finite(n, bad):
    values = np.arange(n, dtype=np.float64)
    values[n // 2] = bad
    assert not gdice._rank(values, -np.inf, 3)[0]
