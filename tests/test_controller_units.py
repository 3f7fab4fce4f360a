"""The controller tables and distributions, piece by piece (issue 15: mutation audit).

Shapes that differ in every dimension (2 agents, 3 nodes, 4 observations, 5 actions), so
that a swapped axis or a wrong index shows; every refusal of ``Controller.check`` at its
boundary with its message; the draws of ``_draw`` recomputed from the generator.
"""

from __future__ import annotations

import numpy as np
import pytest

from stratagem.controller import Controller, ControllerDistribution, SampleBatch, _draw
from stratagem.errors import ValidationError


def controller():
    rng = np.random.default_rng(4)
    return Controller(rng.integers(0, 5, (2, 3)), rng.integers(0, 3, (2, 3, 4)), np.array([2, 1]))


def test_sizes_of_a_controller():
    c = controller()
    assert (c.n_agents, c.n_nodes, c.n_obs) == (2, 3, 4)


def test_batch_is_a_copy_of_one_sample():
    c = controller()
    b = c.batch()
    assert len(b) == 1
    assert b.action.shape == (1, 2, 3) and b.next.shape == (1, 2, 3, 4) and b.start.shape == (1, 2)
    for got, want in zip(b.take(0), (c.action, c.next, c.start), strict=True):
        np.testing.assert_array_equal(got, want)
    b.action[:] = -1
    b.next[:] = -1
    b.start[:] = -1
    assert c.action.min() >= 0 and c.next.min() >= 0 and c.start.min() >= 0


def test_check_accepts_the_edges():
    c = controller()
    c.action[1, 2] = 4
    c.next[0, 1, 3] = 2
    c.start[:] = [0, 2]
    assert c.check(n_actions=5) is c
    assert c.check() is c
    empty = Controller(np.zeros((2, 3), np.int64), np.zeros((2, 3, 0), np.int64), np.zeros(2, np.int64))
    assert empty.check(n_actions=1) is empty


@pytest.mark.parametrize("change, match", [
    (lambda c: setattr(c, "next", c.next[:, :2]), r"controller tables disagree: action \(2, 3\), "
                                                   r"next \(2, 2, 4\), start \(2,\)"),
    (lambda c: setattr(c, "next", c.next[:1]), "controller tables disagree"),
    (lambda c: setattr(c, "start", np.array([0, 0, 0])), r"start \(3,\); expected"),
    (lambda c: c.next.__setitem__((1, 2, 3), 3), r"next-node entries must lie in \[0, 3\)"),
    (lambda c: c.next.__setitem__((0, 0, 0), -1), r"next-node entries must lie in \[0, 3\)"),
    (lambda c: c.start.__setitem__(1, 3), r"start nodes must lie in \[0, 3\)"),
    (lambda c: c.start.__setitem__(0, -1), r"start nodes must lie in \[0, 3\)"),
    (lambda c: c.action.__setitem__((1, 1), 5), r"actions must lie in \[0, 5\)"),
    (lambda c: c.action.__setitem__((0, 1), -1), r"actions must lie in \[0, 5\)"),
])
def test_check_refuses_each_bad_table(change, match):
    c = controller()
    change(c)
    with pytest.raises(ValidationError, match=match):
        c.check(n_actions=5)


