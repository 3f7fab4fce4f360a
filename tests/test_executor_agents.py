"""Agents that differ (issue 15, classes 1 and 5).

A team whose agents have the same tables, the same seed or the same observations
hides every bug that mixes agents up. Here each agent has its own tables, its own
observations and its own seed, and stochastic policies are checked against an
exact expectation worked out independently (a small dense Markov chain over
(state, node of agent 0, node of agent 1)) on several problems, sizes and seeds.
"""

from __future__ import annotations

import hashlib
import random

import numpy as np
import pytest

from conftest import load_problem
from stratagem.controller import Controller, ControllerDistribution
from stratagem.controller_io import StochasticController
from stratagem.engine import simulate_stochastic
from stratagem.engine.exact import exact_value
from stratagem.executor import AgentExecutor, TeamExecutor, agent_seed


def random_policy(n_agents, n_nodes, n_actions, n_obs, seed, sparse=True) -> ControllerDistribution:
    """Rows that differ from agent to agent, node to node; some entries zero."""
    rng = np.random.default_rng(seed)
    base = ControllerDistribution.uniform(n_agents, n_nodes, n_actions, n_obs, learn_start=True)

    def rows(shape):
        p = rng.dirichlet(np.full(shape[-1], 0.6), size=shape[:-1])
        if sparse and shape[-1] > 2:
            p = np.where(rng.random(p.shape) < 0.25, 0.0, p) + 1e-3 * (p == p.max(-1, keepdims=True))
        return p

    return ControllerDistribution(rows(base.p_action.shape), rows(base.p_next.shape),
                                  rows(base.p_start.shape), base.mask_action, base.mask_next,
                                  base.mask_start).normalised()


def stochastic_value(model, dist: ControllerDistribution, horizon: int, discount: float) -> float:
    """Expected return of a 2-agent stochastic FSC, by dynamic programming over (s, q0, q1).

    Each agent draws its action on entering a node and its next node from its own
    observation; V_t(s, q0, q1) sums over both agents' actions, the next state, the
    joint observation and both agents' next nodes.
    """
    assert dist.n_agents == 2
    a0, a1 = model.n_actions
    o0, o1 = model.n_obs
    S = model.n_states
    pa0, pa1 = dist.p_action[0][:, :a0], dist.p_action[1][:, :a1]  # (Q, A)
    pn0, pn1 = dist.p_next[0][:, :o0], dist.p_next[1][:, :o1]  # (Q, O, Q)
    R = model.R.reshape(S, a0, a1)
    T = model.T.reshape(S, a0, a1, S)
    O = model.O.reshape(a0, a1, S, o0, o1)
    q = dist.n_nodes
    v = np.zeros((S, q, q))
    for _ in range(horizon):
        # X[q0, q1, s', o0, o1] = sum_{q0', q1'} P0(q0'|q0,o0) P1(q1'|q1,o1) V(s', q0', q1')
        x = np.einsum("aoc,bpd,tcd->abtop", pn0, pn1, v, optimize=True)
        future = np.einsum("sxyt,xytop,abtop->sxyab", T, O, x, optimize=True)
        v = np.einsum("ax,by,sxyab->sab", pa0, pa1, R[..., None, None] + discount * future,
                      optimize=True)
    return float(np.einsum("s,a,b,sab->", model.b0, dist.p_start[0], dist.p_start[1], v))


PROBLEMS = ["dectiger", "broadcastChannel", "recycling", "relay4"]


def test_the_independent_evaluator_agrees_with_exact_value_on_deterministic_controllers():
    for name in PROBLEMS:
        model = load_problem(name, 0.9)
        dist = random_policy(2, 3, max(model.n_actions), max(model.n_obs), seed=1)
        a, n, s = dist.sample(1, np.random.default_rng(2)).take(0)
        eye_a, eye_q = np.eye(dist.p_action.shape[-1]), np.eye(3)
        onehot = ControllerDistribution(eye_a[a], eye_q[n], eye_q[s], dist.mask_action,
                                        dist.mask_next, dist.mask_start)
        assert stochastic_value(model, onehot, 12, 0.9) == pytest.approx(
            exact_value(model, (a, n, s), horizon=12), rel=1e-9, abs=1e-9), name


@pytest.mark.parametrize("name", PROBLEMS)
@pytest.mark.parametrize("n_nodes, seed", [(2, 0), (3, 1), (4, 2)])
def test_stochastic_policy_matches_its_exact_expectation(name, n_nodes, seed):
    horizon, gamma, episodes = 15, 0.9, 3000
    model = load_problem(name, gamma)
    domain = model.to_domain(horizon=horizon)
    dist = random_policy(2, n_nodes, max(model.n_actions), max(model.n_obs), seed=10 + seed)
    want = stochastic_value(model, dist, horizon, gamma)
    res = simulate_stochastic(domain, dist, episodes, seed=seed)
    assert abs(res.mean[0] - want) < 4 * res.stderr[0] + 1e-9, (res.mean[0], want, res.stderr[0])


# --- team executors: every agent its own tables, observations and seed --------------------

