"""G-DICE's small pieces, each against a value worked out directly (issue 15: mutation audit).

The restart distribution on all three tables (with masks and a learnt start node), the
table-size guard at its boundary, the sampling stream, the metrics row of ``tell``, the
relative entropy and the refusals of ``GDiceConfig.validate``, each with its message.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from stratagem import gdice
from stratagem.controller import ControllerDistribution, SampleBatch
from stratagem.errors import ConfigError


def masked_uniform(learn_start=True):
    """Two agents that differ: agent 1 lacks action 1, agent 0 sees only one observation."""
    return ControllerDistribution.uniform(
        2, 3, 3, 2, action_mask=np.array([[1, 1, 1], [1, 0, 1]]), obs_counts=np.array([1, 2]),
        learn_start=learn_start)


def widened(best, mask, w):
    """``(1 - w) onehot(best) + w uniform`` over the allowed entries, renormalised."""
    onehot = np.eye(mask.shape[-1])[best]
    uniform = mask / mask.sum(-1, keepdims=True)
    want = np.where(mask, (1 - w) * onehot + w * uniform, 0.0)
    return want / want.sum(-1, keepdims=True)


@pytest.mark.parametrize("w", [0.3, 0.75])
def test_restart_widens_every_table_around_the_best_ever(w):
    dist = masked_uniform()
    best_action = np.array([[2, 0, 1], [0, 2, 2]])
    best_next = np.array([[[1, 0], [2, 0], [0, 0]], [[2, 1], [0, 2], [1, 1]]])
    best_start = np.array([2, 1])
    state = gdice.GDiceState(dist=dist, iteration=7, threshold=3.0, best_action=best_action,
                             best_next=best_next, best_start=best_start, best_value=4.0,
                             last_improvement=2, restarts=1)
    config = gdice.GDiceConfig(n_nodes=3, restart_width=w, learn_start=True)
    new = gdice.restart(state, config)
    for name, best, mask in [("p_action", best_action, dist.mask_action),
                             ("p_next", best_next, dist.mask_next),
                             ("p_start", best_start, dist.mask_start)]:
        assert getattr(new.dist, name) == pytest.approx(widened(best, mask, w), abs=1e-12), name
    assert new.threshold == -math.inf
    assert (new.last_improvement, new.restarts, new.iteration) == (7, 2, 7)
    assert new.best_value == 4.0


def test_restart_with_a_fixed_start_keeps_node_zero():
    dist = masked_uniform(learn_start=False)
    state = gdice.GDiceState(dist=dist, best_action=np.zeros((2, 3), np.int64),
                             best_next=np.zeros((2, 3, 2), np.int64), best_start=np.zeros(2, np.int64))
    new = gdice.restart(state, gdice.GDiceConfig(n_nodes=3, restart_width=0.5))
    np.testing.assert_array_equal(new.dist.p_start, [[1, 0, 0], [1, 0, 0]])


def test_restart_before_any_best_changes_nothing():
    state = gdice.GDiceState(dist=masked_uniform(), threshold=2.0)
    assert gdice.restart(state, gdice.GDiceConfig(n_nodes=3, restart_width=0.5)) is state


def test_best_batch_before_any_iteration_is_refused():
    with pytest.raises(ConfigError, match="^no iteration has been run yet: there is no best controller$"):
        gdice.best_batch(gdice.GDiceState(dist=masked_uniform()))


@pytest.mark.parametrize("n_agents, n_actions, n_obs", [(2, 5, 3), (3, 40, 1)])
def test_the_table_size_guard_at_its_boundary(monkeypatch, n_agents, n_actions, n_obs):
    q = 4
    entries = n_agents * q * max(n_actions, n_obs * q)  # (3 x 4 x 40: p_action is the larger)
    config = gdice.GDiceConfig(n_nodes=q)
    monkeypatch.setattr(gdice, "MAX_TABLE_ENTRIES", entries)
    gdice.check_table_size(config, n_agents, n_actions, n_obs)  # exactly at the limit: fine
    monkeypatch.setattr(gdice, "MAX_TABLE_ENTRIES", entries - 1)
    with pytest.raises(ConfigError, match=f"n_nodes = {q} needs {entries} entries") as err:
        gdice.check_table_size(config, n_agents, n_actions, n_obs)
    assert f"MAX_TABLE_ENTRIES = {entries - 1}" in str(err.value)
    with pytest.raises(ConfigError, match="use fewer nodes"):
        gdice.init(config, n_agents, n_actions, n_obs)


def test_init_learns_the_start_node_only_when_asked():
    fixed = gdice.init(gdice.GDiceConfig(n_nodes=3), 2, 2, 2)
    learnt = gdice.init(gdice.GDiceConfig(n_nodes=3, learn_start=True), 2, 2, 2)
    np.testing.assert_array_equal(fixed.dist.p_start, [[1, 0, 0], [1, 0, 0]])
    np.testing.assert_allclose(learnt.dist.p_start, np.full((2, 3), 1 / 3))


@pytest.mark.parametrize("seed, iteration", [(0, 0), (5, 3)])
def test_ask_draws_from_the_seed_and_iteration_stream(seed, iteration):
    config = gdice.GDiceConfig(n_nodes=3, n_samples=7, seed=seed)
    state = gdice.init(config, 2, 3, 2)
    state.iteration = iteration
    got = gdice.ask(state, config)
    want = state.dist.sample(7, np.random.default_rng([seed, iteration, 0]))
    for a, b in zip((got.action, got.next, got.start), (want.action, want.next, want.start), strict=True):
        np.testing.assert_array_equal(a, b)


def test_tell_reports_every_metric():
    config = gdice.GDiceConfig(n_nodes=2, n_samples=5, n_elites=3, alpha=0.5, restart=False)
    state = gdice.init(config, 1, 2, 2)
    state.threshold = 2.5  # the third-best (2.0) falls below the level set
    batch = gdice.ask(state, config)
    values = np.array([1.0, 4.0, 2.0, 3.0, -1.0])
    new, row = gdice.tell(state, config, batch, values, seconds=1.5)
    assert row["iteration"] == 1 and new.iteration == 1
    assert row["best"] == 4.0 and row["best_ever"] == 4.0
    assert row["elite_mean"] == pytest.approx(3.0)  # the top 3, kept or not
    assert row["sample_mean"] == pytest.approx(1.8)
    assert row["threshold"] == 3.0 and row["n_elites_kept"] == 2
    assert row["entropy"] == pytest.approx(new.dist.entropy())
    assert row["entropy_share"] == pytest.approx(gdice.relative_entropy(new.dist))
    assert row["restarted"] is False and row["seconds"] == 1.5
    # a worse iteration keeps the best-ever and its iteration of improvement
    batch2 = gdice.ask(new, config)
    newer, row2 = gdice.tell(new, config, batch2, np.array([0.0, 1.0, 3.5, 0.5, 0.0]))
    assert row2["best"] == 3.5 and row2["best_ever"] == 4.0
    assert newer.last_improvement == 1
    np.testing.assert_array_equal(newer.best_action, batch.action[1])


@pytest.mark.parametrize("values, match", [
    (np.zeros(4), "expected 5 values"),
    (np.array([0, 1, np.nan, 0, 0]), r"^scores must be finite \(a scorer returned NaN or infinity\)$")])
def test_tell_refuses_bad_scores(values, match):
    config = gdice.GDiceConfig(n_nodes=2, n_samples=5, n_elites=2)
    state = gdice.init(config, 1, 2, 2)
    with pytest.raises(ConfigError, match=match):
        gdice.tell(state, config, gdice.ask(state, config), values)


def test_relative_entropy_by_hand():
    uniform = masked_uniform()
    h_action = (3 * math.log(3) + 3 * math.log(2)) / 6  # agent 0: 3 actions, agent 1: 2
    h_next = 9 * math.log(3) / 12  # agent 0's padded observation has one allowed node
    assert uniform.entropy() == pytest.approx(0.5 * (h_action + h_next))
    assert gdice.relative_entropy(uniform) == pytest.approx(1.0)
    p_action = np.zeros_like(uniform.p_action)
    p_action[..., 0] = 1.0  # every action row collapsed: only p_next's entropy remains
    half = ControllerDistribution(p_action, uniform.p_next, uniform.p_start, uniform.mask_action,
                                  uniform.mask_next, uniform.mask_start)
    assert gdice.relative_entropy(half) == pytest.approx(h_next / (h_action + h_next))
    # a distribution with a single allowed entry in every row has no entropy to lose
    one = ControllerDistribution.uniform(2, 1, 1, 1)
    assert gdice.relative_entropy(one) == 0.0


@pytest.mark.parametrize("changes, match", [
    (dict(n_nodes=0), "n_nodes must be a positive integer, got 0"),
    (dict(iterations=True), "iterations must be a positive integer, got True"),
    (dict(final_episodes=2.0), "final_episodes must be a positive integer"),
    (dict(n_elites=6, n_samples=5), r"n_elites \(6\) must not exceed n_samples \(5\)"),
    (dict(alpha=True), r"alpha must lie in \(0, 1\], got True"),
    (dict(alpha="0.5"), r"alpha must lie in \(0, 1\]"),
    (dict(alpha=float("nan")), "alpha must lie"),
    (dict(stall_iterations=0), "stall_iterations must be a positive integer, got 0"),
    (dict(stall_iterations=1.0), "stall_iterations must be a positive integer"),
    (dict(collapse_entropy=0.0), r"collapse_entropy must lie in \(0, 1\], got 0.0"),
    (dict(restart_width=1.01), r"restart_width must lie in \(0, 1\], got 1.01"),
    (dict(entropy_floor=-0.1), r"entropy_floor must lie in \[0, 1\), got -0.1"),
    (dict(entropy_floor="0"), r"entropy_floor must lie in \[0, 1\)"),
    (dict(seed=-1), "seed must be a non-negative integer, got -1"),
    (dict(seed=np.bool_(True)), "seed must be a non-negative integer"),
    (dict(crn=1), "crn must be true or false, got 1"),
    (dict(learn_start="yes"), "learn_start must be true or false"),
    (dict(restart=0), "restart must be true or false"),
    (dict(update="visited"), "update must be one of 'all', 'read', got 'visited'"),
])
def test_each_bad_setting_is_named(changes, match):
    with pytest.raises(ConfigError, match=match):
        gdice.GDiceConfig(**changes).validate()


def test_the_simulation_cap(monkeypatch):
    import importlib

    monkeypatch.setattr(importlib.import_module("stratagem.engine.simulate"), "MAX_SIMULATIONS", 600)
    gdice.GDiceConfig(n_samples=6, n_episodes=100, final_episodes=600).validate()  # at the cap
    with pytest.raises(ConfigError, match="n_samples x n_episodes = 700 simulations at once, more "
                                          "than MAX_SIMULATIONS = 600"):
        gdice.GDiceConfig(n_samples=7, n_episodes=100, final_episodes=10).validate()
    with pytest.raises(ConfigError, match="final_episodes = 601 simulations"):
        gdice.GDiceConfig(n_samples=1, n_episodes=1, final_episodes=601).validate()


def test_the_edges_of_every_range_are_accepted():
    config = gdice.GDiceConfig(n_nodes=1, iterations=1, n_samples=3, n_elites=3, alpha=1.0,
                               n_episodes=1, final_episodes=1, seed=0, entropy_floor=0.0,
                               stall_iterations=1, collapse_entropy=1.0, restart_width=1.0,
                               crn=np.bool_(True))
    assert config.validate() is config
    assert gdice.GDiceConfig(seed=np.int64(3), alpha=np.float32(0.5)).validate().seed == 3
    assert config.to_dict()["n_elites"] == 3 and config.to_dict()["alpha"] == 1.0


def test_best_batch_is_the_best_sample():
    config = gdice.GDiceConfig(n_nodes=2, n_samples=4, n_elites=1)
    state = gdice.init(config, 2, 3, 2)
    batch = gdice.ask(state, config)
    state, _ = gdice.tell(state, config, batch, np.array([0.0, 2.0, 9.0, 1.0]))
    best = gdice.best_batch(state)
    assert isinstance(best, SampleBatch) and len(best) == 1
    for got, want in zip(best.take(0), batch.take(2), strict=True):
        np.testing.assert_array_equal(got, want)


def test_ties_go_to_the_earlier_sample():
    """Sorting is stable: of equal scores the lower sample index is the elite (and the best)."""
    config = gdice.GDiceConfig(n_nodes=2, n_samples=40, n_elites=5, alpha=1.0, restart=False)
    state = gdice.init(config, 2, 3, 2)
    batch = gdice.ask(state, config)
    values = np.random.default_rng(1).integers(0, 3, 40).astype(float)  # quicksort: other ties
    new, _ = gdice.tell(state, config, batch, values)
    elites = np.flatnonzero(values == 2.0)[:5]
    assert np.flatnonzero(values == 2.0).size > 5
    want = np.stack([np.eye(3)[batch.action[i]] for i in elites]).mean(0)
    np.testing.assert_allclose(new.dist.p_action, want)
    np.testing.assert_array_equal(new.best_action, batch.action[elites[0]])


def test_boolean_and_integer_scores_count_as_numbers():
    config = gdice.GDiceConfig(n_nodes=2, n_samples=4, n_elites=1, alpha=1.0, restart=False)
    state = gdice.init(config, 1, 3, 2)
    batch = gdice.ask(state, config)
    new, row = gdice.tell(state, config, batch, [False, True, False, False])
    assert row["best"] == 1.0 and row["sample_mean"] == 0.25 and row["seconds"] == 0.0
    np.testing.assert_array_equal(new.best_action, batch.action[1])


def stalled(p_action_skew: bool, iteration: int, stall: int, collapse: float):
    """A state whose next ``tell`` keeps no elite (the threshold is above every score)."""
    config = gdice.GDiceConfig(n_nodes=2, n_samples=4, n_elites=2, alpha=0.5, restart=True,
                               stall_iterations=stall, collapse_entropy=collapse)
    state = gdice.init(config, 1, 3, 2)
    if p_action_skew:
        p = state.dist.p_action.copy()
        p[:] = [0.8, 0.1, 0.1]
        state.dist = ControllerDistribution(p, state.dist.p_next, state.dist.p_start,
                                            state.dist.mask_action, state.dist.mask_next,
                                            state.dist.mask_start)
    batch = gdice.ask(state, config)
    state.best_action, state.best_next, state.best_start = (t.copy() for t in batch.take(0))
    state.best_value, state.threshold = 10.0, 100.0
    state.iteration, state.last_improvement = iteration, 0
    return gdice.tell(state, config, batch, np.zeros(4))


def test_collapse_rule_at_its_boundaries():
    # stalled for exactly stall_iterations: restart; one fewer: not yet
    assert stalled(True, iteration=2, stall=3, collapse=0.99)[1]["restarted"] is True
    assert stalled(True, iteration=2, stall=4, collapse=0.99)[1]["restarted"] is False
    # entropy share exactly at the limit (the uniform's share is 1): no collapse
    new, row = stalled(False, iteration=5, stall=1, collapse=1.0)
    assert row["entropy_share"] == 1.0 and row["restarted"] is False and new.restarts == 0
    new, row = stalled(True, iteration=5, stall=1, collapse=1.0)
    assert row["entropy_share"] < 1.0 and row["restarted"] is True and new.restarts == 1


def test_tell_refuses_an_empty_batch_clearly():
    config = gdice.GDiceConfig(n_nodes=2, n_samples=5, n_elites=2)
    state = gdice.init(config, 1, 2, 2)
    empty = gdice.ask(state, config).slice(0, 0)
    with pytest.raises(ConfigError, match=r"^no scored samples to update from \(an empty batch\)$"):
        gdice.tell(state, config, empty, np.zeros(0))
