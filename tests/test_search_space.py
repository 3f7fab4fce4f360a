"""The polish's neighbourhoods (``stratagem.search_space.Space``) against brute force.

Every neighbourhood ``Space`` builds is compared, as a multiset of controllers, with one
enumerated here directly from its definition: each table entry tried at each value its
mask allows. The masks are random (unavailable macro-actions, padded observations,
frozen rows of one allowed value, learnt start nodes) and the agents differ, so a
neighbour dropped, duplicated or placed outside the masks, or one agent's mask read for
another, changes the multiset.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter

import numpy as np
import pytest

from stratagem.search_space import Space, _key

TABLES = ("action", "next", "start")


def random_space(rng, agents=2, nodes=3, actions=3, obs=3) -> Space:
    """Masks with every kind of restriction: rows of random allowed entries, rows of one
    allowed entry (padding, frozen by fusion), fully open rows, a partly learnt start."""
    def rows(shape, size):
        m = rng.random((*shape, size)) < 0.6
        m[..., 0] |= ~m.any(-1)  # at least one allowed entry per row
        return m

    mask_action = rows((agents, nodes), actions)
    mask_next = rows((agents, nodes, obs), nodes)
    mask_next[rng.random((agents, nodes, obs)) < 0.4] = True  # open ("real") rows
    frozen = rng.random((agents, nodes, obs)) < 0.2
    mask_next[frozen] = np.eye(nodes, dtype=bool)[rng.integers(0, nodes, frozen.sum())]
    mask_start = rows((agents,), nodes)
    mask_start[0] = False
    mask_start[0, 0] = True  # agent 0 starts at node 0
    return Space(mask_action, mask_next, mask_start)


def random_tables(space: Space, rng):
    """A controller inside the masks (not uniform: each entry a random allowed value)."""
    def pick(mask):
        flat = mask.reshape(-1, mask.shape[-1])
        out = np.array([rng.choice(np.flatnonzero(row)) for row in flat], dtype=np.int64)
        return out.reshape(mask.shape[:-1])

    return pick(space.mask_action), pick(space.mask_next), pick(space.mask_start)


def single_changes(space: Space, tables, read=None) -> list[tuple[int, tuple, int]]:
    """Every (table, index, new value) the masks allow, other than the current value;
    with ``read`` = (entered, looked up) only macro-actions of entered nodes and next nodes
    of looked-up rows (start nodes always)."""
    out = []
    masks = (space.mask_action, space.mask_next, space.mask_start)
    for t, (table, mask) in enumerate(zip(tables, masks, strict=True)):
        for idx in itertools.product(*(range(n) for n in table.shape)):
            if read is not None and t < 2 and not read[t][idx]:
                continue
            for value in range(mask.shape[-1]):
                if mask[idx + (value,)] and value != table[idx]:
                    out.append((t, idx, value))
    return out


def changed(tables, *changes):
    out = [np.array(t, dtype=np.int64, copy=True) for t in tables]
    for t, idx, value in changes:
        out[t][idx] = value
    return tuple(out)


def multiset(batch) -> Counter:
    return Counter(_key(batch.take(i)) for i in range(len(batch)))


def keys(controllers) -> Counter:
    return Counter(_key(c) for c in controllers)


@pytest.mark.parametrize("seed", range(6))
def test_neighbours_are_every_allowed_single_change_once(seed):
    rng = np.random.default_rng(seed)
    space = random_space(rng, agents=2 + seed % 2, nodes=3, actions=2 + seed % 3, obs=3)
    tables = random_tables(space, rng)
    want = keys(changed(tables, c) for c in single_changes(space, tables))
    nb = space.neighbours(tables)
    assert multiset(nb) == want and len(nb) == sum(want.values())
    for i in range(len(nb)):
        space.check(nb.take(i))


@pytest.mark.parametrize("seed", range(4))
def test_neighbours_of_read_entries_are_the_single_changes_of_those_entries(seed):
    rng = np.random.default_rng(100 + seed)
    space = random_space(rng, agents=2, nodes=4, actions=3, obs=2)
    tables = random_tables(space, rng)
    entered = rng.random(tables[0].shape) < 0.5
    looked_up = rng.random(tables[1].shape) < 0.5
    read = (entered, looked_up)
    want = keys(changed(tables, c) for c in single_changes(space, tables, read))
    got = space.neighbours(tables, read)
    assert multiset(got) == want
    # node moves ride behind them with groups=True, and nothing else
    grouped = space.neighbours(tables, read, groups=True)
    assert multiset(grouped) == want + multiset(space.node_moves(tables, looked_up))


def brute_node_moves(space: Space, tables, looked_up=None):
    """One agent's node sent to one node after every open ("real": every node allowed) row,
    kept when at least two (looked-up) rows change."""
    real = space.mask_next.all(-1)
    counted = real if looked_up is None else real & looked_up
    out = []
    n_agents, n_nodes = tables[0].shape
    for k, q, target in itertools.product(range(n_agents), range(n_nodes), range(n_nodes)):
        rows = np.flatnonzero(real[k, q])
        if np.count_nonzero(counted[k, q] & (tables[1][k, q] != target)) < 2:
            continue
        out.append(changed(tables, *((1, (k, q, o), target) for o in rows)))
    return out


@pytest.mark.parametrize("seed", range(6))
def test_node_moves_against_brute_force(seed):
    rng = np.random.default_rng(200 + seed)
    space = random_space(rng, agents=2, nodes=3 + seed % 2, actions=2, obs=4)
    tables = random_tables(space, rng)
    moves = space.node_moves(tables)
    assert multiset(moves) == keys(brute_node_moves(space, tables))
    for i in range(len(moves)):
        space.check(moves.take(i))
    looked_up = rng.random(tables[1].shape) < 0.6
    assert multiset(space.node_moves(tables, looked_up)) == keys(
        brute_node_moves(space, tables, looked_up))


@pytest.mark.parametrize("seed", range(4))
def test_pairs_are_every_two_changes_of_two_different_entries_once(seed):
    rng = np.random.default_rng(300 + seed)
    space = random_space(rng, agents=2, nodes=2, actions=3, obs=2)
    tables = random_tables(space, rng)
    singles = single_changes(space, tables)
    want = keys(changed(tables, a, b) for a, b in itertools.combinations(singles, 2)
                if a[:2] != b[:2])
    m = len(singles)
    got = space.pairs(tables, m * (m - 1) // 2)
    assert multiset(got) == want
    for i in range(len(got)):
        space.check(got.take(i))
    assert space.pairs(tables, m * (m - 1) // 2 - 1) is None  # over the limit: none


def brute_bit_moves(space: Space, tables, features, looked_up=None):
    """One agent's node sent to one node after every open row whose observation has one
    value of one feature: each distinct set of such rows once, neither none nor every open
    row of the node (that is a node move), kept when at least two (looked-up) rows change."""
    real = space.mask_next.all(-1)
    counted = real if looked_up is None else real & looked_up
    out = []
    n_agents, n_nodes = tables[0].shape
    for k, q in itertools.product(range(n_agents), range(n_nodes)):
        sets = {tuple(np.flatnonzero(real[k, q] & (features[k, :, f] == v)))
                for f in range(features.shape[-1]) for v in (False, True)}
        for rows in sets - {(), tuple(np.flatnonzero(real[k, q]))}:
            for target in range(n_nodes):
                if sum(bool(counted[k, q, o] and tables[1][k, q, o] != target)
                       for o in rows) >= 2:
                    out.append(changed(tables, *((1, (k, q, o), target) for o in rows)))
    return out


@pytest.mark.parametrize("seed", range(4))
def test_the_strata_are_the_grouped_neighbourhood_in_order_coarse_bits_fine(seed):
    """Coarse: the macro-action and start changes and the node moves; bit moves; fine: the
    single next-node changes; with reads, each only of the entries read."""
    rng = np.random.default_rng(400 + seed)
    space = random_space(rng, agents=2, nodes=3, actions=3, obs=4)
    tables = random_tables(space, rng)
    bits = ((np.arange(4)[:, None] >> np.arange(2)[None]) & 1).astype(bool)
    features = np.stack([bits, bits[::-1]])  # the agents' features differ
    read = None
    if seed % 2:
        read = (rng.random(tables[0].shape) < 0.6, rng.random(tables[1].shape) < 0.85)
    looked_up = None if read is None else read[1]
    coarse, by_bits, fine = space.strata(tables, read, features)
    singles = single_changes(space, tables, read)
    want_coarse = keys([changed(tables, c) for c in singles if c[0] != 1]
                       + brute_node_moves(space, tables, looked_up))
    want_fine = keys(changed(tables, c) for c in singles if c[0] == 1)
    assert multiset(coarse) == want_coarse
    assert multiset(fine) == want_fine
    want_bits = keys(brute_bit_moves(space, tables, features, looked_up))
    assert multiset(by_bits) == want_bits and len(want_bits)
    for i in range(len(by_bits)):
        space.check(by_bits.take(i))


# --- reachable, kicked, embed (brute force and by hand) ----------------------------------


def _reach_brute(nxt_k, start):
    """Every node a walk from ``start`` along any observation's edge gets to."""
    seen, todo = {int(start)}, [int(start)]
    while todo:
        q = todo.pop()
        for r in nxt_k[q]:
            if int(r) not in seen:
                seen.add(int(r))
                todo.append(int(r))
    return seen


