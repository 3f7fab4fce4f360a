"""Polish: never worse, the paired test refuses noise, node insertions leave neutral
plateaus, and default training reaches the enumerated optimum over all 1- and 2-node joint
controllers of the small shipped problems (and beats always-listen on 3-node Dec-Tiger)."""

from __future__ import annotations

import functools
import itertools
from dataclasses import replace

import numpy as np
import pytest

from conftest import load_problem
from stratagem import gdice, polish, training
from stratagem.controller import SampleBatch
from stratagem.engine.exact import exact_scorer, exact_value
from stratagem.engine.simulate import Reads
from stratagem.errors import ConfigError
from stratagem.upper_bound import mdp_upper_bound

DISCOUNT, HORIZON = 0.9, 100  # the setting


def all_controllers(model, n_nodes: int) -> SampleBatch:
    """Every deterministic joint controller with ``n_nodes`` nodes (start node 0)."""
    per_agent = []
    for k in range(model.n_agents):
        a_n, o_n = model.n_actions[k], model.n_obs[k]
        acts = np.array(list(itertools.product(range(a_n), repeat=n_nodes)))
        nexts = np.array(list(itertools.product(range(n_nodes), repeat=n_nodes * o_n)))
        nexts = nexts.reshape(-1, n_nodes, o_n)
        o_max = max(model.n_obs)
        if o_n < o_max:  # padded observations point at node 0
            nexts = np.concatenate([nexts, np.zeros((len(nexts), n_nodes, o_max - o_n), int)], 2)
        idx = np.array(list(itertools.product(range(len(acts)), range(len(nexts)))))
        per_agent.append((acts[idx[:, 0]], nexts[idx[:, 1]]))
    combos = np.array(list(itertools.product(*(range(len(a)) for a, _ in per_agent))))
    action = np.stack([per_agent[k][0][combos[:, k]] for k in range(model.n_agents)], 1)
    nxt = np.stack([per_agent[k][1][combos[:, k]] for k in range(model.n_agents)], 1)
    return SampleBatch(action.astype(np.int64), nxt.astype(np.int64),
                       np.zeros((len(combos), model.n_agents), np.int64))


def batch_values(model, batch: SampleBatch, discount: float, horizon: int,
                 chunk: int = 4096) -> np.ndarray:
    """Finite-horizon exact values of a whole batch at once (dense; small models only)."""
    n_agents, n_nodes = batch.action.shape[1:]
    qj = n_nodes ** n_agents
    nodes = np.stack(np.unravel_index(np.arange(qj), (n_nodes,) * n_agents), 1)  # (QJ, k)
    split = model.split_joint_obs()  # (JO, k)
    m = model.T[:, :, :, None] * model.O[None]  # (S, JA, S', JO)
    out = []
    for lo in range(0, len(batch), chunk):
        a = batch.action[lo:lo + chunk]
        nx = batch.next[lo:lo + chunk]
        n = len(a)
        k = np.arange(n_agents)
        acts = a[:, k[None, :], nodes]  # (N, QJ, k)
        ja = model.joint_action(acts)  # (N, QJ)
        ind = nx[:, k[None, None, :], nodes[:, None, :], split[None, :, :]]  # (N, QJ, JO, k)
        qn = np.ravel_multi_index(tuple(np.moveaxis(ind, -1, 0)), (n_nodes,) * n_agents)
        r = model.R[:, ja].transpose(1, 2, 0)  # (N, QJ, S)
        w = m[:, ja].transpose(1, 2, 0, 3, 4)  # (N, QJ, S, S', JO)
        v = np.zeros((n, qj, model.n_states))  # V(n, q, s)
        rows = np.arange(n)[:, None, None]
        for _ in range(horizon):
            nxt_v = v[rows, qn]  # (N, QJ, JO, S')
            v = r + discount * np.einsum("nqsto,nqot->nqs", w, nxt_v)
        out.append(v[:, 0, :] @ model.b0)
    return np.concatenate(out)


def optimum(model, n_nodes: int) -> float:
    """The best value over every joint controller with ``n_nodes`` nodes."""
    batch = all_controllers(model, n_nodes)
    if model.n_states > 20:  # the dense tables would be large: one exact value at a time
        return float(exact_scorer(model, DISCOUNT, HORIZON)(batch, 0).max())
    return float(batch_values(model, batch, DISCOUNT, HORIZON).max())


def test_the_dense_enumeration_agrees_with_the_exact_evaluator():
    model = load_problem("recycling")
    batch = all_controllers(model, 2)
    pick = np.random.default_rng(0).choice(len(batch), 12, replace=False)
    sub = SampleBatch(batch.action[pick], batch.next[pick], batch.start[pick])
    dense = batch_values(model, sub, DISCOUNT, HORIZON)
    ref = exact_scorer(model, DISCOUNT, HORIZON)(sub, 0)
    np.testing.assert_allclose(dense, ref, rtol=1e-10, atol=1e-10)
    assert len(all_controllers(model, 2)) == (3**2 * 2**4) ** 2


# every shipped problem with <= ~21k 2-node joint controllers; 1 node: every problem
SMALL = ["2generals", "broadcastChannel", "dectiger", "dectiger_skewed", "mabc", "prisoners",
         "recycling"]
LARGE_ONE_NODE = ["boxPushingUAI07", "Grid3x3corners", "GridSmall", "Mars", "relay4",
                  "wirelessDelay", "wirelessWithOverhead"]
