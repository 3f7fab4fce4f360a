"""Which random stream, and which candidate, every step uses (issue 15, class 3).

Each stream is recomputed here from scratch: SplitMix64 in plain Python integers
(DESIGN.md §5), whole tabular episodes replayed from it, G-DICE's sampling
generator, and ``train``'s choice between its two candidates on the selection
stream and its final value on yet another stream.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import load_problem
from stratagem import gdice
from stratagem.controller import ControllerDistribution, SampleBatch
from stratagem.engine import FINAL_ITERATION, simulate, simulate_stochastic
from stratagem.engine.rng import bernoulli, categorical_cdf, new_stream, randint, stream_key, uniform
from stratagem.evaluation import EVAL_ITERATION
from stratagem.training import SELECT_ITERATION, mc_scorer, train

MASK = 2**64 - 1
GOLDEN, M1, M2 = 0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB


def mix(z: int) -> int:
    z = ((z ^ (z >> 30)) * M1) & MASK
    z = ((z ^ (z >> 27)) * M2) & MASK
    return z ^ (z >> 31)


def key(seed: int, iteration: int, sample: int, episode: int) -> int:
    h = mix((seed + GOLDEN) & MASK)
    h = mix(h ^ ((iteration + GOLDEN) & MASK))
    h = mix(h ^ ((sample + GOLDEN * 3) & MASK))
    return mix(h ^ ((episode + GOLDEN * 5) & MASK))


class Stream:
    """SplitMix64, written out in Python integers."""

    def __init__(self, seed, iteration=0, sample=0, episode=0):
        self.state = key(seed, iteration, sample, episode)

    def uniform(self) -> float:
        self.state = (self.state + GOLDEN) & MASK
        return float(mix(self.state) >> 11) * 2.0**-53

    def categorical(self, cdf) -> int:
        u = self.uniform() * cdf[-1]
        for j in range(len(cdf) - 1):
            if u < cdf[j]:
                return j
        return len(cdf) - 1


KEYS = [(0, 0, 0, 0), (7, 3, 2, 5), (7, 2, 3, 5), (7, 3, 5, 2), (2**31 - 1, 2**31 - 2, 17, 999),
        (123456789, 0, 0, 1)]


@pytest.mark.parametrize("seed, iteration, sample, episode", KEYS)
def test_stream_keys_and_draws_are_splitmix64(seed, iteration, sample, episode):
    assert int(stream_key(seed, iteration, sample, episode)) == key(seed, iteration, sample, episode)
    rng = new_stream(seed, iteration, sample, episode)
    ref = Stream(seed, iteration, sample, episode)
    cdf = np.cumsum([0.1, 0.0, 0.45, 0.2, 0.25])
    for _ in range(50):
        assert uniform(rng) == ref.uniform()
        assert randint(rng, 7) == min(int(ref.uniform() * 7), 6)
        u = ref.uniform()
        assert bernoulli(rng, 0.3) == (u < 0.3)
        assert categorical_cdf(rng, cdf) == ref.categorical(cdf)
    assert int(rng[0]) == ref.state


def test_every_part_of_the_key_makes_its_own_stream():
    keys = {key(*k) for k in KEYS}
    assert len(keys) == len(KEYS)  # swapping iteration, sample and episode gives other streams
    assert int(stream_key(1, 0, 0, 0)) != int(stream_key(0, 1, 0, 0))
    assert len({EVAL_ITERATION, FINAL_ITERATION, SELECT_ITERATION}) == 3


def test_draws_cover_their_ranges():
    rng = new_stream(3)
    xs = np.array([randint(rng, 5) for _ in range(5000)])
    assert set(xs.tolist()) == {0, 1, 2, 3, 4}
    assert np.all(np.abs(np.bincount(xs) / 5000 - 0.2) < 0.03)
    cdf = np.cumsum([0.5, 0.5, 0.0])  # a last entry of zero mass is never drawn
    assert {categorical_cdf(rng, cdf) for _ in range(500)} == {0, 1}


# --- whole episodes of the tabular kernels, replayed from the stream ------------------------

def replay(domain, action, nxt, start, stream: Stream) -> float:
    """One episode of a deterministic joint controller, in plain Python."""
    t_cdf, o_cdf, rewards, b0_cdf, split, mult = domain.params
    s = stream.categorical(b0_cdf)
    node = [int(start[k]) for k in range(len(start))]
    total, weight = 0.0, 1.0
    for _ in range(domain.horizon):
        ja = sum(int(action[k, node[k]]) * int(mult[k]) for k in range(len(node)))
        reward = rewards[s, ja]
        s = stream.categorical(t_cdf[s, ja])
        jo = stream.categorical(o_cdf[ja, s])
        total += weight * reward
        weight *= domain.discount
        node = [int(nxt[k, node[k], split[jo, k]]) for k in range(len(node))]
    return total


def replay_stochastic(domain, dist: ControllerDistribution, stream: Stream) -> float:
    """One episode of a controller distribution used as a policy, in plain Python."""
    t_cdf, o_cdf, rewards, b0_cdf, split, mult = domain.params
    a_cdf, n_cdf, s_cdf = dist.cdfs()
    s = stream.categorical(b0_cdf)
    n = dist.n_agents
    node, act = [0] * n, [0] * n
    for k in range(n):
        node[k] = stream.categorical(s_cdf[k])
        act[k] = stream.categorical(a_cdf[k, node[k]])
    total, weight = 0.0, 1.0
    for _ in range(domain.horizon):
        ja = sum(act[k] * int(mult[k]) for k in range(n))
        reward = rewards[s, ja]
        s = stream.categorical(t_cdf[s, ja])
        jo = stream.categorical(o_cdf[ja, s])
        total += weight * reward
        weight *= domain.discount
        for k in range(n):
            node[k] = stream.categorical(n_cdf[k, node[k], split[jo, k]])
            act[k] = stream.categorical(a_cdf[k, node[k]])
    return total


@pytest.mark.parametrize("name", ["dectiger", "recycling", "relay4"])
@pytest.mark.parametrize("crn", [False, True])
def test_simulate_episode_e_of_sample_i_uses_stream_seed_iteration_i_e(name, crn):
    model = load_problem(name, 0.9)
    domain = model.to_domain(horizon=12)
    dist = ControllerDistribution.uniform(2, 3, max(model.n_actions), max(model.n_obs),
                                          learn_start=True)
    batch = dist.sample(3, np.random.default_rng(1))
    result = simulate(domain, batch, 4, seed=6, iteration=9, crn=crn)
    for i in range(3):
        for e in range(4):
            stream = Stream(6, 9, 0 if crn else i, e)
            assert result.returns[i, e] == pytest.approx(replay(domain, *batch.take(i), stream),
                                                         rel=1e-12, abs=1e-12), (i, e)


@pytest.mark.parametrize("name", ["dectiger", "broadcastChannel", "relay4"])
def test_stochastic_policy_episodes_replay_from_their_streams(name):
    """Each agent draws from its own rows with its own observation, in the documented order."""
    model = load_problem(name, 0.95)
    domain = model.to_domain(horizon=10)
    rng = np.random.default_rng(3)
    base = ControllerDistribution.uniform(2, 3, max(model.n_actions), max(model.n_obs),
                                          learn_start=True)
    dist = ControllerDistribution(
        rng.dirichlet(np.ones(base.p_action.shape[-1]), base.p_action.shape[:-1]),
        rng.dirichlet(np.ones(3), base.p_next.shape[:-1]),
        rng.dirichlet(np.ones(3), base.p_start.shape[:-1]),
        base.mask_action, base.mask_next, base.mask_start).normalised()
    result = simulate_stochastic(domain, dist, 6, seed=4, iteration=2)
    for e in range(6):
        want = replay_stochastic(domain, dist, Stream(4, 2, 0, e))
        assert result.returns[0, e] == pytest.approx(want, rel=1e-12, abs=1e-12), e


def test_a_chunk_of_a_batch_keeps_its_samples_streams():
    """A backend that splits a batch passes the chunk's offset: sample i keeps stream i."""
    from stratagem.engine.simulate import simulate_local

    model = load_problem("dectiger", 0.9)
    domain = model.to_domain(horizon=9)
    batch = ControllerDistribution.uniform(2, 2, 3, 2).sample(5, np.random.default_rng(2))
    full = simulate(domain, batch, 6, seed=3, iteration=1)
    for lo, hi in [(0, 2), (2, 5), (4, 5)]:
        part = simulate_local(domain, batch.slice(lo, hi), 6, 3, 1, False, offset=lo)
        assert np.array_equal(part.returns, full.returns[lo:hi]), (lo, hi)
    crn = simulate_local(domain, batch.slice(2, 5), 6, 3, 1, True, offset=2)
    assert np.array_equal(crn.returns, simulate(domain, batch, 6, seed=3, iteration=1,
                                                crn=True).returns[2:5])


