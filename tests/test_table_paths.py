"""Both paths of the G-DICE table work (issue 14 compiled the small tables; wide tables,
tables of many rows, e.g. capture the flag's 3 x 4 x 64 next-node rows, and the entropy
floor keep the numpy forms): each against an independent reference, on asymmetric
distributions with masked entries and zeros."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import entr

from stratagem import gdice
from stratagem.controller import ControllerDistribution, SampleBatch
from stratagem.errors import ValidationError

# (agents, nodes, actions, observations): compiled path, many next-node rows, wide rows
SHAPES = [(2, 3, 4, 2), (3, 4, 29, 64), (1, 130, 3, 2)]


def _dist(shape, seed):
    k, q, a, o = shape
    rng = np.random.default_rng(seed)
    mask_a = rng.random((k, q, a)) < 0.8
    mask_a[..., 0] = True
    mask_n = rng.random((k, q, o, q)) < 0.7
    mask_n[..., -1] = True
    mask_s = np.zeros((k, q), dtype=bool)
    mask_s[:, : min(2, q)] = True
    p_a = rng.gamma(0.5, size=(k, q, a)) * mask_a
    p_n = rng.gamma(0.5, size=(k, q, o, q)) * mask_n
    p_s = rng.random((k, q)) * mask_s
    p_a[0, 0, :] = 0.0
    p_a[0, 0, 0] = 1.0  # a one-hot row: zeros next to a one
    return ControllerDistribution(p_a, p_n, p_s, mask_a, mask_n, mask_s).normalised()


def _entropy_reference(d):
    return 0.5 * (entr(d.p_action).sum(-1).mean() + entr(d.p_next).sum(-1).mean())


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("seed", [0, 1])
def test_entropy_on_every_path_is_the_mean_row_entropy(shape, seed):
    d = _dist(shape, seed)
    assert d.entropy() == pytest.approx(_entropy_reference(d), rel=1e-12)
    # each table counts: scaling one table's rows changes the value
    flat = ControllerDistribution(np.full_like(d.p_action, 1.0), d.p_next, d.p_start,
                                  np.ones_like(d.mask_action), d.mask_next, d.mask_start)
    flat = flat.normalised()
    assert flat.entropy() == pytest.approx(_entropy_reference(flat), rel=1e-12)
    assert flat.entropy() > d.entropy() - 1e-12


def _frequencies(tables, elites, size):
    sel = tables[elites]
    out = np.zeros((*sel.shape[1:], size))
    for t in sel:
        idx = np.indices(t.shape)
        out[(*idx, t)] += 1.0
    return out / len(elites)


def _update_reference(d, batch, elites, alpha, floor):
    new = []
    for p, m, t, size in ((d.p_action, d.mask_action, batch.action, d.p_action.shape[-1]),
                          (d.p_next, d.mask_next, batch.next, d.p_next.shape[-1]),
                          (d.p_start, d.mask_start, batch.start, d.p_start.shape[-1])):
        x = (1 - alpha) * p + alpha * _frequencies(t, elites, size)
        if floor > 0:
            uni = m / m.sum(-1, keepdims=True)
            x = (1 - floor) * x + floor * uni
        x = np.where(m, x, 0.0)
        new.append(x / x.sum(-1, keepdims=True))
    return new


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("floor", [0.0, 0.15])
@pytest.mark.parametrize("alpha", [0.2, 0.7])
def test_the_update_on_every_path_is_the_cross_entropy_step(shape, floor, alpha):
    d = _dist(shape, 3)
    batch = d.sample(12, np.random.default_rng(4))
    elites = np.array([5, 2, 9, 0])
    cfg = gdice.GDiceConfig(n_nodes=shape[1], n_samples=12, n_elites=4, alpha=alpha,
                            entropy_floor=floor)
    got = gdice._update(d, batch, elites, cfg)
    want = _update_reference(d, batch, elites, alpha, floor)
    for g, w, name in zip((got.p_action, got.p_next, got.p_start), want,
                          ("p_action", "p_next", "p_start"), strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-15, err_msg=name)
    for m, g in ((d.mask_action, got.mask_action), (d.mask_next, got.mask_next),
                 (d.mask_start, got.mask_start)):
        assert np.array_equal(m, g)


@pytest.mark.parametrize("shape", [(2, 3, 4, 2), (1, 130, 3, 2)])  # compiled, numpy path
def test_the_update_refuses_a_row_with_nothing_allowed(shape):
    d = _dist(shape, 5)
    batch = d.sample(4, np.random.default_rng(0))
    bad = ControllerDistribution(d.p_action, d.p_next, d.p_start, d.mask_action,
                                 np.zeros_like(d.mask_next), d.mask_start)
    cfg = gdice.GDiceConfig(n_nodes=shape[1], n_samples=4, n_elites=2)
    with pytest.raises(ValidationError) as err:
        gdice._update(bad, batch, np.array([0, 1]), cfg)
    assert str(err.value) == "a distribution row has no allowed entry (all masked out)"


def test_a_distribution_with_one_allowed_entry_per_row_has_entropy_share_zero():
    # every row fixed: the uniform distribution over the masks has entropy 0 too
    k, q, a, o = 2, 3, 4, 2
    mask_a = np.zeros((k, q, a), dtype=bool)
    mask_a[..., 1] = True
    mask_n = np.zeros((k, q, o, q), dtype=bool)
    mask_n[..., 0] = True
    mask_s = np.zeros((k, q), dtype=bool)
    mask_s[:, 0] = True
    d = ControllerDistribution(mask_a * 1.0, mask_n * 1.0, mask_s * 1.0, mask_a, mask_n,
                               mask_s).normalised()
    cfg = gdice.GDiceConfig(n_nodes=q, n_samples=4, n_elites=2, restart=False)
    state = gdice.GDiceState(dist=d)
    batch = gdice.ask(state, cfg)
    _, metrics = gdice.tell(state, cfg, batch, np.array([1.0, 3.0, 2.0, 0.0]))
    assert metrics["entropy"] == 0.0
    assert metrics["entropy_share"] == 0.0


def test_draws_on_every_path_follow_the_rows():
    d = _dist((1, 130, 3, 2), 6)
    batch = d.sample(4000, np.random.default_rng(7))
    assert isinstance(batch, SampleBatch)
    freq = _frequencies(batch.next, np.arange(4000), 130)
    np.testing.assert_allclose(freq, d.p_next, atol=0.05)
    assert np.all(freq[~d.mask_next] == 0)  # masked entries never drawn
