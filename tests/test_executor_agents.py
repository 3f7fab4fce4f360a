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
from stratagem.errors import ValidationError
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


# --- controllers built in Python: default names, and tables an executor refuses --------------

def plain_distribution(q=3, a=4, o=2) -> ControllerDistribution:
    """A bare ControllerDistribution (no names at all), two agents, q != a != o."""
    return random_policy(2, q, a, o, seed=12, sparse=False)


def test_executors_of_bare_controllers_make_up_names():
    d = plain_distribution()
    r = AgentExecutor(d, 1, seed=3)
    assert r.agent == 1 and r.agent_name == "agent1" and r.stochastic
    assert r.action_names == ("a0", "a1", "a2", "a3") and r.observation_names == ("o0", "o1")
    assert r.current_stratagem is None and r.current_action in r.action_names
    c = Controller(np.array([[0, 2], [1, 1]]), np.zeros((2, 2, 3), dtype=np.int64),
                   np.array([1, 0]))
    r0, r1 = AgentExecutor(c, 0), AgentExecutor(c, "agent1")
    assert r0.action_names == ("a0", "a1", "a2") and r1.action_names == ("a0", "a1")
    assert r0.observation_names == ("o0", "o1", "o2") and r0.current_action == "a2"
    assert r1.agent == 1 and r1.agent_name == "agent1" and not r1.stochastic


def test_padded_observations_beyond_an_agents_names_are_not_followed():
    nxt = np.array([[[1, 0, 99], [0, 1, 99]]])  # column 2 is padding for an agent with 2 names
    c = Controller(np.array([[0, 1]]), nxt, np.array([0]), agent_names=("solo",),
                   action_names=(("x", "y"),), obs_names=(("lo", "hi"),))
    r = AgentExecutor(c, "solo")
    assert r.act("lo") == "y" and r.act(1) == "y"
    with pytest.raises(ValidationError, match=r"observation index 2 is not in \[0, 2\)"):
        r.act(2)


def test_unnormalised_rows_draw_with_their_proportions():
    d = plain_distribution()
    scaled = ControllerDistribution(d.p_action * 3.0, d.p_next * 0.5, d.p_start * 2.0,
                                    d.mask_action, d.mask_next, d.mask_start)
    obs = [0, 1, 1, 0] * 10
    assert run(AgentExecutor(scaled, 0, seed=9), obs) == run(AgentExecutor(d, 0, seed=9), obs)
    n, hits = 4000, 0
    r = AgentExecutor(scaled, 1, seed=1)
    for _ in range(n):
        r.reset()
        hits += r.current_node == 0
    p = d.p_start[1, 0]
    assert abs(hits / n - p) < 4 * np.sqrt(p * (1 - p) / n)


def test_from_file_passes_the_seed(tmp_path):
    from stratagem.controller_io import save_controller

    path = tmp_path / "policy.json"
    save_controller(path, two_agent_stochastic())
    obs = ["hi", "lo"] * 10
    assert run(AgentExecutor.from_file(path, "R2", seed=4), obs) == run(
        AgentExecutor(two_agent_stochastic(), 1, seed=4), obs)
    team = TeamExecutor.from_file(path, seed=4)
    assert [a.seed for a in team.agents] == [agent_seed(4, 0), agent_seed(4, 1)]


def bad_stochastic(change):
    d = plain_distribution()
    tables = {"p_action": d.p_action.copy(), "p_next": d.p_next.copy(), "p_start": d.p_start.copy()}
    tables["p_action"][1, :, 3] = 0.0  # agent R2 has three actions
    tables["p_action"][1] /= tables["p_action"][1].sum(-1, keepdims=True)
    change(tables)
    return StochasticController(tables["p_action"], tables["p_next"], tables["p_start"],
                                d.mask_action, d.mask_next, d.mask_start, agent_names=("R1", "R2"),
                                action_names=(("a", "b", "c", "d"), ("a", "b", "c")),
                                obs_names=(("lo", "hi"),) * 2)


