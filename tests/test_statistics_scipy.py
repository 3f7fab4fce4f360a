"""The statistics the project's claims rest on, against an independent implementation
(scipy.stats): standard errors, paired against unpaired, normal and t intervals, the
one-sided tests of the paper's result shapes and of the polish, and the coverage of the
bootstrap interval and of the learning curves' band on simulated data whose answer is
known.

Every check draws data where the wrong statistic gives a different number: pairs that
are strongly correlated (a paired and an unpaired error differ several-fold), few
episodes (``ddof=0`` against ``ddof=1`` shows), and differences of both signs.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from stratagem import polish
from stratagem.engine.simulate import SimResult
from stratagem.evaluation import Matrix
from stratagem.experiments import fitness
from stratagem.plots import curve_band


def correlated_pairs(rng, n: int, shift: float, noise: float = 0.3):
    """(a, b): b shares a's large per-episode variation (common random numbers)."""
    common = rng.normal(10.0, 4.0, n)
    return common + shift + rng.normal(0, noise, n), common + rng.normal(0, noise, n)


def test_the_95_percent_normal_quantile_is_scipys():
    from stratagem.domains.ctf import detection

    for z in (fitness.Z95, detection.Z95):
        assert z == pytest.approx(stats.norm.ppf(0.975), abs=1e-6)


@pytest.mark.parametrize("n", [2, 3, 7, 40])
def test_paired_is_the_mean_difference_its_sem_and_a_normal_interval(n):
    rng = np.random.default_rng(n)
    a, b = correlated_pairs(rng, n, shift=0.4)
    st = fitness.paired(a, b)
    d = a - b
    assert st["n"] == n
    assert st["estimate"] == pytest.approx(d.mean(), rel=1e-12)
    assert st["se"] == pytest.approx(stats.sem(d), rel=1e-12)  # ddof=1
    lo, hi = stats.norm.interval(0.95, loc=d.mean(), scale=stats.sem(d))
    assert st["interval"] == pytest.approx([lo, hi], rel=1e-6, abs=1e-9)
    # the paired error is the one of ttest_rel, not the unpaired (Welch) one
    t_rel = stats.ttest_rel(a, b).statistic
    assert st["estimate"] / st["se"] == pytest.approx(t_rel, rel=1e-10)
    unpaired = np.hypot(stats.sem(a), stats.sem(b))
    assert unpaired > 3 * st["se"]  # the data make the two errors differ
    # the sign: a minus b
    assert fitness.paired(b, a)["estimate"] == pytest.approx(-st["estimate"])


def test_paired_of_one_episode_has_no_error():
    st = fitness.paired(np.array([3.0]), np.array([1.0]))
    assert st == {"estimate": 2.0, "se": 0.0, "interval": [2.0, 2.0], "n": 1}


def test_matrix_paired_difference_and_z_against_scipys_t_statistics():
    rng = np.random.default_rng(8)
    n = 9
    a = np.stack([correlated_pairs(rng, n, s)[0] for s in (0.5, -0.2, 1.5)])  # (cols, episodes)
    b = np.stack([correlated_pairs(rng, n, 0.0)[1] for _ in range(3)])
    returns = np.stack([a, b])  # (rows, cols, episodes)
    res = SimResult(returns.reshape(6, n), np.ones((6, n), dtype=np.int64))
    assert res.stderr == pytest.approx(stats.sem(returns.reshape(6, n), axis=1), rel=1e-12)
    m = Matrix(["A", "B"], ["X", "Y", "Z"], returns.mean(axis=2),
               res.stderr.reshape(2, 3), n, returns)
    mean, se = m.paired_difference(0, 1)
    t = stats.ttest_rel(a, b, axis=1)
    assert mean / se == pytest.approx(t.statistic, rel=1e-10)
    assert se == pytest.approx(stats.sem(a - b, axis=1), rel=1e-12)
    for col in range(3):  # z compares two cells' own errors: Welch's unpaired statistic
        welch = stats.ttest_ind(a[col], b[col], equal_var=False).statistic
        assert m.z(0, 1, col) == pytest.approx(welch, rel=1e-10)
        assert m.z(1, 0, col) == pytest.approx(-welch, rel=1e-10)


def test_curve_band_is_the_t_interval_of_the_seeds_mean():
    rng = np.random.default_rng(4)
    runs = rng.normal(0, 1, (5, 12)).cumsum(axis=1)
    ragged = [list(r) for r in runs] + [list(runs[0][:8] + 1.0)]  # cut to the shortest: 8
    mean, lo, hi = curve_band(ragged)
    arr = np.array([r[:8] for r in ragged])
    want_lo, want_hi = stats.t.interval(0.95, 5, loc=arr.mean(axis=0),
                                        scale=stats.sem(arr, axis=0))
    assert mean == pytest.approx(arr.mean(axis=0))
    assert lo == pytest.approx(want_lo, rel=1e-9) and hi == pytest.approx(want_hi, rel=1e-9)
    one = curve_band([[1.0, 2.0]])
    assert [x.tolist() for x in one] == [[1.0, 2.0]] * 3  # one run: no band