FAST = {("dectiger_skewed", 2), ("broadcastChannel", 2), ("wirelessWithOverhead", 1),
        ("dectiger", 2)}  # the misses, kept in the fast suite
CASES = [(p, q) for p in SMALL for q in (1, 2)] + [(p, 1) for p in LARGE_ONE_NODE]


@pytest.mark.parametrize("name,n_nodes", [
    c if c in FAST else pytest.param(*c, marks=pytest.mark.slow) for c in CASES])
@pytest.mark.slow  # over a second (docs/testing.md)
def test_default_training_reaches_the_enumerated_optimum(name, n_nodes):
    model = load_problem(name)
    best = optimum(model, n_nodes)
    result = training.train(model.to_domain(HORIZON, DISCOUNT), gdice.GDiceConfig(n_nodes=n_nodes))
    found = exact_value(model, result.controller, DISCOUNT, HORIZON)
    assert found == pytest.approx(best, rel=1e-6, abs=1e-9), (name, n_nodes, found, best)
    assert best <= mdp_upper_bound(model, DISCOUNT, HORIZON) + 1e-9
    assert result.polish["value_after"] >= result.polish["value_before"]
    assert result.polish["scored"] == "exact"


def test_no_polish_is_g_dice_alone():
    model = load_problem("dectiger_skewed")
    domain = model.to_domain(HORIZON, DISCOUNT)
    config = gdice.GDiceConfig(n_nodes=2, iterations=5, n_samples=20)
    plain = training.train(domain, config, polish=None)
    assert plain.polish is None and "polish" not in plain.controller.meta
    polished = training.train(domain, config)
    assert polished.controller.meta["polish"] == {
        k: v for k, v in polished.polish.items() if k != "seconds"}
    # same G-DICE run underneath: the start of the polish is G-DICE's controller
    assert polished.polish["value_before"] == pytest.approx(
        exact_value(model, plain.controller, DISCOUNT, HORIZON))


def _always_listen(model) -> float:
    return exact_value(model, (np.zeros((2, 3), int), np.zeros((2, 3, 2), int),
                               np.zeros(2, int)), DISCOUNT, HORIZON)


def test_dectiger_three_nodes_default_beats_always_listen():
    # the claim: 3-node controllers better than always-listen (-20) exist, e.g.
    # -14.115 (each agent opens after hearing the tiger twice on one side); default
    # training finds one through polish's node insertions
    model = load_problem("dectiger")
    result = training.train(model.to_domain(HORIZON, DISCOUNT), gdice.GDiceConfig(n_nodes=3))
    found = exact_value(model, result.controller, DISCOUNT, HORIZON)
    assert _always_listen(model) == pytest.approx(-20.0, abs=1e-3)
    assert found > -18.0, found
    assert found <= mdp_upper_bound(model, DISCOUNT, HORIZON) + 1e-9


def _listen_forever(n_nodes: int = 3):
    return (np.zeros((2, n_nodes), int), np.zeros((2, n_nodes, 2), int), np.zeros(2, int))


def test_node_insertion_leaves_always_listen_where_single_and_pair_changes_cannot():
    model = load_problem("dectiger")
    space = polish.Space.uniform(2, 3, 3, 2)
    scorer = exact_scorer(model, DISCOUNT, HORIZON)
    start = _listen_forever()
    stuck = polish.polish(start, space, polish.PolishConfig(restarts=0, insert_limit=0),
                          scorer=scorer)
    assert stuck.value == pytest.approx(_always_listen(model)) and stuck.steps == 0
    moved = polish.polish(start, space, polish.PolishConfig(restarts=0), scorer=scorer)
    assert moved.value == pytest.approx(-14.115128159, abs=1e-6)
    assert exact_value(model, moved.tables, DISCOUNT, HORIZON) == pytest.approx(moved.value)
    action = moved.tables[0]
    assert sorted(action[:, 1:].max(axis=1)) == [1, 2]  # one opens left, the other right


@pytest.mark.parametrize("seed", range(4))
def test_node_splits_are_value_neutral_and_reach_the_new_nodes(seed):
    model = load_problem("recycling")
    space = polish.Space.uniform(2, 4, 3, 2)
    rng = np.random.default_rng(seed)
    action, nxt, start = space.random(rng)
    nxt[:, :2] = rng.integers(0, 2, size=(2, 2, 2))  # nodes 2 and 3 unreachable
    tables = (action, nxt, start)
    value = exact_value(model, tables, DISCOUNT, 30)
    for agent in range(2):
        splits = space.expansions(tables, agent, 1000)
        assert splits and all(new for _, new in splits)
        for t, new in splits:
            space.check(t)
            assert space.reachable(t)[agent, new].all()
            assert exact_value(model, t, DISCOUNT, 30) == pytest.approx(value, rel=1e-12)
    ins = space.insertions(tables, 500, rng)
    assert 0 < len(ins) <= 500
    ring = np.tile(((np.arange(4) + 1) % 4)[None, :, None], (2, 1, 2))  # all reachable
    full = (action, ring, start)
    assert space.insertions(full, 500, rng) is None


def test_node_insertions_respect_the_masks():
    mask = np.array([[True, False, True], [True, True, True]])
    space = polish.Space.uniform(2, 3, 3, 2, action_mask=mask, obs_counts=np.array([1, 2]))
    ins = space.insertions(_listen_forever(), 10000, np.random.default_rng(0))
    assert len(ins) > 0
    for i in range(len(ins)):
        space.check(ins.take(i))
    assert not np.any(ins.next[:, 0, :, 1])  # agent 0's padded observation stays at node 0


