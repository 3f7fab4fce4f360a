"""The polish's budgets and random streams, counted from the outside.

Fake scorers record every call the polish makes (how many controllers, on which stream,
on how many episodes) and the checks recount from those records what the polish says
it spent and which episodes it met: the budget in evaluations (one controller on
``episodes`` episodes), that nothing starts once it is spent, that every confirmation
meets episodes of its own, that the streams a result reports are the ones it used, and
that a second climb or another seed restarts from controllers and meets episodes of its
own.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
import pytest

from stratagem import polish, training
from stratagem.engine.simulate import Reads
from stratagem.errors import ConfigError

E, CONFIRM = 40, 200  # screening and confirmation episodes: a confirmation is 2 x 5 evaluations
ROOM = 2 * CONFIRM / E


def _signal(batch) -> np.ndarray:
    """Worth 1 per node emitting action 0, a little for next nodes (agents weigh them
    differently): many small improvements, so climbs go on until the budget ends them."""
    k = batch.action.shape[1]
    return ((batch.action == 0).sum(axis=(1, 2))
            + 0.3 * (batch.next * (1 + np.arange(k))[None, :, None, None]).sum(axis=(1, 2, 3))
            / batch.next[0].size).astype(float)


class Recorder:
    """``returns`` and ``reads`` of a synthetic black box that log every call."""

    def __init__(self, phase=None):
        self.calls = []  # (kind, controllers, stream, episodes, phase)
        self.phase = phase if phase is not None else [0]

    def returns(self, batch, stream, episodes):
        self.calls.append(("returns", len(batch), stream, episodes, self.phase[0]))
        common = np.random.default_rng([stream, 1]).normal(0, 3.0, episodes)
        own = np.random.default_rng([stream, 2]).normal(0, 1.0, (len(batch), episodes))
        return 2 * _signal(batch)[:, None] + common[None] + own

    def reads(self, batch, stream, episodes):
        self.calls.append(("reads", len(batch), stream, episodes, self.phase[0]))
        rng = np.random.default_rng([stream, 3])
        return Reads(rng.integers(1, 3, size=batch.action.shape),  # every node entered
                     rng.integers(0, 2, size=batch.next.shape))

    def spent(self, calls=None) -> float:
        """Evaluations of ``calls`` (all): controllers x episodes / ``E``."""
        return sum(n * e for _, n, _, e, _ in (self.calls if calls is None else calls)) / E


SPACE = polish.Space.uniform(2, 3, 3, 2, learn_start=True)


def _start(seed):
    return SPACE.random(np.random.default_rng(seed))


def _config(**changes):
    return polish.PolishConfig(**{**dict(episodes=E, confirm_episodes=CONFIRM, restarts=0,
                                         insert_limit=0), **changes})


# --- budgets -------------------------------------------------------------------------------

@pytest.mark.parametrize("budget", [1, 7, 60, 333])
def test_the_exact_climb_spends_exactly_its_budget_on_the_controllers_it_scores(budget):
    """A deterministic scorer that counts the controllers it is given: the polish reports
    that count, which is the budget exactly when restarts would go on (pairs and node
    insertions included, each batch cut to what is left)."""
    seen = []
    weights = np.random.default_rng(5).normal(size=(2, 3, 3))

    def scorer(batch, iteration):
        seen.append(len(batch))
        k, q = np.meshgrid(np.arange(2), np.arange(3), indexing="ij")
        return weights[k[None], q[None], batch.action].sum(axis=(1, 2)) + 0.01 * batch.start.sum(1)

    space = polish.Space.uniform(2, 3, 3, 2)
    result = polish.polish(_start(1), space, polish.PolishConfig(restarts=40,
                                                                max_evaluations=budget),
                           scorer=scorer)
    assert sum(seen) == result.evaluations == budget
    seen.clear()
    free = polish.polish(_start(1), space, polish.PolishConfig(restarts=2, max_evaluations=0),
                         scorer=scorer)
    assert sum(seen) == free.evaluations > 333  # no limit: the climbs run to their ends


@pytest.mark.parametrize("budget", [30, 75, 150])
@pytest.mark.parametrize("with_reads", [False, True])
def test_the_black_box_climb_counts_every_simulation_and_starts_nothing_past_its_budget(
        budget, with_reads):
    """Recounted from the calls: the evaluations reported are the episodes simulated over
    ``episodes`` (the reads' replays of the incumbent included); every call starts below
    the budget; every race leaves room for one confirmation; the total ends less than one
    confirmation past the budget."""
    rec = Recorder()
    config = _config(max_evaluations=budget, node_moves=True)
    result = polish.polish(_start(budget), SPACE, config, returns=rec.returns,
                           reads=rec.reads if with_reads else None)
    assert result.evaluations == math.ceil(rec.spent())
    assert result.steps >= 1
    for i, call in enumerate(rec.calls):
        before = rec.spent(rec.calls[:i])
        assert before < budget, (i, call, before)
        last_round = call[0] == "returns" and call[3] == E and call[1] > 1
        if last_round:  # the end of a race: one confirmation still fits
            assert rec.spent(rec.calls[:i + 1]) <= budget - ROOM + 1e-9, (i, call)
    assert rec.spent() < budget + ROOM


@pytest.mark.parametrize("budget, kick", [(40, 0), (60, 0), (61, 1), (89, 1), (145, 1),
                                          (292, 2)])
def test_with_restarts_only_the_last_call_may_start_past_the_budget(budget, kick):
    """The restarts' last comparison with the best (a paired confirmation) may begin once
    the budget is spent; nothing else does, and nothing after it. (All but (60, 0) end
    that way; at (292, 2) a count of racing rounds' shares summed in floating point
    once stopped just short of the budget, and a climb began after it was spent.)"""
    rec = Recorder()
    result = polish.polish(_start(3), SPACE, _config(max_evaluations=budget, restarts=6,
                                                      kick=kick),
                           returns=rec.returns, reads=rec.reads)
    assert result.evaluations == math.ceil(rec.spent())
    past = [i for i in range(len(rec.calls)) if rec.spent(rec.calls[:i]) >= budget]
    assert past in ([], [len(rec.calls) - 1])
    if past:
        assert rec.calls[-1][:2] == ("returns", 2) and rec.calls[-1][3] == CONFIRM
    assert result.climbs >= 2


@pytest.mark.parametrize("confirm", [300, 30])
def test_a_confirmation_counts_its_episodes_when_they_are_no_multiple_of_a_screening(confirm):
    """300 confirmation episodes of two controllers on screenings of 40: 15 evaluations
    (they were counted as 2 x 300 // 40 = 14); 30: 1.5 (counted as 2)."""
    rec = Recorder()
    result = polish.polish(_start(5), SPACE, _config(confirm_episodes=confirm,
                                                      max_evaluations=97, restarts=3),
                           returns=rec.returns, reads=rec.reads)
    assert any(c[3] == confirm for c in rec.calls)
    assert result.evaluations == math.ceil(rec.spent())


# --- random streams --------------------------------------------------------------------

def _by_stream(calls):
    out = defaultdict(list)
    for kind, n, stream, episodes, _ in calls:
        out[stream].append((kind, n, episodes))
    return out


RACE = [8, 16, 32, E]  # the racing rounds' episodes at race_first 8


@pytest.mark.parametrize("first", [polish.POLISH_ITERATION, polish.POLISH_ITERATION + 977])
@pytest.mark.parametrize("race", [True, False])
def test_each_stream_is_met_by_one_screening_or_one_confirmation_only(first, race):
    """Per stream: one race (its rounds in order, the reads of its incumbent before it),
    one full screening, one value or one paired confirmation, never two of them; the
    streams are the reported ``streams`` from ``first_stream`` on, each used."""
    rec = Recorder()
    result = polish.polish(_start(7), SPACE, _config(max_evaluations=400, restarts=2,
                                                      race=race),
                           returns=rec.returns, reads=rec.reads, first_stream=first)
    streams = _by_stream(rec.calls)
    used = sorted(s for s, calls in streams.items() if any(c[0] == "returns" for c in calls))
    assert used == list(range(first, first + result.streams)) and result.streams > 3
    assert all(first <= s <= first + result.streams for s in streams)  # a last count's too
    confirmations = screenings = 0
    for s, calls in streams.items():
        kinds = [c[0] for c in calls]
        assert kinds.count("reads") <= 1 and kinds[:kinds.count("reads")] == ["reads"] * (
            kinds.count("reads")), (s, calls)  # the reads of a step come first
        rets = [c for c in calls if c[0] == "returns"]
        if not rets:
            continue
        shape = [(n > 1, e) for _, n, e in rets]
        if shape == [(True, CONFIRM)]:
            confirmations += 1
            assert rets[0][1] == 2  # the candidate and the incumbent, on fresh episodes
        elif shape == [(False, E)]:
            pass  # a climb's starting value
        else:  # a race on one stream, every round a prefix of the same episodes
            assert [e for _, _, e in rets] == (RACE if race else [E]), (s, calls)
            sizes = [n for _, n, _ in rets]
            assert sizes == sorted(sizes, reverse=True) and sizes[-1] >= 2
            screenings += 1
    assert confirmations >= 2 and screenings >= 2


def test_the_two_climbs_of_the_blind_first_polish_meet_disjoint_streams():
    """``training._climbs``: every stream the second climb screens or confirms on lies past
    every stream the first one used (its reads' streams included)."""
    phase = [0]
    rec = Recorder(phase)
    real = polish.polish

    def tagged(*args, **kwargs):
        phase[0] += 1
        return real(*args, **kwargs)

    config = _config(max_evaluations=120, restarts=2)
    mp = pytest.MonkeyPatch()
    mp.setattr(training.polishing, "polish", tagged)
    try:
        out = training._climbs(_start(11), SPACE, config, True, returns=rec.returns,
                               reads=rec.reads)
    finally:
        mp.undo()
    one = {c[2] for c in rec.calls if c[4] == 1}
    two = {c[2] for c in rec.calls if c[4] == 2}
    assert one and two and out["blind_phase"]["streams"] > 0
    assert max(one) < min(two)
    assert min(two) == polish.POLISH_ITERATION + max(out["blind_phase"]["evaluations"],
                                                     out["blind_phase"]["streams"])


def _restart_starts(seed: int, climb_key: int, blind_restarts: bool = False):
    """The controllers the restarts of an exact climb start from (in order)."""
    singles = []

    def scorer(batch, iteration):
        if len(batch) == 1:
            singles.append(tuple(t.copy() for t in batch.take(0)))
        return (batch.action == 1).sum(axis=(1, 2)).astype(float)

    polish.polish(_start(0), SPACE, polish.PolishConfig(restarts=4, seed=seed, pair_limit=0,
                                                        insert_limit=0),
                  scorer=scorer, climb_key=climb_key, blind_restarts=blind_restarts)
    return [polish._key(t) for t in singles[1:]]  # the first is the start's own value


def test_restarts_follow_the_seed_and_the_climb_key():
    base = _restart_starts(0, 0)
    assert len(base) == 4 and len(set(base)) == 4
    assert _restart_starts(0, 0) == base  # reproducible
    for other in (_restart_starts(1, 0), _restart_starts(0, 1), _restart_starts(1, 1)):
        assert not set(other) & set(base)  # another seed or climb: restarts of its own
    assert not set(_restart_starts(0, 1, True)) & set(_restart_starts(0, 0, True))


def test_the_second_climb_of_the_blind_first_polish_restarts_from_controllers_of_its_own():
    phase = [0]
    starts = defaultdict(list)
    real = polish.polish

    def tagged(*args, **kwargs):
        phase[0] += 1
        return real(*args, **kwargs)

    def scorer(batch, iteration):
        if len(batch) == 1:
            starts[phase[0]].append(polish._key(polish._tied(SPACE, batch.take(0))))
        return (batch.action == 1).sum(axis=(1, 2)).astype(float)

    mp = pytest.MonkeyPatch()
    mp.setattr(training.polishing, "polish", tagged)
    try:
        training._climbs(_start(2), SPACE, polish.PolishConfig(restarts=3, pair_limit=0,
                                                               insert_limit=0),
                         True, scorer=scorer)
    finally:
        mp.undo()
    first, second = starts[1][1:], starts[2][1:]  # each climb's restarts (tied, both)
    assert len(first) == len(second) == 3
    assert not set(first) & set(second)


# -- how many neighbours fit what is left of the budget (``_Paired._fit``), at its edges


def _fit_climb(race: bool, episodes: int = 4, confirm: int = 8, budget: int = 40):
    space = polish.Space.uniform(1, 3, 2, 2)
    config = polish.PolishConfig(restarts=0, episodes=episodes, confirm_episodes=confirm,
                                 max_evaluations=budget, race=race, race_first=1,
                                 race_keep=0.5, candidates=1)
    return polish._Paired(lambda b, s, n: np.zeros((len(b), n)), config, space)


def _neighbourhood(n: int):
    from stratagem.controller import SampleBatch

    action = np.zeros((n, 1, 3), np.int64)
    action[:, 0, 0] = np.arange(n)  # each neighbour tells itself apart (_fit reads no entry)
    return SampleBatch(action, np.zeros((n, 1, 3, 2), np.int64), np.zeros((n, 1), np.int64))


@pytest.mark.parametrize("spent", [0, 3, 40, 100, 156, 159, 160])
def test_full_screening_takes_the_most_neighbours_whose_screening_fits(spent):
    """Without racing a screening of n neighbours costs (n + 1) x episodes (the incumbent
    too); the largest n within what is left is kept, exactly at the edge included."""
    climb = _fit_climb(race=False)  # 40 evaluations x 4 episodes = 160 controller-episodes
    climb.simulated = spent
    left = 160 - spent
    want = max((n for n in range(0, 60) if (n + 1) * 4 <= left), default=0)
    got = climb._fit(_neighbourhood(50))
    assert (0 if got is None else len(got)) == min(want, 50)
    if want and want < 50:
        assert (want + 1) * 4 <= left < (want + 2) * 4


@pytest.mark.parametrize("spent", [0, 20, 60, 100, 121, 130, 140, 143, 144])
def test_a_race_takes_the_most_neighbours_whose_race_and_one_confirmation_fit(spent):
    """With racing the room kept is one confirmation (candidate and incumbent on
    ``confirm_episodes``); the race's own cost is ``_race_episodes``, checked here by
    brute force over n."""
    climb = _fit_climb(race=True)
    climb.simulated = spent
    left = 160 - spent - 2 * 8

    def race_cost(n):  # rounds of 1, 2, 4 episodes, half kept (at least 1), incumbent too
        cost, alive = 0, n
        for e in (1, 2, 4):
            cost += (alive + 1) * e
            alive = min(alive, max(1, -(-alive // 2)))
        return cost

    want = max((n for n in range(0, 60) if race_cost(n) <= left), default=0)
    got = climb._fit(_neighbourhood(50))
    assert (0 if got is None else len(got)) == min(want, 50), (spent, want)
    if got is not None:  # a random subset of distinct neighbours, in their order
        ids = got.action[:, 0, 0]
        assert len(set(ids.tolist())) == len(ids) and np.all(np.diff(ids) > 0)
    assert [climb._race_episodes(n) for n in range(1, 12)] == [race_cost(n) for n in range(1, 12)]


def test_a_confirmed_move_takes_the_candidates_value():
    """Deterministic returns (each controller worth its own constant): one move to the
    better macro-action, whose value is the candidate's mean on the confirmation, not the
    incumbent's."""
    space = polish.Space.uniform(1, 2, 2, 2)
    start = (np.zeros((1, 2), np.int64), np.zeros((1, 2, 2), np.int64), np.zeros(1, np.int64))

    def returns(batch, stream, n):
        worth = 3.0 * (batch.action[:, 0, 0] == 1) + 0.5 * (batch.action[:, 0, 1] == 1)
        return np.repeat(worth[:, None], n, axis=1)

    r = polish.polish(start, space, polish.PolishConfig(restarts=0, episodes=4,
                                                        confirm_episodes=8),
                      returns=returns)
    assert r.value_before == 0.0 and r.value == 3.5 and r.steps == 2


@pytest.mark.parametrize("bad", ["one episode", "rows", "flat", "nan"])
def test_black_box_returns_must_be_finite_controllers_by_episodes(bad):
    """Returns of the wrong shape, of a single episode, or not finite are refused with one
    message; exactly two episodes per controller are enough."""
    space = polish.Space.uniform(1, 2, 2, 2)
    start = (np.zeros((1, 2), np.int64), np.zeros((1, 2, 2), np.int64), np.zeros(1, np.int64))

    def returns(batch, stream, n):
        r = np.zeros((len(batch), n))
        return {"one episode": r[:, :1], "rows": r[:-1], "flat": r.ravel(),
                "nan": np.where(r == 0, np.nan, r), "two": r}[bad]

    with pytest.raises(ConfigError) as err:
        polish.polish(start, space, polish.PolishConfig(restarts=0, episodes=2), returns=returns)
    assert str(err.value) == "polish: returns must give finite (controllers, episodes) returns"


def test_two_episodes_per_controller_are_enough():
    space = polish.Space.uniform(1, 2, 2, 2)
    start = (np.zeros((1, 2), np.int64), np.zeros((1, 2, 2), np.int64), np.zeros(1, np.int64))
    r = polish.polish(start, space, polish.PolishConfig(restarts=0, episodes=2,
                                                        confirm_episodes=2, race=False),
                      returns=lambda b, s, n: np.ones((len(b), n)))
    assert r.value == 1.0 and r.steps == 0
