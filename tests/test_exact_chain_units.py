"""The per-controller exact evaluation's size guards, at their boundaries (issue 15: mutation audit)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import load_problem
from stratagem.controller import SampleBatch
from stratagem.engine import exact, exact_kernels
from stratagem.errors import ValidationError

# dectiger: 2 states, 2 agents, 4 joint observations; 2-node controllers: 4 joint nodes
TABLES = (np.array([[0, 2], [1, 0]]), np.array([[[1, 0], [0, 1]], [[0, 0], [1, 1]]]), np.array([1, 0]))


def test_the_pair_limit_at_its_boundary(monkeypatch):
    model = load_problem("dectiger", 0.9)
    monkeypatch.setattr(exact, "MAX_PAIRS", 8)  # 2 states x 4 joint nodes: exactly the limit
    value = exact.exact_value(model, TABLES)
    monkeypatch.setattr(exact, "MAX_PAIRS", 7)
    with pytest.raises(ValidationError, match=r"^exact evaluation needs 8 \(state, joint node\) pairs; "
                                              r"the limit is 7: use Monte Carlo \(--score mc\)$"):
        exact.exact_value(model, TABLES)
    assert np.isfinite(value)


def test_the_entry_limit_at_its_boundary(monkeypatch):
    model = load_problem("dectiger", 0.9)
    entries = 2 * 2 * 4 * 4  # (s, s', joint obs) per joint node, times 4 joint nodes
    monkeypatch.setattr(exact, "MAX_ENTRIES", entries)
    exact.exact_value(model, TABLES)
    monkeypatch.setattr(exact, "MAX_ENTRIES", entries - 1)
    with pytest.raises(ValidationError, match=rf"^exact evaluation would build {entries} transition "
                                              rf"entries \(limit {entries - 1}\): use Monte Carlo"):
        exact.exact_value(model, TABLES)


def test_a_discount_of_zero_is_the_first_reward():
    model = load_problem("dectiger", 0.9)
    batch = SampleBatch(TABLES[0][None], TABLES[1][None], TABLES[2][None])
    ja = model.joint_action(TABLES[0][[0, 1], TABLES[2]])  # each agent's start action
    want = float(model.b0 @ model.R[:, ja])
    assert exact.exact_values(model, batch, discount=0.0)[0] == pytest.approx(want, abs=1e-12)
    assert exact.exact_value(model, TABLES, discount=0.0) == pytest.approx(want, abs=1e-12)


def _reach_with(model, batch, n_order, n_edges, grows=20):
    """``exact_kernels._reach`` of sample 0 from buffers of the given sizes, grown as the kernel does."""
    t = exact._Tables(model)
    action, nxt, start = (np.ascontiguousarray(a, dtype=np.int64)
                          for a in (batch.action, batch.next, batch.start))
    qj = action.shape[2] ** action.shape[1]
    index = np.full(qj, -1, dtype=np.int64)
    bufs = (np.empty(n_order, dtype=np.int64), np.empty(n_order, dtype=np.int64),
            np.zeros(n_order + 1, dtype=np.int64), np.empty(n_edges, dtype=np.int64),
            np.empty(n_edges, dtype=np.int64))
    node = np.zeros(action.shape[1], dtype=np.int64)
    fulls = []
    for _ in range(grows):
        m, e = exact_kernels._reach(t.Ot_nz, t.split, t.mult, action, nxt, start, 0, index, *bufs, node)
        assert (index == -1).all()  # left as it came, also when a buffer was too small
        if m >= 0:
            order, ja, ptr, obs, dest = bufs
            return fulls, order[:m].tolist(), ja[:m].tolist(), ptr[:m + 1].tolist(), \
                obs[:e].tolist(), dest[:e].tolist()
        fulls.append(m)
        bufs = exact_kernels._grow_reach(m, qj, *bufs)
    raise AssertionError(f"still too small after {grows} grows: {fulls}")


def test_reach_asks_for_larger_buffers_and_then_gives_the_same_chain():
    model = load_problem("dectiger", 0.9)
    batch = SampleBatch(TABLES[0][None], TABLES[1][None], TABLES[2][None])
    fulls, *chain = _reach_with(model, batch, 4, 64)  # 4 joint nodes, 16 edges at most
    assert fulls == [] and len(chain[0]) >= 2
    small_nodes, *chain_n = _reach_with(model, batch, 1, 64)
    small_edges, *chain_e = _reach_with(model, batch, 4, 1)
    assert small_nodes[0] == -1 and set(small_nodes) == {-1}
    assert small_edges[0] == -2 and set(small_edges) == {-2}
    assert chain_n == chain and chain_e == chain