def _set(name, index, value):
    def change(tables):
        tables[name][index] = value
    return change


@pytest.mark.parametrize("change, message", [
    (_set("p_start", (1, 0), -0.1), "^agent 'R2': p_start holds negative or non-finite entries$"),
    (_set("p_action", (1, 2, 1), np.nan), "^agent 'R2': p_action holds negative or non-finite entries$"),
    (_set("p_next", (1, 0, 1, 2), np.inf), "^agent 'R2': p_next holds negative or non-finite entries$"),
    (_set("p_start", (1, slice(None)), 0.0), "^agent 'R2': a row of p_start has no probability mass$"),
    (_set("p_action", (1, 1, slice(None)), 0.0), "^agent 'R2': a row of p_action has no probability mass$"),
    (_set("p_next", (1, 2, 0, slice(None)), 0.0), "^agent 'R2': a row of p_next has no probability mass$"),
    (_set("p_action", (1, 0, 3), 0.2), "^agent 'R2': p_action puts mass on actions beyond its 3 names$"),
])
def test_stochastic_tables_an_executor_cannot_follow_are_refused(change, message):
    c = bad_stochastic(change)
    AgentExecutor(c, 0)  # agent R1's tables are fine
    with pytest.raises(ValidationError, match=message):
        AgentExecutor(c, "R2")


def test_mass_only_on_named_actions_and_tiny_rows_are_fine():
    c = bad_stochastic(_set("p_action", (1, 0, 3), 0.0))
    AgentExecutor(c, 1)
    c = bad_stochastic(_set("p_start", (1, slice(None)), 1e-300))
    assert AgentExecutor(c, 1, seed=0).current_node in (0, 1, 2)


def det(action, nxt, start):
    return Controller(np.array(action), np.array(nxt), np.array(start), agent_names=("R1", "R2"),
                      action_names=(("a", "b", "c"), ("a", "b")), obs_names=(("lo", "hi"),) * 2)


GOOD = dict(action=[[0, 2], [1, 0]], nxt=[[[0, 1], [1, 0]], [[1, 1], [0, 0]]], start=[1, 1])


@pytest.mark.parametrize("field, value, message", [
    ("action", [[0, 2], [1, 2]], r"^agent 'R2': macro-action indices must lie in \[0, 2\)$"),
    ("action", [[0, 2], [-1, 0]], r"^agent 'R2': macro-action indices must lie in \[0, 2\)$"),
    ("start", [1, 2], r"^agent 'R2': start node 2 is not in \[0, 2\)$"),
    ("start", [1, -1], r"^agent 'R2': start node -1 is not in \[0, 2\)$"),
    ("nxt", [[[0, 1], [1, 0]], [[1, 2], [0, 0]]], r"^agent 'R2': next-node entries must lie in \[0, 2\)$"),
    ("nxt", [[[0, 1], [1, 0]], [[1, 1], [-1, 0]]], r"^agent 'R2': next-node entries must lie in \[0, 2\)$"),
])
def test_deterministic_tables_an_executor_cannot_follow_are_refused(field, value, message):
    c = det(**{**GOOD, field: value})
    AgentExecutor(c, "R1")
    with pytest.raises(ValidationError, match=message):
        AgentExecutor(c, "R2")
    assert AgentExecutor(det(**GOOD), "R2").current_action == "a"  # the edges are fine


@pytest.mark.parametrize("agent, message", [
    (True, "^an agent is a name or an index, got bool$"),
    (1.0, "^an agent is a name or an index, got float$"),
    (2, r"^agent index 2 is not in \[0, 2\)$"),
    ("R3", r"^no agent named 'R3' in the controller \(agents: \['R1', 'R2'\]\)$"),
])
def test_bad_agents_are_refused(agent, message):
    with pytest.raises(ValidationError, match=message):
        AgentExecutor(det(**GOOD), agent)


def test_only_controllers_are_executed():
    with pytest.raises(ValidationError,
                       match="^expected a Controller or a ControllerDistribution, got dict$"):
        AgentExecutor({"action": [[0]]}, 0)
