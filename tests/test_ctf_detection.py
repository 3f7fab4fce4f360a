"""Detection of switches against a placebo, and the no-switch control
(stratagem.domains.ctf.detection), on hand-built episodes and hand-frozen controllers."""

from __future__ import annotations

import numpy as np
import pytest

from stratagem.controller import Controller
from stratagem.domains import ctf
from stratagem.domains.ctf import measure as M
from stratagem.domains.ctf.detection import detection, no_switch_control, pair_delays
from stratagem.engine import simulate
from stratagem.errors import ValidationError

H = 40


def hand(owners: list[list[list[int]]], lengths: list[int], events) -> M.Measured:
    """A ``Measured`` from per-episode robot stratagems (``owners[e][k]``: one per step index
    0..length-1) and per-episode team switches ``(step, new tactic, own tactic changed)``."""
    n, agents = len(owners), len(owners[0])
    own = np.full((n, H + 1, agents), -1, dtype=np.int8)
    for e, rows in enumerate(owners):
        for k, row in enumerate(rows):
            assert len(row) == lengths[e]
            own[e, :lengths[e], k] = row
    step = np.full((n, M.MAX_EVENTS), -1, dtype=np.int64)
    to = np.full((n, M.MAX_EVENTS), -1, dtype=np.int64)
    flag = np.zeros((n, M.MAX_EVENTS), dtype=bool)
    for e, evs in enumerate(events):
        for v, (t, s, o) in enumerate(evs):
            step[e, v], to[e, v], flag[e, v] = t, s, o
    z = np.zeros(n, dtype=np.int64)
    ev = np.full((n, M.MAX_EVENTS), -1, dtype=np.int64)
    return M.Measured(returns=np.zeros(n), lengths=np.asarray(lengths, dtype=np.int64),
                      first_switch=z - 1, n_switches=z, delays=np.full((n, M.MAX_EVENTS, agents),
                                                                       -2),
                      switch_from=ev, switch_to=ev, start_tactic=z, switch_step=ev,
                      team_switch_step=step, team_switch_to=to, team_switch_own=flag,
                      owners=own, index_changes=z, match=np.arange(4))


def two_episodes() -> M.Measured:
    # episode 0 (20 steps): robot 0 in C1 until step index 6, then C2; robot 1 always in C2.
    # A switch to E2 at step 5: robot 0 is a pair entering after 7 - 5 + 1 = 3 steps, robot 1
    # is already there (no pair).
    # episode 1 (30 steps): robot 0 always in C1, robot 1 in C1 then C3 from index 16. A
    # switch to E3 at step 3: robot 0 never enters (a pair, never), robot 1 after 16 - 3 + 1
    # = 14 steps. At step 8 a change of team index that changed no opponent's own tactic,
    # and one at step 30, the game's end: neither counts.
    return hand(
        [[[0] * 7 + [1] * 13, [1] * 20], [[0] * 30, [0] * 16 + [2] * 14]], [20, 30],
        [[(5, 1, True)], [(3, 2, True), (8, 3, False), (30, 1, True)]])


def test_pairs_skip_robots_already_there_and_count_delays_by_hand():
    m = two_episodes()
    real = pair_delays(m, 0)
    assert real[0, 0].tolist() == [3, -2]  # robot 1 was already in C2
    assert real[1, 0].tolist() == [-1, 14]
    assert (real[1, 1:] == -2).all()  # the index-only change and the switch at the end
    d = detection(m, window=10)
    assert d.pairs == 3 and d.share == pytest.approx(1 / 3)
    assert d.median_delay == 8.5 and d.never_fraction == pytest.approx(1 / 3)
    assert detection(m, window=14).share == pytest.approx(2 / 3)
    assert detection(m, window=2).share == 0.0


def test_the_placebo_applies_another_episodes_switches():
    m = two_episodes()
    fake = pair_delays(m, 1)
    # episode 0 meets episode 1's switch to E3 at step 3: neither robot ever enters C3
    assert fake[0, 0].tolist() == [-1, -1]
    # episode 1 meets episode 0's switch to E2 at step 5: both robots in C1, never C2
    assert fake[1, 0].tolist() == [-1, -1]
    d = detection(m, window=10)
    assert d.placebo_pairs == 4 and d.placebo_share == 0.0
    assert d.difference == pytest.approx(1 / 3)


