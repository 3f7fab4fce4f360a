"""``engine.simulate.count_reads``: the node entries and next-node look-ups of the episodes
``simulate`` scores, checked against those episodes recorded one by one (``trace``), on
a tabular problem (every action ends every step) and on capture the flag (macro-actions
of different lengths: a row is read only when its agent's macro-action ends)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import load_problem
from stratagem.controller import Controller, ControllerDistribution, SampleBatch
from stratagem.domains.ctf import CTFConfig, make_domain
from stratagem.engine import trace
from stratagem.engine.simulate import count_reads
from stratagem.errors import ValidationError


def _domain(name):
    if name == "ctf":  # asymmetric teams: agents differ in where they start and what they see
        return make_domain(CTFConfig(n_blue=3, n_red=2), "E2", horizon=40)
    return load_problem(name, 0.9).to_domain(horizon=25)


def _batch(domain, n, seed, nodes=3):
    dist = ControllerDistribution.uniform(domain.n_agents, nodes, domain.n_actions, domain.n_obs,
                                          domain.action_mask(), domain.obs_counts())
    return dist.sample(n, np.random.default_rng(seed))


def _traced(domain, batch, i, n_episodes, seed, iteration):
    """Entries and reads of sample i's episodes, counted from their traces (stream of sample 0)."""
    a, nx, s = batch.take(i)
    c = Controller(a, nx, s)
    entries = np.zeros(a.shape, dtype=np.int64)
    reads = np.zeros(nx.shape, dtype=np.int64)
    agents = np.arange(a.shape[0])
    for e in range(n_episodes):
        tr = trace(domain, c, seed=seed, episode=e, iteration=iteration)
        entries[agents, s] += 1
        steps = len(tr.rewards)
        # an episode that ended before the horizon ended on a terminal step, which moves no
        # one; one that ran to the horizon read its last step's rows too
        moved = tr.done[: steps - 1] if steps < domain.horizon else tr.done
        t, k = np.nonzero(moved)
        np.add.at(reads, (k, tr.nodes[t, k], tr.obs[t, k]), 1)
        np.add.at(entries, (k, nx[k, tr.nodes[t, k], tr.obs[t, k]]), 1)
    return entries, reads


@pytest.mark.parametrize("name", ["dectiger", "ctf"])
@pytest.mark.slow  # over a second (docs/testing.md)
def test_reads_are_those_of_the_traced_episodes(name):
    domain = _domain(name)
    batch = _batch(domain, 3, seed=5)
    r = count_reads(domain, batch, 12, seed=9, iteration=4, crn=True)
    assert r.entries.shape == batch.action.shape and r.reads.shape == batch.next.shape
    for i in range(len(batch)):
        entries, reads = _traced(domain, batch, i, 12, seed=9, iteration=4)
        assert np.array_equal(r.reads[i], reads), (name, i)
        assert np.array_equal(r.entries[i], entries), (name, i)
    # every read moves its agent into a node: entries = starts + reads, agent by agent
    per_agent = r.reads.sum(axis=(2, 3)) + 12
    assert np.array_equal(r.entries.sum(axis=2), per_agent)
    assert len(np.unique(per_agent)) > 1 or name == "dectiger"  # CTF agents' counts differ


def test_without_common_random_numbers_each_sample_reads_its_own_stream():
    domain = _domain("ctf")
    batch = _batch(domain, 4, seed=6)
    r = count_reads(domain, batch, 10, seed=3, iteration=2, crn=False)
    entries, reads = _traced(domain, batch, 0, 10, seed=3, iteration=2)  # sample 0: stream 0
    assert np.array_equal(r.reads[0], reads) and np.array_equal(r.entries[0], entries)
    for i in range(1, 4):  # sample i alone at offset i: the numbers of the whole batch
        one = SampleBatch(batch.action[i:i + 1], batch.next[i:i + 1], batch.start[i:i + 1])
        alone = count_reads(domain, one, 10, seed=3, iteration=2, crn=False, offset=i)
        assert np.array_equal(alone.reads[0], r.reads[i])
        assert np.array_equal(alone.entries[0], r.entries[i])
    same = SampleBatch(*(np.repeat(t[:1], 4, axis=0) for t in (batch.action, batch.next,
                                                                batch.start)))
    own = count_reads(domain, same, 10, seed=3, iteration=2, crn=False).reads
    assert not all(np.array_equal(own[0], own[i]) for i in range(1, 4))  # streams differ


def test_bad_calls_are_refused():
    domain = _domain("dectiger")
    batch = _batch(domain, 2, seed=1)
    with pytest.raises(ValidationError, match="n_episodes must be at least 1"):
        count_reads(domain, batch, 0)
    wrong = SampleBatch(batch.action, batch.next[:, :, :, :1], batch.start)
    with pytest.raises(ValidationError):
        count_reads(domain, wrong, 5)
