"""The paper's result shapes on the full reproduction (slow: ~1.5 min on 2 cores).

Run with ``make test-slow`` (or ``pytest -m slow``). The quick pipeline is
covered by the CLI tests; this one checks what the full run shows.
"""

from __future__ import annotations

import pytest

from stratagem.evaluation import parse_markdown_table
from stratagem.experiments.paper import ReproduceConfig, reproduce

pytestmark = pytest.mark.slow


def test_full_reproduction_shows_the_papers_shapes_within_ten_minutes(tmp_path):
    result = reproduce(ReproduceConfig(), tmp_path, progress=False)
    assert result.seconds < 600
    rows, cols, mean, err = parse_markdown_table((tmp_path / "table2.md").read_text())
    assert rows == ["C1", "C2", "C3", "C4", "C(w)"]
    assert cols == ["E1", "E2", "E3", "E4", "E(u)"]
    # the shapes that held for every master seed tried (0, 1, 2), and C(w)'s lead on
    # E(u) (held for seeds 0 and 2); Table 3's C(w-hat) vs C(w) is within noise here
    # (paired differences of a few points, either sign, depending on the seed), so it
    # is reported, not asserted
    robust = [name for name in result.checks if not name.startswith("Table 3")]
    failed = [name for name in robust if not result.checks[name]]
    assert not failed, failed
    report = result.report.read_text()
    assert "Which of the paper's result shapes held in this run" in report