@pytest.mark.parametrize("seed", range(6))
def test_reachable_nodes_are_those_a_walk_along_any_edge_reaches(seed):
    rng = np.random.default_rng(seed)
    space = random_space(rng, agents=3, nodes=5, obs=2)
    tables = random_tables(space, rng)
    reach = space.reachable(tables)
    assert reach.shape == (3, 5) and reach.dtype == bool
    for k in range(3):
        want = _reach_brute(tables[1][k], tables[2][k])
        assert set(np.flatnonzero(reach[k]).tolist()) == want, (k, tables[1][k], tables[2][k])


def test_reachable_by_hand_with_agents_that_differ():
    space = Space.uniform(2, 4, 2, 2, learn_start=True)
    action = np.zeros((2, 4), dtype=np.int64)
    nxt = np.array([[[1, 1], [1, 1], [3, 0], [3, 3]],     # agent 0: 0 -> 1 -> 1
                    [[0, 0], [2, 2], [2, 3], [0, 3]]])    # agent 1 from 1: 1 -> 2 -> 3 -> 0
    start = np.array([0, 1])
    np.testing.assert_array_equal(space.reachable((action, nxt, start)),
                                  [[True, True, False, False], [True, True, True, True]])


@pytest.mark.parametrize("n", [0, 1, 3])
def test_a_kick_makes_n_single_changes_inside_the_space(n):
    rng = np.random.default_rng(4)
    space = random_space(rng, agents=2, nodes=3, obs=2)
    tables = random_tables(space, rng)
    before = tuple(t.copy() for t in tables)
    out = space.kicked(tables, n, np.random.default_rng(9))
    for t, b in zip(tables, before, strict=True):
        np.testing.assert_array_equal(t, b)  # the input is left as it was
    space.check(out)
    changed = sum(int((a != b).sum()) for a, b in zip(out, before, strict=True))
    assert changed <= n and (n == 0) == (changed == 0)
    again = space.kicked(tables, n, np.random.default_rng(9))
    assert _key(again) == _key(out)  # the generator decides
    if n == 1:
        assert changed == 1


