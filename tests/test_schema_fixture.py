"""A run directory written before config.toml had a schema resumes to the numbers that an
uninterrupted run of the code that wrote it gave (tests/fixtures/schema1/README.md).

The black-box train fixture is where the version matters: its polish ran before racing
screening existed, and with today's default (racing) the same commands end elsewhere
(-2.92 against -196.56), so only a resume that fills ``[polish] race`` as it was repeats it.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from stratagem import cli

FIXTURES = Path(__file__).parent / "fixtures" / "schema1"


@pytest.mark.parametrize("command,run,reference", [("solve", "solve-2of4", "solve-4"),
                                                   ("train", "train-2of4", "train-4")])
def test_a_schema_1_run_resumes_to_its_uninterrupted_numbers(command, run, reference, tmp_path,
                                                             capsys):
    where = tmp_path / run
    shutil.copytree(FIXTURES / run, where)
    code = cli.main([command, "--resume", str(where), "--iterations", "4", "--threads", "1",
                     "--json"])
    out, err = capsys.readouterr()
    assert code == cli.EXIT_OK, err
    assert "schema 1" in err
    got, want = json.loads(out), json.loads((FIXTURES / f"{reference}.json").read_text())
    for key in ("value_mc", "stderr_mc", "best_training_score", "iterations"):
        assert got[key] == pytest.approx(want[key]), key
    assert got["polish"]["value_after"] == pytest.approx(want["polish_value_after"])
    assert got["polish"]["steps"] == want["polish_steps"]
    assert "schema = 2" in (where / "config.toml").read_text()