def test_a_placebo_from_the_same_episode_gives_exactly_zero():
    m = two_episodes()
    d = detection(m, placebo_shift=0)
    assert d.difference == 0.0 and d.share == d.placebo_share
    rng = np.random.default_rng(3)
    m = random_measured(rng, 300)
    assert detection(m, placebo_shift=0).difference == 0.0
    assert detection(m, placebo_shift=300).difference == 0.0  # a full cycle: itself


def random_measured(rng, n: int, react: float = 0.0) -> M.Measured:
    """Random episodes: robots wander between 4 stratagems; after each switch a robot jumps
    into the target with probability ``react`` per step (0: it does not look)."""
    owners, lengths, events = [], [], []
    for _ in range(n):
        length = int(rng.integers(10, H))
        times = sorted(set(rng.integers(1, length + 3, size=rng.integers(0, 4)).tolist()))
        evs = [(t, int(rng.integers(0, 4)), bool(rng.random() < 0.8)) for t in times]
        rows = []
        for _k in range(2):
            s, row, target = int(rng.integers(0, 4)), [], None
            for t in range(length):
                for (te, to, _o) in evs:
                    if te == t:
                        target = to
                if target is not None and rng.random() < react:
                    s = target
                elif rng.random() < 0.1:
                    s = int(rng.integers(0, 4))
                row.append(s)
            rows.append(row)
        owners.append(rows)
        lengths.append(length)
        events.append(evs)
    return hand(owners, lengths, events)


def test_a_team_that_does_not_look_is_not_credited_and_one_that_does_is():
    rng = np.random.default_rng(5)
    blind = detection(random_measured(rng, 3000, react=0.0))
    assert abs(blind.difference) < 4 * blind.se  # no better than its placebo
    looking = detection(random_measured(rng, 3000, react=0.5))
    assert looking.difference > 0.2 and looking.difference > 10 * looking.se


def test_the_paired_standard_error_matches_a_bootstrap_over_episodes():
    """The delta-method s.e. of the difference of two ratio estimates, episodes the unit,
    against the s.d. of the same difference over 2000 bootstrap resamples of episodes."""
    rng = np.random.default_rng(11)
    m = random_measured(rng, 1500, react=0.2)
    d = detection(m)
    real, fake = pair_delays(m, 0), pair_delays(m, 1)
    per = [((x >= -1).sum(axis=(1, 2)), ((x >= 1) & (x <= 10)).sum(axis=(1, 2)))
           for x in (real, fake)]
    (n_r, h_r), (n_p, h_p) = per
    assert d.difference == pytest.approx(h_r.sum() / n_r.sum() - h_p.sum() / n_p.sum())
    boot = np.random.default_rng(0).integers(0, n_r.size, size=(2000, n_r.size))
    diffs = h_r[boot].sum(1) / n_r[boot].sum(1) - h_p[boot].sum(1) / n_p[boot].sum(1)
    assert d.se == pytest.approx(diffs.std(ddof=1), rel=0.1)


def test_detection_needs_a_traced_measurement():
    d = ctf.make_domain(None, "E1")
    m = M.measure(d, ctf.scripted_controller(d, "sweep"), 5, seed=0, iteration=0)
    with pytest.raises(ValidationError, match="trace=True"):
        detection(m)
    with pytest.raises(ValidationError, match="window"):
        detection(two_episodes(), window=0)


# --- the no-switch control --------------------------------------------------------------


def _stratagems(d, seed: int, n: int = 2, nodes: int = 3) -> list[Controller]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        out.append(Controller(
            action=rng.integers(0, d.n_actions, size=(d.n_agents, nodes)),
            next=rng.integers(0, nodes, size=(d.n_agents, nodes, d.n_obs)),
            start=rng.integers(0, nodes, size=d.n_agents), agent_names=d.agent_names,
            action_names=d.action_names, obs_names=d.obs_names))
    return out


