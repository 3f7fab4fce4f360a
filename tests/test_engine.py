"""The engine against independent references: exact values, its own determinism."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from conftest import load_problem
from stratagem.controller import Controller, ControllerDistribution
from stratagem.engine import simulate, simulate_stochastic, trace
from stratagem.engine.exact import exact_value
from stratagem.engine.rng import new_stream, stream_key, uniform

HORIZON = 30


def random_batch(model, n_nodes, n, seed):
    dist = ControllerDistribution.uniform(
        model.n_agents, n_nodes, max(model.n_actions), max(model.n_obs)
    )
    return dist.sample(n, np.random.default_rng(seed))


@pytest.mark.parametrize("name", ["dectiger", "broadcastChannel", "recycling", "GridSmall"])
def test_monte_carlo_matches_exact_value(name):
    model = load_problem(name, 0.9)
    domain = model.to_domain(horizon=HORIZON)
    batch = random_batch(model, 2, 4, seed=7)
    result = simulate(domain, batch, 4000, seed=11)
    for i in range(len(batch)):
        exact = exact_value(model, batch.take(i), horizon=HORIZON)
        z = (result.mean[i] - exact) / max(result.stderr[i], 1e-12)
        assert abs(z) < 3.0, (name, i, result.mean[i], exact, result.stderr[i])


def test_exact_infinite_horizon_is_the_limit_of_finite_horizons():
    model = load_problem("dectiger", 0.9)
    c = random_batch(model, 3, 1, seed=1).take(0)
    inf = exact_value(model, c)
    assert exact_value(model, c, horizon=400) == pytest.approx(inf, rel=1e-9, abs=1e-9)
    assert exact_value(model, c, horizon=5) != pytest.approx(inf, rel=1e-3)


def test_exact_value_by_hand_for_always_listen():
    # Dec-Tiger, both agents always listen: -2 per step, so -2 (1 - 0.9^H) / (1 - 0.9)
    model = load_problem("dectiger", 0.9)
    listen = model.action_names[0].index("listen")
    c = (np.full((2, 1), listen), np.zeros((2, 1, 2), dtype=np.int64), np.zeros(2, dtype=np.int64))
    assert exact_value(model, c, horizon=10) == pytest.approx(-2 * (1 - 0.9**10) / 0.1)
    assert exact_value(model, c) == pytest.approx(-20.0)


def test_same_seed_same_numbers_for_one_and_two_threads():
    model = load_problem("recycling", 0.9)
    domain = model.to_domain(horizon=HORIZON)
    batch = random_batch(model, 3, 16, seed=3)
    old = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = simulate(domain, batch, 200, seed=5, iteration=2)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = simulate(domain, batch, 200, seed=5, iteration=2)
    finally:
        numba.set_num_threads(old)
    np.testing.assert_array_equal(one.returns, two.returns)
    np.testing.assert_array_equal(one.lengths, two.lengths)


def test_streams_depend_on_every_counter_and_chunks_keep_global_indices():
    keys = {int(stream_key(1, it, i, e)) for it in range(3) for i in range(3) for e in range(3)}
    assert len(keys) == 27
    model = load_problem("dectiger", 0.9)
    domain = model.to_domain(horizon=HORIZON)
    batch = random_batch(model, 2, 6, seed=4)
    whole = simulate(domain, batch, 50, seed=9)
    from stratagem.engine import simulate_local

    part = simulate_local(domain, batch.slice(3, 6), 50, 9, 0, False, offset=3)
    np.testing.assert_array_equal(whole.returns[3:], part.returns)


def test_common_random_numbers_give_equal_returns_to_equal_controllers():
    model = load_problem("dectiger", 0.9)
    domain = model.to_domain(horizon=HORIZON)
    batch = random_batch(model, 2, 1, seed=4)
    twice = type(batch)(*(np.concatenate([t, t]) for t in (batch.action, batch.next, batch.start)))
    crn = simulate(domain, twice, 100, seed=1, crn=True)
    np.testing.assert_array_equal(crn.returns[0], crn.returns[1])
    indep = simulate(domain, twice, 100, seed=1, crn=False)
    assert not np.array_equal(indep.returns[0], indep.returns[1])


def test_uniform_draws_look_uniform():
    rng = new_stream(123)
    draws = np.array([uniform(rng) for _ in range(20000)])
    assert draws.min() >= 0.0 and draws.max() < 1.0
    counts, _ = np.histogram(draws, bins=10, range=(0, 1))
    chi2 = ((counts - 2000) ** 2 / 2000).sum()
    assert chi2 < 30  # 9 degrees of freedom: p ~ 0.0004


def test_trace_replays_episode_of_simulate():
    model = load_problem("dectiger", 0.9)
    domain = model.to_domain(horizon=HORIZON)
    a, n, s = random_batch(model, 3, 1, seed=8).take(0)
    c = Controller(a, n, s)
    result = simulate(domain, c, 5, seed=21)
    for e in range(5):
        tr = trace(domain, c, seed=21, episode=e)
        weights = 0.9 ** np.arange(len(tr.rewards))
        assert float(tr.rewards @ weights) == pytest.approx(result.returns[0, e])
        # the controller tables are followed: each step's action is the node's action
        assert np.array_equal(tr.actions, a[np.arange(2)[None, :], tr.nodes])
        assert np.array_equal(tr.nodes[1:], n[np.arange(2)[None, :], tr.nodes[:-1], tr.obs[:-1]])


def test_stochastic_policy_of_a_deterministic_distribution_matches_exact():
    model = load_problem("broadcastChannel", 0.9)
    domain = model.to_domain(horizon=HORIZON)
    a, n, s = random_batch(model, 2, 1, seed=2).take(0)
    dist = ControllerDistribution.uniform(2, 2, 2, 2)
    onehot = ControllerDistribution(
        np.eye(2)[a], np.eye(2)[n], np.eye(2)[s], dist.mask_action, dist.mask_next, dist.mask_start
    )
    res = simulate_stochastic(domain, onehot, 4000, seed=3)
    exact = exact_value(model, (a, n, s), horizon=HORIZON)
    assert abs(res.mean[0] - exact) < 3 * res.stderr[0] + 1e-9


def test_stochastic_policy_value_is_the_mixture_of_its_start_nodes():
    # a 2-node controller whose start node is drawn 50/50 and whose tables are
    # deterministic is worth the average of the two deterministic start choices
    model = load_problem("dectiger", 0.9)
    domain = model.to_domain(horizon=HORIZON)
    a, n, _ = random_batch(model, 2, 1, seed=5).take(0)
    base = ControllerDistribution.uniform(2, 2, 3, 2, learn_start=True)
    dist = ControllerDistribution(
        np.eye(3)[a], np.eye(2)[n], np.array([[1.0, 0.0], [0.5, 0.5]]),
        base.mask_action, base.mask_next, base.mask_start,
    )
    res = simulate_stochastic(domain, dist, 6000, seed=4)
    v0 = exact_value(model, (a, n, np.array([0, 0])), horizon=HORIZON)
    v1 = exact_value(model, (a, n, np.array([0, 1])), horizon=HORIZON)
    assert abs(res.mean[0] - 0.5 * (v0 + v1)) < 3 * res.stderr[0]
