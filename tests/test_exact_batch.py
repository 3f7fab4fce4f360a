"""The batched exact scorer (numba, all samples in one call) against the per-controller one.

``exact_values`` must give the numbers ``exact_value`` (scipy, one controller at a
time) gives, to rounding, on shipped problems and random models with agents that
differ in actions and observations, for 1 to 4 agents, several controller sizes,
finite horizons (discount 1 included) and the infinite horizon (dense solve and
value iteration both); and refuse a joint node space past its limits with a
message that says what to do.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from conftest import load_problem
from stratagem.controller import ControllerDistribution, SampleBatch
from stratagem.domains.tabular import TabularModel
from stratagem.engine import exact
from stratagem.engine.exact import exact_scorer, exact_value, exact_values
from stratagem.errors import ValidationError

REL = 1e-9


def batch_for(model: TabularModel, n_nodes: int, n: int, seed: int) -> SampleBatch:
    domain = model.to_domain(5)
    dist = ControllerDistribution.uniform(model.n_agents, n_nodes, domain.n_actions,
                                          domain.n_obs, domain.action_mask(),
                                          domain.obs_counts(), learn_start=True)
    return dist.sample(n, np.random.default_rng(seed))


def random_model(seed: int, n_agents: int) -> TabularModel:
    """A random Dec-POMDP whose agents differ in their numbers of actions and observations."""
    rng = np.random.default_rng(seed)
    s = int(rng.integers(1, 5))
    n_act = tuple(int(x) for x in rng.integers(1, 4, n_agents))
    n_obs = tuple(int(x) for x in rng.integers(1, 4, n_agents))
    ja, jo = math.prod(n_act), math.prod(n_obs)

    def rows(shape):
        p = rng.random(shape) * (rng.random(shape) < 0.6)  # some zeros
        p[..., 0] += p.sum(-1) == 0
        return p / p.sum(-1, keepdims=True)

    return TabularModel(
        agent_names=tuple(f"agent{i}" for i in range(n_agents)),
        state_names=tuple(f"s{i}" for i in range(s)),
        action_names=tuple(tuple(f"a{j}" for j in range(n)) for n in n_act),
        obs_names=tuple(tuple(f"o{j}" for j in range(n)) for n in n_obs),
        T=rows((s, ja, s)), O=rows((ja, s, jo)), R=rng.normal(0, 5, (s, ja)),
        b0=rows((s,)), discount=0.9, name=f"random{seed}",
    ).validate()


def reference(model, batch, discount, horizon):
    return np.array([exact_value(model, batch.take(i), discount, horizon)
                     for i in range(len(batch))])


def assert_close(got, want):
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=REL, atol=REL)


@pytest.mark.parametrize("name", ["dectiger", "recycling", "broadcastChannel", "GridSmall"])
@pytest.mark.parametrize("n_nodes", [1, 2, 3])
def test_batched_equals_per_controller_on_shipped_problems(name, n_nodes):
    model = load_problem(name)
    batch = batch_for(model, n_nodes, 12, seed=n_nodes)
    for discount, horizon in ((0.9, 1), (0.9, 37), (1.0, 20), (0.95, None)):
        assert_close(exact_values(model, batch, discount, horizon),
                     reference(model, batch, discount, horizon))


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("n_agents", [1, 2, 3, 4])
def test_batched_equals_per_controller_on_random_models_with_unequal_agents(seed, n_agents):
    model = random_model(seed * 10 + n_agents, n_agents)
    n_nodes = 1 + seed % 3
    batch = batch_for(model, n_nodes, 6, seed=seed)
    for discount, horizon in ((0.9, 12), (1.0, 9), (0.9, None)):
        assert_close(exact_values(model, batch, discount, horizon),
                     reference(model, batch, discount, horizon))


def test_infinite_horizon_by_value_iteration_equals_the_linear_solve(monkeypatch):
    """Past the dense-solve size the infinite horizon is value iteration: same values."""
    model = load_problem("recycling")
    batch = batch_for(model, 3, 10, seed=4)
    want = reference(model, batch, 0.9, None)
    dense = exact_values(model, batch, 0.9)
    monkeypatch.setattr(exact, "DENSE_MAX", 0)
    iterated = exact_values(model, batch, 0.9)
    assert_close(dense, want)
    assert_close(iterated, want)
    assert not np.array_equal(dense, iterated)  # really two computations


def test_scorer_matches_and_ignores_the_iteration():
    model = load_problem("dectiger")
    batch = batch_for(model, 3, 50, seed=1)
    score = exact_scorer(model, 0.9, 100)
    assert_close(score(batch, 0), reference(model, batch, 0.9, 100))
    assert np.array_equal(score(batch, 0), score(batch, 7))


def test_same_values_for_one_and_two_threads():
    model = load_problem("broadcastChannel")
    batch = batch_for(model, 3, 40, seed=2)
    old = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = exact_values(model, batch, 0.9, 50)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = exact_values(model, batch, 0.9, 50)
    finally:
        numba.set_num_threads(old)
    assert np.array_equal(one, two)


def test_an_empty_batch_and_horizon_zero():
    model = load_problem("dectiger")
    batch = batch_for(model, 2, 3, seed=0)
    assert exact_values(model, batch.slice(0, 0), 0.9, 10).shape == (0,)
    assert np.array_equal(exact_values(model, batch, 0.9, 0), np.zeros(3))


def test_a_joint_node_space_past_the_limit_is_refused_clearly(monkeypatch):
    model = load_problem("dectiger")
    batch = batch_for(model, 3, 2, seed=0)
    monkeypatch.setattr(exact, "MAX_PAIRS", 17)  # dectiger, 3 nodes: 2 x 9 = 18 pairs
    with pytest.raises(ValidationError, match=r"18 \(state, joint node\) pairs.*--score mc"):
        exact_values(model, batch, 0.9, 10)
    monkeypatch.setattr(exact, "MAX_PAIRS", 10**9)
    monkeypatch.setattr(exact, "MAX_JOINT_NEXT", 35)  # 9 joint nodes x 4 joint observations
    with pytest.raises(ValidationError, match=r"next-joint-node table of 36 entries"):
        exact_values(model, batch, 0.9, 10)


def test_bad_batches_and_settings_are_clear_errors():
    model = load_problem("dectiger")
    batch = batch_for(model, 2, 2, seed=0)
    with pytest.raises(ValidationError, match="discount below 1"):
        exact_values(model, batch, 1.0)
    bad = SampleBatch(batch.action.copy(), batch.next.copy(), batch.start.copy())
    bad.action[0, 1, 0] = 3  # dectiger agents have 3 actions
    with pytest.raises(ValidationError, match="actions outside"):
        exact_values(model, bad, 0.9, 5)
    bad = SampleBatch(batch.action.copy(), batch.next.copy(), batch.start.copy())
    bad.next[1, 0, 1, 0] = 2
    with pytest.raises(ValidationError, match="node indices outside"):
        exact_values(model, bad, 0.9, 5)
    with pytest.raises(ValidationError, match="agents"):
        exact_values(model, SampleBatch(batch.action[:, :1], batch.next[:, :1],
                                        batch.start[:, :1]), 0.9, 5)


def test_repeated_controllers_are_valued_once_with_the_same_numbers(monkeypatch):
    model = load_problem("recycling")
    base = batch_for(model, 3, 5, seed=9)
    pick = np.array([0, 1, 0, 2, 2, 2, 3, 4, 0, 1, 4, 3])
    batch = SampleBatch(base.action[pick], base.next[pick], base.start[pick])
    seen = []
    real = exact._batch_values

    def spy(*args):
        seen.append(len(args[7]))  # the action tables handed to the kernel
        return real(*args)

    monkeypatch.setattr(exact, "_batch_values", spy)
    got = exact_values(model, batch, 0.9, 25)
    assert seen == [5]
    assert np.array_equal(got, exact_values(model, base, 0.9, 25)[pick])
    assert_close(got, reference(model, batch, 0.9, 25))


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs two numba threads")
def test_small_batches_run_on_one_thread_and_the_thread_count_comes_back(monkeypatch):
    model = load_problem("recycling")
    base = batch_for(model, 3, 6, seed=4)
    want = real_values(model, base)
    seen = []
    real = exact._batch_values

    def spy(*args):
        seen.append(numba.get_num_threads())
        if len(args[7]) == 1:
            raise RuntimeError("a kernel that fails")
        return real(*args)

    monkeypatch.setattr(exact, "_batch_values", spy)
    old = numba.get_num_threads()
    try:
        numba.set_num_threads(2)
        for n in (2, exact.SERIAL_MAX_SAMPLES + 1):
            sub = base.slice(0, n)
            assert np.array_equal(exact_values(model, sub, 0.9, 20), want[:n])
        with pytest.raises(RuntimeError, match="a kernel that fails"):
            exact_values(model, base.slice(0, 1), 0.9, 20)
        assert seen == [1, 2, 1] and numba.get_num_threads() == 2
    finally:
        numba.set_num_threads(old)


def real_values(model, batch):
    """Each controller of ``batch`` valued alone (20 steps, discount 0.9)."""
    return np.concatenate([exact_values(model, batch.slice(i, i + 1), 0.9, 20)
                           for i in range(len(batch))])
