"""Polish: local search on a deterministic joint controller, one table entry at a time.

G-DICE (``stratagem.gdice``) returns the best controller it sampled; often a
single table entry of it can still be changed for the better. ``polish``
climbs from it: every step scores all controllers that differ from the
incumbent in one entry (one agent's macro-action of one node, one agent's
successor of one (node, observation), or a learnt start node), moves to the
best one if it is an improvement, and stops when none is (a local optimum of
that neighbourhood). On a plateau (no neighbour better, some exactly as good:
typically a change to a node the controller never reaches, which only pays
with a second change) it may take up to ``sideways`` moves in a row to a random
equal-valued neighbour not visited before in this climb (off by default: a
random walk among neutral changes rarely finds the few that pay; the node
insertions below search them systematically). At a single-change
optimum whose pairs of changes number at most ``pair_limit``, all pairs are
scored too (two agents' changes that only pay together: coordination), and the
climb goes on from the best pair if it improves. At an optimum of pairs too,
node insertions are scored when some agent has nodes its controller never
reaches (at most ``insert_limit``; ``Space.insertions``): value-neutral node
splits make unreachable nodes reachable clones of reached ones (an unrolling
of the controller), then the macro-actions of one or two of the new nodes
change. No single or pair move can find such a change, since a change to an
unreachable node is worth nothing until an edge leads there: from Dec-Tiger's
"always listen" (-20 at discount 0.9, horizon 100, 3 nodes) the -14.1
controller in which each agent opens a door after hearing the tiger twice on
the same side is six table entries away, four of them neutral. Which entries may
change are read from boolean masks of
the table shapes (``Space``): unavailable macro-actions, padded observations and
entries frozen by fusion stay as they are.

Two kinds of scorer:

- ``scorer`` (deterministic, e.g. ``engine.exact.exact_scorer`` on a tabular
  model): a change is kept when it raises the value by more than ``rel_tol``
  relative. Pairs and node insertions are tried with this scorer only.
- ``returns`` (black box): ``returns(batch, stream, episodes) -> (N, episodes)``
  per-episode returns on common random numbers (episode e of every sample sees the same
  stream). The incumbent and its neighbours are screened on one stream; the
  best-looking neighbour is then confirmed on a fresh stream with a one-sided
  paired test (mean difference over its standard error above ``z``), so noise
  and the winner's curse of the screening are not taken for progress.

With ``reads`` beside ``returns`` (``reads(batch, stream, episodes)``: the
node entries and next-node look-ups of those very episodes, ``engine.simulate.count_reads``),
a climb screens only the neighbours that change an entry the incumbent's
screening episodes read. The others play those episodes exactly as the incumbent
does (no episode looks the changed entry up), so their screened difference is 0
and they could never be chosen: leaving them out changes no move and saves their
evaluations (on capture the flag, ~2650 neighbours of which ~80% change a row of a
noisy sensor reading or an unreached node). Counting costs one evaluation.

With ``node_moves`` the black-box climb also screens *node moves*
(``Space.node_moves``): one agent's node sent to one node after every observation it
can make. That is a single change of a controller that ignores what it sees, and
one that no single-entry climb of an observing controller makes. With racing the
neighbourhood is then tried in two strata (``Space.strata``): the coarse moves
(macro-actions, start nodes, node moves) first, the single next-node changes of one
observation's row only when no coarse move is confirmed. Off by default; the second
climb of ``training.train``'s blind-first polish turns it on.

With ``blind=True`` the climb keeps to the controllers that ignore what they see:
every controller is scored as its tied version (``gdice.tie``: observation 0's next
node after every real observation), observation 0's column is the only one screened
(read when any real observation's row was), so each next-node change there is a node
move, and the result is tied. ``training.train`` climbs this way first when G-DICE
itself sampled only such controllers (``GDiceConfig.tied_iterations >= iterations``),
then climbs over every observation's row from the result. On capture the flag that
order found the observing stratagems G-DICE and one untied climb did not
(docs/experiments/2026-12-ctf-version-2.md, "The optimiser").

Random restarts (``restarts``; each starts from the best so far with ``kick``
random entries changed, an iterated local search, or with ``kick=0`` from a
uniform random controller of the space) and a
budget of controller evaluations (``max_evaluations``; a black-box evaluation
is one controller on ``episodes`` episodes) are options. The result is never
worse than the start: the best of all climbs is returned, and the start's climb
only ever moves up (by the scorer's measure).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from stratagem.controller import SampleBatch
from stratagem.engine.rng import Stream
from stratagem.errors import ConfigError
from stratagem.gdice import _is_int, _tied_reads, tie
from stratagem.search_space import Space, Tables, _copy, _key, _one  # noqa: F401 (re-exported)

if TYPE_CHECKING:
    from stratagem.engine.simulate import Reads

Scorer = Callable[[SampleBatch, int], np.ndarray]  # (batch, iteration) -> (N,) values
Returns = Callable[[SampleBatch, int, int], np.ndarray]  # (batch, stream, episodes) -> (N, E)
ReadsOf = Callable[[SampleBatch, int, int], "Reads"]  # (batch of one, stream, episodes) -> reads
POLISH_ITERATION = int(Stream.POLISH)  # first random stream of the black-box polish


@dataclass(frozen=True)
class PolishConfig:
    """Settings of one polish."""

    restarts: int = 20  # further climbs after the one from the start
    kick: int = 0  # a restart changes this many random entries of the best (0: uniform random)
    max_evaluations: int = 20000  # controller evaluations over all climbs (0: no limit; train's
    # blind-first polish gives each of its two climbs this budget)
    max_work: float = 5e9  # exact scoring in train: evaluations x S^2 x JO x joint nodes at most
    seed: int = 0  # seeds the random restarts
    rel_tol: float = 1e-9  # deterministic scorer: smallest relative gain that counts
    episodes: int = 200  # black box: common-random-number episodes per evaluation
    confirm_episodes: int = 1000  # black box: fresh episodes of the paired confirmation
    confirm_ratio: int = 5  # black box in train: confirmation episodes at most this many
    # times the screening's
    mc_share: float = 0.25  # black box in train: at most this share of G-DICE's simulations
    # (per climb: the blind-first polish runs two)
    z: float = 3.0  # black box: one-sided paired test threshold (mean / standard error)
    candidates: int = 3  # black box: best-looking neighbours tried per step before stopping
    sideways: int = 0  # moves to an equal-valued neighbour allowed in a row (plateaus)
    pair_limit: int = 2000  # at a single-change optimum, try all pairs of changes if this few
    insert_limit: int = 3000  # at a pair optimum, score this many node insertions (0: none)
    node_moves: bool = False  # black box: also screen one node's next node for all observations
    race: bool = True  # black box: screen by successive halving (``race_first``, ``race_keep``)
    race_first: int = 8  # black box racing: episodes of the first round (doubling each round)
    race_keep: float = 0.25  # black box racing: share of a round's neighbours kept for the next

    def validate(self) -> PolishConfig:
        """Raise ``ConfigError`` naming the first field out of range."""
        if not isinstance(self.node_moves, bool | np.bool_):
            raise ConfigError(f"polish node_moves must be true or false, got {self.node_moves!r}")
        for name in ("restarts", "max_evaluations", "seed", "sideways", "kick", "pair_limit",
                     "insert_limit"):
            value = getattr(self, name)
            if not _is_int(value) or value < 0:
                raise ConfigError(f"polish {name} must be a non-negative integer, got {value!r}")
        for name in ("episodes", "confirm_episodes", "candidates", "confirm_ratio"):
            value = getattr(self, name)
            if not _is_int(value) or value < (2 if "episodes" in name else 1):
                raise ConfigError(f"polish {name} must be an integer >= "
                                  f"{2 if 'episodes' in name else 1}, got {value!r}")
        if not isinstance(self.race, bool | np.bool_):
            raise ConfigError(f"polish race must be true or false, got {self.race!r}")
        if not _is_int(self.race_first) or self.race_first < 2:
            raise ConfigError(f"polish race_first must be an integer >= 2, got {self.race_first!r}")
        if not (isinstance(self.race_keep, int | float) and not isinstance(self.race_keep, bool)
                and 0 < self.race_keep < 1):
            raise ConfigError(f"polish race_keep must be a number in (0, 1), "
                              f"got {self.race_keep!r}")
        for name in ("rel_tol", "z", "max_work", "mc_share"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and not isinstance(value, bool)
                    and math.isfinite(value) and value >= 0):
                raise ConfigError(f"polish {name} must be a finite number >= 0, got {value!r}")
        return self

    def to_dict(self) -> dict:
        """Plain dict (for TOML / JSON)."""
        return asdict(self)


DEFAULT = PolishConfig()  # what ``training.train`` polishes with unless told otherwise


@dataclass
class PolishResult:
    """The outcome of ``polish``."""

    tables: Tables  # the best controller found (action, next, start)
    value: float  # its value by the scorer (black box: its mean on the last confirmation)
    value_before: float  # the start controller's value by the same measure
    evaluations: int  # controller evaluations spent
    steps: int  # moves made (improving or sideways), over all climbs
    climbs: int  # climbs run (1 + the restarts the budget allowed)
    from_restart: bool  # whether the best came from a random restart
    streams: int = 0  # black box: random streams used (a next climb starts past them)

    def to_dict(self) -> dict:
        """The numbers (for result.json)."""
        return {"value_before": self.value_before, "value_after": self.value,
                "evaluations": self.evaluations, "steps": self.steps, "climbs": self.climbs,
                "from_restart": self.from_restart, "streams": self.streams}


def polish(
    start: Tables,
    space: Space,
    config: PolishConfig | None = None,
    *,
    scorer: Scorer | None = None,
    returns: Returns | None = None,
    reads: ReadsOf | None = None,
    blind: bool = False,
    first_stream: int = POLISH_ITERATION,
    climb_key: int = 0,
    features: np.ndarray | None = None,
    blind_restarts: bool = False,
) -> PolishResult:
    """Hill-climb from ``start`` (then from random restarts); returns the best controller.

    Give exactly one of ``scorer`` (deterministic values, e.g. exact) or
    ``returns`` (black box: per-episode returns on common random numbers), and
    with ``returns`` optionally ``reads`` (the same episodes' reads: neighbours
    no screening episode tells from the incumbent are not screened).

    With ``blind`` the climb stays among controllers that ignore what they see:
    every controller is scored with observation 0's next node after every real
    observation (``gdice.tie``), so a change of that column moves the node after
    all of them, and the other columns are not screened; the result is tied.
    The start is tied first: the result is never worse than the tied start. The exact
    climb (``scorer``) still scores the changes of the other columns; tied, they score
    as the incumbent and are never taken (the black-box climb does not screen them).
    ``features`` ((agents, obs, F) bool, ``Domain.obs_features``) adds the bit moves
    (``Space.bit_moves``) to a racing black-box climb with ``node_moves``, as a stratum
    between the coarse moves and the single rows (not to a blind climb: tied, they are
    node moves or nothing).
    With ``blind_restarts`` a random restart starts from a controller that ignores what
    it sees (a uniform random one, tied), from which the climb may open the observations.
    ``first_stream`` is the black-box climb's first random stream and ``climb_key`` is
    mixed into the restarts' random generator: a second climb after another gives
    the first one's ``evaluations`` more and its own key, so it meets fresh episodes
    and restarts of its own (not another training seed's).
    """
    config = (config or PolishConfig()).validate()
    if (scorer is None) == (returns is None):
        raise ConfigError("polish needs exactly one of scorer= (deterministic) or returns= "
                          "(black box, per-episode returns)")
    if reads is not None and returns is None:
        raise ConfigError("polish: reads= goes with returns= (the black-box screening)")
    start = _copy(start)
    space.check(start)
    if blind:
        scorer, returns, reads = _blind(space, scorer, returns, reads)
        start = _tied(space, start)
        space.check(start)
    key = [config.seed, 0x9011] + ([climb_key] if climb_key else [])
    climb = (_Exact(scorer, config, space, key[2:]) if scorer is not None
             else _Paired(returns, config, space, reads, first_stream, key[2:],
                          None if blind else features))
    best, best_v = start, climb.value(start)
    before = best_v
    best, best_v = climb.run(start, best_v)
    rng = np.random.default_rng(key)
    climbs, from_restart = 1, False
    for _ in range(config.restarts):
        if climb.exhausted():
            break
        t = space.kicked(best, config.kick, rng) if config.kick else space.random(rng)
        if blind_restarts and not config.kick:
            t = _tied(space, t)
        t_v = climb.value(t)
        t, t_v = climb.run(t, t_v)
        climbs += 1
        wins, t_v = climb.better(t, t_v, best, best_v)
        if wins:
            best, best_v, from_restart = t, t_v, True
    if blind:
        best = _tied(space, best)
    streams = climb.stream - climb.first_stream if isinstance(climb, _Paired) else 0
    return PolishResult(best, float(best_v), float(before), math.ceil(climb.evaluations),
                        climb.steps, climbs, from_restart, streams)


def _tied(space: Space, tables: Tables) -> Tables:
    """``tables`` with observation 0's next node after every real observation."""
    t = tie(_one(tables), space.mask_next)
    return _copy(t.take(0))


def _blind(space: Space, scorer, returns, reads):
    """The scorer, returns and reads of ``polish(blind=True)``: every batch tied; reads
    only in observation 0's column, counted there when any real observation was read."""
    mask = space.mask_next

    def tied_scorer(batch, iteration):
        return scorer(tie(batch, mask), iteration)

    def tied_returns(batch, stream, episodes):
        return returns(tie(batch, mask), stream, episodes)

    def tied_reads(batch, stream, episodes):
        r = reads(tie(batch, mask), stream, episodes)
        looked = np.zeros_like(r.reads)
        looked[..., 0] = _tied_reads(r, mask).reads[..., 0]  # any real observation's reads
        return replace(r, reads=looked)

    return (None if scorer is None else tied_scorer, None if returns is None else tied_returns,
            None if reads is None else tied_reads)


class _Exact:
    """Steepest ascent with a deterministic scorer."""

    def __init__(self, scorer: Scorer, config: PolishConfig, space: Space,
                 key: list[int] | None = None):
        self.scorer, self.config, self.space = scorer, config, space
        self.evaluations = self.steps = 0
        self.rng = np.random.default_rng([config.seed, 0x51DE, *(key or [])])

    def exhausted(self) -> bool:
        return 0 < self.config.max_evaluations <= self.evaluations

    def _score(self, batch: SampleBatch) -> np.ndarray:
        self.evaluations += len(batch)
        values = np.asarray(self.scorer(batch, 0), dtype=np.float64)
        if values.shape != (len(batch),) or not np.all(np.isfinite(values)):
            raise ConfigError("polish: the scorer must return one finite value per controller")
        return values

    def value(self, tables: Tables) -> float:
        return float(self._score(_one(tables))[0])

    def gain(self, new: float, old: float) -> bool:
        return new > old + self.config.rel_tol * max(1.0, abs(old))

    def _trim(self, batch: SampleBatch) -> SampleBatch:
        """``batch`` cut to the evaluations left in the budget (all of it without one)."""
        left = self.config.max_evaluations - self.evaluations
        return batch.slice(0, left) if self.config.max_evaluations and len(batch) > left else batch

    def _try_moves(self, moves: SampleBatch | None, nb: SampleBatch, values: np.ndarray,
                   j: int) -> tuple[SampleBatch, np.ndarray, int]:
        """Score the further ``moves`` (pairs, insertions; None: none) within the budget:
        they, their values and the best of them if it beats ``values[j]``, else ``nb,
        values, j`` unchanged."""
        if moves is None or self.exhausted():
            return nb, values, j
        moves = self._trim(moves)
        m_values = self._score(moves)
        best = int(np.argmax(m_values))
        return (moves, m_values, best) if m_values[best] > values[j] else (nb, values, j)

    def run(self, tables: Tables, v: float) -> tuple[Tables, float]:
        seen, side = {_key(tables)}, 0
        while not self.exhausted():
            nb = self.space.neighbours(tables)
            if len(nb) == 0:
                break
            nb = self._trim(nb)
            values = self._score(nb)
            j = int(np.argmax(values))
            if not self.gain(float(values[j]), v) and self.config.pair_limit:
                nb, values, j = self._try_moves(
                    self.space.pairs(tables, self.config.pair_limit), nb, values, j)
            if not self.gain(float(values[j]), v) and self.config.insert_limit:
                nb, values, j = self._try_moves(
                    self.space.insertions(tables, self.config.insert_limit, self.rng), nb, values, j)
            if self.gain(float(values[j]), v):
                side = 0
            elif side < self.config.sideways:
                tie = np.abs(values - v) <= self.config.rel_tol * max(1.0, abs(v))
                ties = [i for i in np.flatnonzero(tie) if _key(nb.take(int(i))) not in seen]
                if not ties:
                    break
                j, side = int(ties[int(self.rng.integers(len(ties)))]), side + 1
            else:
                break
            tables = _copy(nb.take(j))
            v = max(v, float(values[j]))  # a sideways move keeps the climb's value
            seen.add(_key(tables))
            self.steps += 1
        return tables, v

    def better(self, t: Tables, t_v: float, best: Tables, best_v: float) -> tuple[bool, float]:
        """Whether a restart's climb beat the best so far, and its value."""
        return self.gain(t_v, best_v), t_v


class _Paired:
    """Steepest ascent on common random numbers, each move confirmed by a paired test.

    With ``config.race`` a neighbourhood is screened by successive halving on one
    stream (``_race``); without, every neighbour on ``config.episodes`` episodes.
    """

    def __init__(self, returns: Returns, config: PolishConfig, space: Space,
                 reads: ReadsOf | None = None, first_stream: int = POLISH_ITERATION,
                 key: list[int] | None = None, features: np.ndarray | None = None):
        self.returns, self.config, self.space, self.reads = returns, config, space, reads
        self.features = features
        self.simulated = 0  # controllers x episodes simulated (counted exactly, in integers)
        self.steps = 0
        self.stream = first_stream
        self.first_stream = first_stream
        self.rng = np.random.default_rng([config.seed, 0x7ACE, *(key or [])])

    def _neighbours(self, tables: Tables) -> list[SampleBatch]:
        """The neighbours worth screening on the next stream (all, without ``reads``), in
        the order they are tried: with racing and ``node_moves`` the coarse moves first
        (``Space.strata``), the single next-node changes only when none of those is
        confirmed; else one batch."""
        read = None
        if self.reads is not None:
            self.simulated += self.config.episodes  # counting replays the incumbent's
            # screening episodes
            r = self.reads(_one(tables), self.stream, self.config.episodes)
            read = (r.entries[0] > 0, r.reads[0] > 0)
        if self.config.race and self.config.node_moves:
            return [b for b in self.space.strata(tables, read, self.features) if len(b)]
        nb = self.space.neighbours(tables, read, groups=self.config.node_moves)
        return [nb] if len(nb) else []

    @property
    def evaluations(self) -> float:
        """Controller evaluations spent: one is one controller on ``config.episodes``
        episodes, so a racing round or a confirmation counts its episodes' share."""
        return self.simulated / self.config.episodes

    def exhausted(self) -> bool:
        return 0 < self.config.max_evaluations * self.config.episodes <= self.simulated

    def _left(self) -> float:
        """Controller-episodes left in the budget (inf without one)."""
        return (math.inf if not self.config.max_evaluations
                else self.config.max_evaluations * self.config.episodes - self.simulated)

    def _returns(self, batch: SampleBatch, episodes: int, *,
                 next_stream: bool = True) -> np.ndarray:
        """Returns of ``batch`` on the current stream (then the next one, unless told not
        to), counted as ``len(batch) x episodes`` simulated."""
        self.simulated += len(batch) * episodes
        r = np.asarray(self.returns(batch, self.stream, episodes), dtype=np.float64)
        if next_stream:
            self.stream += 1
        if r.ndim != 2 or r.shape[0] != len(batch) or r.shape[1] < 2 or not np.all(
                np.isfinite(r)):
            raise ConfigError("polish: returns must give finite (controllers, episodes) returns")
        return r

    def value(self, tables: Tables) -> float:
        return float(self._returns(_one(tables), self.config.episodes).mean())

    def confirmed(self, cand: Tables, inc: Tables) -> tuple[bool, float, float]:
        """Paired test on a fresh stream: (accepted, candidate mean, incumbent mean)."""
        both = SampleBatch(np.stack([cand[0], inc[0]]), np.stack([cand[1], inc[1]]),
                           np.stack([cand[2], inc[2]]))
        r = self._returns(both, self.config.confirm_episodes)
        return paired_better(r[0], r[1], self.config.z), float(r[0].mean()), float(r[1].mean())

    def _rounds(self) -> list[int]:
        """Episodes of each racing round: ``race_first`` doubling, the last ``episodes``."""
        full, e, out = self.config.episodes, min(self.config.race_first, self.config.episodes), []
        while e < full:
            out.append(e)
            e *= 2
        return [*out, full]

    def _race_cost(self, n: int) -> float:
        """Evaluations a race over ``n`` neighbours costs (incumbent included)."""
        return self._race_episodes(n) / self.config.episodes

    def _race_episodes(self, n: int) -> int:
        """Controller-episodes a race over ``n`` neighbours simulates (incumbent included)."""
        cost, alive = 0, n
        for e in self._rounds():
            cost += (alive + 1) * e
            alive = self._kept(alive)
        return cost

    def _kept(self, n: int) -> int:
        return min(n, max(self.config.candidates, math.ceil(n * self.config.race_keep)))

    def _screen(self, tables: Tables, nb: SampleBatch) -> tuple[np.ndarray, np.ndarray]:
        """(indices into ``nb``, their screened mean minus the incumbent's), best first.

        Without racing: every neighbour on ``config.episodes`` episodes of one stream.
        With it (successive halving): round r screens the survivors on the first e_r
        episodes of that same stream (common random numbers: episode e is the same
        game for all, and round r + 1's episodes begin with round r's), keeps the best
        ``race_keep`` of them (at least ``candidates``; ties in random order) and
        doubles e_r, from ``race_first`` to ``config.episodes``. A neighbourhood of N
        costs about 0.15 N evaluations at the defaults instead of N.
        """
        if not self.config.race:
            both = SampleBatch(np.concatenate([tables[0][None], nb.action]),
                               np.concatenate([tables[1][None], nb.next]),
                               np.concatenate([tables[2][None], nb.start]))
            r = self._returns(both, self.config.episodes)
            diff = r[1:].mean(axis=1) - r[0].mean()
            order = np.argsort(-diff, kind="stable")
            return order, diff[order]
        alive = self.rng.permutation(len(nb))
        rounds = self._rounds()
        for i, e in enumerate(rounds):
            sub = SampleBatch(nb.action[alive], nb.next[alive], nb.start[alive])
            both = SampleBatch(np.concatenate([tables[0][None], sub.action]),
                               np.concatenate([tables[1][None], sub.next]),
                               np.concatenate([tables[2][None], sub.start]))
            r = self._returns(both, e, next_stream=i == len(rounds) - 1)
            diff = r[1:].mean(axis=1) - r[0].mean()
            order = np.argsort(-diff, kind="stable")  # alive is in random order: ties too
            if i == len(rounds) - 1:
                return alive[order], diff[order]
            alive = alive[order[: self._kept(len(alive))]]
        raise AssertionError("unreachable")  # pragma: no cover

    def _fit(self, nb: SampleBatch) -> SampleBatch | None:
        """``nb`` cut to what the budget left can screen (None: not even one)."""
        e = self.config.episodes
        if self.config.race:  # room for one confirmation after the screening
            left = self._left() - 2 * self.config.confirm_episodes
            cost = self._race_episodes
        else:  # the incumbent and n neighbours on every episode
            left, cost = self._left(), (lambda n: (n + 1) * e)
        if cost(len(nb)) <= left:
            return nb
        lo, hi = 0, len(nb)  # the most neighbours whose screening fits
        while lo < hi:
            mid = (lo + hi + 1) // 2
            lo, hi = (mid, hi) if cost(mid) <= left else (lo, mid - 1)
        if lo < 1:
            return None
        if self.config.race:  # a random subset (the racing order is random anyway)
            keep = np.sort(self.rng.choice(len(nb), size=lo, replace=False))
            return SampleBatch(nb.action[keep], nb.next[keep], nb.start[keep])
        return nb.slice(0, lo)

    def _move(self, tables: Tables, nb: SampleBatch) -> Tables | None:
        """The first of the best-looking ``candidates`` of ``nb`` that the paired test on a
        fresh stream confirms (None: none)."""
        nb = self._fit(nb)
        if nb is None:
            return None
        order, diff = self._screen(tables, nb)
        for j, d in zip(order[: self.config.candidates], diff[: self.config.candidates],
                        strict=True):
            if d <= 0 or self.exhausted():
                break
            cand = _copy(nb.take(int(j)))
            ok, cand_v, _ = self.confirmed(cand, tables)
            if ok:
                return cand, cand_v
        return None

    def run(self, tables: Tables, v: float) -> tuple[Tables, float]:
        while not self.exhausted():
            strata = self._neighbours(tables)
            if not strata:
                break
            found = None
            for nb in strata:
                found = self._move(tables, nb)
                if found is not None or self.exhausted():
                    break
            if found is None and self.config.race and self.config.insert_limit:
                ins = self.space.insertions(tables, self.config.insert_limit, self.rng)
                if ins is not None and not self.exhausted():
                    found = self._move(tables, ins)
            if found is None:
                break
            tables, v = found
            self.steps += 1
        return tables, v

    def better(self, t: Tables, t_v: float, best: Tables, best_v: float) -> tuple[bool, float]:
        """Whether a restart's climb beat the best so far (paired test), and its value."""
        if t_v <= best_v:  # not even better on its own screening: no confirmation spent
            return False, t_v
        ok, t_mean, _ = self.confirmed(t, best)
        return ok, t_mean


def paired_better(candidate: np.ndarray, incumbent: np.ndarray, z: float) -> bool:
    """One-sided paired test: is ``candidate`` better on the same episodes, by ``z`` errors?

    ``candidate[e]`` and ``incumbent[e]`` are returns of episode e on the same
    random stream (common random numbers). A difference that is zero on every
    episode is no improvement.
    """
    d = np.asarray(candidate, dtype=np.float64) - np.asarray(incumbent, dtype=np.float64)
    mean = float(d.mean())
    if mean <= 0:
        return False
    se = float(d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else math.inf
    return se == 0.0 or mean > z * se