def test_a_kick_stops_where_the_space_has_no_neighbour():
    space = Space(np.ones((1, 1, 1), bool), np.ones((1, 1, 1, 1), bool), np.ones((1, 1), bool))
    one = (np.zeros((1, 1), np.int64), np.zeros((1, 1, 1), np.int64), np.zeros(1, np.int64))
    assert _key(space.kicked(one, 5, np.random.default_rng(0))) == _key(one)


def test_embed_keeps_the_controller_and_copies_node_0_into_the_new_nodes():
    from stratagem.controller import Controller, SampleBatch
    from stratagem.errors import ConfigError
    from stratagem.search_space import embed

    action = np.array([[2, 1], [0, 3]])
    nxt = np.array([[[1, 0], [1, 1]], [[0, 1], [1, 0]]])
    start = np.array([1, 0])
    for given in ((action, nxt, start), Controller(action, nxt, start),
                  SampleBatch(action[None], nxt[None], start[None])):
        out = embed(given, 4)
        assert len(out) == 1
        np.testing.assert_array_equal(out.action[0], [[2, 1, 2, 2], [0, 3, 0, 0]])
        np.testing.assert_array_equal(out.next[0][:, :2], nxt)
        np.testing.assert_array_equal(out.next[0][:, 2:], np.repeat(nxt[:, :1], 2, axis=1))
        np.testing.assert_array_equal(out.start[0], start)
        assert out.action.dtype == np.int64
    assert len(embed((action, nxt, start), 2)) == 1  # as many nodes: itself
    np.testing.assert_array_equal(embed((action, nxt, start), 2).next[0], nxt)
    with pytest.raises(ConfigError, match="a 2-node controller does not fit in 1 nodes"):
        embed((action, nxt, start), 1)
    with pytest.raises(ConfigError, match="embed takes one controller, got a batch of 2"):
        embed(SampleBatch(np.stack([action] * 2), np.stack([nxt] * 2), np.stack([start] * 2)), 3)
    with pytest.raises(ConfigError, match=r"embed: tables \(2, 2\), \(2, 3, 2\), \(2,\) are not"):
        embed((action, np.zeros((2, 3, 2), np.int64), start), 3)
    with pytest.raises(ConfigError, match="are not one controller's"):
        embed((action, nxt, np.array([0])), 3)


