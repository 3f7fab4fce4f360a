"""The speed work of issue 14 in the engine keeps every number: the two-episode loop of
``kernel_template.evaluate`` and the branch-free draws of the tabular domain."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import load_problem
from stratagem.controller import ControllerDistribution, SampleBatch
from stratagem.domains.tabular import TabularModel, _count_draw, _draw_table
from stratagem.engine import simulate, trace
from stratagem.engine.rng import categorical_cdf, new_stream
from stratagem.engine.simulate import simulate_local
from stratagem.errors import ValidationError


@pytest.mark.parametrize("n_samples, n_episodes", [(1, 1), (3, 3), (2, 5), (4, 2)])
@pytest.mark.parametrize("name", ["dectiger", "recycling"])
def test_every_episode_is_the_one_run_alone(name, n_samples, n_episodes):
    """Odd and even totals: each (sample, episode) equals that episode run alone (``trace``
    on the common stream; a one-sample call at the sample's offset on its own stream)."""
    model = load_problem(name, 0.9)
    domain = model.to_domain(horizon=15)
    dist = ControllerDistribution.uniform(2, 3, max(model.n_actions), max(model.n_obs),
                                          learn_start=True)
    batch = dist.sample(n_samples, np.random.default_rng(5))
    crn = simulate(domain, batch, n_episodes, seed=4, iteration=3, crn=True)
    own = simulate(domain, batch, n_episodes, seed=4, iteration=3)
    from stratagem.controller import Controller

    for i in range(n_samples):
        c = Controller(*(t.copy() for t in batch.take(i)))
        for e in range(n_episodes):
            rec = trace(domain, c, seed=4, episode=e, iteration=3)
            assert crn.returns[i, e] == pytest.approx(float(
                (rec.rewards * domain.discount ** np.arange(rec.rewards.size)).sum()),
                rel=1e-12, abs=1e-12), (i, e)
            assert crn.lengths[i, e] == rec.rewards.size
        alone = simulate_local(domain, batch.slice(i, i + 1), n_episodes, 4, 3, False, offset=i)
        assert np.array_equal(alone.returns[0], own.returns[i])
        first = simulate_local(domain, batch.slice(i, i + 1), 1, 4, 3, False, offset=i)
        assert first.returns[0, 0] == own.returns[i, 0]  # a call of one episode: one lane


def test_a_terminal_episode_ends_its_lane_only():
    """Episodes of different lengths in one call (a terminating domain): each keeps its own."""
    domain = load_problem("dectiger", 0.9).to_domain(horizon=7)
    batch = ControllerDistribution.uniform(2, 2, 3, 2).sample(3, np.random.default_rng(0))
    result = simulate(domain, batch, 3, seed=1)
    assert result.lengths.min() == result.lengths.max() == 7  # tabular: never terminal
    # the capture-the-flag domain does end episodes early
    import stratagem

    ctf = stratagem.ctf_domain(opponent="E1")
    dist = ControllerDistribution.uniform(ctf.n_agents, 2, ctf.n_actions, ctf.n_obs)
    b = dist.sample(1, np.random.default_rng(3))
    r = simulate(ctf, b, 5, seed=2)
    from stratagem.controller import Controller

    c = Controller(*(t.copy() for t in b.take(0)))
    for e in range(5):
        rec = trace(ctf, c, seed=2, episode=e)
        assert r.lengths[0, e] == rec.rewards.size
        assert r.returns[0, e] == pytest.approx(float(
            (rec.rewards * ctf.discount ** np.arange(rec.rewards.size)).sum()), rel=1e-12)


def _rows(rng, n_rows, n):
    p = rng.dirichlet(np.ones(n), n_rows)
    p[rng.random(p.shape) < 0.3] = 0.0  # zero entries: equal neighbouring cdf values
    p[::5, -1] = 0.0
    if n > 2:  # a negative entry (a model loaded without validation): the sums fall back
        p[::3, 1] = -0.4 * p[::3, 0]
    return p


@pytest.mark.parametrize("n", [1, 2, 3, 4, 7])
def test_the_branch_free_draw_is_the_linear_search(n):
    rng = np.random.default_rng(n)
    for p in _rows(rng, 60, n):
        cdf = np.cumsum(p)
        table = _draw_table(p[None], "T", "toy")[0]
        s1, s2 = new_stream(n, 1, 2, 3), new_stream(n, 1, 2, 3)
        for _ in range(50):
            assert _count_draw(s1, table) == categorical_cdf(s2, cdf)
        assert s1[0] == s2[0]  # one uniform per draw


def test_the_draw_table_is_the_cumulative_sum_of_a_valid_model():
    p = np.random.default_rng(0).dirichlet(np.ones(5), (3, 4))
    np.testing.assert_array_equal(_draw_table(p, "T", "toy"), np.cumsum(p, axis=-1))


def test_a_model_with_non_finite_probabilities_is_refused_by_to_domain():
    m = load_problem("dectiger", 0.9)
    bad = TabularModel(m.agent_names, m.state_names, m.action_names, m.obs_names,
                       np.where(m.T > 0.4, np.nan, m.T), m.O, m.R, m.b0, 0.9, name="bad")
    with pytest.raises(ValidationError, match="bad: T holds NaN or infinite"):
        bad.to_domain(horizon=3)


def test_sample_batch_unchanged_by_simulation():
    batch = ControllerDistribution.uniform(2, 2, 3, 2).sample(3, np.random.default_rng(0))
    copy = SampleBatch(batch.action.copy(), batch.next.copy(), batch.start.copy())
    simulate(load_problem("dectiger", 0.9).to_domain(horizon=4), batch, 3)
    assert all(np.array_equal(a, b) for a, b in zip(batch.take(slice(None)),
                                                     copy.take(slice(None)), strict=True))
