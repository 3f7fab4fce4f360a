"""G-DICE: finds brute-force optima, improves, updates towards the best samples."""

from __future__ import annotations

import itertools

import numba
import numpy as np
import pytest

from conftest import load_problem
from stratagem import gdice
from stratagem.controller import ControllerDistribution, SampleBatch
from stratagem.engine.exact import exact_value
from stratagem.errors import ConfigError
from stratagem.training import train


def brute_force_one_node(model, discount):
    """The best joint 1-node controller (each agent repeats one action) by enumeration."""
    best = -np.inf
    for acts in itertools.product(*(range(a) for a in model.n_actions)):
        c = (np.array(acts)[:, None], np.zeros((model.n_agents, 1, max(model.n_obs)), dtype=np.int64),
             np.zeros(model.n_agents, dtype=np.int64))
        best = max(best, exact_value(model, c, discount=discount))
    return best


@pytest.mark.parametrize("name", ["dectiger", "broadcastChannel", "recycling"])
def test_one_node_gdice_finds_the_brute_force_optimum(name):
    model = load_problem(name, 0.9)
    optimum = brute_force_one_node(model, 0.9)
    domain = model.to_domain(horizon=120)
    config = gdice.GDiceConfig(n_nodes=1, iterations=15, n_samples=30, n_elites=5, alpha=0.3,
                               n_episodes=300, final_episodes=500, seed=1)
    result = train(domain, config)
    found = exact_value(model, result.controller, discount=0.9)
    assert found == pytest.approx(optimum, abs=1e-6), (name, found, optimum)


def test_elite_mean_rises_on_dectiger():
    model = load_problem("dectiger", 0.9)
    domain = model.to_domain(horizon=30)
    config = gdice.GDiceConfig(n_nodes=3, iterations=25, n_samples=40, n_elites=5, alpha=0.2,
                               n_episodes=100, final_episodes=200, seed=2)
    result = train(domain, config)
    elite = [row["elite_mean"] for row in result.state.history]
    assert np.mean(elite[-5:]) > np.mean(elite[:5]) + 5.0
    assert result.state.history[-1]["entropy"] < result.state.history[0]["entropy"]


def count_scorer(batch: SampleBatch, iteration: int) -> np.ndarray:
    """Synthetic black box: how many nodes of agent 0 emit action 0 (optimum: all)."""
    return (batch.action[:, 0, :] == 0).sum(axis=1).astype(float)


def test_update_moves_towards_the_best_samples_not_the_worst():
    config = gdice.GDiceConfig(n_nodes=4, iterations=20, n_samples=30, n_elites=4, alpha=0.3,
                               restart=False)
    state = gdice.init(config, n_agents=2, n_actions=3, n_obs=2)
    for _ in range(config.iterations):
        batch = gdice.ask(state, config)
        state, _ = gdice.tell(state, config, batch, count_scorer(batch, state.iteration))
    # a reversed sort would drive P(action 0) of agent 0 towards zero
    assert state.dist.p_action[0, :, 0].min() > 0.9
    assert state.best_value == 4.0
    # agent 1 is irrelevant to the score: it stays spread out
    assert state.dist.p_action[1].max() < 0.99


def test_one_tell_with_alpha_one_equals_the_elite_frequencies():
    config = gdice.GDiceConfig(n_nodes=2, n_samples=6, n_elites=2, alpha=1.0)
    state = gdice.init(config, n_agents=1, n_actions=3, n_obs=2)
    batch = gdice.ask(state, config)
    values = np.array([0.0, 5.0, 1.0, 7.0, 2.0, 3.0])
    new, _ = gdice.tell(state, config, batch, values)
    elites = [3, 1]
    expected = np.zeros((1, 2, 3))
    for i in elites:
        for q in range(2):
            expected[0, q, batch.action[i, 0, q]] += 0.5
    np.testing.assert_allclose(new.dist.p_action, expected)
    assert new.threshold == 5.0
    assert new.best_value == 7.0
    np.testing.assert_array_equal(new.best_action, batch.action[3])