@pytest.mark.parametrize("seeds", [3, 5])
def test_the_curve_band_covers_the_true_curve_95_percent_of_the_time(seeds):
    """2000 simulated studies of 3 or 5 seeds (learning curves of 4 points with a known
    mean curve): each point's band covers it 93-97% of the time. A normal 1.96 band
    covers ~81% (3 seeds) and ~88% (5)."""
    rng = np.random.default_rng(seeds)
    truth = np.array([0.0, 1.0, 1.5, 1.7])
    hits = np.zeros(4)
    for _ in range(2000):
        runs = truth + rng.normal(0, 0.5, (seeds, 4))
        _, lo, hi = curve_band(runs.tolist())
        hits += (lo <= truth) & (truth <= hi)
    assert ((0.93 <= hits / 2000) & (hits / 2000 <= 0.97)).all(), hits / 2000


def test_paired_better_is_scipys_one_sided_paired_t_test():
    """``paired_better(c, i, z)`` with z the t quantile at level alpha is the decision of
    ``ttest_rel(c, i, alternative='greater')`` at alpha: one-sided, in the candidate's
    favour, on paired (not pooled) errors."""
    rng = np.random.default_rng(21)
    alpha, decisions = 0.05, {True: 0, False: 0}
    for _ in range(300):
        n = int(rng.integers(3, 30))
        shift = float(rng.choice([-0.3, -0.05, 0.0, 0.05, 0.1, 0.3]))
        c, i = correlated_pairs(rng, n, shift)
        z = stats.t.ppf(1 - alpha, n - 1)
        want = bool(stats.ttest_rel(c, i, alternative="greater").pvalue < alpha)
        assert polish.paired_better(c, i, z) == want
        decisions[want] += 1
        # the other direction is the other one-sided test, never both
        if want:
            assert not polish.paired_better(i, c, z)
    assert min(decisions.values()) > 50  # both answers were exercised


def _shape_matrices(rng, n: int, n_u: int, hat_gain: np.ndarray):
    """Table 2 (C1..C4, C(w) against E1..E4, E(u)) and Table 3 (C(w-hat), C(w) against
    ``n_u`` unseen u) with per-episode returns."""
    common = rng.normal(0, 3, (5, n))
    t2 = np.empty((5, 5, n))
    for i in range(5):
        for j in range(5):
            t2[i, j] = common[j] + (2.0 if i == j else 0.1 * i) + rng.normal(0, 0.5, n)
    base = rng.normal(0, 3, (n_u, n))
    t3 = np.stack([base + hat_gain[:, None] + rng.normal(0, 0.2, (n_u, n)),
                   base + rng.normal(0, 0.2, (n_u, n))])
    m2 = Matrix([f"C{i + 1}" for i in range(4)] + ["C(w)"], ["E1", "E2", "E3", "E4", "E(u)"],
                t2.mean(2), t2.std(2, ddof=1) / np.sqrt(n), n, t2)
    m3 = Matrix(["C(w-hat)", "C(w)"], [f"u{k}" for k in range(n_u)], t3.mean(2),
                t3.std(2, ddof=1) / np.sqrt(n), n, t3)
    return m2, m3


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_shape_checks_one_sided_tests_against_scipy(seed):
    rng = np.random.default_rng(seed)
    n_u = 9
    gain = rng.normal([0.4, -0.1, 0.2][seed % 3], 0.5, n_u)
    t2, t3 = _shape_matrices(rng, 30, n_u, gain)
    out = fitness.shape_checks(t2, t3, hat_row=0, w_row=1)
    # Table 2, C_j against E_j: the lower end of the paired normal interval above 0
    for j in range(4):
        rec = out[f"Table 2: C{j + 1} beats every other stratagem against E{j + 1}"]
        runner = int(rec["versus"][1:]) - 1
        d = t2.returns[j, j] - t2.returns[runner, j]
        assert runner != j and t2.mean[runner, j] == max(t2.mean[i, j] for i in range(4) if i != j)
        lo = stats.norm.interval(0.95, loc=d.mean(), scale=stats.sem(d))[0]
        assert rec["interval"][0] == pytest.approx(lo, rel=1e-6)
        assert rec["held"] == (lo > 0)
    # Table 3: the mean over unseen u, one-sided in C(w-hat)'s favour over the u
    diffs = (t3.returns[0] - t3.returns[1]).mean(axis=1)
    rec = out[f"Table 3: C(w-hat) beats C(w) on the mean over {n_u} unseen u"]
    assert rec["se"] == pytest.approx(stats.sem(diffs), rel=1e-10)
    t1 = stats.ttest_1samp(diffs, 0.0, alternative="greater")
    assert rec["estimate"] / rec["se"] == pytest.approx(t1.statistic, rel=1e-10)
    lo, hi = stats.t.interval(0.95, n_u - 1, loc=diffs.mean(), scale=stats.sem(diffs))
    assert rec["interval"] == pytest.approx([lo, hi], rel=1e-9)
    assert rec["held"] == (t1.statistic > stats.t.ppf(0.975, n_u - 1))
    # the sign test: scipy's exact one-sided binomial test
    wins = int((diffs > 0).sum())
    rec = out["Table 3: C(w-hat) beats C(w) on more unseen u than not (sign test)"]
    p = stats.binomtest(wins, n_u, 0.5, alternative="greater").pvalue
    assert rec["estimate"] == wins and rec["p_value"] == pytest.approx(p, rel=1e-12)
    assert rec["held"] == (p < 0.05)


