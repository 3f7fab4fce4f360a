"""Every statistic a report prints, against values worked by hand (issue 15, class 4).

The paired difference of the evaluation matrix is what the paper's claims rest on
(controller A beats controller B against opponent X), so its sign, its standard
error and the streams behind it are pinned here on small hand-made numbers, with
rows, columns and episodes that all differ (a transposed or sign-flipped
statistic cannot pass by symmetry).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import load_problem
from stratagem import bounds
from stratagem.controller import Controller, ControllerDistribution
from stratagem.engine import simulate
from stratagem.engine.simulate import SimResult
from stratagem.errors import ConfigError
from stratagem.evaluation import EVAL_ITERATION, Matrix, evaluate_matrix, parse_markdown_table

# 3 controllers x 2 opponents x 4 episodes, every number different
RETURNS = np.array([
    [[1.0, 2.0, 4.0, 7.0], [10.0, 0.0, -3.0, 5.0]],
    [[0.5, 2.5, 1.0, 3.0], [9.0, 1.0, -1.0, 6.0]],
    [[3.0, 3.0, 3.0, 3.0], [-2.0, -6.0, 0.0, 4.0]],
])


def hand_matrix() -> Matrix:
    mean = RETURNS.mean(axis=2)
    stderr = RETURNS.std(axis=2, ddof=1) / 2.0  # sqrt(4 episodes)
    return Matrix(["A", "B", "C"], ["X", "Y"], mean, stderr, 4, RETURNS.copy())


def test_paired_difference_by_hand():
    m = hand_matrix()
    mean, se = m.paired_difference(0, 1)
    # A - B, episode by episode: X: [0.5, -0.5, 3, 4], Y: [1, -1, -2, -1]
    assert mean == pytest.approx([7.0 / 4, -3.0 / 4])
    dx = np.array([0.5, -0.5, 3.0, 4.0])
    dy = np.array([1.0, -1.0, -2.0, -1.0])
    sd_x = math.sqrt(((dx - dx.mean()) ** 2).sum() / 3)
    sd_y = math.sqrt(((dy - dy.mean()) ** 2).sum() / 3)
    assert se == pytest.approx([sd_x / 2, sd_y / 2])
    assert se.shape == (2,) and mean.shape == (2,)


def test_paired_difference_has_the_sign_of_row_one_minus_row_two():
    m = hand_matrix()
    for r1, r2 in [(0, 1), (0, 2), (1, 2)]:
        mean12, se12 = m.paired_difference(r1, r2)
        mean21, se21 = m.paired_difference(r2, r1)
        assert mean12 == pytest.approx(m.mean[r1] - m.mean[r2])  # sign: r1 minus r2
        assert mean21 == pytest.approx(-mean12)
        assert se21 == pytest.approx(se12)
    assert m.paired_difference(2, 0)[0] == pytest.approx([3.0 - 3.5, -1.0 - 3.0])


def test_paired_difference_is_sharper_than_the_cells_under_common_numbers():
    # B = A + 1 on every episode: the difference is exactly 1 with no error at all
    returns = np.stack([RETURNS[0], RETURNS[0] + 1.0])
    m = Matrix(["A", "B"], ["X", "Y"], returns.mean(2), returns.std(2, ddof=1) / 2, 4, returns)
    mean, se = m.paired_difference(1, 0)
    assert mean == pytest.approx([1.0, 1.0]) and se == pytest.approx([0.0, 0.0])


def test_paired_difference_edge_cases():
    one = Matrix(["A", "B"], ["X"], np.zeros((2, 1)), np.zeros((2, 1)), 1,
                 np.array([[[2.0]], [[5.0]]]))
    mean, se = one.paired_difference(0, 1)
    assert mean == pytest.approx([-3.0]) and se == pytest.approx([0.0])
    two = Matrix(["A", "B"], ["X"], np.zeros((2, 1)), np.zeros((2, 1)), 2,
                 np.array([[[2.0, 6.0]], [[1.0, 1.0]]]))
    mean, se = two.paired_difference(0, 1)  # differences 1 and 5: sd 2 sqrt(2), se 2
    assert mean == pytest.approx([3.0]) and se == pytest.approx([2.0])
    bare = Matrix(["A"], ["X"], np.zeros((1, 1)), np.zeros((1, 1)), 3)
    with pytest.raises(ValueError, match="^this matrix holds no per-episode returns$"):
        bare.paired_difference(0, 0)


def test_z_score_and_best_row_by_hand():
    m = hand_matrix()
    se = math.hypot(m.stderr[0, 1], m.stderr[2, 1])
    assert m.z(0, 2, 1) == pytest.approx((3.0 - (-1.0)) / se)
    assert m.z(2, 0, 1) == pytest.approx(-(3.0 - (-1.0)) / se)
    assert m.z(0, 1, 0) == pytest.approx((3.5 - 1.75) / math.hypot(m.stderr[0, 0], m.stderr[1, 0]))
    assert m.best_row(0) == 0 and m.best_row(1) == 1  # X: A 3.5, B 1.75, C 3; Y: 3, 3.75, -1
    m.mean[2, 1] = 9.0
    assert m.best_row(1) == 2
    # no error at all: the z score is finite, not a division by zero
    flat = Matrix(["A", "B"], ["X"], np.array([[2.0], [1.0]]), np.zeros((2, 1)), 1)
    assert flat.z(0, 1, 0) == pytest.approx(1.0 / 1e-12)


def test_markdown_and_csv_print_every_cell_with_its_error():
    m = hand_matrix()
    assert m.to_markdown().splitlines()[2].startswith("| A | **3.50 ± ")  # two digits by default
    text = m.to_markdown(digits=3)
    rows, cols, mean, err = parse_markdown_table(text)
    assert rows == ["A", "B", "C"] and cols == ["X", "Y"]
    assert mean == pytest.approx(m.mean, abs=5e-4) and err == pytest.approx(m.stderr, abs=5e-4)
    lines = text.splitlines()
    assert lines[0] == "| | X | Y |" and lines[1] == "|---|---|---|"
    assert "**3.500 ± " in lines[2] and "**3.000 ± " not in lines[2]  # A is best in X
    assert "**3.750 ± " in lines[3] and lines[3].count("**") == 2  # B in Y
    assert "**" not in lines[4]
    assert "**" not in m.to_markdown(bold_best=False)
    m.mean[2, 0] = m.mean[0, 0]  # a tie: both bold
    assert m.to_markdown().splitlines()[4].count("**") == 2
    csv = m.to_csv().splitlines()
    assert csv[0] == "controller,opponent,mean,stderr,episodes"
    assert csv[1:3] == [f"A,X,3.500000,{m.stderr[0, 0]:.6f},4", f"A,Y,3.000000,{m.stderr[0, 1]:.6f},4"]
    assert csv[6] == f"C,Y,-1.000000,{m.stderr[2, 1]:.6f},4" and len(csv) == 7


def test_bold_marks_each_columns_best_in_a_wide_matrix():
    m = Matrix(["XA", "BX"], ["p", "q", "r"], np.array([[1.0, 5.0, 2.0], [4.0, 0.0, 3.0]]),
               np.full((2, 3), 0.5), 10)
    lines = m.to_markdown(digits=1).splitlines()
    assert lines[2] == "| XA | 1.0 ± 0.5 | **5.0 ± 0.5** | 2.0 ± 0.5 |"
    assert lines[3] == "| BX | **4.0 ± 0.5** | 0.0 ± 0.5 | **3.0 ± 0.5** |"
    rows, cols, mean, err = parse_markdown_table(m.to_markdown())
    assert rows == ["XA", "BX"] and cols == ["p", "q", "r"]
    assert mean == pytest.approx(m.mean) and err == pytest.approx(m.stderr)


def test_sim_result_mean_and_standard_error_by_hand():
    r = SimResult(np.array([[1.0, 3.0, 8.0], [2.0, 2.0, 2.0]]), np.array([[1, 2, 3], [4, 5, 6]]))
    assert r.mean == pytest.approx([4.0, 2.0])
    assert r.stderr == pytest.approx([math.sqrt(13.0) / math.sqrt(3.0), 0.0])  # var (9+1+16)/2
    assert r.steps == 21
    single = SimResult(np.array([[5.0], [1.0]]), np.array([[1], [1]]))
    assert single.stderr == pytest.approx([0.0, 0.0])


def test_evaluate_matrix_recomputes_from_the_evaluation_stream():
    """Every cell is ``simulate`` on the evaluation stream with common random numbers."""
    model = load_problem("dectiger", 0.9)
    short, long = model.to_domain(horizon=6), model.to_domain(horizon=15)
    dist = ControllerDistribution.uniform(2, 3, 3, 2)
    batch = dist.sample(3, np.random.default_rng(12))
    ctrls = {f"c{i}": Controller(*batch.take(i)) for i in range(3)}
    m = evaluate_matrix(ctrls, {"short": short, "long": long}, episodes=40, seed=5)
    assert m.rows == ["c0", "c1", "c2"] and m.cols == ["short", "long"] and m.episodes == 40
    for j, d in enumerate([short, long]):
        for i, c in enumerate(ctrls.values()):
            ref = simulate(d, c, 40, seed=5, iteration=EVAL_ITERATION, crn=True)
            assert np.array_equal(m.returns[i, j], ref.returns[0])
            assert m.mean[i, j] == ref.mean[0] and m.stderr[i, j] == ref.stderr[0]
        # not the training stream of the same seed
        train_stream = simulate(d, ctrls["c0"], 40, seed=5, iteration=0).returns[0]
        assert not np.array_equal(m.returns[0, j], train_stream)
    default = evaluate_matrix({"c0": ctrls["c0"]}, {"short": short})
    assert default.episodes == 1000 and default.returns.shape == (1, 1, 1000)
    ref = simulate(short, ctrls["c0"], 1000, seed=0, iteration=EVAL_ITERATION, crn=True)
    assert np.array_equal(default.returns[0, 0], ref.returns[0])  # seed 0 by default
    # the same controller twice: identical episodes (common random numbers), difference 0
    twin = evaluate_matrix({"a": ctrls["c1"], "b": ctrls["c1"]}, {"long": long}, episodes=30, seed=2)
    mean, se = twin.paired_difference(0, 1)
    assert mean == pytest.approx([0.0]) and se == pytest.approx([0.0])


class CountingBackend:
    """A backend that runs locally and counts the calls it gets."""

    def __init__(self):
        self.calls = []

    def simulate(self, domain, batch, n_episodes, seed, iteration, crn):
        from stratagem.engine import simulate_local

        self.calls.append((n_episodes, seed, iteration, crn))
        return simulate_local(domain, batch, n_episodes, seed, iteration, crn)


def test_evaluate_matrix_runs_every_cell_on_the_given_backend():
    model = load_problem("recycling", 0.9)
    d = model.to_domain(horizon=5)
    c = Controller(*ControllerDistribution.uniform(2, 2, 3, 2).sample(2, np.random.default_rng(1))
                   .take(0))
    backend = CountingBackend()
    m = evaluate_matrix({"a": c, "b": c}, {"x": d, "y": d}, episodes=7, seed=3, backend=backend)
    assert backend.calls == [(7, 3, EVAL_ITERATION, True)] * 4
    assert np.array_equal(m.returns[0, 0], simulate(d, c, 7, seed=3, iteration=EVAL_ITERATION).returns[0])


# --- bounds.py: every term against numbers worked by hand (other m, delta, kl than test_bounds) --

def test_bound_terms_at_other_values():
    m, d, kl = 7, 0.03, 0.7
    assert bounds.lemma1_gap(kl, m, d) == pytest.approx(math.sqrt((0.7 + math.log(28 / 0.03)) / 13))
    assert bounds.lemma2_gap(kl, m, d) == pytest.approx(math.sqrt((0.7 + math.log(56 / 0.03)) / 13))
    assert bounds.lemma3_gap(m, d) == pytest.approx(math.sqrt(math.log(1 / 0.03) / 14))
    assert bounds.theorem1_gap(kl, m, d) == pytest.approx(
        2 * math.sqrt((0.7 + math.log(112 / 0.03)) / 13))
    assert bounds.lemma1_gap(0.0, 1, 0.5) == pytest.approx(math.sqrt(math.log(8.0)))
    assert bounds.inter_controller_weights(2, 3, 4) == 2 * 3 * 2 * 16
    assert bounds.inter_controller_weights(5, 1, 3) == 0  # one stratagem: no switches


def test_rescale_maps_the_return_bounds_to_the_unit_interval():
    assert bounds.rescale(-100.0, -100.0, 300.0) == 0.0
    assert bounds.rescale(300.0, -100.0, 300.0) == 1.0
    assert bounds.rescale(0.0, -100.0, 300.0) == pytest.approx(0.25)
    assert bounds.rescale(7.0, 2.0, 4.0) == pytest.approx(2.5)  # outside: not clipped
    for low, high in [(1.0, 1.0), (2.0, 1.0)]:
        with pytest.raises(ConfigError, match=r"low < high, got \["):
            bounds.rescale(0.0, low, high)


def test_min_weights_for_gap_is_the_first_m_that_reaches_the_gap():
    for gap, eps, delta in [(0.5, 0.0, 0.1), (0.3, 2.0, 0.05), (1.0, 0.5, 0.2), (0.9, 0.0, 0.5)]:
        m = bounds.min_weights_for_gap(gap, eps, delta)
        linear = next(k for k in range(1, 10**5) if bounds.theorem1_gap(eps, k, delta) <= gap)
        assert m == linear, (gap, eps, delta)
    assert bounds.min_weights_for_gap(100.0, 1.0, 0.1) == 1  # m = 1 already suffices
    # the search may double up to ``limit`` and no further
    need = bounds.min_weights_for_gap(0.9, 0.0, 0.5)
    hi = 1
    while hi < need:
        hi *= 2
    assert bounds.min_weights_for_gap(0.9, 0.0, 0.5, limit=hi) == need
    with pytest.raises(ConfigError, match="no m below"):
        bounds.min_weights_for_gap(0.9, 0.0, 0.5, limit=hi // 2)
    # "at most gap": a gap met exactly by some m gives that m, also when it is the limit
    for m in (1, 6, 37, 8):
        exact = bounds.theorem1_gap(0.5, m, 0.1)
        assert bounds.min_weights_for_gap(exact, 0.5, 0.1) == m
    assert bounds.min_weights_for_gap(bounds.theorem1_gap(0.5, 8, 0.1), 0.5, 0.1, limit=8) == 8
    for bad in (0.0, -0.1):
        with pytest.raises(ConfigError, match="gap must be positive"):
            bounds.min_weights_for_gap(bad, 0.0, 0.1)


def test_bad_bound_arguments_say_which():
    with pytest.raises(ConfigError, match=r"m \(number of training switching weights\) must be >= 1"):
        bounds.lemma3_gap(0, 0.1)
    with pytest.raises(ConfigError, match=r"delta must lie in \(0, 1\), got 1.5"):
        bounds.lemma1_gap(0.0, 3, 1.5)


# --- the return range of a tabular domain (rescaling for the bounds uses it) ---------------

@pytest.mark.parametrize("name, discount, horizon", [("dectiger", 0.9, 10), ("recycling", 1.0, 7),
                                                     ("broadcastChannel", 0.5, 3)])
def test_tabular_reward_range_counts_every_step(name, discount, horizon):
    model = load_problem(name)
    d = model.to_domain(horizon=horizon, discount=discount)
    steps = sum(discount**t for t in range(horizon))
    assert d.reward_range == pytest.approx((model.R.min() * steps, model.R.max() * steps))
    always = (np.zeros((2, 1), dtype=np.int64), np.zeros((2, 1, 2), dtype=np.int64),
              np.zeros(2, dtype=np.int64))
    returns = simulate(d, Controller(*always), 50, seed=1).returns
    assert d.reward_range[0] <= returns.min() and returns.max() <= d.reward_range[1]