def test_level_set_rule_skips_updates_below_the_threshold():
    config = gdice.GDiceConfig(n_nodes=2, n_samples=5, n_elites=2, alpha=0.5)
    state = gdice.init(config, n_agents=1, n_actions=2, n_obs=2)
    batch = gdice.ask(state, config)
    state, _ = gdice.tell(state, config, batch, np.array([10.0, 9.0, 1.0, 1.0, 1.0]))
    assert state.threshold == 9.0
    before = state.dist.p_action.copy()
    batch = gdice.ask(state, config)
    state, row = gdice.tell(state, config, batch, np.array([9.5, 1.0, 1.0, 1.0, 1.0]))
    # only the 9.5 sample clears the threshold: update from it alone
    assert row["n_elites_kept"] == 1
    assert state.threshold == 9.5
    batch = gdice.ask(state, config)
    kept = state.dist.p_action.copy()
    state, row = gdice.tell(state, config, batch, np.zeros(5))
    assert row["n_elites_kept"] == 0
    np.testing.assert_array_equal(state.dist.p_action, kept)
    assert not np.array_equal(before, kept)


def test_entropy_floor_keeps_rows_away_from_collapse():
    config = gdice.GDiceConfig(n_nodes=2, iterations=30, n_samples=10, n_elites=2, alpha=0.9,
                               entropy_floor=0.1, restart=False)
    state = gdice.init(config, n_agents=1, n_actions=4, n_obs=2)
    for _ in range(config.iterations):
        batch = gdice.ask(state, config)
        state, _ = gdice.tell(state, config, batch, count_scorer(batch, 0))
    assert state.dist.p_action.min() >= 0.1 / 4 - 1e-12


def test_masks_are_respected_by_samples_and_updates():
    mask = np.array([[True, False, True], [True, True, True]])
    config = gdice.GDiceConfig(n_nodes=3, iterations=5, n_samples=20, n_elites=3)
    state = gdice.init(config, 2, 3, 2, action_mask=mask, obs_counts=np.array([1, 2]))
    for _ in range(config.iterations):
        batch = gdice.ask(state, config)
        assert not np.any(batch.action[:, 0, :] == 1)
        assert not np.any(batch.next[:, 0, :, 1] != 0)  # padded observation
        assert np.all(batch.start == 0)
        state, _ = gdice.tell(state, config, batch, count_scorer(batch, 0))
    assert np.all(state.dist.p_action[0, :, 1] == 0)


@pytest.mark.parametrize(
    "changes",
    [dict(n_elites=60, n_samples=50), dict(alpha=0.0), dict(alpha=1.5), dict(iterations=-1),
     dict(n_nodes=0), dict(entropy_floor=1.0), dict(n_episodes=0)],
)
def test_impossible_configs_are_refused(changes):
    with pytest.raises(ConfigError):
        gdice.GDiceConfig(**changes).validate()


def test_same_seed_same_controller_with_one_and_two_threads():
    model = load_problem("dectiger", 0.9)
    domain = model.to_domain(horizon=30)
    config = gdice.GDiceConfig(n_nodes=2, iterations=4, n_samples=20, n_elites=3,
                               n_episodes=50, final_episodes=100, seed=9)
    old = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = train(domain, config)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = train(domain, config)
    finally:
        numba.set_num_threads(old)
    np.testing.assert_array_equal(one.controller.action, two.controller.action)
    np.testing.assert_array_equal(one.controller.next, two.controller.next)
    assert one.value == two.value and one.stderr == two.stderr


def test_rows_stay_probability_vectors():
    config = gdice.GDiceConfig(n_nodes=3, n_samples=8, n_elites=3, alpha=0.7)
    state = gdice.init(config, n_agents=2, n_actions=4, n_obs=3)
    rng = np.random.default_rng(0)
    for _ in range(40):
        batch = gdice.ask(state, config)
        state, _ = gdice.tell(state, config, batch, rng.normal(size=8))
        for p in (state.dist.p_action, state.dist.p_next, state.dist.p_start):
            assert np.all(p >= 0)
            np.testing.assert_allclose(p.sum(-1), 1.0, atol=1e-12)


def test_a_distribution_prior_is_used_as_given():
    prior = ControllerDistribution.uniform(1, 2, 2, 2)
    prior.p_action[:] = [[0.9, 0.1], [0.2, 0.8]]
    config = gdice.GDiceConfig(n_nodes=2)
    state = gdice.init(config, 1, 2, 2, prior=prior)
    np.testing.assert_allclose(state.dist.p_action[0], [[0.9, 0.1], [0.2, 0.8]])


