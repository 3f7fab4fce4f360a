"""Unit tests of fusion's pieces: the prior of the unified controllers, the meta scorer
(eq. 4), ``fuse``'s wiring into ``train``, and ``stratagem_of``. Fast: ``simulate`` and
``train`` are replaced by recorders where the wiring is what is tested."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from stratagem import fusion, gdice
from stratagem.controller import Controller
from stratagem.engine.rng import FUSION_SEED_STRIDE
from stratagem.errors import ConfigError, ValidationError
from stratagem.fusion import fusion_prior, meta_scorer, stratagem_of


def ctrl(action, nxt, start) -> Controller:
    return Controller(np.asarray(action, dtype=np.int64), np.asarray(nxt, dtype=np.int64),
                      np.asarray(start, dtype=np.int64))


# three stratagems of 1, 2 and 3 nodes, two agents that differ, three observations
A = ctrl([[2], [1]], [[[0, 0, 0]], [[0, 0, 0]]], [0, 0])
B = ctrl([[0, 1], [2, 0]], [[[1, 0, 1], [1, 1, 0]], [[0, 0, 1], [0, 1, 1]]], [1, 0])
C = ctrl([[1, 2, 0], [0, 0, 2]],
         [[[1, 2, 0], [2, 2, 1], [0, 1, 2]], [[2, 0, 1], [0, 2, 2], [1, 1, 0]]], [2, 1])
STRATS = [A, B, C]
OFFSETS = [0, 1, 3]


def expected_prior(strats, n_actions, counts, sp):
    """The prior recomputed entry by entry (before normalisation, which leaves it unchanged)."""
    sizes = [c.n_nodes for c in strats]
    total = sum(sizes)
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    owner = np.repeat(np.arange(len(strats)), sizes)
    n_agents, n_obs = strats[0].n_agents, strats[0].n_obs
    pa = np.zeros((n_agents, total, n_actions))
    pn = np.zeros((n_agents, total, n_obs, total))
    ps = np.zeros((n_agents, total))
    for s, c in enumerate(strats):
        for k in range(n_agents):
            for q in range(c.n_nodes):
                u = offsets[s] + q
                pa[k, u, c.action[k, q]] = 1
                for o in range(n_obs):
                    own = offsets[s] + c.next[k, q, o]
                    n_other = (owner != s).sum()
                    if o >= counts[k] or n_other == 0:
                        pn[k, u, o, own] = 1
                    else:
                        pn[k, u, o, owner != s] = sp / n_other
                        pn[k, u, o, own] = 1 - sp
            ps[k, offsets[s] + c.start[k]] = 1
    ps /= ps.sum(axis=1, keepdims=True)
    return pa, pn, ps, owner


@pytest.mark.parametrize("sp", [0.0, 0.15, 0.6])
@pytest.mark.parametrize("counts", [None, [3, 2], [1, 3]])
def test_prior_matches_its_definition(sp, counts):
    prior, owner = fusion_prior(STRATS, n_actions=3, obs_counts=counts, switch_prior=sp)
    pa, pn, ps, own = expected_prior(STRATS, 3, [3, 3] if counts is None else counts, sp)
    assert owner.shape == (2, 6)
    np.testing.assert_array_equal(owner, [own, own])
    np.testing.assert_allclose(prior.p_action, pa)
    np.testing.assert_allclose(prior.p_next, pn)
    np.testing.assert_allclose(prior.p_start, ps)
    for mask in (prior.mask_action, prior.mask_next, prior.mask_start):
        assert mask.dtype == bool  # gdice negates the masks (~mask)
    np.testing.assert_array_equal(prior.mask_action, pa > 0)
    np.testing.assert_array_equal(prior.mask_start, ps > 0)
    # the mask allows switching even where the prior weight is 0 (sp = 0); padded
    # observations allow only the own edge
    c = [3, 3] if counts is None else counts
    for k in range(2):
        for o in range(3):
            allowed = prior.mask_next[k, :, o].sum(axis=1)
            if o >= c[k]:
                assert allowed.tolist() == [1] * 6
            else:
                # own edge + the nodes of the other stratagems
                assert allowed.tolist() == [1 + 5, 1 + 4, 1 + 4, 1 + 3, 1 + 3, 1 + 3]
    if sp > 0:
        np.testing.assert_array_equal(prior.mask_next, pn > 0)


def test_prior_own_edge_and_switch_weights_are_not_swapped():
    prior, _ = fusion_prior([A, B], n_actions=3, switch_prior=0.3)
    # node 0 (stratagem A, agent 0) on every observation: own edge 0.7, B's two nodes 0.15
    np.testing.assert_allclose(prior.p_next[0, 0, 2], [0.7, 0.15, 0.15])
    # node 2 (B's node 1), agent 1, obs 2: own edge to B's node 1 (= 2), A's one node 0.3
    np.testing.assert_allclose(prior.p_next[1, 2, 2], [0.3, 0.0, 0.7])
    # start nodes: A's 0 and B's start, uniform
    np.testing.assert_allclose(prior.p_start, [[0.5, 0, 0.5], [0.5, 0.5, 0]])


def test_one_stratagem_keeps_its_own_edges():
    prior, owner = fusion_prior([B], n_actions=3, switch_prior=0.4)
    assert owner.tolist() == [[0, 0], [0, 0]]
    for k in range(2):
        for q in range(2):
            for o in range(3):
                expect = np.zeros(2)
                expect[B.next[k, q, o]] = 1
                np.testing.assert_array_equal(prior.p_next[k, q, o], expect)
                np.testing.assert_array_equal(prior.mask_next[k, q, o], expect > 0)


@pytest.mark.parametrize("sp", [-0.01, 1.0, 1.5])
def test_switch_prior_outside_range_is_refused(sp):
    with pytest.raises(ValidationError, match=r"switch_prior must lie in \[0, 1\), got"):
        fusion_prior(STRATS, n_actions=3, switch_prior=sp)


def test_incompatible_stratagems_messages():
    with pytest.raises(ValidationError, match="^fusion needs at least one stratagem$"):
        fusion_prior([], n_actions=3)
    three = ctrl(np.zeros((3, 1)), np.zeros((3, 1, 3)), np.zeros(3))
    with pytest.raises(ValidationError, match="stratagem 2 has 3 agents, stratagem 0 has 2"):
        fusion_prior([A, B, three], n_actions=3)
    two_obs = ctrl(np.zeros((2, 1)), np.zeros((2, 1, 2)), np.zeros(2))
    with pytest.raises(ValidationError,
                       match="stratagem 1 handles 2 observations, stratagem 0 handles 3"):
        fusion_prior([A, two_obs, B], n_actions=3)
    fusion_prior([A], n_actions=3)  # one stratagem is enough


def test_meta_scorer_means_over_domains_with_their_own_streams(monkeypatch):
    calls = []

    def fake_simulate(domain, batch, n, *, seed, iteration, crn, backend):
        calls.append((domain, n, seed, iteration, crn, backend))
        return SimpleNamespace(mean=np.asarray(batch, dtype=float) * domain + seed % 5)

    monkeypatch.setattr(fusion, "simulate", fake_simulate)
    config = gdice.GDiceConfig(n_episodes=10, seed=11, crn=False)
    domains = [1.0, 2.0, 5.0]
    score = meta_scorer(domains, config, backend="bk")
    batch = [1.0, 3.0]
    got = score(batch, 4)
    seeds = [11 + FUSION_SEED_STRIDE * j for j in range(3)]
    assert calls == [(d, 3, s, 4, False, "bk") for d, s in zip(domains, seeds, strict=True)]
    expect = np.mean([np.asarray(batch) * d + s % 5 for d, s in zip(domains, seeds, strict=True)],
                     axis=0)
    np.testing.assert_allclose(got, expect)
    # fewer episodes than domains: still one episode each
    calls.clear()
    meta_scorer(domains, gdice.GDiceConfig(n_episodes=2, seed=0), None)(batch, 0)
    assert [c[1] for c in calls] == [1, 1, 1]
    assert [c[4] for c in calls] == [gdice.GDiceConfig().crn] * 3


def fake_domain(n_agents=2, n_actions=3, counts=(3, 2)):
    return SimpleNamespace(n_agents=n_agents, n_actions=n_actions,
                           obs_counts=lambda: np.asarray(counts))


def recording_train(record):
    def fake_train(domain, config, **kw):
        record.update(domain=domain, config=config, **kw)
        prior = kw["prior"]
        c = Controller(prior.p_action.argmax(-1), prior.p_next.argmax(-1), prior.p_start.argmax(-1))
        return SimpleNamespace(controller=c)
    return fake_train


def test_fuse_wires_prior_scorer_and_final_domains_into_train(monkeypatch):
    record = {}
    monkeypatch.setattr(fusion, "train", recording_train(record))
    d0, d1 = fake_domain(), fake_domain()
    config = gdice.GDiceConfig(n_nodes=2, learn_start=False, seed=5, iterations=3)
    result = fusion.fuse([A, B, C], [d0, d1], config, switch_prior=0.25, run_dir="rd",
                         resume=True, progress=True, backend="bk", label="lab")
    assert record["domain"] is d0
    fc = record["config"]
    assert fc.n_nodes == 6 and fc.learn_start is True
    assert fc.seed == 5 and fc.iterations == 3
    assert record["run_dir"] == "rd" and record["resume"] is True and record["progress"] is True
    assert record["backend"] == "bk" and record["label"] == "lab"
    assert record["final_domains"] == [d0, d1] and record["polish"] is None
    # the prior uses the domain's observation counts and the switch prior
    expect, _ = fusion_prior([A, B, C], 3, [3, 2], 0.25)
    np.testing.assert_allclose(record["prior"].p_next, expect.p_next)
    # the scorer is the meta scorer over both domains
    calls = []
    monkeypatch.setattr(fusion, "simulate", lambda d, b, n, **kw: calls.append((d, kw["backend"], kw["seed"]))
                        or SimpleNamespace(mean=np.zeros(len(b))))
    record["scorer"]([0.0], 0)
    assert calls == [(d0, "bk", 5), (d1, "bk", 5 + FUSION_SEED_STRIDE)]
    c = result.controller
    np.testing.assert_array_equal(c.node_owner, [[0, 1, 1, 2, 2, 2]] * 2)
    assert c.stratagem_names == ("C1", "C2", "C3")
    assert c.meta["fusion"] == {"switch_prior": 0.25, "n_training_weights": 2}
    record.clear()
    result = fusion.fuse([A, B], [d0], config, names=["x", "y"])
    assert result.controller.stratagem_names == ("x", "y")
    # the defaults: a fresh, silent run labelled "fusion", no backend
    assert record["resume"] is False and record["progress"] is False
    assert record["label"] == "fusion" and record["run_dir"] is None and record["backend"] is None


def test_fuse_refuses_bad_domains(monkeypatch):
    monkeypatch.setattr(fusion, "train", recording_train({}))
    config = gdice.GDiceConfig()
    with pytest.raises(ValidationError,
                       match=r"^fusion needs at least one training domain \(switching weights\)$"):
        fusion.fuse([A], [], config)
    with pytest.raises(ValidationError, match="a stratagem has 2 agents but the domain has 3"):
        fusion.fuse([A], [fake_domain(n_agents=3)], config)
    monkeypatch.setenv("STRATAGEM_MAX_WEIGHTS", "2")
    fusion.fuse([A], [fake_domain(), fake_domain()], config)  # at the limit: fine
    with pytest.raises(ConfigError, match=r"training opponents .switching weights.: 3 .*"
                                          r"\(each is simulated every iteration\);"):
        fusion.fuse([A], [fake_domain()] * 3, config)


def test_stratagem_of_reads_each_agents_owner_table():
    c = ctrl(np.zeros((2, 3)), np.zeros((2, 3, 1)), np.zeros(2))
    with pytest.raises(ValidationError, match="not fused"):
        stratagem_of(c, np.zeros((1, 2), dtype=np.int64))
    with pytest.raises(ValidationError,
                       match="^this controller is not fused: it has no node_owner table$"):
        stratagem_of(c, np.zeros((1, 2), dtype=np.int64))
    c.node_owner = np.array([[0, 1, 2], [2, 0, 1]])
    nodes = np.array([[0, 0], [1, 2], [2, 1]])
    assert stratagem_of(c, nodes).tolist() == [[0, 2], [1, 1], [2, 0]]
