"""Theorem 1 and Lemmas 1-3 against values worked by hand from the paper's equations."""

from __future__ import annotations

import math

import pytest

from stratagem import bounds
from stratagem.errors import ConfigError


def test_terms_match_the_equations():
    m, d = 10, 0.1
    assert bounds.lemma3_gap(m, d) == pytest.approx(math.sqrt(math.log(10) / 20))
    assert bounds.lemma1_gap(2.0, m, d) == pytest.approx(math.sqrt((2 + math.log(400)) / 19))
    assert bounds.lemma2_gap(2.0, m, d) == pytest.approx(math.sqrt((2 + math.log(800)) / 19))
    assert bounds.theorem1_gap(2.0, m, d) == pytest.approx(2 * math.sqrt((2 + math.log(1600)) / 19))


def test_theorem_gap_shrinks_with_more_training_weights():
    gaps = [bounds.theorem1_gap(1.0, m, 0.05) for m in (1, 10, 100, 1000)]
    assert all(a > b for a, b in zip(gaps, gaps[1:], strict=False))
    m = bounds.min_weights_for_gap(0.2, 1.0, 0.05)
    assert bounds.theorem1_gap(1.0, m, 0.05) <= 0.2 < bounds.theorem1_gap(1.0, m - 1, 0.05)


def test_weight_count_and_rescaling():
    assert bounds.inter_controller_weights(3, 4, 5) == 3 * 4 * 3 * 25
    assert bounds.rescale(0.0, -100.0, 100.0) == 0.5


@pytest.mark.parametrize("m, delta", [(0, 0.1), (5, 0.0), (5, 1.0), (2.5, 0.1)])
def test_bad_arguments_are_refused(m, delta):
    with pytest.raises(ConfigError):
        bounds.theorem1_gap(0.0, m, delta)
