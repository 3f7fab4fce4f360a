"""The full reproduction: the game's fitness and the paper's shapes (its reproduction took
31 minutes on 2 cores at the default seed on today's game, 25 December 2026).

Run with ``make test-full`` (or ``pytest -m full``); ``make test`` leaves it out. The quick pipeline is
covered by the CLI tests; this one checks what the full run shows at the default
master seed, one test per fitness threshold of DESIGN.md §7 (version 3). A threshold
that this game and search do not yet reach at the default seed is marked ``xfail``
with the measured value (strict: the test fails the day it passes, so the mark
cannot outlive the shortfall); docs/ctf.md holds the table.
"""

from __future__ import annotations

import json
import math

import pytest

from stratagem.evaluation import parse_markdown_table
from stratagem.experiments.paper import ReproduceConfig, reproduce

pytestmark = [pytest.mark.slow, pytest.mark.full]


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """One full reproduction (default master seed 0), shared by the tests below."""
    run = tmp_path_factory.mktemp("full")
    return reproduce(ReproduceConfig(), run, progress=False), run


def _held(full, name: str) -> bool:
    fit = full[0].fitness
    matches = [k for k in fit["fit"] if k.startswith(name)]
    assert len(matches) == 1, (name, list(fit["fit"]))
    return fit["fit"][matches[0]]


def test_games_are_long_enough_to_answer_a_switch(full):
    fit = full[0].fitness
    assert fit["fastest_capture_steps"] >= 12 and fit["median_game_steps"] >= 20, fit
    assert _held(full, "median game")


def test_switches_happen_while_the_game_is_open(full):
    fit = full[0].fitness
    assert fit["own_tactic_switch_before_end_fraction"] >= 0.6, fit
    assert _held(full, "an opponent's own tactic changes")


def test_answering_a_switch_is_worth_points(full):
    fit = full[0].fitness
    est, se = fit["learned_answers_minus_start_only"], fit["learned_answers_minus_start_only_se"]
    assert est - 5 * se >= 25, (est, se)
    assert _held(full, "answering is worth points")


def test_looking_is_worth_points(full):
    fit = full[0].fitness
    assert fit["blind_gap"] > 5 * fit["blind_gap_se"], fit
    assert _held(full, "looking is worth points")


def test_every_stratagem_wins_its_own_game_and_loses_somewhere(full):
    fit = full[0].fitness
    assert fit["diagonal_positive"] and fit["all_lose"], (fit["diagonal"], fit["diagonal_se"])
    assert _held(full, "every C_j")


@pytest.mark.xfail(strict=True, reason=(
    "measured at master seed 0: detection minus placebo -0.001 ± 0.001 for C(w) (the "
    "learned-answers team, which knows the tactic, +0.029 ± 0.001: entering the matching "
    "stratagem is rarely the best answer; docs/ctf.md)"))
def test_fusion_detects_switches_better_than_a_placebo(full):
    fit = full[0].fitness
    est, se = fit["detection_minus_placebo"], fit["detection_minus_placebo_se"]
    assert est >= 0.10 and est > 5 * se, fit["detection_placebo"]
    assert _held(full, "fusion detects")


def test_fusions_lead_comes_from_switching(full):
    fit = full[0].fitness
    assert fit["cw_minus_no_switch"] > 5 * fit["cw_minus_no_switch_se"], fit
    assert _held(full, "fusion's lead comes from switching")


def test_fusion_recovers_half_the_learned_answers_lead(full):
    fit = full[0].fitness
    low = fit["fusion_learned_gap_recovered_interval"][0]
    assert low is not None and math.isfinite(low) and low >= 0.5, fit
    assert _held(full, "fusion recovers")


def test_the_detection_reference_detects(full):
    """The informed team that enters the new stratagem's start node at its next decision
    must pass the detection measure by far: what a detecting team looks like to it."""
    placebo = full[0].fitness["detection_placebo"]["informed, start-node answers"]
    assert placebo["difference"] > 0.3 and placebo["difference"] > 10 * placebo["se"], placebo


def test_full_reproduction_reports_every_claim_with_its_interval(full):
    result, tmp_path = full
    rows, cols, mean, err = parse_markdown_table((tmp_path / "table2.md").read_text())
    assert rows == ["C1", "C2", "C3", "C4", "C(w)"]
    assert cols == ["E1", "E2", "E3", "E4", "E(u)"]
    # Table 2 has no two identical rows of stratagems
    assert len({tuple(r) for r in mean[:4]}) == 4
    stored = json.loads((tmp_path / "result.json").read_text())
    assert set(stored["checks"]) == set(stored["check_stats"])
    assert stored["fitness"]["episodes"] >= 20000
    for key in ("learned_answers_minus_start_only", "blind_gap", "detection_minus_placebo",
                "cw_minus_no_switch"):
        assert stored["fitness"][f"{key}_se"] is not None, key
    for name, st in stored["check_stats"].items():
        assert "estimate" in st and "interval" in st, name
    report = result.report.read_text()
    assert "Which of the paper's result shapes held in this run" in report
    assert "### Detection against a placebo" in report
    assert "481.2" in report and "385.8" in report  # the paper's Tables 2 and 3 beside ours