def test_the_mean_over_a_few_unseen_u_uses_the_t_quantile():
    """Six unseen u whose gains have t = 2.36: past the normal 1.96, short of t(5)'s 2.57."""
    rng = np.random.default_rng(5)
    gains = np.array([1.0, 2.0, 0.2, 1.5, -0.5, 1.0])
    t2, t3 = _shape_matrices(rng, 10, 6, gains)
    t3.returns[0] = t3.returns[1] + gains[:, None]  # the gains exactly, episode by episode
    rec = fitness.shape_checks(t2, t3, 0, 1)["Table 3: C(w-hat) beats C(w) on the mean over 6 unseen u"]
    assert rec["estimate"] / rec["se"] == pytest.approx(2.36, abs=0.01)
    assert not rec["held"]


def test_shape_checks_sign_test_both_ways():
    """All u won: p = 2^-n (held); none won: p = 1 (not held)."""
    rng = np.random.default_rng(9)
    for gain, p, held in ((3.0, 2.0 ** -7, True), (-3.0, 1.0, False)):
        t2, t3 = _shape_matrices(rng, 20, 7, np.full(7, gain))
        rec = fitness.shape_checks(t2, t3, 0, 1)[
            "Table 3: C(w-hat) beats C(w) on more unseen u than not (sign test)"]
        assert rec["p_value"] == pytest.approx(p) and rec["held"] is held


def _coverage(trials: int, n: int, n_boot: int | None, mean_only: bool) -> float:
    """Share of ``trials`` simulated data sets whose 95% bootstrap interval covers the
    known answer: a ratio of means 2 (num = 2 den + noise, pairs correlated), or a mean
    of 1 (``mean_only``: den = 1)."""
    rng = np.random.default_rng(2026)
    kw = {} if n_boot is None else {"n_boot": n_boot}
    hits = 0
    for trial in range(trials):
        if mean_only:
            num, den, truth = rng.normal(1.0, 2.0, n), np.ones(n), 1.0
        else:
            den = rng.normal(3.0, 1.0, n)
            num, truth = 2.0 * den + rng.normal(0, 1.0, n), 2.0
        lo, hi = fitness._bootstrap_ratio(num, den, seed=trial, **kw)
        hits += lo <= truth <= hi
    return hits / trials


def test_the_bootstrap_interval_covers_a_known_ratio_95_percent_of_the_time():
    """2000 simulated data sets of 50 correlated pairs (400 resamples each, so the test
    stays fast): measured 94.0%. Quantiles of 5% / 95% give ~90%; resampling numerator
    and denominator apart (not in pairs) ~99%."""
    assert 0.93 <= _coverage(2000, 50, 400, mean_only=False) <= 0.97


@pytest.mark.slow
@pytest.mark.parametrize("mean_only", [False, True])
def test_the_bootstrap_interval_at_its_default_resamples_covers_95_percent(mean_only):
    assert 0.93 <= _coverage(2000, 60, None, mean_only) <= 0.97


def test_the_bootstrap_is_reproducible_and_seeded():
    rng = np.random.default_rng(1)
    den = rng.normal(3, 1, 30)
    num = 2 * den + rng.normal(0, 1, 30)
    a = fitness._bootstrap_ratio(num, den, seed=5)
    assert a == fitness._bootstrap_ratio(num, den, seed=5)
    assert a != fitness._bootstrap_ratio(num, den, seed=6)
    assert a[0] < num.mean() / den.mean() < a[1]
    # a denominator that is zero on every resample: no interval
    assert np.isnan(fitness._bootstrap_ratio(num, np.zeros(30), seed=5)).all()


def test_paired_better_at_its_edges():
    """Two episodes are a test (an s.e. of 1 here, not infinity); a mean of exactly z
    standard errors is not past z; an s.e. of exactly 1 is no free pass."""
    inc = np.zeros(2)
    assert polish.paired_better(np.array([3.0, 5.0]), inc, 3.0)  # mean 4 > 3 x 1
    assert not polish.paired_better(np.array([1.0, 3.0]), inc, 2.0)  # mean 2 = 2 x 1
    assert not polish.paired_better(np.array([-0.5, 1.5]), inc, 3.0)  # se 1, mean 0.5
    assert stats.sem([1.0, 3.0]) == 1.0 and stats.sem([-0.5, 1.5]) == 1.0
    assert not polish.paired_better(np.array([5.0]), np.array([0.0]), 3.0)  # one episode
    assert polish.paired_better(np.full(4, 2.0), np.full(4, 1.0), 3.0)  # no noise at all