@pytest.mark.parametrize("seed", range(6))
def test_polish_never_returns_a_worse_controller(seed):
    model = load_problem("recycling")
    domain = model.to_domain(30, DISCOUNT)
    space = polish.Space.uniform(2, 3, domain.n_actions, domain.n_obs, domain.action_mask(),
                                 domain.obs_counts())
    start = space.random(np.random.default_rng(seed))
    scorer = exact_scorer(model, DISCOUNT, 30)
    config = polish.PolishConfig(restarts=2, max_evaluations=150 + 40 * seed, seed=seed)
    result = polish.polish(start, space, config, scorer=scorer)
    before = exact_value(model, start, DISCOUNT, 30)
    after = exact_value(model, result.tables, DISCOUNT, 30)
    assert result.value_before == pytest.approx(before)
    assert result.value == pytest.approx(after)
    assert after >= before - 1e-12
    assert result.evaluations <= config.max_evaluations


@pytest.mark.slow  # over a second (docs/testing.md)
def test_polish_from_the_optimum_keeps_it_whatever_the_restarts_find():
    model = load_problem("dectiger_skewed")
    space = polish.Space.uniform(2, 2, 3, 2)
    best = (np.array([[2, 0], [2, 0]]), np.ones((2, 2, 2), int), np.zeros(2, int))  # -12
    scorer = exact_scorer(model, DISCOUNT, HORIZON)
    for budget in (30, 200, 0):  # restarts cut short, or run to the end
        result = polish.polish(best, space, polish.PolishConfig(restarts=5,
                                                                max_evaluations=budget),
                               scorer=scorer)
        assert result.value == pytest.approx(optimum(model, 2))
        assert exact_value(model, result.tables, DISCOUNT, HORIZON) == pytest.approx(result.value)


def test_a_polished_controller_has_no_improving_single_change():
    model = load_problem("dectiger_skewed")
    space = polish.Space.uniform(2, 2, 3, 2)
    scorer = exact_scorer(model, DISCOUNT, HORIZON)
    result = polish.polish(space.random(np.random.default_rng(3)), space,
                           polish.PolishConfig(restarts=0, max_evaluations=0), scorer=scorer)
    values = scorer(space.neighbours(result.tables), 0)
    assert values.max() <= result.value + 1e-9 * max(1.0, abs(result.value))


def test_neighbours_change_exactly_one_allowed_entry():
    mask = np.array([[True, False, True], [True, True, True]])
    space = polish.Space.uniform(2, 3, 3, 2, action_mask=mask, obs_counts=np.array([1, 2]))
    start = space.random(np.random.default_rng(0))
    nb = space.neighbours(start)
    # agent 0: 3 nodes x 1 other action, 3 nodes x 1 observation x 2 other nodes;
    # agent 1: 3 x 2 + 3 x 2 x 2
    assert len(nb) == 3 + 6 + 6 + 12
    for i in range(len(nb)):
        diff = sum(int((a != b).sum()) for a, b in zip(nb.take(i), start, strict=True))
        assert diff == 1
        space.check(nb.take(i))  # stays inside the masks
    assert not np.any(nb.action[:, 0, :] == 1)


def test_neighbours_of_read_rows_only():
    space = polish.Space.uniform(2, 3, 3, 2, obs_counts=np.array([1, 2]))
    start = space.random(np.random.default_rng(4))
    entered = np.array([[True, False, True], [False, False, True]])
    looked_up = np.zeros((2, 3, 2), bool)
    looked_up[0, 2, 0] = looked_up[1, 2, 1] = True
    nb = space.neighbours(start, (entered, looked_up))
    # 3 entered nodes x 2 other actions, 2 looked-up rows x 2 other nodes, agent 0's start
    # (node 0 fixed: no start changes)
    assert len(nb) == 3 * 2 + 2 * 2
    full = space.neighbours(start)
    keys = {b"".join(t.tobytes() for t in full.take(i)) for i in range(len(full))}
    for i in range(len(nb)):  # a subset of the full neighbourhood, each in a read entry
        a, n, st = nb.take(i)
        assert b"".join(t.tobytes() for t in (a, n, st)) in keys
        changed_a = np.argwhere(a != start[0])
        changed_n = np.argwhere(n != start[1])
        assert all(entered[k, q] for k, q in changed_a)
        assert all(looked_up[k, q, o] for k, q, o in changed_n)


def test_screening_only_read_neighbours_makes_the_same_moves_for_fewer_evaluations():
    """Dec-Tiger as a black box, 4 nodes of which the start controller reaches 2: the
    neighbours that change an unread entry play every screening episode as the incumbent
    does, so leaving them out changes no move (screening every neighbour on all episodes:
    a race's random order depends on which neighbours it screens)."""
    model = load_problem("dectiger")
    domain = model.to_domain(20, DISCOUNT)
    space = polish.Space.uniform(2, 4, 3, 2)
    start = space.random(np.random.default_rng(0))
    start[1][:, 2:, :] = 0  # nodes 0 and 1 lead only to nodes 0 and 1: 2 and 3 unreached
    start[1][:, :2, :] = np.minimum(start[1][:, :2, :], 1)
    config = polish.PolishConfig(restarts=0, episodes=60, confirm_episodes=300, z=2.0,
                                 max_evaluations=0, race=False)
    returns = training.crn_returns([domain], 5)
    plain = polish.polish(start, space, config, returns=returns)
    read = polish.polish(start, space, config, returns=returns,
                         reads=training.crn_reads([domain], 5))
    assert plain.steps >= 2 and read.steps == plain.steps
    for a, b in zip(read.tables, plain.tables, strict=True):
        np.testing.assert_array_equal(a, b)
    assert read.value == plain.value
    assert read.evaluations < 0.7 * plain.evaluations  # 177 against 301


