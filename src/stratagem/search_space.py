"""The search space of a polish: which table entries may change, and the neighbourhoods.

``Space`` holds boolean masks of a joint controller's tables (unavailable macro-actions,
padded observations and entries frozen by fusion stay as they are) and builds the
controllers one climb step of ``stratagem.polish`` scores: single changes (optionally
only of the entries an episode read), node moves, pairs, value-neutral node splits and
insertions, kicks and uniform random restarts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stratagem.controller import Controller, ControllerDistribution, SampleBatch
from stratagem.errors import ConfigError

Tables = tuple[np.ndarray, np.ndarray, np.ndarray]  # action (k, q), next (k, q, o), start (k,)


@dataclass(frozen=True)
class Space:
    """Which table entries may take which values (masks of the table shapes)."""

    mask_action: np.ndarray  # (agents, nodes, actions) bool
    mask_next: np.ndarray  # (agents, nodes, obs, nodes) bool
    mask_start: np.ndarray  # (agents, nodes) bool

    @classmethod
    def of(cls, dist: ControllerDistribution) -> Space:
        """The entries a G-DICE distribution may sample (fusion's frozen ones stay fixed)."""
        return cls(dist.mask_action, dist.mask_next, dist.mask_start)

    @classmethod
    def uniform(cls, n_agents: int, n_nodes: int, n_actions: int, n_obs: int,
                action_mask: np.ndarray | None = None, obs_counts: np.ndarray | None = None,
                learn_start: bool = False) -> Space:
        """All controllers with ``n_nodes`` nodes (start node 0 unless ``learn_start``)."""
        return cls.of(ControllerDistribution.uniform(n_agents, n_nodes, n_actions, n_obs,
                                                     action_mask, obs_counts, learn_start))

    def check(self, tables: Tables) -> None:
        """Raise ``ConfigError`` unless ``tables`` is a controller of this space."""
        action, nxt, start = tables
        k, q, _ = self.mask_action.shape
        if action.shape != (k, q) or nxt.shape != self.mask_next.shape[:3] or start.shape != (k,):
            raise ConfigError(f"polish: controller tables {action.shape}, {nxt.shape}, "
                              f"{start.shape} do not fit the space ({k} agents, {q} nodes, "
                              f"{self.mask_next.shape[2]} observations)")
        ok = (np.take_along_axis(self.mask_action, action[..., None], -1).all()
              and np.take_along_axis(self.mask_next, nxt[..., None], -1).all()
              and np.take_along_axis(self.mask_start, start[..., None], -1).all())
        if not ok:
            raise ConfigError("polish: the start controller uses a table entry its space "
                              "does not allow (an unavailable action or a frozen entry)")

    def random(self, rng: np.random.Generator) -> Tables:
        """A uniform random controller of this space."""
        dist = ControllerDistribution(
            self.mask_action.astype(float), self.mask_next.astype(float),
            self.mask_start.astype(float), self.mask_action, self.mask_next, self.mask_start,
        ).normalised()
        return dist.sample(1, rng).take(0)

    def pairs(self, tables: Tables, limit: int) -> SampleBatch | None:
        """Every controller that differs from ``tables`` in two entries (None: over ``limit``)."""
        nb = self.neighbours(tables)
        m = len(nb)
        if m * (m - 1) // 2 > limit or m < 2:
            return None
        base = [np.asarray(t) for t in tables]
        where = []  # per single change: (which table, flat index, new value)
        for i in range(m):
            for t, (new, old) in enumerate(zip(nb.take(i), base, strict=True)):
                idx = np.flatnonzero(new.ravel() != old.ravel())
                if idx.size:
                    where.append((t, int(idx[0]), int(new.ravel()[idx[0]])))
        i, j = np.triu_indices(m, 1)
        keep = np.array([where[a][:2] != where[b][:2] for a, b in zip(i, j, strict=True)], bool)
        i, j = i[keep], j[keep]
        out = SampleBatch(np.repeat(base[0][None], len(i), 0), np.repeat(base[1][None], len(i), 0),
                          np.repeat(base[2][None], len(i), 0))
        tabs = (out.action, out.next, out.start)
        for r, (a, b) in enumerate(zip(i, j, strict=True)):
            for t, flat, value in (where[a], where[b]):
                tabs[t][r].flat[flat] = value
        return out

    def reachable(self, tables: Tables) -> np.ndarray:
        """(agents, nodes) bool: nodes each agent's controller can reach from its start node.

        Every observation's edge counts (padded ones too), so this never misses a
        reachable node; at worst it calls an unreachable one reachable.
        """
        action, nxt, start = tables
        n_nodes = action.shape[1]
        reach = np.zeros(action.shape, dtype=bool)
        for k in range(action.shape[0]):
            adj = np.stack([np.bincount(nxt[k, q], minlength=n_nodes) > 0 for q in range(n_nodes)])
            reach[k] = _reach(adj, int(start[k]))
        return reach

    def expansions(self, tables: Tables, agent: int, limit: int) -> list[tuple[Tables, list]]:
        """Value-neutral node splits that make ``agent``'s unreachable nodes reachable.

        A split picks a reachable edge (node q, observation o) -> p and an
        unreachable node u, makes u a clone of p (p's macro-action and successors
        as given, p itself if it was a clone's original) and redirects (q, o) to u:
        the controller behaves exactly as before (an unrolling of the given one),
        but u is now on its paths, so changing u is no longer value-neutral.
        Returns every controller reached by one or more splits in a row (the
        lowest unreachable node filled first; none that cuts a node off), each
        with its list of new nodes, at most ``limit`` of them; splits the masks
        forbid are skipped.
        """
        # No two sequences of splits give one controller: each new node has one edge in
        # (its clone's successors are originals), so the sequence can be read back.
        out = []
        action, nxt, _ = tables
        n_nodes, n_obs = self.mask_next.shape[1:3]
        # A split changes two rows of the agent's successor graph (q's, and u's, which
        # becomes p's as given), so its reachability is found on that (nodes x nodes)
        # graph, and it depends on (q, the old target) only: cached per frontier entry.
        given = np.stack([np.bincount(nxt[agent, p], minlength=n_nodes) for p in range(n_nodes)])
        clone_ok = {}  # p -> may an unreachable node u take p's successors (the masks)
        frontier = [(_copy(tables), [], list(range(n_nodes)))]  # tables, new nodes, origins
        while frontier and len(out) < limit:
            t, new, origin = frontier.pop(0)
            t_count = np.stack([np.bincount(t[1][agent, q], minlength=n_nodes)
                                for q in range(n_nodes)])
            start = int(t[2][agent])
            t_adj = t_count > 0
            reach = _reach(t_adj, start)
            lost = np.flatnonzero(~reach)
            if lost.size == 0:
                continue
            u = int(lost[0])
            for q in np.flatnonzero(reach):
                keeps = {}  # old target w -> whether redirecting (q, o) from w to u cuts none off
                for o in range(n_obs):
                    w = int(t[1][agent, q, o])
                    p = origin[w]  # u becomes a clone of p, as given
                    if (p, u) not in clone_ok:
                        clone_ok[p, u] = bool(
                            self.mask_action[agent, u, action[agent, p]]
                            and self.mask_next[agent, u, np.arange(n_obs), nxt[agent, p]].all())
                    if not (self.mask_next[agent, q, o, u] and clone_ok[p, u]):
                        continue
                    if w not in keeps:
                        adj = t_adj.copy()
                        row = t_count[q].copy()
                        row[w] -= 1
                        row[u] += 1
                        adj[q] = row > 0
                        adj[u] = given[p] > 0
                        keeps[w] = bool(_reach(adj, start)[reach].all())
                    if not keeps[w]:  # a clone cut off: no gain
                        continue
                    s = _copy(t)
                    s[0][agent, u] = action[agent, p]
                    s[1][agent, u] = nxt[agent, p]
                    s[1][agent, q, o] = u
                    s_origin = origin.copy()
                    s_origin[u] = p
                    out.append((s, new + [u]))
                    frontier.append((s, new + [u], s_origin))
                    if len(out) >= limit:
                        return out
        return out

    def insertions(self, tables: Tables, limit: int, rng: np.random.Generator) -> SampleBatch | None:
        """Node insertions: neutral splits (``expansions``), then new macro-actions on new nodes.

        For every joint choice of splits (per agent: none, or a sequence from
        ``expansions``), every controller that changes the macro-action of one or
        two of the new nodes (of any agents). From Dec-Tiger's always-listen this
        holds "agent 0 opens left after hearing right twice, agent 1 opens right
        after hearing left twice", six table changes away and value-neutral until
        the last two. Joint choices are tried in random order until ``limit``
        controllers are gathered (None: no agent has an unreachable node).
        """
        k = tables[0].shape[0]
        per_agent = [[(None, [])] + self.expansions(tables, a, limit) for a in range(k)]
        if all(len(e) == 1 for e in per_agent):
            return None
        sizes = [len(e) for e in per_agent]
        total = math.prod(sizes)
        order = (rng.permutation(total) if total <= 4 * limit
                 else rng.integers(total, size=4 * limit))
        bases: list[Tables] = []  # one per joint choice of splits
        rows: list[tuple] = []  # (base, agent 1, node 1, action 1, agent 2, node 2, action 2)
        for flat in order:
            pick = np.unravel_index(int(flat), sizes)
            if all(int(i) == 0 for i in pick):
                continue
            base = _copy(tables)
            changes = []  # (agent, node, new action) for every new node
            for a, i in enumerate(pick):
                t, new = per_agent[a][int(i)]
                if t is None:
                    continue
                base[0][a], base[1][a] = t[0][a], t[1][a]
                for u in new:
                    changes += [(a, u, int(b)) for b in np.flatnonzero(self.mask_action[a, u])
                                if b != base[0][a, u]]
            b = len(bases)
            bases.append(base)
            for x in range(len(changes)):
                for y in range(x, len(changes)):
                    (a1, u1, b1), (a2, u2, b2) = changes[x], changes[y]
                    if y > x and (a1, u1) == (a2, u2):
                        continue
                    rows.append((b, a1, u1, b1, a2, u2, b2))
            if len(rows) >= limit:
                break
        if not rows:
            return None
        idx = np.array(rows[:limit], dtype=np.int64)
        which = idx[:, 0]
        out = SampleBatch(np.stack([t[0] for t in bases])[which],
                          np.stack([t[1] for t in bases])[which],
                          np.stack([t[2] for t in bases])[which])
        n = np.arange(len(idx))
        out.action[n, idx[:, 1], idx[:, 2]] = idx[:, 3]
        out.action[n, idx[:, 4], idx[:, 5]] = idx[:, 6]
        return out

    def kicked(self, tables: Tables, n: int, rng: np.random.Generator) -> Tables:
        """``tables`` after ``n`` random single-entry changes (each to a random neighbour)."""
        for _ in range(n):
            nb = self.neighbours(tables)
            if len(nb) == 0:
                break
            tables = _copy(nb.take(int(rng.integers(len(nb)))))
        return tables

    def neighbours(self, tables: Tables, read: tuple[np.ndarray, np.ndarray] | None = None,
                   groups: bool = False) -> SampleBatch:
        """Every controller that differs from ``tables`` in exactly one allowed entry.

        ``read`` = (entered (agents, nodes), looked up (agents, nodes, obs)) keeps only the
        changes of a macro-action of an entered node or a next node of a looked-up row.
        ``groups`` adds ``node_moves`` after them.
        """
        action, nxt, start = tables
        alt_a = self.mask_action.copy()
        np.put_along_axis(alt_a, action[..., None], False, -1)
        alt_n = self.mask_next.copy()
        np.put_along_axis(alt_n, nxt[..., None], False, -1)
        if read is not None:
            alt_a &= np.asarray(read[0], dtype=bool)[..., None]
            alt_n &= np.asarray(read[1], dtype=bool)[..., None]
        alt_s = self.mask_start.copy()
        np.put_along_axis(alt_s, start[..., None], False, -1)
        ia, inn, ist = np.argwhere(alt_a), np.argwhere(alt_n), np.argwhere(alt_s)
        m = len(ia) + len(inn) + len(ist)
        out = SampleBatch(np.repeat(action[None], m, 0), np.repeat(nxt[None], m, 0),
                          np.repeat(start[None], m, 0))
        rows = np.arange(m)
        r = rows[:len(ia)]
        out.action[r, ia[:, 0], ia[:, 1]] = ia[:, 2]
        r = rows[len(ia):len(ia) + len(inn)]
        out.next[r, inn[:, 0], inn[:, 1], inn[:, 2]] = inn[:, 3]
        r = rows[len(ia) + len(inn):]
        out.start[r, ist[:, 0]] = ist[:, 1]
        if not groups:
            return out
        group = self.node_moves(tables, None if read is None else read[1])
        return SampleBatch(*(np.concatenate([a, b]) for a, b in zip(
            (out.action, out.next, out.start), (group.action, group.next, group.start),
            strict=True)))

    def strata(self, tables: Tables, read: tuple[np.ndarray, np.ndarray] | None = None,
               features: np.ndarray | None = None) -> list[SampleBatch]:
        """``neighbours(tables, read, groups=True)`` in parts, tried in this order: the
        *coarse* moves (a macro-action, a start node, or a node move: what a controller
        that ignores what it sees can change), with ``features`` the *bit moves*
        (``bit_moves``: the rows of one feature's value together), and the *fine* ones
        (one next node of one observation's row)."""
        singles = self.neighbours(tables, read)
        fine = np.any(singles.next != tables[1][None], axis=(1, 2, 3))
        looked_up = None if read is None else read[1]
        moves = self.node_moves(tables, looked_up)
        coarse = _cat(SampleBatch(singles.action[~fine], singles.next[~fine],
                                  singles.start[~fine]), moves)
        out = [coarse]
        if features is not None:
            out.append(self.bit_moves(tables, features, looked_up))
        return [*out, SampleBatch(singles.action[fine], singles.next[fine], singles.start[fine])]

    def bit_moves(self, tables: Tables, features: np.ndarray,
                  looked_up: np.ndarray | None = None) -> SampleBatch:
        """Every controller in which one agent's node goes to one node q' after every real
        observation with one value of one feature (``features``: (agents, obs, F) bool,
        e.g. capture the flag's observation bits): the move of a controller that looks at
        that one feature, which no single-row change makes when the rows that share the
        feature's value differ in bits that are rarely seen or noisy. Only those that
        change at least two (looked-up, if given) rows and not every real row (a node
        move)."""
        action, nxt, start = tables
        feats = np.asarray(features, dtype=bool)
        real = self.mask_next.all(axis=-1)  # (agents, nodes, obs)
        counted = real if looked_up is None else real & np.asarray(looked_up, dtype=bool)
        moves = []
        for k, q in np.argwhere(real.any(axis=-1)):
            seen = set()
            for f in range(feats.shape[-1]):
                for value in (False, True):
                    rows = real[k, q] & (feats[k, :, f] == value)
                    key = rows.tobytes()
                    if rows.all() or not rows.any() or key in seen or (rows == real[k, q]).all():
                        continue
                    seen.add(key)
                    for target in range(nxt.shape[1]):
                        if np.count_nonzero(counted[k, q] & rows & (nxt[k, q] != target)) >= 2:
                            moves.append((k, q, rows, target))
        m = len(moves)
        out = SampleBatch(np.repeat(action[None], m, 0), np.repeat(nxt[None], m, 0),
                          np.repeat(start[None], m, 0))
        for i, (k, q, rows, target) in enumerate(moves):
            out.next[i, k, q, rows] = target
        return out

    def node_moves(self, tables: Tables, looked_up: np.ndarray | None = None) -> SampleBatch:
        """Every controller in which one node of one agent goes to one node q' after all
        its real observations (the move of a controller that ignores what it sees).

        Only those that change at least two (looked-up, if given) rows: one row is a
        single change, and unread rows play no screening episode differently.
        """
        action, nxt, start = tables
        real = self.mask_next.all(axis=-1)  # (agents, nodes, obs): padding allows one node
        counted = real if looked_up is None else real & np.asarray(looked_up, dtype=bool)
        moves = []
        for k, q in np.argwhere(real.any(axis=-1)):
            for target in range(nxt.shape[1]):
                if np.count_nonzero(counted[k, q] & (nxt[k, q] != target)) >= 2:
                    moves.append((k, q, target))
        m = len(moves)
        out = SampleBatch(np.repeat(action[None], m, 0), np.repeat(nxt[None], m, 0),
                          np.repeat(start[None], m, 0))
        for i, (k, q, target) in enumerate(moves):
            out.next[i, k, q, real[k, q]] = target
        return out


def _cat(a: SampleBatch, b: SampleBatch) -> SampleBatch:
    return SampleBatch(*(np.concatenate([x, y]) for x, y in zip(
        (a.action, a.next, a.start), (b.action, b.next, b.start), strict=True)))


def _reach(adj: np.ndarray, start: int) -> np.ndarray:
    """(nodes,) bool: the nodes reachable from ``start`` in the graph ``adj[q, p]`` (q -> p)."""
    reach = np.zeros(adj.shape[0], dtype=bool)
    reach[start] = True
    while True:
        more = reach | adj[reach].any(0)
        if (more == reach).all():
            return reach
        reach = more


def _copy(tables: Tables) -> Tables:
    return tuple(np.array(t, dtype=np.int64, copy=True) for t in tables)


def _key(tables: Tables) -> bytes:
    return b"".join(np.ascontiguousarray(t, dtype=np.int64).tobytes() for t in tables)


def _one(tables: Tables) -> SampleBatch:
    return SampleBatch(tables[0][None], tables[1][None], tables[2][None])


def embed(tables, n_nodes: int) -> SampleBatch:
    """A controller of fewer nodes as one of ``n_nodes`` that plays exactly as it does.

    ``tables``: a ``Controller``, a ``SampleBatch`` of one or (action, next, start).
    The new nodes copy node 0 (its macro-action and next nodes) and no edge leads to
    them, so every episode is played as before; a search over ``n_nodes`` nodes that
    starts from it can only add behaviour (a larger controller can represent every
    smaller one).
    """
    if isinstance(tables, Controller):
        tables = (tables.action, tables.next, tables.start)
    elif isinstance(tables, SampleBatch):
        if len(tables) != 1:
            raise ConfigError(f"embed takes one controller, got a batch of {len(tables)}")
        tables = tables.take(0)
    action, nxt, start = (np.asarray(t, dtype=np.int64) for t in tables)
    k, q = action.shape
    if nxt.shape[:2] != (k, q) or start.shape != (k,):
        raise ConfigError(f"embed: tables {action.shape}, {nxt.shape}, {start.shape} are not "
                          f"one controller's")
    if not 1 <= q <= n_nodes:
        raise ConfigError(f"embed: a {q}-node controller does not fit in {n_nodes} nodes")
    extra = n_nodes - q
    action = np.concatenate([action, np.repeat(action[:, :1], extra, axis=1)], axis=1)
    nxt = np.concatenate([nxt, np.repeat(nxt[:, :1], extra, axis=1)], axis=1)
    return SampleBatch(action[None], nxt[None], start.copy()[None])