# --- node splits and insertions, against their definitions -------------------------------


def _splits_brute(space: Space, tables, agent: int) -> list[tuple[bytes, list[int]]]:
    """Every controller one or more splits in a row make of ``agent``'s controller, in the
    order of a breadth-first walk: each step fills the lowest unreachable node u with a
    clone of the target p's original (its macro-action and successors in ``tables``) and
    redirects one edge (q, o) of a reachable q to it; a split the masks forbid, or one
    after which a node reachable before is not, is left out; a controller met before too."""
    action, nxt, _ = tables
    n_nodes, n_obs = space.mask_next.shape[1:3]
    out, seen = [], {_key(tables)}
    todo = [(tuple(np.array(t, copy=True) for t in tables), [], list(range(n_nodes)))]
    while todo:
        t, new, origin = todo.pop(0)
        reach = _reach_brute(t[1][agent], t[2][agent])
        lost = [u for u in range(n_nodes) if u not in reach]
        if not lost:
            continue
        u = lost[0]
        for q in sorted(reach):
            for o in range(n_obs):
                p = origin[int(t[1][agent, q, o])]
                if not (space.mask_next[agent, q, o, u]
                        and space.mask_action[agent, u, action[agent, p]]
                        and all(space.mask_next[agent, u, x, nxt[agent, p, x]]
                                for x in range(n_obs))):
                    continue
                s = tuple(np.array(x, copy=True) for x in t)
                s[0][agent, u] = action[agent, p]
                s[1][agent, u] = nxt[agent, p]
                s[1][agent, q, o] = u
                if not reach <= _reach_brute(s[1][agent], s[2][agent]):
                    continue
                if _key(s) in seen:
                    continue
                seen.add(_key(s))
                out.append((_key(s), new + [u]))
                todo.append((s, new + [u], [*origin[:u], p, *origin[u + 1:]]))
    return out