def test_sample_batch_take_and_slice():
    rng = np.random.default_rng(1)
    b = SampleBatch(rng.integers(0, 5, (6, 2, 3)), rng.integers(0, 3, (6, 2, 3, 4)),
                    rng.integers(0, 3, (6, 2)))
    assert len(b) == 6
    part = b.slice(2, 5)
    assert len(part) == 3
    for got, want in zip(part.take(1), b.take(3), strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(part.start, b.start[2:5])
    np.testing.assert_array_equal(part.next, b.next[2:5])


def test_uniform_masks_actions_observations_and_the_start():
    d = ControllerDistribution.uniform(2, 3, 5, 4, action_mask=np.array([[1, 1, 0, 1, 1], [0, 1, 1, 1, 1]]),
                                       obs_counts=np.array([4, 2]))
    assert (d.n_agents, d.n_nodes) == (2, 3)
    np.testing.assert_allclose(d.p_action[0], np.tile([0.25, 0.25, 0, 0.25, 0.25], (3, 1)))
    np.testing.assert_allclose(d.p_action[1], np.tile([0, 0.25, 0.25, 0.25, 0.25], (3, 1)))
    np.testing.assert_allclose(d.p_next[0], np.full((3, 4, 3), 1 / 3))
    np.testing.assert_allclose(d.p_next[1, :, :2], np.full((3, 2, 3), 1 / 3))
    np.testing.assert_allclose(d.p_next[1, :, 2:], np.tile([1.0, 0, 0], (3, 2, 1)))  # padded: node 0
    np.testing.assert_array_equal(d.mask_next[1, :, 2:, 0], True)
    np.testing.assert_array_equal(d.mask_next[1, :, 2:, 1:], False)
    np.testing.assert_array_equal(d.p_start, [[1, 0, 0], [1, 0, 0]])
    np.testing.assert_array_equal(d.mask_start, [[True, False, False]] * 2)
    learnt = ControllerDistribution.uniform(2, 3, 5, 4, learn_start=True)
    np.testing.assert_allclose(learnt.p_start, np.full((2, 3), 1 / 3))
    assert learnt.mask_start.all() and learnt.mask_action.all() and learnt.mask_next.all()


def test_normalised_zeroes_masked_entries_and_refuses_empty_rows():
    d = ControllerDistribution.uniform(2, 3, 5, 4, learn_start=True)
    p_action = np.arange(30, dtype=float).reshape(2, 3, 5) + 1
    mask = d.mask_action.copy()
    mask[1, 2, :2] = False
    n = ControllerDistribution(p_action, d.p_next * 2, d.p_start * 3, mask, d.mask_next,
                               d.mask_start).normalised()
    want = np.where(mask, p_action, 0.0)
    np.testing.assert_allclose(n.p_action, want / want.sum(-1, keepdims=True))
    np.testing.assert_allclose(n.p_next, d.p_next)
    np.testing.assert_allclose(n.p_start, d.p_start)
    assert n.mask_action is mask
    for table in ("mask_action", "mask_next", "mask_start"):
        masks = {t: getattr(d, t).copy() for t in ("mask_action", "mask_next", "mask_start")}
        masks[table][1] = False  # agent 1: every row of this table empty
        empty = r"^a distribution row has no allowed entry \(all masked out\)$"
        with pytest.raises(ValidationError, match=empty):
            ControllerDistribution(d.p_action, d.p_next, d.p_start, **masks).normalised()


def test_mode_and_cdfs():
    rng = np.random.default_rng(2)
    base = ControllerDistribution.uniform(2, 3, 5, 4, learn_start=True)
    d = ControllerDistribution(rng.dirichlet(np.ones(5), (2, 3)), rng.dirichlet(np.ones(3), (2, 3, 4)),
                               rng.dirichlet(np.ones(3), 2), base.mask_action, base.mask_next,
                               base.mask_start)
    m = d.mode()
    np.testing.assert_array_equal(m.action[0], d.p_action.argmax(-1))
    np.testing.assert_array_equal(m.next[0], d.p_next.argmax(-1))
    np.testing.assert_array_equal(m.start[0], d.p_start.argmax(-1))
    assert m.action.shape == (1, 2, 3) and m.next.shape == (1, 2, 3, 4) and m.start.shape == (1, 2)
    ca, cn, cs = d.cdfs()
    np.testing.assert_allclose(ca[..., 2], d.p_action[..., :3].sum(-1))
    np.testing.assert_allclose(cn[..., 1], d.p_next[..., :2].sum(-1))
    np.testing.assert_allclose(cs[..., 0], d.p_start[..., 0])
    np.testing.assert_allclose(ca[..., -1], 1.0)
    assert ca.flags.c_contiguous and cn.flags.c_contiguous and cs.flags.c_contiguous


@pytest.mark.parametrize("seed", [0, 7])
def test_draw_inverts_the_cdf_of_each_row(seed):
    p = np.array([[0.5, 0.0, 1.5], [0.0, 2.0, 0.0], [1.0, 1.0, 0.0]])  # unnormalised rows, zeros
    u = np.random.default_rng(seed).random((50, 3, 1))
    got = _draw(p, 50, np.random.default_rng(seed))
    assert got.shape == (50, 3) and got.dtype == np.int64
    totals = p.sum(-1)
    for i in range(50):
        for r in range(3):
            x = u[i, r, 0] * totals[r]
            want = int(np.searchsorted(np.cumsum(p[r]), x, side="right"))
            assert got[i, r] == want
    assert set(got[:, 1]) == {1} and 1 not in set(got[:, 0]) and 2 not in set(got[:, 2])


def test_draw_never_returns_past_the_last_entry():
    class One:
        def random(self, shape):
            return np.ones(shape)  # u equals the row's total: every cdf entry is <= u

    got = _draw(np.array([[0.2, 0.3, 0.5], [1.0, 0.0, 0.0]]), 2, One())
    np.testing.assert_array_equal(got, [[2, 2], [2, 2]])


def test_entropy_of_rows_with_zeros_by_hand_and_without_warnings():
    """5 actions, 3 nodes: the mean is over rows, not over another axis of the same size."""
    import math
    import warnings

    d = ControllerDistribution.uniform(2, 3, 5, 4, action_mask=np.array([[1, 1, 0, 1, 1], [1] * 5]),
                                       obs_counts=np.array([4, 2]))
    h_action = (3 * math.log(4) + 3 * math.log(5)) / 6
    h_next = (12 * math.log(3) + 6 * math.log(3) + 6 * 0.0) / 24  # agent 1: 2 padded observations
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # log(0) of the masked entries must not warn
        assert d.entropy() == pytest.approx(0.5 * (h_action + h_next))
