"""The fitness measurements behind the paper's claims (``stratagem.experiments.fitness``),
worked by hand: the delay summary, the diagonal of Table 2, which of equal candidates a
check compares with, and each one-sided threshold at its exact edge."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from stratagem.domains.ctf import measure as M
from stratagem.evaluation import Matrix
from stratagem.experiments import fitness

NAMES = ["C1", "C2", "C3", "C4", "C(w)"]
COLS = ["E1", "E2", "E3", "E4", "E(u)"]


def _measured(delays: list[list[int]]) -> M.Measured:
    """One episode whose followed switches have these per-robot delays."""
    d = np.full((1, M.MAX_EVENTS, len(delays[0])), -2, dtype=np.int64)
    d[0, :len(delays)] = delays
    z = np.zeros(1, dtype=np.int64)
    ev = np.full((1, M.MAX_EVENTS), -1, dtype=np.int64)
    return M.Measured(returns=np.zeros(1), lengths=z + 40, first_switch=z, n_switches=z + 3,
                      delays=d, switch_from=ev, switch_to=ev, start_tactic=z, switch_step=ev,
                      team_switch_step=ev, team_switch_to=ev,
                      team_switch_own=np.zeros((1, M.MAX_EVENTS), bool),
                      owners=np.full((1, 41, d.shape[2]), -1, np.int8), index_changes=z)


def test_the_delay_summary_by_hand():
    """Three switches, three robots: delays 0 (already there) three times, 1, 2, 5 and 9,
    two never (censored). Median 1 of the seven answered (mean 17 / 7); of the four that
    were not there already, median 3.5; three of the seven already there; two of nine
    pairs censored."""
    got = fitness._delay_summary(_measured([[0, 2, -1], [0, 5, 9], [-1, 1, 0]]))
    assert got == {"median": 1.0, "mean": pytest.approx(17 / 7),
                   "median_when_not_already": 3.5, "already_fraction": pytest.approx(3 / 7),
                   "detected": 7, "censored_fraction": pytest.approx(2 / 9)}
    none = fitness._delay_summary(_measured([[-1, -1, -1]]))
    assert none["median"] is None and none["already_fraction"] is None
    assert none["censored_fraction"] == 1.0


def _two_episode_table() -> Matrix:
    """Table 2 on two episodes: C1 scores 10 everywhere but against E4 (0); C3 scores 10
    against E3; C2 and C4 score (4, 6) on their own tactic: a mean of 5, exactly 5 standard
    errors (s.e. sqrt(2) / sqrt(2) = 1), and C4 beats C1 against E4 by exactly that."""
    r = np.zeros((5, 5, 2))
    r[0, :4] = 10.0
    r[0, 3] = 0.0
    r[2, 2] = 10.0
    r[1, 1] = r[3, 3] = [4.0, 6.0]
    return Matrix(NAMES, COLS, r.mean(2), r.std(2, ddof=1) / np.sqrt(2), 2, r)


def test_the_diagonal_by_hand_at_exactly_five_standard_errors():
    t2 = _two_episode_table()
    got = fitness._diagonal(t2)
    assert got["diagonal"] == [10.0, 5.0, 10.0, 5.0]
    assert got["diagonal_se"] == pytest.approx([stats.sem(t2.returns[j, j]) for j in range(4)])
    assert got["diagonal_se"][1] == 1.0  # ddof=1 (ddof=0 gives 0.71: 5 s.e. would hold)
    # C2 and C4 tie for the smallest mean: the first of them is reported
    assert got["diagonal_min"] == 5.0 and got["diagonal_min_stratagem"] == "C2"
    assert got["diagonal_min_se"] == 1.0
    assert got["diagonal_positive"] is False  # 5 is not above 5 x 1
    # C1 is beaten only by C4 against E4, by exactly 5 s.e.: not significantly
    assert got["stratagems_losing_somewhere"] == [False, True, True, True]
    assert got["all_lose"] is False
    t2.returns[3, 3] = [4.5, 6.5]  # now C4's mean 5.5 is above 5 x 1 and beats C1 by it
    t2.mean[3, 3] = 5.5
    again = fitness._diagonal(t2)
    assert again["stratagems_losing_somewhere"] == [True, True, True, True]
    assert again["diagonal_min_stratagem"] == "C2" and not again["diagonal_positive"]


def _tied_matrices():
    """Table 2 with ties: against E1 the runners-up C2 and C3 have equal means (integer
    returns, different episodes); against E(u) C1 and C3 are the best stratagems, equal."""
    rng = np.random.default_rng(4)
    r = rng.integers(-5, 5, size=(5, 5, 8)).astype(float)
    r[0, 0] += 20
    r[1, 0] = r[2, 0][::-1] + 0.0  # the same mean, another order of episodes
    r[2, 0, 0] -= 3.0
    r[2, 0, 1] += 3.0
    r[3, 0] -= 10.0
    r[:4, 4] = rng.integers(-5, 5, size=(4, 8))
    r[2, 4] = r[0, 4][::-1]
    r[3, 4] -= 10.0
    r[1, 4] -= 10.0
    r[4, 4] += 30.0
    t2 = Matrix(NAMES, COLS, r.mean(2), r.std(2, ddof=1) / np.sqrt(8), 8, r)
    t3 = Matrix(["C(w-hat)", "C(w)"], ["u0", "u1"], np.zeros((2, 2)), np.ones((2, 2)), 8,
                rng.normal(size=(2, 2, 8)))
    assert t2.mean[1, 0] == t2.mean[2, 0] == t2.mean[1:4, 0].max()
    assert not np.array_equal(r[1, 0], r[2, 0])
    assert t2.mean[0, 4] == t2.mean[2, 4] == t2.mean[:4, 4].max()
    return t2, t3


def test_a_tie_compares_with_the_first_of_the_equal_stratagems():
    t2, t3 = _tied_matrices()
    out = fitness.shape_checks(t2, t3, 0, 1)
    rec = out["Table 2: C1 beats every other stratagem against E1"]
    assert rec["versus"] == "C2"
    assert rec["estimate"] == pytest.approx((t2.returns[0, 0] - t2.returns[1, 0]).mean())
    assert rec["se"] == pytest.approx(stats.sem(t2.returns[0, 0] - t2.returns[1, 0]))
    rec = out["Table 2: C(w) beats the best stratagem against E(u)"]
    assert rec["versus"] == "C1"
    assert rec["se"] == pytest.approx(stats.sem(t2.returns[4, 4] - t2.returns[0, 4]))


def test_a_tie_of_interval_ends_keeps_the_first_beating_stratagem():
    """C1 loses to C2 against E1 and to C3 against E2 with the same paired interval: the
    check reports the first found (tactics in order, then stratagems)."""
    r = np.zeros((5, 5, 4))
    r[0] = 20.0
    r[0, 0] = r[0, 1] = [0.0, 1.0, 2.0, 3.0]
    r[1, 0] = r[2, 1] = [10.0, 10.0, 10.0, 10.0]
    t2 = Matrix(NAMES, COLS, r.mean(2), r.std(2, ddof=1) / 2, 4, r)
    t3 = Matrix(["C(w-hat)", "C(w)"], ["u0", "u1"], np.zeros((2, 2)), np.ones((2, 2)), 4,
                np.random.default_rng(0).normal(size=(2, 2, 4)))
    rec = fitness.shape_checks(t2, t3, 0, 1)["Table 2: C1 loses significantly against some tactic"]
    assert rec["versus"] == "C2 on E1" and rec["held"]


FIT = {"median_game_steps": 20.0, "fastest_capture_steps": 12,
       "own_tactic_switch_before_end_fraction": 0.6,
       "learned_answers_minus_start_only": 35.1, "learned_answers_minus_start_only_se": 2.0,
       "blind_gap": 51.0, "blind_gap_se": 10.0, "diagonal_positive": True, "all_lose": True,
       "detection_minus_placebo": 0.2, "detection_minus_placebo_se": 0.01,
       "cw_minus_no_switch": 10.1, "cw_minus_no_switch_se": 2.0,
       "fusion_learned_gap_recovered_interval": [0.5, 0.9]}


@pytest.mark.parametrize("change, failing", [
    # a difference exactly FIT_Z standard errors above its threshold does not clear it
    ({"learned_answers_minus_start_only": 35.0}, "answering is worth points"),
    ({"blind_gap": 50.0}, "looking is worth points"),
    ({"cw_minus_no_switch": 10.0}, "fusion's lead comes from switching"),
    ({"detection_minus_placebo": 0.25, "detection_minus_placebo_se": 0.05}, "fusion detects"),
    # the fixed thresholds are met at their value (>=)
    ({"detection_minus_placebo": 0.10, "detection_minus_placebo_se": 0.01}, None),
    ({"median_game_steps": 20.0, "fastest_capture_steps": 12}, None),
    ({"fusion_learned_gap_recovered_interval": [0.5, 0.5]}, None),
])
def test_each_one_sided_threshold_at_its_exact_edge(change, failing):
    assert fitness.FIT_Z == 5.0
    held = fitness.fitness_holds({**FIT, **change})
    failed = [k for k, v in held.items() if not v]
    if failing is None:
        assert not failed
    else:
        assert len(failed) == 1 and failed[0].startswith(failing), failed


def test_theorem_1_holds_at_its_exact_edge():
    """V(C(w-hat)) >= V(w*) - gap: the low end of the interval equal to it holds."""
    assert fitness.theorem1_check({"interval": [0.5, 0.6]}, 0.75, gap=0.25)
    assert not fitness.theorem1_check({"interval": [0.4999, 0.6]}, 0.75, gap=0.25)



# --- fitness(): every summary of a small run, recomputed from the engine's episodes ------

U = np.stack([
    np.array([[0.6, 0.4, 0, 0], [0, 0.7, 0.3, 0], [0, 0, 0.8, 0.2], [0.1, 0, 0, 0.9]]),
    np.array([[0.9, 0, 0, 0.1], [0.5, 0.5, 0, 0], [0, 0.3, 0.7, 0], [0, 0, 0.2, 0.8]]),
    np.array([[0.7, 0, 0.3, 0], [0, 0.6, 0, 0.4], [0.2, 0, 0.8, 0], [0, 0.1, 0, 0.9]]),
])


@pytest.fixture  # per test: mutmut credits a fixture's calls to the test that set it up
def small_run():
    """Four random 2-node stratagems, two fused controllers of them, 48 episodes; Table 2
    the engine's E(u) episodes of C(w) and, for the stratagems, integer returns of which
    C2 and C3 tie for the best against E(u). The learned answers are the start-node table
    (their search is ``test_ctf_answers``'s)."""
    import sys
    from pathlib import Path
    from types import SimpleNamespace

    from stratagem.domains import ctf
    from stratagem.domains.ctf import answers
    from stratagem.engine import simulate
    from stratagem.evaluation import EVAL_ITERATION

    sys.path.insert(0, str(Path(__file__).parent))
    from test_ctf_detection import _fused, _stratagems

    n, seed = 48, 5
    known = ctf.make_domain(None, "E1", switching=U, initial_tactic=-1)
    strats = _stratagems(known, 7, n=4, nodes=2)
    fused = {"C(w)": _fused(strats, [0, 1, 2], seed=3, cross=0.5),
             "C(w-hat)": _fused(strats, [1, 1, 3], seed=6, cross=0.5)}
    rng = np.random.default_rng(1)
    r = rng.integers(-20, 20, size=(5, 5, n)).astype(float)
    r[2, 4] = r[1, 4][::-1]
    r[1, 4] += 15
    r[2, 4] += 15  # C2 and C3 tie for the best mean against E(u)
    r[4, 4] = simulate(known, fused["C(w)"], n, seed=seed, iteration=EVAL_ITERATION,
                       crn=True).returns[0]
    t2 = Matrix(NAMES, COLS, r.mean(2), r.std(2, ddof=1) / np.sqrt(n), n, r)
    learned = answers.LearnedAnswers(answers.start_answers(strats), 1.0, 0.5, 1.0, [0.5, 1.0],
                                     7)
    mp = pytest.MonkeyPatch()
    mp.setattr(answers, "learn_answers", lambda *a, **k: learned)
    try:
        out, raw = fitness.fitness(
            SimpleNamespace(eval_episodes=n, seed=seed, answer_episodes=16), {}, known,
            {f"C{j + 1}": c for j, c in enumerate(strats)}, fused, None, t2)
    finally:
        mp.undo()
    return SimpleNamespace(out=out, raw=raw, known=known, strats=strats, fused=fused, t2=t2,
                           n=n, seed=seed, it=EVAL_ITERATION, learned=learned)


def test_the_games_length_and_switches_summaries(small_run):
    from stratagem.engine import simulate

    s = small_run
    games = simulate(s.known, s.fused["C(w)"], s.n, seed=s.seed, iteration=s.it, crn=True)
    lengths = games.lengths[0]
    assert s.out["median_game_steps"] == np.median(lengths) != lengths.mean()
    assert s.out["p90_game_steps"] == np.quantile(lengths, 0.9)
    m = M.measure(s.known, s.fused["C(w)"], s.n, s.seed, s.it)
    switched = (m.first_switch >= 0) & (m.first_switch < m.lengths)
    assert 0 < switched.sum() < s.n  # the share's denominator shows: every episode
    assert s.out["own_tactic_switch_before_end_fraction"] == switched.sum() / s.n
    assert s.out["median_first_switch_step"] == np.median(m.first_switch[switched])
    assert s.out["mean_switches_per_episode"] == m.n_switches.sum() / s.n


def test_the_informed_team_against_the_best_stratagem_and_the_start_only_team(small_run):
    s = small_run
    assert s.out["best_stratagem"] == "C2"  # tied with C3: the first
    best = s.t2.returns[1, 4]
    inf = M.measure_informed(s.known, s.strats, s.n, s.seed, s.it).returns
    d = inf - best
    assert s.out["informed_minus_best_stratagem"] == pytest.approx(d.mean())
    assert s.out["informed_minus_best_stratagem_se"] == pytest.approx(stats.sem(d))
    start = M.measure(s.known, s.fused["C(w)"], s.n, s.seed, s.it).start_tactic
    start_only = np.array([s.t2.returns[start[e], 4, e] for e in range(s.n)])
    assert len(set(start.tolist())) > 1
    assert s.out["informed_start_only_mean"] == pytest.approx(start_only.mean())
    d = inf - start_only
    assert s.out["informed_minus_start_only"] == pytest.approx(d.mean())
    assert s.out["informed_minus_start_only_se"] == pytest.approx(stats.sem(d))
    cw = s.t2.returns[4, 4]
    gap = inf.mean() - best.mean()
    assert s.out["fusion_gap_recovered"] == pytest.approx((cw.mean() - best.mean()) / gap)


def test_the_no_switch_control_and_the_no_switching_opponents(small_run):
    from stratagem.domains import ctf
    from stratagem.domains.ctf.detection import no_switch_control
    from stratagem.engine import simulate

    s = small_run
    frozen = simulate(s.known, no_switch_control(s.fused["C(w)"], s.strats), s.n,
                      seed=s.seed, iteration=s.it, crn=True).returns[0]
    d = s.t2.returns[4, 4] - frozen
    assert s.out["cw_minus_no_switch"] == pytest.approx(d.mean())
    assert s.out["cw_minus_no_switch_se"] == pytest.approx(stats.sem(d))
    calm = ctf.with_switching(s.known, None, -1)
    got = s.out["no_switching_opponent"]["C3"]
    r = simulate(calm, s.strats[2], s.n, seed=s.seed, iteration=s.it, crn=True).returns[0]
    e_u = simulate(s.known, s.strats[2], s.n, seed=s.seed, iteration=s.it, crn=True).returns[0]
    assert got == pytest.approx({"E(u)": e_u.mean(), "no switch": r.mean(),
                                 "E(u) se": stats.sem(e_u), "no switch se": stats.sem(r)})


def test_the_delays_reported_are_the_measured_ones(small_run):
    from stratagem.domains.ctf.detection import detection, pair_delays

    s = small_run
    m = M.measure(s.known, s.fused["C(w)"], s.n, s.seed, s.it, trace=True)
    assert s.out["detection"]["C(w)"] == fitness._delay_summary(m)
    d = detection(m)
    assert s.out["detection_minus_placebo"] == d.difference
    assert s.out["detection_minus_placebo_se"] == d.se
    want = pair_delays(m)
    np.testing.assert_array_equal(s.raw["C(w)"], want[want >= 1])


# --- the helpers behind the thresholds: edges the mutation run found untested -----------


def test_a_threshold_with_a_missing_or_non_finite_number_never_holds():
    ok = {"x": 10.0, "x_se": 1.0}
    assert fitness._clears(ok, "x", 4.0) and not fitness._clears(ok, "x", 5.0)
    for est, se in ((None, 1.0), (10.0, None), (float("nan"), 1.0), (10.0, float("nan")),
                    (float("inf"), 1.0), (10.0, float("inf")), (None, None)):
        assert fitness._clears({"x": est, "x_se": se}, "x", -1e9) is False, (est, se)
    assert fitness._clears({}, "x") is False


def test_a_check_with_a_plain_number_has_no_se_or_interval():
    assert fitness.check_stat(True, 3, extra=1) == {"held": True, "estimate": 3.0, "se": None,
                                                   "interval": None, "extra": 1}
    st = {"estimate": 2.0, "se": 0.5, "interval": [1.0, 3.0], "n": 9}
    assert fitness.check_stat(0, st) == {"held": False, **st}


def test_the_diagonal_holds_between_five_and_six_standard_errors_and_every_stratagem_loses():
    t2 = _two_episode_table()
    for j in range(4):  # every C_j: (4.5, 6.5) on its own tactic, 5.5 = 5.5 s.e.
        t2.returns[j, j] = [4.5, 6.5]
    got = fitness._diagonal(t2)
    assert got["diagonal_positive"] is True
    assert got["stratagems_losing_somewhere"] == [True] * 4 and got["all_lose"] is True
    t2.returns[3, 3] = [4.0, 6.0]  # 5.0: not above 5 s.e.
    assert fitness._diagonal(t2)["diagonal_positive"] is False


def test_a_stratagem_loses_where_some_beating_is_significant_not_where_it_is_largest():
    """Against C1, C2 wins by 100 on E1 with an s.e. of 50 (not significant) and C3 by 30
    on E2 with an s.e. of 1 (significant): C1 loses somewhere. Choosing the largest upper
    end, or the largest mean, would miss it."""
    n = 100
    z = np.random.default_rng(0).standard_normal(n)
    z = (z - z.mean()) / z.std(ddof=1)
    r = np.full((5, 5, n), -1000.0)
    r[0] = 0.0
    r[1, 0] = 100 + 500 * z
    r[2, 1] = 30 + 10 * z
    t2 = Matrix(NAMES, COLS, r.mean(2), r.std(2, ddof=1) / np.sqrt(n), n, r)
    assert fitness._diagonal(t2)["stratagems_losing_somewhere"][0] is True
    r[2, 1] = 30 + 200 * z  # now neither is significant
    assert fitness._diagonal(t2)["stratagems_losing_somewhere"][0] is False


def test_an_empty_delay_summary_is_none_everywhere():
    none = fitness._delay_summary(_measured([[-1, -1, -1]]))
    assert {k: none[k] for k in ("median", "mean", "median_when_not_already",
                                 "already_fraction")} == dict.fromkeys(
        ("median", "mean", "median_when_not_already", "already_fraction"))
    assert none["detected"] == 0
    only_there = fitness._delay_summary(_measured([[0, 0, -1]]))  # answered, none later
    assert only_there["median_when_not_already"] is None and only_there["median"] == 0.0


def test_the_bootstrap_ratio_resamples_every_episode_and_drops_zero_denominators():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a zero denominator is dropped, never divided by
        assert fitness._bootstrap_ratio(np.array([10.0, 0.0]), np.ones(2), 0) == [0.0, 10.0]
        assert fitness._bootstrap_ratio(np.full(3, 0.25), np.full(3, 0.5), 1) == [0.5, 0.5]
        lo, hi = fitness._bootstrap_ratio(np.array([1.0, 1.0]), np.array([1.0, -1.0]), 2)
    assert (lo, hi) == (-1.0, 1.0)  # resamples whose denominator is 0 left out
    assert all(np.isnan(fitness._bootstrap_ratio(np.ones(2), np.zeros(2), 3)))


def test_the_fitness_checks_are_named_as_the_report_and_result_json_name_them():
    assert list(fitness.fitness_holds(FIT)) == [
        "median game >= 20 steps and fastest capture-and-return >= 12",
        "an opponent's own tactic changes while the game is open in >= 60% of E(u) episodes",
        "answering is worth points: learned answers minus told-only-the-start >= +25",
        "looking is worth points: blind_gap > 5 s.e.",
        "every C_j beats 0 against its own E_j and loses to another stratagem somewhere",
        "fusion detects: detection minus placebo >= 0.10 and > 5 s.e.",
        "fusion's lead comes from switching: C(w) minus its no-switch control > 5 s.e.",
        "fusion recovers >= half of the learned-answers lead (95% interval)",
    ]
    assert "looking is worth points: blind_gap > 5 s.e." not in fitness.fitness_holds(
        {k: v for k, v in FIT.items() if not k.startswith("blind_gap")})


# -- the one-sided tests of shape_checks at their edges: each builds returns where the
# wrong end of the interval, a non-strict comparison, a loop over C(w) or E(u), or the
# n = 1 / n = 2 cases of Table 3 give another answer


def _matrices(r: np.ndarray, t3r: np.ndarray | None = None):
    """Table 2 from (5, 5, n) returns; Table 3 from (2, n_u, n) returns (default 2 u of 0)."""
    n = r.shape[2]
    se = r.std(2, ddof=1) / np.sqrt(n)
    t2 = Matrix(NAMES, COLS, r.mean(2), se, n, r)
    if t3r is None:
        t3r = np.zeros((2, 2, n))
    t3 = Matrix(["C(w-hat)", "C(w)"], [f"u{k}" for k in range(t3r.shape[1])], t3r.mean(2),
                t3r.std(2, ddof=1) / np.sqrt(t3r.shape[2]), t3r.shape[2], t3r)
    return t2, t3


def _checks(r: np.ndarray, t3r: np.ndarray | None = None) -> dict:
    return fitness.shape_checks(*_matrices(r, t3r), 0, 1)


def _plain_returns(n: int = 6) -> np.ndarray:
    """Every cell 0 on every episode but a spread that gives each paired difference an s.e."""
    return np.zeros((5, 5, n))


def test_c_j_beats_needs_the_lower_end_above_zero_not_the_upper():
    r = _plain_returns()
    r[0, 0] = [1.0, -1.0, 2.0, -2.0, 1.5, 0.5]  # mean 1/3: the interval straddles 0
    r[4, 4] = r[0, 0]  # C(w) against the best stratagem on E(u): the same
    for key in ("Table 2: C1 beats every other stratagem against E1",
                "Table 2: C(w) beats the best stratagem against E(u)"):
        out = _checks(r)[key]
        assert out["interval"][0] < 0 < out["interval"][1] and not out["held"], key


def test_c_j_equal_to_its_runner_up_does_not_beat_it():
    r = _plain_returns()  # C1 and every other stratagem the same on E1: interval [0, 0]
    out = _checks(r)
    rec = out["Table 2: C1 beats every other stratagem against E1"]
    assert rec["interval"] == [0.0, 0.0] and not rec["held"]
    rec = out["Table 2: C1 loses significantly against some tactic"]
    assert rec["interval"] == [0.0, 0.0] and not rec["held"]
    rec = out["Table 2: C(w) beats the best stratagem against E(u)"]
    assert rec["interval"] == [0.0, 0.0] and not rec["held"]


def test_a_small_sure_lead_is_held_whatever_its_size():
    """A lead of 0.5 with a lower end of about 0.4: above 0 (not above 1) is what counts."""
    r = _plain_returns()
    lead = np.array([0.5, 0.45, 0.55, 0.5, 0.48, 0.52])
    r[0, 0] = lead  # C1 beats the rest on E1
    r[4, 4] = lead  # C(w) beats every stratagem on E(u)
    r[1, 2] = 1.2 * lead  # C2 beats C3 on E3 (by more than C1 on E1): C3 loses somewhere
    t2, t3 = _matrices(r)
    out = fitness.shape_checks(t2, t3, 0, 1)
    for key in ("Table 2: C1 beats every other stratagem against E1",
                "Table 2: C(w) beats the best stratagem against E(u)",
                "Table 2: C3 loses significantly against some tactic"):
        assert 0 < out[key]["interval"][0] < 1 and out[key]["held"], key
    assert out["Table 2: C3 loses significantly against some tactic"]["versus"] == "C2 on E3"


def test_losing_somewhere_counts_stratagems_against_e1_to_e4_only():
    """C1 is beaten only by C(w) (on E1) and only on E(u) (by C2): neither is a stratagem
    beating it on a tactic, so it does not lose significantly anywhere; and C(w) has no
    check of its own."""
    r = _plain_returns()
    beat = np.array([5.0, 5.2, 4.8, 5.1, 4.9, 5.0])
    r[4, 0] = beat  # C(w) beats C1 on E1
    r[1, 4] = beat  # C2 beats C1 on E(u)
    out = _checks(r)
    rec = out["Table 2: C1 loses significantly against some tactic"]
    assert not rec["held"] and rec["interval"][0] == 0.0
    assert sorted(k for k in out if "loses significantly" in k) == [
        f"Table 2: C{i} loses significantly against some tactic" for i in range(1, 5)]


def test_losing_somewhere_reports_the_comparison_with_the_highest_lower_end():
    """Against a brute force over (stratagem, tactic): the reported interval is the one with
    the highest lower end, not the highest upper end; a lower end below 0 with an upper end
    above 0 is not held."""
    rng = np.random.default_rng(11)
    for _ in range(20):
        r = rng.normal(0, 1, (5, 5, 6)) * rng.uniform(0.1, 3.0, (5, 5, 1))
        out = _checks(r)
        for i in range(4):
            cands = []
            for j in range(4):
                for i2 in range(4):
                    if i2 != i:
                        d = r[i2, j] - r[i, j]
                        lo = d.mean() - fitness.Z95 * stats.sem(d)
                        cands.append((lo, f"C{i2 + 1} on E{j + 1}"))
            lo, versus = max(cands, key=lambda c: c[0])
            rec = out[f"Table 2: C{i + 1} loses significantly against some tactic"]
            assert rec["versus"] == versus and rec["interval"][0] == pytest.approx(lo)
            assert rec["held"] == (lo > 0)


@pytest.mark.parametrize("n_u", [1, 2])
def test_table3_mean_with_one_or_two_unseen_u(n_u):
    """One u: s.e. 0 and the interval the point (no t quantile of 0 degrees of freedom); two
    u: the s.e. of the two and t(1)'s quantile 12.71."""
    gains = np.array([2.0, 1.0])[:n_u]
    base = np.zeros((n_u, 6))
    t3r = np.stack([base + gains[:, None], base])
    t2, t3 = _matrices(_plain_returns(), t3r)
    rec = fitness.shape_checks(t2, t3, 0, 1)[
        f"Table 3: C(w-hat) beats C(w) on the mean over {n_u} unseen u"]
    assert rec["n"] == n_u and rec["estimate"] == pytest.approx(gains.mean())
    if n_u == 1:
        assert rec["se"] == 0.0 and rec["interval"] == [2.0, 2.0] and rec["held"]
    else:
        se = stats.sem(gains)
        q = stats.t.ppf(0.975, 1)
        assert rec["se"] == pytest.approx(se) and q == pytest.approx(12.706, abs=1e-3)
        assert rec["interval"] == pytest.approx([1.5 - q * se, 1.5 + q * se])
        assert not rec["held"]  # 1.5 - 12.7 * 0.5 < 0


def test_table3_mean_exactly_at_zero_is_not_held_and_a_tie_is_no_win():
    """Every u the same for both controllers: the mean's interval is [0, 0] (not held) and
    the sign test counts no win (a difference of 0 is not a win), p = 1."""
    t3r = np.zeros((2, 5, 6))
    out = _checks(_plain_returns(), t3r)
    rec = out["Table 3: C(w-hat) beats C(w) on the mean over 5 unseen u"]
    assert rec["interval"] == [0.0, 0.0] and not rec["held"]
    rec = out["Table 3: C(w-hat) beats C(w) on more unseen u than not (sign test)"]
    assert rec["estimate"] == 0.0 and rec["p_value"] == 1.0 and rec["n"] == 5


def test_sign_test_at_its_edge():
    """5 of 5 u won: p = 1/32 (held); 4 of 5 with one tie: p = 6/32 (not held); the record
    names the number of u."""
    for gains, p in (([1.0, 2.0, 1.0, 3.0, 1.0], 1 / 32), ([1.0, 2.0, 0.0, 3.0, 1.0], 6 / 32)):
        t3r = np.stack([np.zeros((5, 6)) + np.array(gains)[:, None], np.zeros((5, 6))])
        rec = _checks(_plain_returns(), t3r)[
            "Table 3: C(w-hat) beats C(w) on more unseen u than not (sign test)"]
        assert rec["p_value"] == pytest.approx(p) and rec["n"] == 5
        assert rec["held"] == (p < 0.05)


# -- fitness() whole: the blind twin, the learned answers, every team's detection and
# no-switch numbers, each recomputed here from the engine and scipy


@pytest.fixture  # per test: mutmut credits a fixture's calls to the test that set it up
def whole_run():
    """As ``small_run``, with C1's blind twin given (every observation's row tied to the
    first) and learned answers that stay on about half of the start-node table's entries,
    so that every team fitness() measures plays differently."""
    import sys
    from pathlib import Path
    from types import SimpleNamespace

    from stratagem.domains import ctf
    from stratagem.domains.ctf import answers
    from stratagem.engine import simulate
    from stratagem.evaluation import EVAL_ITERATION

    sys.path.insert(0, str(Path(__file__).parent))
    from test_ctf_detection import _fused, _stratagems

    n, seed = 40, 8
    known = ctf.make_domain(None, "E1", switching=U, initial_tactic=-1)
    e1 = ctf.make_domain(None, "E1")
    strats = _stratagems(known, 4, n=4, nodes=2)
    fused = {"C(w)": _fused(strats, [0, 1, 2], seed=2, cross=0.5),
             "C(w-hat)": _fused(strats, [2, 0, 3], seed=9, cross=0.5)}
    c1 = strats[0]
    blind = type(c1)(action=c1.action, next=np.repeat(c1.next[:, :, :1], c1.next.shape[2], 2),
                     start=c1.start, agent_names=c1.agent_names, action_names=c1.action_names,
                     obs_names=c1.obs_names, meta={"blind": True})
    r = np.random.default_rng(3).integers(-30, 30, size=(5, 5, n)).astype(float)
    r[0, 0] = simulate(e1, c1, n, seed=seed, iteration=EVAL_ITERATION, crn=True).returns[0]
    r[4, 4] = simulate(known, fused["C(w)"], n, seed=seed, iteration=EVAL_ITERATION,
                       crn=True).returns[0]
    r[:4, 4] -= 1000  # C(w) far above every stratagem against E(u): the best is a stratagem
    r[2, 4] += 25  # C3 the best stratagem against E(u)
    t2 = Matrix(NAMES, COLS, r.mean(2), r.std(2, ddof=1) / np.sqrt(n), n, r)
    table = M.start_answers(strats).copy()
    stay = np.random.default_rng(5).random(table.shape) < 0.5
    table[stay & (table >= 0)] = M.STAY
    learned = answers.LearnedAnswers(table, 2.0, 1.5, 1.0, [1.0, 1.5, 2.0], 11)
    calls = []
    mp = pytest.MonkeyPatch()
    mp.setattr(answers, "learn_answers", lambda *a, **k: calls.append((a, k)) or learned)
    try:
        out, raw = fitness.fitness(
            SimpleNamespace(eval_episodes=n, seed=seed, answer_episodes=24), {"E1": e1}, known,
            {f"C{j + 1}": c for j, c in enumerate(strats)}, fused, blind, t2)
    finally:
        mp.undo()
    return SimpleNamespace(out=out, raw=raw, known=known, e1=e1, strats=strats, fused=fused,
                           blind=blind, t2=t2, n=n, seed=seed, it=EVAL_ITERATION,
                           learned=learned, calls=calls, run=lambda **kw: fitness.fitness(
                               SimpleNamespace(eval_episodes=n, seed=seed, answer_episodes=24),
                               {"E1": e1}, kw.pop("known", known),
                               {f"C{j + 1}": c for j, c in enumerate(strats)}, fused, blind, t2,
                               **kw))


def _st(d: np.ndarray) -> tuple[float, float, list[float]]:
    se = float(stats.sem(d))
    return float(d.mean()), se, list(stats.norm.interval(0.95, loc=d.mean(), scale=se))


def test_fitness_blind_gap_is_c1_minus_its_blind_twin_on_e1(whole_run):
    from stratagem.engine import simulate

    s = whole_run
    b = simulate(s.e1, s.blind, s.n, seed=s.seed, iteration=s.it, crn=True).returns[0]
    d = s.t2.returns[0, 0] - b
    assert d.std() > 0  # the twin plays otherwise on some episode
    est, se, iv = _st(d)
    assert s.out["blind_gap"] == pytest.approx(est) and s.out["blind_gap_se"] == pytest.approx(se)
    assert s.out["blind_gap_interval"] == pytest.approx(iv)
    assert s.out["blind_mean"] == pytest.approx(b.mean())
    assert s.out["episodes"] == s.n


def test_fitness_learned_answers_numbers(whole_run):
    s = whole_run
    from stratagem.engine.rng import Stream

    (args, kw), = s.calls
    assert args[0] is s.known and list(args[1]) == s.strats  # the stratagems in tactic order
    assert args[2:] == (24, s.seed, int(Stream.ANSWERS)) and not kw  # their own stream
    ans = M.measure_informed(s.known, s.strats, s.n, s.seed, s.it,
                             answers=s.learned.answers).returns
    inf = M.measure_informed(s.known, s.strats, s.n, s.seed, s.it).returns
    assert not np.array_equal(ans, inf)  # the answers differ from the start-node ones
    start = M.measure(s.known, s.fused["C(w)"], s.n, s.seed, s.it).start_tactic
    start_only = s.t2.returns[start, 4, np.arange(s.n)]
    best = s.t2.returns[2, 4]
    assert s.out["best_stratagem"] == "C3"
    assert s.out["learned_answers_mean"] == pytest.approx(ans.mean())
    est, se, iv = _st(ans - start_only)
    assert s.out["learned_answers_minus_start_only"] == pytest.approx(est)
    assert s.out["learned_answers_minus_start_only_se"] == pytest.approx(se)
    assert s.out["learned_answers_minus_start_only_interval"] == pytest.approx(iv)
    est, se, _ = _st(ans - best)
    assert s.out["learned_answers_minus_best_stratagem"] == pytest.approx(est)
    assert s.out["learned_answers_minus_best_stratagem_se"] == pytest.approx(se)
    assert s.out["learned_answers_entries"] == s.learned.n_answering > 0
    assert s.out["learned_answers_training"] == {
        "episodes": 24, "learned": 2.0, "stay": 1.5, "start": 1.0, "moves": 2,
        "evaluations": 11}
    est, se, iv = _st(inf - best)
    assert s.out["informed_mean"] == pytest.approx(inf.mean())
    assert s.out["best_stratagem_mean"] == pytest.approx(best.mean())
    assert s.out["informed_minus_best_stratagem_interval"] == pytest.approx(iv)
    est, se, iv = _st(inf - start_only)
    assert s.out["informed_minus_start_only_interval"] == pytest.approx(iv)
    d = start_only - best
    assert s.out["start_only_minus_best_stratagem"] == pytest.approx(d.mean())
    assert s.out["start_only_minus_best_stratagem_se"] == pytest.approx(stats.sem(d))
    cw = s.t2.returns[4, 4]
    for key, ref in (("fusion_gap_recovered", inf), ("fusion_learned_gap_recovered", ans)):
        assert s.out[key] == pytest.approx((cw.mean() - best.mean()) / (ref.mean() - best.mean()))
        assert s.out[f"{key}_interval"] == fitness._bootstrap_ratio(cw - best, ref - best, s.seed)


def test_fitness_game_summaries_and_the_diagonal(whole_run):
    s = whole_run
    m = M.measure(s.known, s.fused["C(w)"], s.n, s.seed, s.it)
    switched = (m.first_switch >= 0) & (m.first_switch < m.lengths)
    assert s.out["fastest_capture_steps"] == s.known.info.config.min_capture_steps() == 13
    assert s.out["switch_before_end_fraction"] == switched.mean()
    assert s.out["median_episode_steps"] == np.median(m.lengths)
    assert {k: s.out[k] for k in fitness._diagonal(s.t2)} == fitness._diagonal(s.t2)


def test_fitness_no_switch_controls_of_both_fused_controllers(whole_run):
    from stratagem.domains import ctf
    from stratagem.domains.ctf.detection import no_switch_control
    from stratagem.engine import simulate

    s = whole_run
    for key, name in (("cw", "C(w)"), ("cw_hat", "C(w-hat)")):
        own = simulate(s.known, s.fused[name], s.n, seed=s.seed, iteration=s.it,
                       crn=True).returns[0]
        frozen = simulate(s.known, no_switch_control(s.fused[name], s.strats), s.n,
                          seed=s.seed, iteration=s.it, crn=True).returns[0]
        est, se, iv = _st(own - frozen)
        assert s.out[f"{key}_minus_no_switch"] == pytest.approx(est), key
        assert s.out[f"{key}_minus_no_switch_se"] == pytest.approx(se), key
        assert s.out[f"{key}_minus_no_switch_interval"] == pytest.approx(iv), key
        assert s.out[f"{key}_no_switch_mean"] == pytest.approx(frozen.mean()), key
    calm = ctf.with_switching(s.known, None, -1)
    control = s.out["no_switching_opponent"]
    assert list(control) == ["C1", "C2", "C3", "C4", "C(w)", "C(w-hat)", "informed"]
    teams = {**{f"C{j + 1}": c for j, c in enumerate(s.strats)}, **s.fused}
    for name, c in teams.items():
        r = simulate(calm, c, s.n, seed=s.seed, iteration=s.it, crn=True).returns[0]
        e_u = simulate(s.known, c, s.n, seed=s.seed, iteration=s.it, crn=True).returns[0]
        assert control[name] == pytest.approx({"E(u)": e_u.mean(), "no switch": r.mean(),
                                               "E(u) se": stats.sem(e_u),
                                               "no switch se": stats.sem(r)}), name
    r = M.measure_informed(calm, s.strats, s.n, s.seed, s.it).returns
    inf = M.measure_informed(s.known, s.strats, s.n, s.seed, s.it).returns
    assert control["informed"] == pytest.approx({"E(u)": inf.mean(), "no switch": r.mean(),
                                                 "E(u) se": stats.sem(inf),
                                                 "no switch se": stats.sem(r)})


def test_fitness_detection_of_every_team_and_the_raw_delays(whole_run):
    from stratagem.domains.ctf.detection import detection, pair_delays

    s = whole_run
    m_w = M.measure(s.known, s.fused["C(w)"], s.n, s.seed, s.it, trace=True)
    m_hat = M.measure(s.known, s.fused["C(w-hat)"], s.n, s.seed, s.it, trace=True)
    m_inf = M.measure_informed(s.known, s.strats, s.n, s.seed, s.it, trace=True)
    m_ans = M.measure_informed(s.known, s.strats, s.n, s.seed, s.it,
                               answers=s.learned.answers, trace=True)
    want = {"C(w)": m_w, "C(w-hat)": m_hat, "informed, start-node answers": m_inf,
            "informed, learned answers": m_ans}
    got = s.out["detection_placebo"]
    assert list(got) == list(want)
    for name, m in want.items():
        assert got[name] == detection(m).as_dict(), name
    assert len({(v["share"], v["pairs"]) for v in got.values()}) == 4  # all differ
    d = detection(m_w)
    assert s.out["detection_minus_placebo_interval"] == list(d.interval)
    assert (s.out["detection_share"], s.out["detection_placebo_share"]) == (d.share,
                                                                            d.placebo_share)
    assert s.out["detection_window"] == d.window == 10
    assert s.out["detection_median_delay"] == d.median_delay
    assert s.out["detection_never_fraction"] == d.never_fraction
    delays = {"C(w)": fitness._delay_summary(m_w), "C(w-hat)": fitness._delay_summary(m_hat),
              "informed": fitness._delay_summary(m_inf)}
    assert s.out["detection"] == delays
    assert s.out["detection_median_steps"] == {k: v["median"] for k, v in delays.items()}
    assert s.out["fit"] == fitness.fitness_holds(s.out)
    assert list(s.raw) == ["C(w)", "C(w-hat)", "informed, learned answers"]
    for name, m in (("C(w)", m_w), ("C(w-hat)", m_hat), ("informed, learned answers", m_ans)):
        p = pair_delays(m)
        np.testing.assert_array_equal(s.raw[name], p[p >= 1])


class _RecordingBackend:
    """The local backend, recording how every simulation was asked for."""

    name = "recording"

    def __init__(self):
        self.calls = []

    def simulate(self, domain, batch, n_episodes, seed, iteration, crn):
        from stratagem.engine.simulate import simulate_local

        self.calls.append((n_episodes, seed, iteration, crn))
        return simulate_local(domain, batch, n_episodes, seed, iteration, crn)


def test_fitness_runs_every_simulation_on_the_backend_it_is_given(whole_run):
    """reproduce passes its backend (Ray, a pool): every engine simulation of fitness() goes
    through it, on the evaluation stream with common random numbers, to the same numbers."""
    s = whole_run
    backend = _RecordingBackend()
    from stratagem.domains.ctf import answers

    mp = pytest.MonkeyPatch()
    mp.setattr(answers, "learn_answers", lambda *a, **k: s.learned)
    try:
        out, _ = s.run(backend=backend)
    finally:
        mp.undo()
    # the blind twin, two no-switch controls, C(w-hat) on E(u), and 7 teams x 2 opponents
    assert len(backend.calls) == 1 + 2 + 1 + 2 * 6
    assert set(backend.calls) == {(s.n, s.seed, s.it, True)}
    assert out == s.out


def test_fitness_refuses_a_measurement_that_disagrees_with_table_2(whole_run):
    import dataclasses

    from stratagem.domains.ctf import answers
    from stratagem.domains.ctf import measure as measure_module

    s = whole_run
    real = measure_module.measure
    mp = pytest.MonkeyPatch()
    mp.setattr(answers, "learn_answers", lambda *a, **k: s.learned)
    mp.setattr(measure_module, "measure", lambda *a, **k: dataclasses.replace(
        real(*a, **k), returns=real(*a, **k).returns + 1.0))
    try:
        with pytest.raises(RuntimeError, match=r"^measure\(\) and the engine disagree on "
                                               r"C\(w\)'s E\(u\) episodes$"):
            s.run()
    finally:
        mp.undo()


def test_fitness_against_opponents_that_never_switch(whole_run):
    """No switch in any episode: the share is 0 and the first switch's step is None."""
    from types import SimpleNamespace

    from stratagem.domains import ctf
    from stratagem.domains.ctf import answers
    from stratagem.engine import simulate

    s = whole_run
    calm = ctf.with_switching(s.known, None, -1)
    t2 = s.t2

    r = t2.returns.copy()
    r[4, 4] = simulate(calm, s.fused["C(w)"], s.n, seed=s.seed, iteration=s.it,
                       crn=True).returns[0]
    mp = pytest.MonkeyPatch()
    mp.setattr(answers, "learn_answers", lambda *a, **k: s.learned)
    try:
        out, _ = fitness.fitness(
            SimpleNamespace(eval_episodes=s.n, seed=s.seed, answer_episodes=24),
            {"E1": s.e1}, calm, {f"C{j + 1}": c for j, c in enumerate(s.strats)}, s.fused,
            s.blind, Matrix(NAMES, COLS, r.mean(2), r.std(2, ddof=1) / np.sqrt(s.n), s.n, r))
    finally:
        mp.undo()
    assert out["own_tactic_switch_before_end_fraction"] == 0.0
    assert out["median_first_switch_step"] is None


@pytest.mark.parametrize("curves, held", [
    ([[0, 2, 3, 3]], False),                # four points: too short to tell, however it rises
    ([[0, 1, 2, 3, 3]], True),              # five: k = 1, first 0, last 3, the last step 0
    ([[0, 1, 2, 3, 4]], False),             # the last step 1 is exactly a quarter of the rise 4
    ([[0, 1, 2, 3, 3.9]], True),            # 0.9 of a rise of 3.9: just under a quarter
    ([[0, 4, 4, 4, 5]], True),              # 1 of a rise of 5 from the first point alone
    ([[3, 3, 2, 1, 0]], False),             # falls
    ([[1, 0, 0, 2, 1]], False),             # ends where it starts (its last step falls)
    ([[1, 1, 1, 1, 1]], False),             # flat: no rise
    # ten points, k = 2: first fifth 0.5, last 8.5, late 8.5 - 6.5 = 2.0, exactly a quarter
    ([list(range(10))], False),
    ([[0, 2, 4, 6, 8, 9, 9.5, 10, 10, 10]], True),   # late 10 - 9.75 = 0.25 of a rise of 9
    # ten points, k = 2: late 8 - 4 = 4 of a rise of 8 (with k = 1 it would look level)
    ([[0, 0, 0, 0, 0, 0, 2, 6, 8, 8]], False),
    # twelve points, k = 2: late 10 - 10 = 0 (with k = 3: 10 - 5 = 5 of a rise of 10)
    ([[0] * 7 + [5, 10, 10, 10, 10]], True),
    # the mean over seeds, cut to the shortest: the second seed's extra point is ignored
    ([[0, 1, 2, 3, 3], [0, 1, 2, 3, 3, -100]], True),
    ([[0, 1, 2, 3, 4], [0, 1, 2, 3, 2]], True),       # mean 0, 1, 2, 3, 3 (the first alone: no)
    ([[0, 1, 2, 3, 2], [0, 1, 2, 3, 6]], False),      # mean 0, 1, 2, 3, 4 (the first alone: yes)
])
def test_a_learning_curve_rises_and_levels_by_hand(curves, held):
    """Figures 3 and 4's check: the mean curve over seeds ends above its first fifth, and its
    last fifth gains less than a quarter of the whole rise over the fifth before it."""
    assert fitness.rises_and_levels(curves) is held


def test_a_zero_gap_to_recover_is_reported_as_none_not_divided_by(whole_run):
    """When the informed team's returns equal the best stratagem's on every episode there is
    no gap for fusion to recover: the share is None and its interval undefined (nan), not a
    division by zero."""
    s = whole_run
    informed = M.measure_informed(s.known, s.strats, s.n, s.seed, s.it).returns
    r = s.t2.returns.copy()
    r[2, 4] = informed  # C3, the best stratagem against E(u), plays as the informed team
    t2 = Matrix(NAMES, COLS, r.mean(2), r.std(2, ddof=1) / np.sqrt(s.n), s.n, r)
    from types import SimpleNamespace

    from stratagem.domains.ctf import answers

    mp = pytest.MonkeyPatch()
    mp.setattr(answers, "learn_answers", lambda *a, **k: s.learned)
    try:
        out, _ = fitness.fitness(SimpleNamespace(eval_episodes=s.n, seed=s.seed, answer_episodes=24),
                                 {"E1": s.e1}, s.known,
                                 {f"C{j + 1}": c for j, c in enumerate(s.strats)}, s.fused,
                                 s.blind, t2)
    finally:
        mp.undo()
    assert out["fusion_gap_recovered"] is None
    assert all(np.isnan(x) for x in out["fusion_gap_recovered_interval"])
    assert out["fusion_learned_gap_recovered"] is not None  # the learned answers differ