def _with_unreachable(rng, agents=2, nodes=4, actions=3, obs=2):
    """A space and a controller inside it in which each agent's last nodes are off its
    paths (it starts at node 0; its reachable nodes, 1 or 2 as the agents differ, point
    among themselves). The masks are open but for some forbidden macro-actions and next
    nodes, and a frozen row (one allowed next node), so that splits exist and some are
    forbidden."""
    mask_action = rng.random((agents, nodes, actions)) < 0.7
    mask_action[:, :, :2] = True  # at least two macro-actions a new node may take
    mask_next = rng.random((agents, nodes, obs, nodes)) < 0.85
    mask_start = np.zeros((agents, nodes), dtype=bool)
    mask_start[:, 0] = True
    action = np.zeros((agents, nodes), dtype=np.int64)
    nxt = np.zeros((agents, nodes, obs), dtype=np.int64)
    for k in range(agents):
        keep = 1 + k % 2
        for q in range(nodes):
            action[k, q] = rng.choice(np.flatnonzero(mask_action[k, q]))
            for o in range(obs):
                v = int(rng.integers(0, keep if q < keep else nodes))
                mask_next[k, q, o, v] = True
                nxt[k, q, o] = v
        q, o = int(rng.integers(0, keep)), int(rng.integers(0, obs))
        mask_next[k, q, o] = np.arange(nodes) == nxt[k, q, o]  # a frozen row
    space = Space(mask_action, mask_next, mask_start)
    return space, (action, nxt, np.zeros(agents, dtype=np.int64))


def _actions_along(tables, agent: int, obs_seq) -> list[int]:
    action, nxt, start = tables
    q, out = int(start[agent]), []
    for o in obs_seq:
        out.append(int(action[agent, q]))
        q = int(nxt[agent, q, o])
    return out


@pytest.mark.parametrize("seed", range(8))
def test_node_splits_are_every_split_sequence_in_breadth_first_order(seed):
    rng = np.random.default_rng(100 + seed)
    space, tables = _with_unreachable(rng)
    while min(len(_splits_brute(space, tables, a)) for a in range(2)) < 2:
        space, tables = _with_unreachable(rng)  # an example with splits for both agents
    walks = rng.integers(0, 2, size=(20, 8))
    for agent in range(2):
        want = _splits_brute(space, tables, agent)
        got = space.expansions(tables, agent, 10_000)
        assert [(_key(t), new) for t, new in got] == want
        for t, new in got:
            space.check(t)
            assert space.reachable(t)[agent, new].all()
            for other in range(2):  # the other agent's tables are left as they were
                if other != agent:
                    for a, b in zip(t, tables, strict=True):
                        np.testing.assert_array_equal(a[other], b[other])
            for w in walks:  # value-neutral: the same macro-actions after any observations
                assert _actions_along(t, agent, w) == _actions_along(tables, agent, w)
        for limit in (1, 2, 5):  # a limit keeps the first ones
            assert [(_key(t), new) for t, new in space.expansions(tables, agent, limit)] \
                == want[:limit]