def _fused(strats, starts, seed: int, cross: float = 0.4) -> Controller:
    """The stratagems' union with some edges redirected into the other stratagems' nodes."""
    rng = np.random.default_rng(seed)
    action, nxt, owner, entry = M.informed_tables(strats)
    nxt = nxt.copy()
    total = nxt.shape[1]
    hop = rng.random(nxt.shape) < cross
    other = rng.integers(0, total, size=nxt.shape)
    k = np.arange(nxt.shape[0])[:, None, None]
    q = np.arange(total)[None, :, None]
    into_other = owner[k, other] != owner[k, q]
    nxt[hop & into_other] = other[hop & into_other]
    start = np.array([entry[s, a] for a, s in enumerate(starts)])
    return Controller(action=action, next=nxt, start=start, node_owner=owner,
                      agent_names=strats[0].agent_names, action_names=strats[0].action_names,
                      obs_names=strats[0].obs_names)


def test_the_no_switch_control_is_the_hand_frozen_controller():
    d = ctf.make_domain(None, "E2")
    strats = _stratagems(d, 1)
    fused = _fused(strats, [1, 0, 1], seed=2)
    frozen = no_switch_control(fused, strats)
    by_hand = fused.next.copy()
    sizes = [c.n_nodes for c in strats]
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    changed = 0
    for k in range(fused.n_agents):
        for q in range(fused.n_nodes):
            s = int(np.searchsorted(offsets, q, side="right") - 1)
            for o in range(fused.n_obs):
                if fused.node_owner[k, fused.next[k, q, o]] != s:
                    by_hand[k, q, o] = offsets[s] + strats[s].next[k, q - offsets[s], o]
                    changed += 1
    assert changed > 100  # the fused controller does switch
    np.testing.assert_array_equal(frozen.next, by_hand)
    np.testing.assert_array_equal(frozen.start, fused.start)
    np.testing.assert_array_equal(frozen.action, fused.action)
    assert (fused.next != frozen.next).any()  # the fused one is untouched


def test_the_no_switch_control_plays_each_robots_starting_stratagem():
    d = ctf.make_domain(None, "E3", switching=np.full((3, 4, 4), 0.25), initial_tactic=-1)
    strats = _stratagems(d, 4)
    for starts in ([0, 0, 0], [1, 0, 1]):
        fused = _fused(strats, starts, seed=5)
        frozen = no_switch_control(fused, strats)
        # the team in which robot k plays its starting stratagem's own table
        team = Controller(
            action=np.stack([strats[s].action[k] for k, s in enumerate(starts)]),
            next=np.stack([strats[s].next[k] for k, s in enumerate(starts)]),
            start=np.array([strats[s].start[k] for k, s in enumerate(starts)]),
            agent_names=d.agent_names, action_names=d.action_names, obs_names=d.obs_names)
        a = simulate(d, frozen, 300, seed=8, iteration=1, crn=True).returns[0]
        b = simulate(d, team, 300, seed=8, iteration=1, crn=True).returns[0]
        np.testing.assert_array_equal(a, b)
        c = simulate(d, fused, 300, seed=8, iteration=1, crn=True).returns[0]
        assert (c != a).any()  # switching changes the games


def test_the_no_switch_control_checks_its_stratagems():
    d = ctf.make_domain(None, "E1")
    strats = _stratagems(d, 1)
    fused = _fused(strats, [0, 0, 0], seed=2)
    with pytest.raises(ValidationError, match="node blocks"):
        no_switch_control(fused, strats[::-1])
    with pytest.raises(ValidationError, match="fused"):
        no_switch_control(strats[0], strats)


# --- the delay's first step, the pairs' denominators, the median and the paired s.e. -----


def edge_episodes() -> M.Measured:
    """Episode 0 (20 steps), a switch to E2 at step 4: robot 0 enters C2 at the decisions
    of step 4 itself (index 4: delay 1); robot 1 plays C2 during step 4 (index 3) and leaves
    it then (not a pair: it was there when the switch came); robot 2 enters at index 8
    (delay 5). Episode 1 (20 steps), a switch to E4 at step 2: robot 0 enters C4 at index 13
    (delay 12), robot 1 is in C4 throughout (not a pair), robot 2 never."""
    return hand(
        [[[0] * 4 + [1] * 16, [0] * 3 + [1] + [0] * 16, [0] * 8 + [1] * 12],
         [[0] * 13 + [3] * 7, [3] * 20, [0] * 20]], [20, 20],
        [[(4, 1, True)], [(2, 3, True)]])