# --- G-DICE's sampling stream and the Monte Carlo scorer's ------------------------------

def test_ask_draws_from_seed_and_iteration():
    config = gdice.GDiceConfig(n_nodes=3, n_samples=5, seed=13)
    state = gdice.init(config, 2, 3, 2)
    for it in (0, 4):
        state.iteration = it
        batch = gdice.ask(state, config)
        ref = state.dist.sample(5, np.random.default_rng([13, it, 0]))
        for got, want in zip(batch.take(slice(None)), ref.take(slice(None)), strict=True):
            assert np.array_equal(got, want)


@pytest.mark.parametrize("crn", [False, True])
def test_mc_scorer_scores_on_the_iterations_stream(crn):
    model = load_problem("dectiger", 0.9)
    domain = model.to_domain(horizon=8)
    config = gdice.GDiceConfig(n_nodes=2, n_samples=4, n_elites=2, n_episodes=30, seed=3,
                               crn=crn)
    batch = gdice.ask(gdice.init(config, 2, 3, 2), config)
    got = mc_scorer(domain, config)(batch, 5)
    want = simulate(domain, batch, 30, seed=3, iteration=5, crn=crn).mean
    assert np.array_equal(got, want)
    assert not np.array_equal(got, simulate(domain, batch, 30, seed=3, iteration=6, crn=crn).mean)