def _insertions_brute(space: Space, tables) -> Counter:
    """Every controller of a joint choice of splits (per agent: none, or one of its split
    sequences; not none for all) in which one or two of the new nodes (of any agents) take
    another macro-action their mask allows (two changes: two different nodes)."""
    k = tables[0].shape[0]
    per_agent = [[None] + space.expansions(tables, a, 10_000) for a in range(k)]
    out = Counter()
    for pick in itertools.product(*per_agent):
        if all(p is None for p in pick):
            continue
        base = tuple(np.array(t, copy=True) for t in tables)
        changes = []
        for a, p in enumerate(pick):
            if p is None:
                continue
            t, new = p
            base[0][a], base[1][a] = t[0][a], t[1][a]
            changes += [(a, u, b) for u in new for b in range(space.mask_action.shape[-1])
                        if space.mask_action[a, u, b] and b != base[0][a, u]]
        for x, y in itertools.combinations_with_replacement(range(len(changes)), 2):
            (a1, u1, b1), (a2, u2, b2) = changes[x], changes[y]
            if x != y and (a1, u1) == (a2, u2):
                continue
            s = tuple(np.array(t, copy=True) for t in base)
            s[0][a1, u1] = b1
            s[0][a2, u2] = b2
            out[_key(s)] += 1
    return out