def test_a_delay_counts_from_the_step_of_the_switch_and_pairs_start_where_it_came():
    m = edge_episodes()
    real = pair_delays(m, 0)
    assert real[0, 0].tolist() == [1, -2, 5]
    assert real[1, 0].tolist() == [12, -2, -1]
    fake = pair_delays(m, 1)  # each episode's robots against the other's switch: never
    assert fake[0, 0].tolist() == [-1, -1, -1] and fake[1, 0].tolist() == [-1, -1, -1]


def test_detections_summaries_by_hand():
    """4 real pairs (delays 1, 5, 12, never), 6 placebo pairs (all never)."""
    d = detection(edge_episodes(), window=10)
    assert d.pairs == 4 and d.placebo_pairs == 6
    assert d.share == 2 / 4 and d.placebo_share == 0.0 and d.difference == 0.5
    assert d.median_delay == 5.0 and d.mean_delay == 6.0  # an odd count: median != mean
    assert d.never_fraction == 1 / 4 and d.placebo_never_fraction == 1.0
    assert detection(edge_episodes(), window=11).share == 2 / 4
    assert detection(edge_episodes(), window=12).share == 3 / 4
    assert detection(edge_episodes(), window=1).share == 1 / 4


@pytest.mark.parametrize("seed, n", [(2, 12), (3, 40)])
def test_the_standard_error_is_scipys_sem_of_the_paired_linearisation(seed, n):
    """A few episodes (so ``ddof`` shows): the s.e. is ``scipy.stats.sem`` over episodes of
    each episode's real minus placebo linearised share, and differs from the unpaired one
    (the two shares' s.e. combined as if independent) on the same data."""
    from scipy import stats

    m = random_measured(np.random.default_rng(seed), n, react=0.3)
    d = detection(m, window=10)
    per = []
    for x in (pair_delays(m, 0), pair_delays(m, 1)):
        pairs = (x >= -1).sum(axis=(1, 2)).astype(float)
        hits = ((x >= 1) & (x <= 10)).sum(axis=(1, 2)).astype(float)
        ratio = hits.sum() / pairs.sum()
        per.append((ratio, (hits - ratio * pairs) / pairs.mean()))
    (r_real, u_real), (r_fake, u_fake) = per
    assert d.share == pytest.approx(r_real, rel=1e-12)
    assert d.se == pytest.approx(stats.sem(u_real - u_fake), rel=1e-12)
    unpaired = np.hypot(stats.sem(u_real), stats.sem(u_fake))
    assert abs(unpaired - d.se) > 0.05 * d.se
    q = stats.norm.ppf(0.975)
    assert d.interval == pytest.approx((d.difference - q * d.se, d.difference + q * d.se),
                                       rel=1e-6)


# --- what a detection result says when there is little to measure, and the error paths ---