# --- train: the better candidate on the selection stream, the value on the final stream ------

def noise_scorer(batch: SampleBatch, iteration: int) -> np.ndarray:
    """Scores unrelated to the controllers: the best sample and the mode then differ."""
    return np.random.default_rng([99, iteration]).random(len(batch))


def same(a: SampleBatch, b: SampleBatch) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(a.take(0), b.take(0), strict=True))


def select_score(domains, cand, config) -> float:
    return float(np.mean([simulate(d, cand, config.final_episodes, seed=config.seed,
                                   iteration=SELECT_ITERATION).mean[0] for d in domains]))


def check_train(domains, config):
    # polish off: this pins the choice between the two candidates, which polish then refines
    result = train(domains[0], config, scorer=noise_scorer, final_domains=domains, polish=None)
    best, mode = gdice.best_batch(result.state), result.state.dist.mode()
    if same(best, mode):
        want, label = best, "best-sample"
    else:
        s_best, s_mode = select_score(domains, best, config), select_score(domains, mode, config)
        want, label = (best, "best-sample") if s_best >= s_mode else (mode, "distribution-mode")
    c = result.controller
    assert same(c.batch(), want) and c.meta["selected"] == label
    returns = np.concatenate([simulate(d, want, config.final_episodes, seed=config.seed,
                                       iteration=FINAL_ITERATION).returns[0] for d in domains])
    assert result.value == pytest.approx(returns.mean(), rel=1e-12, abs=1e-12)
    assert result.stderr == pytest.approx(returns.std(ddof=1) / np.sqrt(returns.size), rel=1e-12)
    assert c.meta["value_mc"] == result.value and c.meta["final_episodes"] == returns.size
    # the value is not the selection stream's number (that one is biased by the choice)
    assert result.value != pytest.approx(select_score(domains, want, config), rel=1e-9)
    return label, (None if same(best, mode) else (s_best, s_mode))


def test_train_keeps_the_better_candidate_and_measures_it_afresh():
    model = load_problem("dectiger", 0.9)
    domain = model.to_domain(horizon=10)
    labels = []
    for seed in range(6):
        config = gdice.GDiceConfig(n_nodes=2, iterations=2, n_samples=6, n_elites=2,
                                   final_episodes=60, seed=seed)
        label, scores = check_train([domain], config)
        labels.append(label)
        if scores is not None:
            assert scores[0] != scores[1]  # a real choice was made
    assert set(labels) == {"best-sample", "distribution-mode"}, labels  # both branches are met


def test_train_averages_selection_and_value_over_the_final_domains():
    # with seed 4 the second domain reverses the choice the first alone would make
    model = load_problem("dectiger", 0.9)
    domains = [model.to_domain(horizon=3), model.to_domain(horizon=25)]
    for seed in (0, 4):
        config = gdice.GDiceConfig(n_nodes=2, iterations=2, n_samples=6, n_elites=2,
                                   final_episodes=40, seed=seed)
        check_train(domains, config)