@pytest.mark.parametrize("seed", range(8))
def test_node_insertions_are_every_one_or_two_new_macro_actions_on_every_split(seed):
    rng = np.random.default_rng(200 + seed)
    space, tables = _with_unreachable(rng)
    while min(len(space.expansions(tables, a, 10_000)) for a in range(2)) < 1:
        space, tables = _with_unreachable(rng)  # splits for both agents: joint choices
    want = _insertions_brute(space, tables)
    total = sum(want.values())
    got = space.insertions(tables, total, np.random.default_rng(seed))
    assert multiset(got) == want  # all of them, each once per way it arises
    some = space.insertions(tables, max(1, total // 3), np.random.default_rng(seed))
    assert len(some) == max(1, total // 3)
    assert not multiset(some) - want  # each joint choice of splits tried once at most
    for i in range(len(some)):
        space.check(some.take(i))
    picks = math.prod(1 + len(space.expansions(tables, a, 10_000)) for a in range(2))
    for draw in range(30):  # fewer rows than joint choices: still no choice tried twice
        few = space.insertions(tables, max(1, picks - 1), np.random.default_rng(draw))
        assert not multiset(few) - want, draw
    other = space.insertions(tables, max(1, total // 3), np.random.default_rng(seed + 50))
    same = space.insertions(tables, max(1, total // 3), np.random.default_rng(seed))
    assert multiset(same) == multiset(some)  # the generator decides which
    if total // 3 > 4:
        assert multiset(other) != multiset(some)


def test_node_insertions_when_each_agent_has_a_single_split():
    rng = np.random.default_rng(7)
    for _ in range(2000):
        space, tables = _with_unreachable(rng, nodes=3)
        if [len(space.expansions(tables, a, 10)) for a in range(2)] == [1, 1]:
            break
    else:
        pytest.fail("no example with one split per agent")
    want = _insertions_brute(space, tables)
    assert want and multiset(space.insertions(tables, 10_000, rng)) == want


# --- the space's own checks and edges -----------------------------------------------------


def test_check_refuses_each_wrong_shape_and_each_entry_outside_its_mask():
    from stratagem.errors import ConfigError

    rng = np.random.default_rng(3)
    space = random_space(rng, agents=2, nodes=3, actions=4, obs=5)
    tables = random_tables(space, rng)
    space.check(tables)  # a controller of the space passes
    fits = r"do not fit the space \(2 agents, 3 nodes, 5 observations\)"
    for t in range(3):  # each table with one agent too few
        bad = list(tables)
        bad[t] = bad[t][:1]
        with pytest.raises(ConfigError, match=fits):
            space.check(tuple(bad))
    masks = (space.mask_action, space.mask_next, space.mask_start)
    for t, mask in enumerate(masks):  # one entry set to a value its mask forbids
        flat = mask.reshape(-1, mask.shape[-1])
        row = next(i for i in range(len(flat)) if not flat[i].all())
        bad = [np.array(x, copy=True) for x in tables]
        bad[t].reshape(-1)[row] = int(np.flatnonzero(~flat[row])[0])
        with pytest.raises(ConfigError, match="uses a table entry its space does not allow"):
            space.check(tuple(bad))


def test_a_uniform_space_starts_at_node_0_unless_it_learns_the_start():
    assert Space.uniform(2, 3, 2, 2).mask_start.tolist() == [[True, False, False]] * 2
    assert Space.uniform(2, 3, 2, 2, learn_start=True).mask_start.all()


def test_embed_takes_a_one_node_controller():
    from stratagem.search_space import embed

    out = embed((np.array([[1], [0]]), np.zeros((2, 1, 2), np.int64), np.zeros(2, np.int64)), 3)
    np.testing.assert_array_equal(out.action[0], [[1, 1, 1], [0, 0, 0]])


def test_a_node_split_where_one_node_has_two_edges_to_the_target():
    """Node 0 goes to node 1 after both observations: redirecting one of them to a clone of
    1 keeps 1 reachable by the other, so both redirections are splits."""
    space = Space.uniform(1, 4, 2, 2)
    action = np.array([[0, 1, 0, 0]])
    nxt = np.array([[[1, 1], [0, 0], [0, 0], [0, 0]]])
    tables = (action, nxt, np.zeros(1, np.int64))
    got = [(_key(t), new) for t, new in space.expansions(tables, 0, 1000)]
    assert got == _splits_brute(space, tables, 0)
    first = [t for t, new in space.expansions(tables, 0, 1000) if new == [2]]
    rows = [t[1][0, 0].tolist() for t in first]
    assert [1, 2] in rows and [2, 1] in rows  # node 0's either edge to node 1, redirected


def test_node_insertions_at_four_times_the_limit_try_each_joint_choice_once():
    rng = np.random.default_rng(11)
    while True:
        space, tables = _with_unreachable(rng)
        space.mask_action[:, :, 2:] = False  # two macro-actions: few rows per joint choice
        tables[0][:] = np.minimum(tables[0], 1)
        picks = math.prod(1 + len(space.expansions(tables, a, 10_000)) for a in range(2))
        if picks % 4 == 0 and picks >= 8:
            break
    want = _insertions_brute(space, tables)
    for draw in range(60):  # the permutation, not draws with replacement, at the edge
        few = space.insertions(tables, picks // 4, np.random.default_rng(draw))
        assert not multiset(few) - want, draw


def test_two_single_changes_make_one_pair():
    space = Space(np.array([[[True, True]]]), np.ones((1, 1, 1, 1), bool),
                  np.ones((1, 1), bool))  # one node: its macro-action is the only choice
    space2 = Space(np.array([[[True, True], [True, False]]]), np.eye(2, dtype=bool)[None, :, None],
                   np.array([[True, True]]))  # two changes: node 0's action, the start
    one = (np.zeros((1, 1), np.int64), np.zeros((1, 1, 1), np.int64), np.zeros(1, np.int64))
    assert space.pairs(one, 10) is None  # a single change makes no pair
    two = (np.zeros((1, 2), np.int64), np.array([[[0], [1]]]), np.zeros(1, np.int64))
    assert len(single_changes(space2, two)) == 2
    pairs = space2.pairs(two, 10)
    assert pairs is not None and len(pairs) == 1
    assert pairs.action[0, 0, 0] == 1 and pairs.start[0, 0] == 1


def test_bit_moves_count_a_feature_that_repeats_another_once():
    rng = np.random.default_rng(8)
    space = random_space(rng, agents=2, nodes=3, actions=3, obs=4)
    space.mask_next[:] = True  # every row real
    tables = random_tables(space, rng)
    bits = ((np.arange(4)[:, None] >> np.arange(2)[None]) & 1).astype(bool)
    features = np.stack([np.concatenate([bits, bits[:, :1], ~bits[:, 1:]], axis=1)] * 2)
    got = space.bit_moves(tables, features)
    assert multiset(got) == keys(brute_bit_moves(space, tables, features))