def test_the_reads_are_those_of_the_screening_that_follows():
    model = load_problem("dectiger")
    domain = model.to_domain(20, DISCOUNT)
    space = polish.Space.uniform(2, 3, 3, 2)
    calls = []
    returns, reads = training.crn_returns([domain], 2), training.crn_reads([domain], 2)

    def spy_returns(batch, stream, n):
        calls.append(("returns", len(batch), stream, n))
        return returns(batch, stream, n)

    def spy_reads(batch, stream, n):
        calls.append(("reads", len(batch), stream, n))
        return reads(batch, stream, n)

    polish.polish(space.random(np.random.default_rng(3)), space,
                  polish.PolishConfig(restarts=0, episodes=40, confirm_episodes=200),
                  returns=spy_returns, reads=spy_reads)
    screens = [i for i, c in enumerate(calls) if c[0] == "reads"]
    assert len(screens) >= 2
    for i in screens:  # the incumbent alone, then the race on that stream: it and its
        assert calls[i][1] == 1  # neighbours, fewer each round on more of its episodes
        race = [c for c in calls[i + 1:i + 5]]
        assert [c[:1] + c[2:] for c in race] == [("returns", calls[i][2], n)
                                                 for n in (8, 16, 32, 40)]
        sizes = [c[1] for c in race]
        assert sizes[0] > 1 and sizes == sorted(sizes, reverse=True)


def test_node_moves_by_hand():
    space = polish.Space.uniform(2, 3, 2, 3, obs_counts=np.array([3, 2]))
    nxt = np.zeros((2, 3, 3), int)
    nxt[0, 0] = [0, 1, 2]  # agent 0, node 0: three rows that differ
    nxt[1, 1, :2] = [2, 2]  # agent 1, node 1: both real rows on node 2 (row 2 is padding)
    tables = (np.zeros((2, 3), int), nxt, np.zeros(2, int))
    moves = space.node_moves(tables)
    got = set()
    for i in range(len(moves)):
        ((k, q),) = np.argwhere((moves.next[i] != nxt).any(axis=-1))  # one node changed
        got.add((int(k), int(q), int(moves.next[i, k, q, 0])))
    # agent 0 node 0: every target changes two of three rows; agent 0 nodes 1, 2 (all 0):
    # targets 1 and 2; agent 1 (two real rows): nodes 0 and 2 to 1 or 2, node 1 to 0 or 1
    want = {(0, 0, 0), (0, 0, 1), (0, 0, 2), (0, 1, 1), (0, 1, 2), (0, 2, 1), (0, 2, 2),
            (1, 0, 1), (1, 0, 2), (1, 2, 1), (1, 2, 2), (1, 1, 0), (1, 1, 1)}
    assert got == want and len(moves) == len(want)
    assert np.all(moves.next[:, 1, :, 2] == 0)  # padding untouched
    looked_up = np.zeros((2, 3, 3), bool)
    looked_up[0, 0, :2] = True  # only rows 0 and 1 of agent 0's node 0 were read
    few = space.node_moves(tables, looked_up)
    assert len(few) == 1 and np.array_equal(few.next[0, 0, 0], [2, 2, 2])  # 0,1 -> 2,2


def test_the_black_box_climb_makes_a_node_move_no_single_change_makes():
    space = polish.Space.uniform(1, 3, 2, 3)
    start = (np.zeros((1, 3), int), np.array([[[0, 1, 2], [0, 0, 0], [0, 0, 0]]]),
             np.zeros(1, int))
    # worth 3 when node 0 goes to node 1 after every observation, else 0: a plateau for
    # single changes
    signal = noisy_returns(lambda b: 3.0 * np.all(b.next[:, 0, 0] == 1, axis=-1))
    config = polish.PolishConfig(restarts=0, episodes=100, pair_limit=0, insert_limit=0,
                                 node_moves=True)
    moved = polish.polish(start, space, config, returns=signal)
    assert moved.steps == 1 and np.array_equal(moved.tables[1][0, 0], [1, 1, 1])
    off = polish.polish(start, space, polish.PolishConfig(
        restarts=0, episodes=100, pair_limit=0, insert_limit=0, node_moves=False), returns=signal)
    assert off.steps == 0


# --- the black-box polish: common random numbers and the paired test ------------------

def noisy_returns(signal):
    """A synthetic black box: ``signal(batch)`` plus episode noise shared by all controllers
    (common random numbers) plus independent noise per (controller, episode)."""

    def returns(batch: SampleBatch, stream: int, episodes: int) -> np.ndarray:
        common = np.random.default_rng([stream, 1]).normal(0, 5.0, episodes)
        own = np.random.default_rng([stream, 2]).normal(0, 1.0, (len(batch), episodes))
        return signal(batch)[:, None] + common[None, :] + own

    return returns


