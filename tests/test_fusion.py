"""Stratagem fusion on a hand-built problem where switching is the only way to do well."""

from __future__ import annotations

import numpy as np
import pytest

from stratagem import gdice
from stratagem.controller import Controller
from stratagem.domains.tabular import TabularModel
from stratagem.engine.exact import exact_value
from stratagem.errors import ValidationError
from stratagem.fusion import fuse, fusion_prior, stratagem_of


def mode_model(accuracy: float = 0.9) -> TabularModel:
    """Two agents; a hidden mode (the 'tactic') fixed per episode; each agent is paid
    +1 for the action that suits the mode, -1 otherwise, and hears the mode right
    with probability ``accuracy`` every step."""
    t = np.zeros((2, 4, 2))
    t[0, :, 0] = t[1, :, 1] = 1.0
    o1 = np.array([[accuracy, 1 - accuracy], [1 - accuracy, accuracy]])  # (mode, obs)
    o = np.zeros((4, 2, 4))
    for ja in range(4):
        for s in range(2):
            o[ja, s] = np.outer(o1[s], o1[s]).reshape(-1)
    r = np.zeros((2, 4))
    for s in range(2):
        for a1 in range(2):
            for a2 in range(2):
                r[s, a1 * 2 + a2] = (1 if a1 == s else -1) + (1 if a2 == s else -1)
    return TabularModel(("r1", "r2"), ("mode0", "mode1"), (("x", "y"),) * 2,
                        (("hear0", "hear1"),) * 2, t, o, r, np.array([0.5, 0.5]), 0.9).validate()


def always(action: int) -> Controller:
    return Controller(np.full((2, 1), action), np.zeros((2, 1, 2), dtype=np.int64),
                      np.zeros(2, dtype=np.int64))


def test_prior_freezes_outputs_and_favours_own_edges():
    a, b = always(0), always(1)
    prior, owner = fusion_prior([a, b], n_actions=2, switch_prior=0.2)
    assert owner.tolist() == [[0, 1], [0, 1]]
    np.testing.assert_array_equal(prior.p_action[:, 0], [[1, 0], [1, 0]])
    np.testing.assert_array_equal(prior.p_action[:, 1], [[0, 1], [0, 1]])
    np.testing.assert_allclose(prior.p_next[0, 0, :, 0], 0.8)  # own edge
    np.testing.assert_allclose(prior.p_next[0, 0, :, 1], 0.2)  # switch to the other stratagem
    assert prior.mask_start[0].tolist() == [True, True]


def test_fusion_learns_to_switch_and_beats_every_stratagem():
    model = mode_model()
    domain = model.to_domain(horizon=40)
    a, b = always(0), always(1)
    best_single = max(exact_value(model, a), exact_value(model, b))
    config = gdice.GDiceConfig(iterations=15, n_samples=30, n_elites=5, alpha=0.3,
                               n_episodes=100, final_episodes=400, seed=3)
    result = fuse([a, b], [domain], config, names=["X", "Y"])
    fused = result.controller
    assert fused.stratagem_names == ("X", "Y")
    value = exact_value(model, fused)
    # following the heard mode is worth far more than any fixed stratagem (~0 here)
    assert value > best_single + 5.0
    # outputs stay frozen: a node of stratagem X still emits X's action
    np.testing.assert_array_equal(fused.action, [[0, 1], [0, 1]])
    # and the learnt switch follows the observation
    assert fused.next[0, 0, 1] == 1 and fused.next[0, 1, 0] == 0
    nodes = np.array([[0, 1], [1, 1]])
    assert stratagem_of(fused, nodes).tolist() == [[0, 1], [1, 1]]


def test_incompatible_stratagems_are_refused():
    a = always(0)
    c3 = Controller(np.zeros((3, 1), dtype=np.int64), np.zeros((3, 1, 2), dtype=np.int64),
                    np.zeros(3, dtype=np.int64))
    with pytest.raises(ValidationError, match="agents"):
        fusion_prior([a, c3], n_actions=2)
