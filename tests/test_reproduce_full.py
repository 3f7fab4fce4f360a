"""The full reproduction: the domain's fitness and the paper's shapes (slow: several minutes
on 2 cores).

Run with ``make test-slow`` (or ``pytest -m slow``). The quick pipeline is
covered by the CLI tests; this one checks what the full run shows.
"""

from __future__ import annotations

import json

import pytest

from stratagem.evaluation import parse_markdown_table
from stratagem.experiments.paper import ReproduceConfig, reproduce

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """One full reproduction (default master seed 0), shared by the tests below."""
    run = tmp_path_factory.mktemp("full")
    return reproduce(ReproduceConfig(), run, progress=False), run


def test_switches_happen_while_the_game_is_open(full):
    result, _ = full
    assert result.fitness["switch_before_end_fraction"] >= 0.6, result.fitness


def test_knowing_the_opponents_tactic_is_worth_a_clear_lead(full):
    # DESIGN.md §7 (issue 9's thresholds): the two opponent-side ones
    fit = full[0].fitness
    assert fit["informed_minus_best_stratagem"] > 5 * fit["informed_minus_best_stratagem_se"], fit
    assert fit["switch_before_end_fraction"] >= 0.6, fit


def test_fusion_recovers_half_the_informed_lead(full):
    fit = full[0].fitness
    assert fit["fusion_gap_recovered"] >= 0.5, fit  # 0.60 [0.52, 0.68] at master seed 0


def test_observation_beats_its_blind_control(full):
    # the blind twin shares C1's G-DICE run and blind climb (tied throughout); blind_gap is
    # what C1's climb over the observation rows found: +25.9 ± 0.6 at master seed 0
    fit = full[0].fitness
    assert fit["blind_gap"] > 5 * fit["blind_gap_se"], fit
    assert all(fit["fit"].values()), fit["fit"]


def test_full_reproduction_reports_every_claim_with_its_interval(full):
    result, tmp_path = full
    rows, cols, mean, err = parse_markdown_table((tmp_path / "table2.md").read_text())
    assert rows == ["C1", "C2", "C3", "C4", "C(w)"]
    assert cols == ["E1", "E2", "E3", "E4", "E(u)"]
    # Table 2 has no two identical rows of stratagems any more
    assert len({tuple(r) for r in mean[:4]}) == 4
    stored = json.loads((tmp_path / "result.json").read_text())
    assert set(stored["checks"]) == set(stored["check_stats"])
    assert stored["fitness"]["episodes"] >= 5000
    for name, st in stored["check_stats"].items():
        assert "estimate" in st and "interval" in st, name
    report = result.report.read_text()
    assert "Which of the paper's result shapes held in this run" in report
    assert "481.2" in report and "385.8" in report  # the paper's Tables 2 and 3 beside ours