def two_agent_stochastic() -> StochasticController:
    """Two agents with the same tables: only their seeds can make them differ."""
    d = random_policy(1, 3, 3, 2, seed=4, sparse=False)
    twice = [np.concatenate([t, t]) for t in (d.p_action, d.p_next, d.p_start)]
    return StochasticController(*twice, twice[0] > 0, twice[1] > 0, twice[2] > 0,
                                agent_names=("R1", "R2"), action_names=(("a", "b", "c"),) * 2,
                                obs_names=(("lo", "hi"),) * 2)


def run(executor, observations):
    out = [executor.reset()]
    for o in observations:
        out.append(executor.act(o))
    return out


def test_agent_seeds_are_a_hash_of_seed_and_agent():
    for seed, agent in [(0, 0), (7, 1), (7, 2), (2**40, 3)]:
        digest = hashlib.sha256(f"stratagem.executor:{seed}:{agent}".encode()).digest()
        assert agent_seed(seed, agent) == int.from_bytes(digest[:8], "little")
    assert len({agent_seed(5, k) for k in range(8)}) == 8
    assert agent_seed(5, 1) != agent_seed(6, 1) and agent_seed(None, 3) is None


def test_each_agent_of_a_team_draws_from_its_own_seed():
    c = two_agent_stochastic()
    team = TeamExecutor(c, seed=11)
    assert [a.seed for a in team.agents] == [agent_seed(11, 0), agent_seed(11, 1)]
    obs = ["lo", "hi", "hi", "lo", "hi"] * 8
    team.reset()
    got = [team.current_actions]
    for o in obs:
        got.append(team.act([o, o]))
    for k in range(2):
        alone = run(AgentExecutor(c, k, seed=agent_seed(11, k)), obs)
        assert [row[k] for row in got] == alone, k
        # the stream is Python's random.Random(agent seed): the start node is its first draw
        first = random.Random(agent_seed(11, k)).random()
        cdf = np.cumsum(c.p_start[k])
        start = min(int(np.searchsorted(cdf, first * cdf[-1], side="right")), 2)
        assert AgentExecutor(c, k, seed=agent_seed(11, k)).current_node == start
    # same tables, same observations, own seeds: the two agents do not move in lockstep
    assert [row[0] for row in got] != [row[1] for row in got]
    again = TeamExecutor(c, seed=11)
    again.reset()
    assert [again.current_actions] + [again.act([o, o]) for o in obs] == got  # reproducible


def test_each_agent_follows_its_own_stochastic_tables():
    """Agent k of a team draws exactly as a one-agent controller made of k's tables."""
    d = random_policy(3, 3, 3, 2, seed=8)
    names = dict(action_names=(("a", "b", "c"),), obs_names=(("lo", "hi"),))
    team = StochasticController(d.p_action, d.p_next, d.p_start, d.mask_action, d.mask_next,
                                d.mask_start, agent_names=("R1", "R2", "R3"),
                                action_names=names["action_names"] * 3,
                                obs_names=names["obs_names"] * 3)
    obs = ["hi", "lo", "lo", "hi", "hi", "lo", "hi"] * 6
    for k in range(3):
        own = StochasticController(*(t[k:k + 1] for t in (d.p_action, d.p_next, d.p_start,
                                                           d.mask_action, d.mask_next, d.mask_start)),
                                   agent_names=("solo",), **names)
        for seed in (1, 2):
            assert run(AgentExecutor(team, k, seed=seed), obs) == run(AgentExecutor(own, 0, seed=seed),
                                                                      obs), (k, seed)
            nodes_team, nodes_own = AgentExecutor(team, k, seed=seed), AgentExecutor(own, 0, seed=seed)
            for o in obs:
                nodes_team.act(o)
                nodes_own.act(o)
                assert nodes_team.current_node == nodes_own.current_node


def test_unseeded_team_agents_are_independent_too():
    c = two_agent_stochastic()
    team = TeamExecutor(c)
    assert [a.seed for a in team.agents] == [None, None]
    team.reset()
    rows = [team.current_actions] + [team.act(["hi", "hi"]) for _ in range(60)]
    assert [r[0] for r in rows] != [r[1] for r in rows]


@pytest.mark.parametrize("name", ["dectiger", "relay4", "broadcastChannel"])
def test_deterministic_team_agents_follow_their_own_tables_and_observations(name):
    model = load_problem(name, 0.9)
    dist = random_policy(2, 4, max(model.n_actions), max(model.n_obs), seed=6)
    for i, (a, n, s) in enumerate(zip(*(t for t in dist.sample(4, np.random.default_rng(3)).take(
            slice(None))), strict=True)):
        c = Controller(a, n, s, agent_names=model.agent_names, action_names=model.action_names,
                       obs_names=model.obs_names)
        team = TeamExecutor(c, seed=i)
        team.reset()
        nodes = list(s)
        rng = np.random.default_rng(i)
        for _ in range(20):
            assert team.current_nodes == nodes
            assert team.action_indices == [int(a[k, nodes[k]]) for k in range(2)]
            obs = [int(rng.integers(model.n_obs[k])) for k in range(2)]
            busy = int(rng.integers(3))  # 0, 1: that agent is still busy; 2: both act
            sent = [None if busy == k else obs[k] for k in range(2)]
            team.act([model.obs_names[k][o] if o is not None and k == 0 else o
                      for k, o in enumerate(sent)])  # names for one agent, indices for the other
            nodes = [nodes[k] if sent[k] is None else int(n[k, nodes[k], sent[k]]) for k in range(2)]