# --- collapse detection and restart ------------------------------------------------------

def collapse(config, scorer=count_scorer, iterations=None):
    """Run G-DICE with ``scorer`` and return the states and metric rows."""
    state = gdice.init(config, n_agents=1, n_actions=3, n_obs=2)
    rows = []
    for _ in range(iterations or config.iterations):
        batch = gdice.ask(state, config)
        state, row = gdice.tell(state, config, batch, scorer(batch, state.iteration))
        rows.append(row)
    return state, rows


def test_collapse_without_improvement_restarts_around_the_best_ever():
    config = gdice.GDiceConfig(n_nodes=3, iterations=40, n_samples=20, n_elites=3, alpha=0.9,
                               stall_iterations=3, collapse_entropy=0.05, restart_width=0.5)
    state, rows = collapse(config)
    hits = [i for i, r in enumerate(rows) if r["restarted"]]
    assert hits and state.restarts == len(hits)
    first = hits[0]
    # only after the entropy fell below the share and the best stalled for 3 iterations
    assert rows[first]["entropy_share"] < 0.05
    assert all(r["best_ever"] == rows[first]["best_ever"] for r in rows[first - 3:first + 1])
    # the restart distribution: half the best-ever's entry plus half uniform
    s = gdice.init(config, 1, 3, 2)
    for _ in range(first + 1):
        batch = gdice.ask(s, config)
        s, _ = gdice.tell(s, config, batch, count_scorer(batch, s.iteration))
    p = s.dist.p_action[0]
    best = s.best_action[0]
    np.testing.assert_allclose(p[np.arange(3), best], 0.5 + 0.5 / 3)
    assert s.threshold == -np.inf and s.last_improvement == s.iteration


def test_no_restart_when_disabled_or_still_improving():
    off = gdice.GDiceConfig(n_nodes=3, iterations=40, n_samples=20, n_elites=3, alpha=0.9,
                            stall_iterations=3, restart=False)
    state, rows = collapse(off)
    assert state.restarts == 0 and not any(r["restarted"] for r in rows)
    assert rows[-1]["entropy_share"] < 0.05  # it did collapse: the paper's G-DICE stays there

    def rising(batch, iteration):  # a new best every iteration: never a stall
        return count_scorer(batch, iteration) + iteration

    on = gdice.GDiceConfig(n_nodes=3, iterations=40, n_samples=20, n_elites=3, alpha=0.9,
                           stall_iterations=3)
    state, rows = collapse(on, rising)
    assert state.restarts == 0


def test_restart_escapes_a_trap_that_plain_g_dice_stays_in():
    """Deceptive score: all zeros is a local optimum, all twos the global one."""

    def trap(batch, iteration):
        a = batch.action[:, 0, :]
        return np.where((a == 2).all(axis=1), 10.0, (a == 0).sum(axis=1).astype(float))

    found = {False: 0, True: 0}
    for seed in range(10):
        base = dict(n_nodes=3, iterations=60, n_samples=10, n_elites=3, alpha=0.7, seed=seed,
                    stall_iterations=3, restart_width=0.8)
        for restart in (False, True):
            state, _ = collapse(gdice.GDiceConfig(**base, restart=restart), trap)
            found[restart] += state.best_value == 10.0
            assert (state.restarts > 0) == restart
    assert found[True] >= 6 and found[True] > found[False] + 2, found


def test_restart_counters_survive_a_checkpoint(tmp_path):
    from stratagem.checkpoint import load_state, save_state

    config = gdice.GDiceConfig(n_nodes=3, iterations=30, n_samples=20, n_elites=3, alpha=0.9,
                               stall_iterations=3)
    state, _ = collapse(config)
    assert state.restarts > 0
    save_state(tmp_path, state)
    back, _ = load_state(tmp_path)
    assert (back.restarts, back.last_improvement) == (state.restarts, state.last_improvement)


@pytest.mark.parametrize("changes", [dict(stall_iterations=0), dict(collapse_entropy=0.0),
                                     dict(restart_width=1.5), dict(restart=1)])
def test_impossible_restart_settings_are_refused(changes):
    with pytest.raises(ConfigError):
        gdice.GDiceConfig(**changes).validate()
