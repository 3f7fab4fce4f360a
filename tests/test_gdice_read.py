"""G-DICE's ``update="read"``: an elite counts only in the rows its scored episodes read.

Hand-worked rows (``read_frequency``), the update of ``tell`` against the paper's update
(equal where every row was read, untouched rows where none was), the readers of
``training`` and ``fusion`` against ``count_reads`` of the very episodes scored, and the
refusals (no reader, a Python simulator, a reader of the wrong shape)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import load_problem
from stratagem import gdice
from stratagem.controller import ControllerDistribution, SampleBatch
from stratagem.engine.simulate import Reads, count_reads
from stratagem.errors import ConfigError, ValidationError
from stratagem.training import domains_reader, mc_reader, train


def test_read_frequency_by_hand():
    p = np.array([[0.5, 0.5, 0.0], [0.2, 0.3, 0.5]])  # two rows of three entries
    choices = np.array([[0, 2], [1, 2]])  # elite 0 chose 0 and 2; elite 1 chose 1 and 2
    read = np.array([[True, False], [False, False]])
    f = gdice.read_frequency(p, choices, read)
    # row 0: elite 0's one-hot at 0 and elite 1's untested draw counted as p
    np.testing.assert_allclose(f[0], [(1 + 0.5) / 2, 0.5 / 2, 0.0])
    np.testing.assert_allclose(f[1], p[1])  # nobody read row 1: p itself


def _state_and_batch(seed=0):
    dist = ControllerDistribution.uniform(
        2, 3, 3, 2, action_mask=np.array([[1, 1, 1], [1, 0, 1]]), obs_counts=np.array([2, 1]),
        learn_start=True)
    dist = ControllerDistribution(dist.p_action, dist.p_next, dist.p_start, dist.mask_action,
                                  dist.mask_next, dist.mask_start)
    batch = dist.sample(6, np.random.default_rng(seed))
    return gdice.GDiceState(dist=dist), batch


def _reader(entries_fn, reads_fn, calls=None):
    def read(elites, indices, iteration):
        if calls is not None:
            calls.append((indices.copy(), iteration))
        return Reads(entries_fn(elites.action.shape), reads_fn(elites.next.shape))
    return read


CONFIG = dict(n_nodes=3, n_samples=6, n_elites=3, alpha=0.4, learn_start=True)


def test_with_every_row_read_the_update_is_the_papers():
    state, batch = _state_and_batch()
    values = np.array([3.0, 9.0, 1.0, 7.0, 5.0, 0.0])
    calls = []
    ones = _reader(lambda s: np.ones(s, np.int64), lambda s: np.full(s, 2, np.int64), calls)
    paper, _ = gdice.tell(state, gdice.GDiceConfig(**CONFIG), batch, values)
    read, _ = gdice.tell(state, gdice.GDiceConfig(**CONFIG, update="read"), batch, values,
                         reader=ones)
    for name in ("p_action", "p_next", "p_start"):
        np.testing.assert_allclose(getattr(read.dist, name), getattr(paper.dist, name),
                                   atol=1e-12)
    assert [list(i) for i, _ in calls] == [[1, 3, 4]] and calls[0][1] == 0  # best first


def test_with_every_row_read_and_an_entropy_floor_the_update_is_the_papers():
    state, batch = _state_and_batch(2)
    values = np.array([4.0, 1.0, 8.0, 2.0, 6.0, 3.0])
    ones = _reader(lambda s: np.ones(s, np.int64), lambda s: np.ones(s, np.int64))
    paper, _ = gdice.tell(state, gdice.GDiceConfig(**CONFIG, entropy_floor=0.1), batch, values)
    read, _ = gdice.tell(state, gdice.GDiceConfig(**CONFIG, entropy_floor=0.1, update="read"),
                         batch, values, reader=ones)
    for name in ("p_action", "p_next", "p_start"):
        np.testing.assert_allclose(getattr(read.dist, name), getattr(paper.dist, name),
                                   atol=1e-12)


def test_rows_no_elite_read_keep_their_distribution():
    state, batch = _state_and_batch(1)
    values = np.array([3.0, 9.0, 1.0, 7.0, 5.0, 0.0])
    config = gdice.GDiceConfig(**CONFIG, update="read")

    def some_reads(shape):  # only agent 0's node 1, observation 0 was read, by elite 0 only
        r = np.zeros(shape, np.int64)
        r[0, 0, 1, 0] = 4
        return r

    def some_entries(shape):  # node 2 of agent 1 entered by every elite
        e = np.zeros(shape, np.int64)
        e[:, 1, 2] = 1
        return e

    new, _ = gdice.tell(state, config, batch, values, reader=_reader(some_entries, some_reads))
    p0, p1 = state.dist, new.dist
    best = int(np.argmax(values))
    want = (1 - 0.4) * p0.p_next[0, 1, 0] + 0.4 * (np.eye(3)[batch.next[best, 0, 1, 0]]
                                                   + 2 * p0.p_next[0, 1, 0]) / 3
    np.testing.assert_allclose(p1.p_next[0, 1, 0], want / want.sum())
    untouched = np.ones(p0.p_next.shape[:-1], bool)
    untouched[0, 1, 0] = False
    np.testing.assert_array_equal(p1.p_next[untouched], p0.p_next[untouched])
    action_untouched = np.ones(p0.p_action.shape[:-1], bool)
    action_untouched[1, 2] = False
    np.testing.assert_array_equal(p1.p_action[action_untouched], p0.p_action[action_untouched])
    elites = [1, 3, 4]
    counts = np.bincount(batch.action[elites, 1, 2], minlength=3) / 3
    want = 0.6 * p0.p_action[1, 2] + 0.4 * counts
    np.testing.assert_allclose(p1.p_action[1, 2], want / want.sum())
    assert not np.allclose(p1.p_start, p0.p_start)  # every episode reads its start


def test_the_read_update_is_refused_without_a_reader_or_with_a_wrong_one():
    state, batch = _state_and_batch()
    config = gdice.GDiceConfig(**CONFIG, update="read")
    values = np.arange(6.0)
    with pytest.raises(ConfigError, match="update='read' needs a reader"):
        gdice.tell(state, config, batch, values)
    wrong = _reader(lambda s: np.ones(s, np.int64), lambda s: np.ones(s[:-1], np.int64))
    with pytest.raises(ValidationError, match="the reader returned reads of shape"):
        gdice.tell(state, config, batch, values, reader=wrong)


def _dectiger():
    return load_problem("dectiger", 0.9).to_domain(horizon=20)


@pytest.mark.parametrize("crn", [True, False])
def test_the_reader_recounts_the_scored_episodes_of_each_elite(crn):
    domain = _dectiger()
    config = gdice.GDiceConfig(n_nodes=3, n_samples=8, n_elites=3, n_episodes=15, seed=4, crn=crn)
    dist = ControllerDistribution.uniform(2, 3, 3, 2)
    batch = dist.sample(8, np.random.default_rng(2))
    everything = count_reads(domain, batch, 15, seed=4, iteration=6, crn=crn)
    idx = np.array([5, 0, 6])
    elites = SampleBatch(batch.action[idx], batch.next[idx], batch.start[idx])
    got = mc_reader(domain, config)(elites, idx, 6)
    np.testing.assert_array_equal(got.reads, everything.reads[idx])
    np.testing.assert_array_equal(got.entries, everything.entries[idx])


def test_a_reader_over_several_domains_sums_their_episodes():
    model = load_problem("dectiger", 0.9)
    a, b = model.to_domain(horizon=7), model.to_domain(horizon=20)  # different lengths
    batch = ControllerDistribution.uniform(2, 2, 3, 2).sample(3, np.random.default_rng(0))
    got = domains_reader([a, b], [3, 11], 10, True)(batch, np.arange(3), 2)
    want = (count_reads(a, batch, 10, seed=3, iteration=2, crn=True).reads
            + count_reads(b, batch, 10, seed=11, iteration=2, crn=True).reads)
    np.testing.assert_array_equal(got.reads, want)


def test_training_with_the_read_update_differs_from_the_papers_and_keeps_unread_rows():
    """Capture the flag: 64 observations per node, most of them (noisy sensor readings)
    never met in a few episodes. The paper's update moves every row; the read update
    leaves the never-read rows uniform and moves the read ones."""
    from stratagem.domains.ctf import CTFConfig, make_domain

    domain = make_domain(CTFConfig(), "E1", horizon=40)
    base = dict(n_nodes=3, iterations=4, n_samples=16, n_elites=4, n_episodes=10, seed=3,
                final_episodes=20, restart=False, crn=True)
    paper = train(domain, gdice.GDiceConfig(**base), polish=None)
    read = train(domain, gdice.GDiceConfig(**base, update="read"), polish=None)
    start = gdice.init(gdice.GDiceConfig(**base), domain.n_agents, domain.n_actions,
                       domain.n_obs, domain.action_mask(), domain.obs_counts()).dist.p_next
    kept = np.all(read.state.dist.p_next == start, axis=-1)
    moved_by_paper = ~np.all(paper.state.dist.p_next == start, axis=-1)
    assert 0.5 < kept.mean() < 1.0  # most rows never read; some were
    assert moved_by_paper.all()  # the paper's update moves every row
    assert not np.array_equal(read.controller.next, paper.controller.next)


def test_a_python_simulator_counts_the_same_reads_as_the_compiled_domain():
    """The tabular model as a Python simulator: the reads counted by replaying its
    episodes in this process are those of the same episodes traced one by one."""
    from stratagem.domains.python_tabular import tabular_python_domain
    from test_count_reads import _traced

    py = tabular_python_domain(load_problem("dectiger", 0.9), horizon=10)
    batch = ControllerDistribution.uniform(2, 3, 3, 2).sample(3, np.random.default_rng(5))
    got = count_reads(py, batch, 6, seed=2, iteration=1, crn=True)
    for i in range(3):
        entries, reads = _traced(py, batch, i, 6, seed=2, iteration=1)
        np.testing.assert_array_equal(got.reads[i], reads)
        np.testing.assert_array_equal(got.entries[i], entries)
    one = SampleBatch(batch.action[1:2], batch.next[1:2], batch.start[1:2])
    alone = count_reads(py, one, 6, seed=2, iteration=1, crn=False, offset=1)
    np.testing.assert_array_equal(
        alone.reads[0], count_reads(py, batch, 6, seed=2, iteration=1, crn=False).reads[1])
    trained = train(py, gdice.GDiceConfig(n_nodes=2, iterations=2, n_samples=6, n_elites=2,
                                          n_episodes=5, final_episodes=10, update="read"),
                    polish=None)
    assert trained.state.iteration == 2


def test_an_own_scorer_without_reader_is_refused():
    with pytest.raises(ConfigError, match="your own scorer needs its reader too"):
        train(_dectiger(), gdice.GDiceConfig(n_nodes=2, iterations=1, n_samples=4, n_elites=2,
                                             update="read"),
              scorer=lambda batch, it: np.zeros(len(batch)), polish=None)


def test_fusion_reads_the_episodes_its_meta_scorer_runs():
    from stratagem.engine.rng import FUSION_SEED_STRIDE
    from stratagem.fusion import meta_reader

    model = load_problem("dectiger", 0.9)
    domains = [model.to_domain(horizon=h) for h in (5, 9, 14)]
    config = gdice.GDiceConfig(n_nodes=2, n_episodes=32, seed=7, crn=True, update="read")
    batch = ControllerDistribution.uniform(2, 2, 3, 2).sample(2, np.random.default_rng(1))
    got = meta_reader(domains, config)(batch, np.arange(2), 3)
    want = sum(count_reads(d, batch, 32 // 3, seed=7 + FUSION_SEED_STRIDE * j, iteration=3,
                           crn=True).reads for j, d in enumerate(domains))
    np.testing.assert_array_equal(got.reads, want)


# --- the tied phase: the first tied_iterations sample controllers that ignore what they see

def _masked():
    """Agent 0 sees 3 observations, agent 1 two (its third is padding: always node 0)."""
    return ControllerDistribution.uniform(2, 3, 2, 3, obs_counts=np.array([3, 2]))


def test_tied_samples_ignore_the_observation_until_the_tied_phase_ends():
    dist = _masked()
    config = gdice.GDiceConfig(n_nodes=3, n_samples=40, n_elites=4, tied_iterations=2)
    for it in (0, 1):
        b = gdice.ask(gdice.GDiceState(dist=dist, iteration=it), config)
        assert np.all(b.next[:, 0] == b.next[:, 0, :, :1])  # all three observations
        assert np.all(b.next[:, 1, :, 1] == b.next[:, 1, :, 0])
        assert np.all(b.next[:, 1, :, 2] == 0)  # padding stays on node 0
    b = gdice.ask(gdice.GDiceState(dist=dist, iteration=2), config)
    assert not np.all(b.next[:, 0] == b.next[:, 0, :, :1])
    assert np.all(b.next[:, 1, :, 2] == 0)


@pytest.mark.parametrize("update", ["all", "read"])
def test_a_tied_update_keeps_each_nodes_rows_equal(update):
    dist = _masked()
    config = gdice.GDiceConfig(n_nodes=3, n_samples=12, n_elites=3, alpha=0.5, update=update,
                               tied_iterations=5)
    state = gdice.GDiceState(dist=dist)

    def reads(shape):  # each elite read one observation's row of one node only
        r = np.zeros(shape, np.int64)
        r[0, 0, 1, 2] = r[1, 1, 0, 1] = r[2, 0, 2, 0] = 1
        return r

    reader = _reader(lambda s: np.ones(s, np.int64), reads)
    for it in range(3):
        state = replace_iteration(state, it)
        batch = gdice.ask(state, config)
        state, _ = gdice.tell(state, config, batch, np.arange(12.0) * (it + 1), reader=reader)
    p = state.dist.p_next
    np.testing.assert_array_equal(p[0], np.repeat(p[0, :, :1], 3, axis=1))
    np.testing.assert_array_equal(p[1, :, 1], p[1, :, 0])
    assert not np.allclose(p[0, 1, 0], dist.p_next[0, 1, 0])  # read through observation 2
    np.testing.assert_array_equal(p[1, :, 2], np.eye(3)[np.zeros(3, int)])  # padding


def replace_iteration(state, it):
    from dataclasses import replace

    return replace(state, iteration=it)


def test_training_fully_tied_gives_a_controller_that_ignores_the_observation():
    from stratagem.domains.ctf import CTFConfig, make_domain

    domain = make_domain(CTFConfig(), "E1", horizon=40)
    config = gdice.GDiceConfig(n_nodes=3, iterations=3, n_samples=12, n_elites=3, n_episodes=8,
                               final_episodes=10, crn=True, update="read", tied_iterations=3)
    c = train(domain, config, polish=None).controller
    assert np.all(c.next == c.next[:, :, :1])
    with pytest.raises(ConfigError, match="tied_iterations must be a non-negative integer"):
        gdice.GDiceConfig(tied_iterations=-1).validate()


# --- which samples feed the read update: the kept elites, each with its own reads ---------

def _reference_read_update(dist, batch, values, threshold, n_elites, alpha, entries, reads,
                           share_rows=0.0):
    """The read update written out: the best ``n_elites`` samples (ties in sample order) at
    or above ``threshold``; in each row, each kept elite adds its one-hot entry where its
    own episodes read the row and the row's old distribution where they did not; start
    nodes are read by every episode; then mixed with ``alpha`` and normalised."""
    order = sorted(range(len(values)), key=lambda i: (-values[i], i))[:n_elites]
    kept = [i for i in order if values[i] >= threshold]

    def table(p, choices, read):
        out = np.zeros_like(p)
        for i in kept:
            onehot = np.eye(p.shape[-1])[choices[i]]
            out += np.where(read[i][..., None], onehot, p)
        return out / len(kept)

    freq_next = table(dist.p_next, batch.next, reads > 0)
    if share_rows:
        freq_next = gdice.shared_read_frequency(
            dist.p_next, batch.next[kept], reads[kept] > 0,
            gdice.real_observations(dist.mask_next), share_rows)
    start_read = np.ones(batch.start.shape, bool)
    mixed = [(1 - alpha) * p + alpha * f for p, f in (
        (dist.p_action, table(dist.p_action, batch.action, entries > 0)),
        (dist.p_next, freq_next),
        (dist.p_start, table(dist.p_start, batch.start, start_read)))]
    return [m / m.sum(-1, keepdims=True) for m in mixed], kept


@pytest.mark.parametrize("seed, threshold, share_rows", [
    (0, -np.inf, 0.0), (1, 5.0, 0.0), (2, 5.5, 0.0), (3, 5.0, 2.0), (4, -np.inf, 1.5)])
def test_the_read_update_takes_only_the_kept_elites_each_with_its_own_reads(
        seed, threshold, share_rows):
    """12 samples of which the best 5 are the elites, those below the level-set threshold
    left out (values with ties); every sample has reads of its own (about half its rows,
    different counts), handed back by sample index: an update that took a non-elite, an
    elite below the threshold, or another elite's reads for its rows, moves other rows."""
    rng = np.random.default_rng(seed)
    dist = ControllerDistribution.uniform(
        2, 3, 3, 3, action_mask=np.array([[1, 1, 1], [1, 0, 1]]), obs_counts=np.array([3, 2]),
        learn_start=True)
    p = [rng.dirichlet(np.ones(n), size=shape) * m for shape, n, m in (
        (dist.p_action.shape[:-1], 3, dist.mask_action),
        (dist.p_next.shape[:-1], 3, dist.mask_next),
        (dist.p_start.shape[:-1], 3, dist.mask_start))]
    dist = ControllerDistribution(*(q / q.sum(-1, keepdims=True) for q in p), dist.mask_action,
                                  dist.mask_next, dist.mask_start)
    batch = dist.sample(12, np.random.default_rng(seed + 50))
    # the 5th and 6th best tie (sample order decides); two at 5.0 meet a threshold of 5.0
    values = rng.permutation([8.0, 6.0, 5.0, 5.0, 4.0, 4.0, 3.0, 1.0, 1.0, 0.0, 2.0, 3.0])
    all_entries = rng.integers(0, 3, size=(12, *batch.action.shape[1:])) * (
        rng.random((12, *batch.action.shape[1:])) < 0.5)
    all_reads = rng.integers(1, 4, size=(12, *batch.next.shape[1:])) * (
        rng.random((12, *batch.next.shape[1:])) < 0.5)
    seen = []

    def reader(elites, indices, iteration):
        seen.append(indices.copy())
        for i, j in enumerate(indices):  # the batch handed over is those samples
            np.testing.assert_array_equal(elites.next[i], batch.next[j])
        return Reads(all_entries[indices], all_reads[indices])

    config = gdice.GDiceConfig(n_nodes=3, n_samples=12, n_elites=5, alpha=0.35,
                               learn_start=True, update="read", share_rows=share_rows)
    state = gdice.GDiceState(dist=dist, threshold=threshold)
    new, row = gdice.tell(state, config, batch, values, reader=reader)
    want, kept = _reference_read_update(dist, batch, values, threshold, 5, 0.35, all_entries,
                                        all_reads, share_rows)
    assert len(kept) == {-np.inf: 5, 5.0: 4, 5.5: 2}[threshold]
    assert [list(s) for s in seen] == [kept]  # the kept elites, best first
    for name, w in zip(("p_action", "p_next", "p_start"), want, strict=True):
        np.testing.assert_allclose(getattr(new.dist, name), w, rtol=1e-12, atol=1e-15)
    assert new.threshold == values[kept[-1]] and row["n_elites_kept"] == len(kept)
