"""What answering a switch is worth: the informed team with learned answers.

The informed reference team of ``stratagem.domains.ctf.measure`` always knows the
opponents' current team tactic. When it changes, robot k in node q of another stratagem
has to do something at its next decision point; an *answer table* says what:
``answers[k, q, t]`` is the node (in the union of the stratagems' nodes) it enters when
the matching stratagem becomes t, or -1: it stays where it is and follows its own
stratagem's edge. Two tables are fixed (defined with ``measure_informed``, which reads
them, and importable from here too):

- ``start_answers``: enter C_t's start node (the reference ``measure_informed`` plays by
  default, the one the fitness threshold uses);
- ``stay_answers``: never answer. That is the team *told only the starting tactic*
  (C_s for the opponents' starting E_s, to the end).

``learn_answers`` searches the tables between and beyond them: coordinate ascent on
paired episodes of a training stream, from the better of the two. A move is taken
when its paired gain on the training episodes exceeds ``z`` standard errors; each sweep
first tries *team moves* (for a pair of stratagems s -> t, every robot and every node
of C_s at once: stay, C_t's start node, or C_t's j-th node, so that robots answer
together) and then single entries (one robot, one node, one target: stay or any node
of C_t). Evaluated on other episodes, the learned team minus the team told only the
start is a lower bound on what perfect detection, answered well, is worth with these
stratagems. It is a reference, like the informed team, not a bound on fusion: no
finite-state controller over our observations reads the tactic, but a fused one may
switch on what it sees anywhere in a game, where an answer table acts only on a change.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from stratagem.controller import Controller
from stratagem.domains.base import Domain
from stratagem.domains.ctf.measure import (  # noqa: F401 - the fixed tables, re-exported
    STAY,
    _check,
    _matches,
    _measure,
    check_answers,
    informed_tables,
    start_answers,
    stay_answers,
)
from stratagem.errors import ValidationError


@dataclass
class LearnedAnswers:
    """What ``learn_answers`` found."""

    answers: np.ndarray  # (agents, nodes, r): node entered on a change to stratagem t, -1 stay
    value: float  # mean return of the table on the training episodes
    stay_value: float  # the same episodes, never answering (told only the start)
    start_value: float  # the same episodes, answering with the start node
    history: list[float] = field(default_factory=list)  # training value after each move
    evaluations: int = 0  # answer tables scored

    @property
    def n_answering(self) -> int:
        """Entries that answer (enter a node) rather than stay (of agents x nodes x (r - 1))."""
        return int((self.answers != STAY).sum())


def learn_answers(domain: Domain, stratagems: Sequence[Controller], n_episodes: int, seed: int,
                  iteration: int, match: Sequence[int] | None = None, sweeps: int = 3,
                  z: float = 2.0) -> LearnedAnswers:
    """Coordinate ascent over answer tables on ``n_episodes`` paired episodes of stream
    ``iteration`` (see the module docstring). Score it on another stream."""
    _check(domain)
    if n_episodes < 2:
        raise ValidationError(f"n_episodes must be at least 2, got {n_episodes}")
    if sweeps < 0:
        raise ValidationError(f"sweeps must be >= 0, got {sweeps}")
    m = _matches(domain, stratagems, match)
    action, nxt, owner, entry = informed_tables(stratagems)
    sizes = [c.n_nodes for c in stratagems]
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    n_agents, n_nodes = action.shape
    r = len(stratagems)
    count = [0]

    def score(table: np.ndarray) -> np.ndarray:
        count[0] += 1
        return _measure(domain, action, nxt, entry[0], owner, entry, table, m, True,
                        n_episodes, seed, iteration).returns

    stay, start = stay_answers(stratagems), start_answers(stratagems)
    r_stay, r_start = score(stay), score(start)
    cur, base = (start.copy(), r_start) if r_start.mean() > r_stay.mean() else (stay.copy(),
                                                                               r_stay)
    history = [float(base.mean())]

    def take_best(candidates) -> bool:
        nonlocal cur, base
        best = None
        for table in candidates:
            if np.array_equal(table, cur):
                continue
            ret = score(table)
            d = ret - base
            gain, se = d.mean(), d.std(ddof=1) / np.sqrt(d.size)
            if gain > z * se and gain > 0 and (best is None or ret.mean() > best[1].mean()):
                best = (table, ret)
        if best is None:
            return False
        cur, base = best
        history.append(float(base.mean()))
        return True

    for _ in range(sweeps):
        moved = 0
        for s in range(r):  # team moves: every robot, every node of C_s, toward C_t
            rows = slice(offsets[s], offsets[s] + sizes[s])
            for t in range(r):
                if t == s:
                    continue
                fills = [np.full(n_agents, STAY), entry[t]] + [
                    np.full(n_agents, offsets[t] + j) for j in range(sizes[t])]
                cands = []
                for fill in fills:
                    table = cur.copy()
                    table[:, rows, t] = np.asarray(fill, dtype=np.int64)[:, None]
                    cands.append(table)
                moved += take_best(cands)
        for k in range(n_agents):  # single entries
            for q in range(n_nodes):
                for t in range(r):
                    if owner[k, q] == t:
                        continue
                    cands = []
                    for node in [STAY, *range(offsets[t], offsets[t] + sizes[t])]:
                        table = cur.copy()
                        table[k, q, t] = node
                        cands.append(table)
                    moved += take_best(cands)
        if not moved:
            break
    return LearnedAnswers(cur, float(base.mean()), float(r_stay.mean()), float(r_start.mean()),
                          history, count[0])