def test_the_paired_test_rejects_a_change_that_only_looks_better_by_noise():
    space = polish.Space.uniform(1, 3, 3, 2)
    start = space.random(np.random.default_rng(0))
    flat = noisy_returns(lambda b: np.zeros(len(b)))  # every controller equally good
    result = polish.polish(start, space, polish.PolishConfig(restarts=3, episodes=100,
                                                             confirm_episodes=400),
                           returns=flat)
    assert result.steps == 0  # screening always shows some neighbour ahead; none confirmed
    assert not result.from_restart
    for a, b in zip(result.tables, start, strict=True):
        np.testing.assert_array_equal(a, b)


def test_the_black_box_polish_climbs_a_real_signal():
    space = polish.Space.uniform(1, 3, 3, 2)
    start = (np.array([[1, 2, 1]]), np.zeros((1, 3, 2), int), np.zeros(1, int))
    # worth 1 per node emitting action 0: small against the noise of one episode
    signal = noisy_returns(lambda b: (b.action[:, 0, :] == 0).sum(axis=1).astype(float))
    result = polish.polish(start, space, polish.PolishConfig(restarts=0, episodes=100),
                           returns=signal)
    np.testing.assert_array_equal(result.tables[0], [[0, 0, 0]])


def test_a_race_keeps_the_best_quarter_each_round_and_ends_on_all_the_episodes():
    """Successive halving by hand: 1 agent, 5 nodes, 4 actions; a neighbour's worth is a
    distinct number (so the ranking is unambiguous), the noise common to all."""
    space = polish.Space.uniform(1, 5, 4, 2)
    start = (np.zeros((1, 5), int), np.zeros((1, 5, 2), int), np.zeros(1, int))
    worth = np.random.default_rng(4).permutation(200).astype(float) / 10

    def value(b):  # a distinct value per (node, action) and (node, obs, next) change
        return (worth[:20].reshape(5, 4)[np.arange(5), b.action[:, 0]].sum(-1)
                + worth[20:70].reshape(5, 2, 5)[np.arange(5)[:, None], np.arange(2),
                                                b.next[:, 0]].sum((-1, -2)))

    calls = []
    inner = noisy_returns(value)

    def returns(batch, stream, episodes):
        calls.append((len(batch), stream, episodes, batch))
        return inner(batch, stream, episodes)

    config = polish.PolishConfig(episodes=64, race_first=8, race_keep=0.25, candidates=2)
    climb = polish._Paired(returns, config, space)
    nb = space.neighbours(start)
    order, diff = climb._screen(start, nb)
    assert [c[2] for c in calls] == [8, 16, 32, 64]  # episodes double up to all of them
    assert len({c[1] for c in calls}) == 1  # one stream: the rounds share their episodes
    n = len(nb)
    sizes = [c[0] - 1 for c in calls]  # the incumbent rides along in every round
    assert sizes[0] == n
    for a, b in itertools.pairwise(sizes):
        assert b == max(2, -(-a // 4))
    assert climb.evaluations == pytest.approx(sum((m + 1) * c[2] / 64
                                                  for m, c in zip(sizes, calls, strict=True)))
    assert climb.evaluations == pytest.approx(climb._race_cost(n))
    assert climb.evaluations < 0.35 * n  # against n + 1 screening every neighbour fully
    true = value(nb) - value(polish._one(start))[0]
    assert order[0] == int(np.argmax(true))  # the best neighbour survives every round
    assert list(diff) == sorted(diff, reverse=True)


def test_racing_finds_the_moves_that_full_screening_finds_for_less():
    """3 agents, 5 nodes, 4 actions, 4 observations (297 neighbours), worth 1 per node
    emitting action 0, from none doing so."""
    space = polish.Space.uniform(3, 5, 4, 4)
    start = (np.ones((3, 5), int), np.zeros((3, 5, 4), int), np.zeros(3, int))
    signal = noisy_returns(lambda b: (b.action == 0).sum(axis=(1, 2)).astype(float))
    config = polish.PolishConfig(restarts=0, episodes=100, confirm_episodes=500,
                                 max_evaluations=0)
    raced = polish.polish(start, space, config, returns=signal)
    full = polish.polish(start, space, replace(config, race=False), returns=signal)
    for t in (raced, full):
        np.testing.assert_array_equal(t.tables[0], np.zeros((3, 5), int))
        assert t.steps == 15
    assert raced.evaluations < 0.4 * full.evaluations


@pytest.mark.parametrize("budget", [40, 75, 130])
def test_a_race_keeps_within_the_budget(budget):
    """The neighbourhood is cut to what the budget can race and confirm once."""
    space = polish.Space.uniform(2, 4, 3, 3)
    start = space.random(np.random.default_rng(budget))
    signal = noisy_returns(lambda b: (b.action == 0).sum(axis=(1, 2)).astype(float))
    config = polish.PolishConfig(restarts=0, episodes=50, confirm_episodes=250,
                                 max_evaluations=budget, insert_limit=0)
    result = polish.polish(start, space, config, returns=signal)
    assert result.steps >= 1
    assert result.evaluations <= budget + 10  # a last confirmation may end past it


def test_the_strata_split_the_neighbourhood_into_blind_moves_and_single_rows():
    space = polish.Space.uniform(2, 3, 3, 3, obs_counts=np.array([3, 2]))
    tables = space.random(np.random.default_rng(7))
    coarse, fine = space.strata(tables)
    assert len(space.strata(tables)) == 2  # no features: no bit moves
    whole = space.neighbours(tables, groups=True)
    keys = sorted(polish._key(b.take(i)) for b in (coarse, fine) for i in range(len(b)))
    assert keys == sorted(polish._key(whole.take(i)) for i in range(len(whole)))
    changed_rows = (fine.next != tables[1][None]).sum(axis=(1, 2, 3))
    assert len(fine) and np.all(changed_rows == 1)  # one row of one node each
    assert np.all((fine.action == tables[0][None]).all(axis=(1, 2)))
    rows = (coarse.next != tables[1][None]).sum(axis=(1, 2, 3))
    assert np.all((rows == 0) | (rows >= 2))  # a macro-action / start, or a node move
    assert np.any(rows >= 2) and np.any(rows == 0)


def test_a_stratified_climb_tries_the_single_rows_only_when_no_blind_move_pays():
    """Worth 2 per node of agent 0 emitting action 0 (a coarse move) and 1 for row
    (node 0, observation 1) going to node 2 while observation 0's stays (a fine one, no
    node move makes it): the climb takes the coarse moves first and the row last."""
    space = polish.Space.uniform(1, 3, 3, 2)
    start = (np.ones((1, 3), int), np.zeros((1, 3, 2), int), np.zeros(1, int))
    sizes = []
    inner = noisy_returns(lambda b: 2.0 * (b.action[:, 0] == 0).sum(-1)
                          + ((b.next[:, 0, 0, 1] == 2) & (b.next[:, 0, 0, 0] == 0)))

    def returns(batch, stream, episodes):
        sizes.append(len(batch))
        return inner(batch, stream, episodes)

    config = polish.PolishConfig(restarts=0, episodes=64, confirm_episodes=320,
                                 node_moves=True, insert_limit=0, max_evaluations=0)
    climb = polish._Paired(returns, config, space)
    got, _ = climb.run(start, 0.0)
    np.testing.assert_array_equal(got[0], [[0, 0, 0]])
    assert got[1][0, 0, 1] == 2
    coarse, fine = space.strata(start)
    assert sizes[0] == len(coarse) + 1  # the first race is over the coarse moves alone
    assert climb.steps == 4


def test_bit_moves_by_hand():
    """1 agent, 2 nodes, 4 observations made of 2 bits (o = b0 + 2 b1); node 0 goes to
    node 0 after every observation."""
    space = polish.Space.uniform(1, 2, 2, 4)
    tables = (np.zeros((1, 2), int), np.zeros((1, 2, 4), int), np.zeros(1, int))
    bits = ((np.arange(4)[:, None] >> np.arange(2)[None]) & 1).astype(bool)[None]
    moves = space.bit_moves(tables, bits)
    got = {(int(np.flatnonzero((m != tables[1][0]).any(-1))[0]),
            tuple(np.flatnonzero(m[np.flatnonzero((m != tables[1][0]).any(-1))[0]]
                                 != 0)), ) for m in moves.next[:, 0]}
    # each node, each bit value (b0=0: {0, 2}, b0=1: {1, 3}, b1=0: {0, 1}, b1=1: {2, 3})
    # to node 1 (to node 0 changes nothing)
    want = {(q, rows) for q in (0, 1) for rows in ((0, 2), (1, 3), (0, 1), (2, 3))}
    assert got == want and len(moves) == len(want)
    looked_up = np.zeros((1, 2, 4), bool)
    looked_up[0, 0, [0, 2]] = True  # node 0 read after observations 0 and 2 only
    few = space.bit_moves(tables, bits, looked_up)
    assert len(few) == 1 and list(few.next[0, 0, 0]) == [1, 0, 1, 0]
    coarse, by_bits, fine = space.strata(tables, features=bits)
    assert len(by_bits) == len(moves)


def test_a_climb_with_features_finds_a_one_bit_controller_no_single_row_finds():
    """Worth 3 when node 0 goes to node 1 after every observation whose bit 0 is set
    and stays after the others; each single row is worth a quarter of it, under noise
    that one row's share cannot beat in the confirmation."""
    space = polish.Space.uniform(1, 2, 2, 8)
    start = (np.zeros((1, 2), int), np.zeros((1, 2, 8), int), np.zeros(1, int))
    bits = ((np.arange(8)[:, None] >> np.arange(3)[None]) & 1).astype(bool)[None]
    odd = np.arange(8) % 2 == 1

    def value(b):
        return 3.0 * ((b.next[:, 0, 0] == 1) == odd[None]).all(-1) + 0.01 * (
            (b.next[:, 0, 0] == 1) & odd[None]).sum(-1)

    signal = noisy_returns(value)
    config = polish.PolishConfig(restarts=0, episodes=64, confirm_episodes=320,
                                 node_moves=True, insert_limit=0, max_evaluations=0)
    with_bits = polish.polish(start, space, config, returns=signal, features=bits)
    assert list(with_bits.tables[1][0, 0]) == [0, 1] * 4
    without = polish.polish(start, space, config, returns=signal)
    assert list(without.tables[1][0, 0]) != [0, 1] * 4


def test_blind_restarts_start_from_controllers_that_ignore_what_they_see():
    space = polish.Space.uniform(2, 3, 3, 4, obs_counts=np.array([4, 3]))
    start = space.random(np.random.default_rng(0))
    singles = []

    def scorer(batch, iteration):
        if len(batch) == 1:
            singles.append(batch.take(0))
        return (batch.action == 1).sum(axis=(1, 2)).astype(float)

    for blind_restarts in (True, False):
        singles.clear()
        polish.polish(start, space, polish.PolishConfig(restarts=4, pair_limit=0,
                                                        insert_limit=0),
                      scorer=scorer, blind_restarts=blind_restarts)
        starts = singles[1:]  # the first is the start's own value
        assert len(starts) == 4
        tied = [all(np.all(t[1][k, :, :n] == t[1][k, :, :1]) for k, n in enumerate((4, 3)))
                for t in starts]
        assert all(tied) if blind_restarts else not any(tied)


def test_paired_better():
    rng = np.random.default_rng(1)
    common = rng.normal(0, 10, 500)
    inc = common + rng.normal(0, 1, 500)
    assert polish.paired_better(inc + 0.5, inc + rng.normal(0, 0.1, 500), 3.0)
    assert not polish.paired_better(inc, inc, 3.0)  # identical episodes: no progress
    assert not polish.paired_better(common + rng.normal(0, 1, 500), inc, 3.0)


def test_black_box_training_polishes_with_the_paired_test():
    model = load_problem("dectiger_skewed")
    domain = model.to_domain(30, DISCOUNT)
    domain = type(domain)(**{**domain.__dict__, "info": {}})  # hide the model: a black box
    config = gdice.GDiceConfig(n_nodes=2, iterations=5, n_samples=20, n_episodes=50,
                               final_episodes=200)
    result = training.train(domain, config, polish=polish.PolishConfig(
        restarts=0, episodes=100, confirm_episodes=400, max_evaluations=400))
    assert result.polish["scored"] == "paired-mc"
    assert result.polish["evaluations"] <= 400 + 8


@pytest.mark.parametrize("changes", [dict(restarts=-1), dict(episodes=1), dict(z=-1.0),
                                     dict(max_evaluations=1.5), dict(sideways=-2),
                                     dict(insert_limit=-1)])
def test_bad_polish_configs_are_refused(changes):
    with pytest.raises(ConfigError):
        polish.PolishConfig(**changes).validate()


def test_polish_needs_exactly_one_scorer_and_a_fitting_start():
    space = polish.Space.uniform(1, 2, 2, 2)
    start = space.random(np.random.default_rng(0))
    with pytest.raises(ConfigError, match="exactly one"):
        polish.polish(start, space)
    with pytest.raises(ConfigError, match="do not fit"):
        polish.polish((np.zeros((1, 3), int), np.zeros((1, 3, 2), int), np.zeros(1, int)),
                      space, scorer=lambda b, i: np.zeros(len(b)))


# --- the blind climb (polish(blind=True)) and the blind-first polish of train -------------

def _is_tied(tables, n_obs_real) -> bool:
    nxt = tables[1]
    return all((nxt[k, :, :n_obs_real[k]] == nxt[k, :, :1]).all() for k in range(nxt.shape[0]))


def _blind_controllers(n_agents: int, n_nodes: int, n_actions: int, n_obs: int) -> SampleBatch:
    """Every deterministic joint controller that ignores what it sees (start node 0)."""
    per = [(np.array(a), np.array(n)) for a in itertools.product(range(n_actions), repeat=n_nodes)
           for n in itertools.product(range(n_nodes), repeat=n_nodes)]
    combos = list(itertools.product(range(len(per)), repeat=n_agents))
    action = np.array([[per[i][0] for i in c] for c in combos], np.int64)
    nxt = np.array([[np.repeat(per[i][1][:, None], n_obs, 1) for i in c] for c in combos],
                   np.int64)
    return SampleBatch(action, nxt, np.zeros((len(combos), n_agents), np.int64))


@functools.cache
def _recycling_best() -> tuple[float, float]:
    """Recycling robots, 2 nodes: the best blind and the best observing value."""
    model = load_problem("recycling")
    blind = float(batch_values(model, _blind_controllers(2, 2, 3, 2), DISCOUNT, HORIZON).max())
    return blind, optimum(model, 2)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.slow  # over a second (docs/testing.md)
def test_the_blind_climb_ends_tied_at_a_blind_local_optimum_below_the_blind_best(seed):
    """Recycling robots, 2 nodes: the blind climb's controller ignores what it sees, no
    blind single change (a macro-action, or a node's next node after every observation)
    improves it, and it is no better than the best of all 1296 blind controllers (31.50
    with observations against 26.32 blind, by enumeration)."""
    model = load_problem("recycling")
    space = polish.Space.uniform(2, 2, 3, 2)
    scorer = exact_scorer(model, DISCOUNT, HORIZON)
    blind_best, observing_best = _recycling_best()
    assert observing_best > blind_best + 3  # observation matters here
    result = polish.polish(space.random(np.random.default_rng(seed)), space,
                           polish.PolishConfig(restarts=3, seed=seed, max_evaluations=0),
                           scorer=scorer, blind=True)
    assert _is_tied(result.tables, [2, 2])
    assert result.value == pytest.approx(float(scorer(polish._one(result.tables), 0)[0]))
    assert result.value <= blind_best + 1e-9
    nb = space.neighbours(result.tables)
    blind_nb = [i for i in range(len(nb)) if _is_tied(nb.take(i), [2, 2])]
    moves = space.node_moves(result.tables)
    values = np.concatenate([scorer(nb.slice(i, i + 1), 0) for i in blind_nb]
                            + [scorer(moves, 0)])
    assert values.max() <= result.value + 1e-9 * max(1.0, abs(result.value))


def test_the_blind_reads_count_observation_zero_where_any_real_observation_was_read():
    space = polish.Space.uniform(2, 2, 3, 3, obs_counts=np.array([3, 2]))
    seen = []

    def reads(batch, stream, episodes):
        seen.append(batch)
        r = np.zeros((1, 2, 2, 3), np.int64)
        r[0, 0, 1, 2] = 4  # agent 0, node 1: only observation 2 looked up
        r[0, 1, 0, 1] = 1  # agent 1, node 0: observation 1
        r[0, 1, 1, 2] = 7  # agent 1's padded observation 2: not a real one
        return Reads(np.ones((1, 2, 2), np.int64), r)

    _, _, tied_reads = polish._blind(space, None, lambda *a: None, reads)
    start = space.random(np.random.default_rng(0))
    got = tied_reads(polish._one(start), 5, 10).reads
    want = np.zeros((1, 2, 2, 3), np.int64)
    want[0, 0, 1, 0] = 4
    want[0, 1, 0, 0] = 1
    np.testing.assert_array_equal(got, want)
    assert _is_tied(seen[0].take(0), [3, 2])  # the episodes replayed are the tied ones


def test_the_second_climb_of_the_blind_first_polish_meets_fresh_streams():
    model = load_problem("dectiger")
    domain = model.to_domain(20, DISCOUNT)
    space = polish.Space.uniform(2, 3, 3, 2)
    streams = []
    inner = training.crn_returns([domain], 3)

    def returns(batch, stream, episodes):
        streams.append(stream)
        return inner(batch, stream, episodes)

    config = polish.PolishConfig(restarts=1, episodes=40, confirm_episodes=200,
                                 max_evaluations=300)
    out = training._climbs(space.random(np.random.default_rng(1)), space, config, True,
                           returns=returns, reads=training.crn_reads([domain], 3))
    first = out["blind_phase"]
    assert first["evaluations"] > 0 and out["evaluations"] > first["evaluations"]
    boundary = polish.POLISH_ITERATION + max(first["evaluations"], first["streams"])
    before = [s for s in streams if s < boundary]
    after = [s for s in streams if s >= boundary]
    assert before and after
    runs = [s for i, s in enumerate(streams) if i == 0 or streams[i - 1] != s]
    assert len(set(runs)) == len(runs)  # a stream is met by one race or confirmation only
    assert len(runs) < len(streams)  # (a race's rounds share theirs)
    assert streams.index(after[0]) == len(before)  # the second climb starts past the first


@pytest.mark.slow  # over a second (docs/testing.md)
def test_train_after_a_fully_tied_g_dice_opens_the_observations_in_the_polish():
    """Recycling robots, 2 nodes, G-DICE tied throughout: it can only return a blind
    controller; the blind climb keeps to those, the second climb over every observation's
    row then finds one that uses what it sees and beats the best blind controller."""
    model = load_problem("recycling")
    domain = model.to_domain(HORIZON, DISCOUNT)
    config = gdice.GDiceConfig(n_nodes=2, iterations=8, n_samples=30, n_episodes=20,
                               final_episodes=50, tied_iterations=8)
    result = training.train(domain, config, polish=polish.PolishConfig(restarts=2))
    assert result.polish["scored"] == "exact" and "blind_phase" in result.polish
    blind_best = _recycling_best()[0]
    assert result.polish["blind_phase"]["value_after"] <= blind_best + 1e-9
    assert result.polish["value_after"] > blind_best + 3
    assert not _is_tied((result.controller.action, result.controller.next,
                         result.controller.start), [2, 2])
    untied = training.train(domain, gdice.GDiceConfig(
        n_nodes=2, iterations=8, n_samples=30, n_episodes=20, final_episodes=50),
        polish=polish.PolishConfig(restarts=2))
    assert "blind_phase" not in untied.polish


def test_the_black_box_blind_climb_scores_only_tied_controllers():
    model = load_problem("recycling")
    domain = model.to_domain(20, DISCOUNT)
    space = polish.Space.uniform(2, 3, 3, 2)
    inner = training.crn_returns([domain], 2)
    batches = []

    def returns(batch, stream, episodes):
        batches.append(batch)
        return inner(batch, stream, episodes)

    start = space.random(np.random.default_rng(5))
    assert not _is_tied(start, [2, 2])
    result = polish.polish(start, space, polish.PolishConfig(
        restarts=2, episodes=40, confirm_episodes=200, max_evaluations=300), blind=True,
        returns=returns, reads=training.crn_reads([domain], 2))
    assert result.evaluations > 20 and _is_tied(result.tables, [2, 2])
    assert all(_is_tied(b.take(i), [2, 2]) for b in batches for i in range(len(b)))


def test_the_blind_first_polish_reports_the_totals_of_both_climbs():
    model = load_problem("recycling")
    domain = model.to_domain(20, DISCOUNT)
    space = polish.Space.uniform(2, 2, 3, 2)
    config = polish.PolishConfig(restarts=2, episodes=40, confirm_episodes=200,
                                 max_evaluations=150)
    start = space.random(np.random.default_rng(7))
    out = training._climbs(start, space, config, True,
                           returns=training.crn_returns([domain], 4),
                           reads=training.crn_reads([domain], 4))
    one, two = out["blind_phase"], out["second_phase"]
    for key in ("evaluations", "steps", "climbs"):
        assert out[key] == one[key] + two[key], key
    assert out["value_before"] == one["value_before"] and out["value_after"] == two["value_after"]
    assert out["from_restart"] == (one["from_restart"] or two["from_restart"])
    # each climb its own cap (a confirmation started below it may pass it by 2 x 200 / 40)
    assert 100 < one["evaluations"] <= 160 and 0 < two["evaluations"] <= 160
