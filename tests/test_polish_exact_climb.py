"""The exact (deterministic-scorer) climb of ``stratagem.polish`` on scorers built by hand:
sideways moves over a plateau, pair moves where no single change gains, the gain's
tolerance at its edge, the step count, and the scorer's output check.

The spaces let only the macro-actions change (every next node and the start node frozen),
so the neighbourhoods are small and known: one agent, 3 nodes, 2 actions; a controller's
value is a function of its action row alone.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from stratagem import polish
from stratagem.errors import ConfigError


def _space(n_nodes: int = 3, n_actions: int = 2) -> polish.Space:
    mask_next = np.zeros((1, n_nodes, 2, n_nodes), bool)
    mask_next[..., 0] = True  # every next node frozen at node 0
    mask_start = np.zeros((1, n_nodes), bool)
    mask_start[:, 0] = True
    return polish.Space(np.ones((1, n_nodes, n_actions), bool), mask_next, mask_start)


def _start(action) -> tuple:
    a = np.array([action], dtype=np.int64)
    return a, np.zeros((1, a.shape[1], 2), np.int64), np.zeros(1, np.int64)


def _scorer(value_of_actions, calls=None):
    def score(batch, iteration):
        if calls is not None:
            calls.append(len(batch))
        return np.array([value_of_actions(tuple(a[0])) for a in batch.action], float)

    return score


def _plateau(actions) -> float:
    """0 unless every node plays action 1 (then 5): single changes from (0, 0, 0) are flat."""
    return 5.0 if all(a == 1 for a in actions) else 0.0


def _config(**kw) -> polish.PolishConfig:
    base = dict(restarts=0, pair_limit=0, insert_limit=0, sideways=0, rel_tol=0.0)
    return polish.PolishConfig(**{**base, **kw})


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sideways_moves_cross_a_plateau_only_as_far_as_allowed(seed):
    space, start = _space(), _start([0, 0, 0])
    stuck = polish.polish(start, space, _config(seed=seed), scorer=_scorer(_plateau))
    assert stuck.steps == 0 and stuck.value == 0.0
    # two sideways moves reach (1, 1, 0)-like controllers, the third change gains 5; a
    # sideways move never goes back to a controller already visited, so the two are two
    # different nodes set to 1 and the climb cannot dither between them
    crossed = polish.polish(start, space, _config(seed=seed, sideways=2), scorer=_scorer(_plateau))
    assert crossed.value == 5.0 and crossed.steps == 3
    np.testing.assert_array_equal(crossed.tables[0], [[1, 1, 1]])
    short = polish.polish(start, space, _config(seed=seed, sideways=1), scorer=_scorer(_plateau))
    assert short.value == 0.0 and short.steps == 1
    assert int(short.tables[0].sum()) == 1  # one node moved sideways, then no more allowed


def test_a_gain_resets_the_sideways_count():
    """Two plateaus of two sideways moves each, with a gain between: sideways=2 crosses
    both only if the count starts again after the gain."""
    def two_plateaus(actions):
        ones = sum(actions)
        return {0: 0.0, 1: 0.0, 2: 0.0, 3: 1.0, 4: 1.0, 5: 1.0, 6: 2.0}[ones]

    space, start = _space(n_nodes=6), _start([0] * 6)
    r = polish.polish(start, space, _config(sideways=2), scorer=_scorer(two_plateaus))
    assert r.value == 2.0 and r.steps == 6


@pytest.mark.parametrize("base, step, tol, tie", [
    (4.0, 2.0, 0.5, True),     # |dv| = 0.5 x max(1, 4) exactly: a tie
    (4.0, 2.0, 0.25, False),   # 1.0 < 2.0: not a tie
    (0.5, 0.375, 0.25, False),  # the scale is max(1, |v|) = 1, not |v| or 2: 0.25 < 0.375
    (0.5, 0.25, 0.25, True),
])
def test_sideways_ties_are_within_the_relative_tolerance(base, step, tol, tie):
    """A neighbour within rel_tol x max(1, |v|) below the climb's value is a tie that a
    sideways move takes; the climb keeps its value (the best seen), so the next neighbour,
    one more step below, is no tie and the climb stops."""
    def slope(actions):  # each 1 costs ``step``
        return base - step * sum(actions)

    r = polish.polish(_start([0, 0, 0]), _space(), _config(sideways=2, rel_tol=tol),
                      scorer=_scorer(slope))
    assert r.steps == (1 if tie else 0) and r.value == base
    assert int(r.tables[0].sum()) == r.steps


def test_the_gain_must_clear_the_relative_tolerance():
    """A change worth exactly rel_tol x max(1, |v|) is no gain; a hair more is."""
    for base, worth, tol, moved in ((10.0, 0.5, 0.05, False), (10.0, 0.5001, 0.05, True),
                                    (0.2, 0.05, 0.05, False), (0.2, 0.0501, 0.05, True),
                                    (-10.0, 0.5, 0.05, False), (-10.0, 0.5001, 0.05, True)):
        def one_step(actions, base=base, worth=worth):
            return base + worth * (actions[0] == 1)

        r = polish.polish(_start([0, 0, 0]), _space(), _config(rel_tol=tol),
                          scorer=_scorer(one_step))
        assert (r.steps == 1) is moved, (base, worth, tol)


def test_pairs_are_tried_when_no_single_change_gains():
    """Worth 3 only when nodes 0 and 1 both play 1: no single change gains, a pair does;
    with pair_limit 0 the climb stops where it started."""
    def pair(actions):
        return 3.0 if actions[0] == 1 and actions[1] == 1 else 0.0

    space, start = _space(), _start([0, 0, 0])
    calls = []
    r = polish.polish(start, space, _config(pair_limit=50), scorer=_scorer(pair, calls))
    assert r.value == 3.0 and r.steps == 1
    np.testing.assert_array_equal(r.tables[0], [[1, 1, 0]])
    # one start value, the 3 single changes, then the 3 pairs; the climb from (1, 1, 0):
    # singles, then pairs again (none gains), and it stops
    assert calls[:3] == [1, 3, 3]
    none = polish.polish(start, space, _config(pair_limit=0), scorer=_scorer(pair))
    assert none.steps == 0 and none.value == 0.0


def test_pairs_are_not_scored_when_a_single_change_gains():
    """Four nodes: 4 single changes, 6 pairs. A single change gains at each step, so the
    pairs are never scored until the climb ends."""
    def single(actions):
        return float(actions[0] == 1) + 10.0 * (actions[0] == 1 and actions[1] == 1)

    calls = []
    r = polish.polish(_start([0, 0, 0, 0]), _space(n_nodes=4), _config(pair_limit=50),
                      scorer=_scorer(single, calls))
    assert calls[:3] == [1, 4, 4]  # the start, its singles (a gain), the next singles
    assert r.value == 11.0 and r.steps == 2


def test_sideways_moves_never_revisit_a_controller():
    """A flat space of two nodes (every controller worth 0) and room for 5 sideways moves:
    the climb walks (0,0) -> (1,0) -> (1,1) -> (0,1) in some order of its draws and stops
    there, every neighbour already visited."""
    for seed in range(4):
        r = polish.polish(_start([0, 0]), _space(n_nodes=2), _config(seed=seed, sideways=5),
                          scorer=_scorer(lambda actions: 0.0))
        assert r.steps == 3 and r.value == 0.0, seed


@pytest.mark.parametrize("bad", ["short", "nan", "inf"])
def test_the_scorer_must_return_one_finite_value_per_controller(bad):
    def score(batch, iteration):
        v = np.zeros(len(batch))
        if bad == "short":
            return v[:-1]
        v[-1] = np.nan if bad == "nan" else np.inf
        return v

    with pytest.raises(ConfigError) as err:
        polish.polish(_start([0, 0, 0]), _space(), _config(), scorer=score)
    assert str(err.value) == "polish: the scorer must return one finite value per controller"


def test_steepest_ascent_takes_the_best_neighbour_not_the_first():
    def weighted(actions):  # node 2's change is worth most, node 0's least
        return 1.0 * (actions[0] == 1) + 2.0 * (actions[1] == 1) + 4.0 * (actions[2] == 1)

    calls = []
    r = polish.polish(_start([0, 0, 0]), _space(), _config(max_evaluations=4),
                      scorer=_scorer(weighted, calls))
    # the budget of 4 is the start and one neighbourhood of 3: one step, the best one
    assert calls == [1, 3] and r.steps == 1 and r.value == 4.0
    np.testing.assert_array_equal(r.tables[0], [[0, 0, 1]])


def test_a_space_with_one_neighbour_still_climbs():
    r = polish.polish(_start([0]), _space(n_nodes=1), _config(),
                      scorer=_scorer(lambda actions: float(actions[0])))
    assert r.steps == 1 and r.value == 1.0


def test_sideways_draws_follow_the_seed():
    """The plateau walk of a 3-node flat space draws its ties from the polish's seed: the
    same seed, the same walk; over seeds, more than one walk."""
    walks = {}
    for seed in range(6):
        runs = [polish.polish(_start([0, 0, 0]), _space(), _config(seed=seed, sideways=4),
                              scorer=_scorer(lambda actions: 0.0)).tables[0].tobytes()
                for _ in range(2)]
        assert runs[0] == runs[1], seed
        walks[seed] = runs[0]
    assert len(set(walks.values())) > 1


def test_a_restart_that_finds_a_better_peak_is_kept_and_counted():
    """(0, 0, 0) is a local optimum worth 1; (1, 1, 1) is worth 10 and reached by a climb
    from any controller with two 1s. Of 20 uniform restarts some land there: the result is
    from a restart, and every climb is counted (the first and the 20 restarts)."""
    def peaks(actions):
        ones = sum(actions)
        return {0: 1.0, 1: 0.0, 2: 0.5, 3: 10.0}[ones]

    r = polish.polish(_start([0, 0, 0]), _space(), _config(restarts=20, seed=3),
                      scorer=_scorer(peaks))
    assert r.value == 10.0 and r.from_restart is True and r.climbs == 21
    assert r.value_before == 1.0
    alone = polish.polish(_start([0, 0, 0]), _space(), _config(restarts=0), scorer=_scorer(peaks))
    assert alone.value == 1.0 and alone.from_restart is False and alone.climbs == 1
    assert alone.streams == 0 and r.streams == 0  # the exact climb uses no random stream


def test_a_racing_black_box_polish_is_reproducible_from_its_seed():
    """The same seed, the same climb (racing permutations, subsets and restarts drawn from
    it); noisy returns keyed by (stream, episode) as common random numbers are."""
    space = polish.Space.uniform(1, 3, 2, 2)
    start = (np.zeros((1, 3), np.int64), np.zeros((1, 3, 2), np.int64), np.zeros(1, np.int64))

    def returns(batch, stream, n):
        noise = np.random.default_rng([stream, 7]).normal(0, 1.0, n)
        worth = batch.action[:, 0, :].sum(axis=1) + 0.5 * (batch.next[:, 0, 0, 0] == 1)
        return worth[:, None] + noise[None, :]

    # the three single action changes tie, so which is tried first is the seed's draw; a
    # budget of one move shows it
    cfg = polish.PolishConfig(restarts=0, episodes=16, confirm_episodes=32, race_first=2,
                              max_evaluations=12, candidates=1)
    ends = {}
    for seed in range(8):
        runs = [polish.polish(start, space, replace(cfg, seed=seed), returns=returns)
                for _ in range(2)]
        for a, b in zip(runs[0].tables, runs[1].tables, strict=True):
            np.testing.assert_array_equal(a, b)
        assert runs[0].to_dict() == runs[1].to_dict() and runs[0].steps == 1
        ends[seed] = runs[0].tables[0].tobytes()
    assert len(set(ends.values())) > 1  # the seeds draw different first moves