def _silent(fn, *args, **kwargs):
    """``fn(...)`` with every warning an error: an empty share or s.e. must not be a 0 / 0."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return fn(*args, **kwargs)


def test_a_window_must_be_a_positive_whole_number_of_steps():
    m = two_episodes()
    for bad in (True, False, 0, -3, 2.5, "10", None):
        with pytest.raises(ValidationError) as err:
            detection(m, window=bad)
        assert str(err.value) == f"window must be a positive number of steps, got {bad!r}"
    assert detection(m, window=np.int64(7)).window == 7
    assert detection(m).window == 10  # the default, DESIGN §8


def test_pair_delays_default_to_the_real_switches():
    m = two_episodes()
    np.testing.assert_array_equal(pair_delays(m), pair_delays(m, 0))
    assert not np.array_equal(pair_delays(m), pair_delays(m, 1))


def test_no_switch_at_all_gives_nan_shares_and_no_delays():
    m = hand([[[0] * 10, [1] * 10], [[0] * 10, [0] * 10]], [10, 10], [[], []])
    d = _silent(detection, m)
    assert (d.pairs, d.placebo_pairs) == (0, 0)
    for value in (d.share, d.placebo_share, d.difference, d.se):
        assert isinstance(value, float) and np.isnan(value)
    assert (d.median_delay, d.mean_delay, d.never_fraction, d.placebo_never_fraction) == (
        None, None, None, None)


def test_pairs_that_never_enter_and_a_placebo_without_pairs():
    # episode 0: both robots in C1 when the opponents switch to E2 at step 3, neither ever
    # enters C2; episode 1: no switch, both robots in C2. The placebo of episode 0 is
    # episode 1's (no switch), that of episode 1 episode 0's switch, where both robots are
    # already in C2: no placebo pair at all
    m = hand([[[0] * 10, [0] * 10], [[1] * 10, [1] * 10]], [10, 10], [[(3, 1, True)], []])
    d = _silent(detection, m)
    assert (d.pairs, d.placebo_pairs) == (2, 0)
    assert d.share == 0.0 and d.never_fraction == 1.0
    assert np.isnan(d.placebo_share) and np.isnan(d.se) and d.placebo_never_fraction is None
    assert d.median_delay is None and d.mean_delay is None  # pairs, but none entered


def test_the_standard_error_needs_two_episodes_and_has_one_with_two():
    one = hand([[[0] * 10, [1] * 10]], [10], [[(3, 1, True)]])
    d = _silent(detection, one)  # its placebo is itself: exactly 0, and no s.e.
    assert d.difference == 0.0 and np.isnan(d.se)
    two = _silent(detection, two_episodes())
    assert np.isfinite(two.se) and two.se > 0


def test_the_error_messages_say_what_is_missing():
    d = ctf.make_domain(None, "E1")
    untraced = M.measure(d, ctf.scripted_controller(d, "sweep"), 5, seed=0, iteration=0)
    with pytest.raises(ValidationError) as err:
        pair_delays(untraced)
    assert str(err.value) == ("detection needs the robots' stratagems at every step: measure "
                              "with trace=True")
    m = two_episodes()
    m.match = None
    with pytest.raises(ValidationError) as err:
        pair_delays(m)
    assert str(err.value) == "detection needs the measurement's match table"
    strats = _stratagems(d, 1)
    with pytest.raises(ValidationError) as err:
        no_switch_control(strats[0], strats)
    assert str(err.value) == "the no-switch control needs a fused controller (node_owner)"
    with pytest.raises(ValidationError) as err:
        no_switch_control(_fused(strats, [0, 0, 0], seed=2), strats[::-1])
    assert str(err.value) == ("the fused controller's node blocks are not these stratagems' "
                              "(in stratagem order)")


def test_the_no_switch_control_checks_the_blocks_even_where_the_actions_agree():
    """Stratagems of 2 and 4 nodes whose every node plays the same macro-action: the actions
    cannot tell the order, the node blocks can."""
    d = ctf.make_domain(None, "E1")
    a, b = (_stratagems(d, s, n=1, nodes=q)[0] for s, q in ((3, 2), (4, 4)))
    for c in (a, b):
        c.action[:] = 0
    fused = _fused([a, b], [0, 1, 0], seed=6)
    with pytest.raises(ValidationError, match="node blocks"):
        no_switch_control(fused, [b, a])


def test_the_no_switch_control_is_a_new_fused_controller_with_its_own_record():
    d = ctf.make_domain(None, "E2")
    strats = _stratagems(d, 7)
    fused = _fused(strats, [1, 0, 1], seed=8)
    fused.meta = {"value_mc": 12.5}
    frozen = no_switch_control(fused, strats)
    assert frozen.next.dtype == np.int64
    np.testing.assert_array_equal(frozen.node_owner, fused.node_owner)
    assert frozen.node_owner is not fused.node_owner  # a copy: editing one leaves the other
    assert frozen.meta == {"value_mc": 12.5, "no_switch_control": True}
    assert fused.meta == {"value_mc": 12.5}
