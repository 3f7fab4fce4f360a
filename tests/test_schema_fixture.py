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
from stratagem.runs.schema import SCHEMA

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
    assert f"schema = {SCHEMA}" in (where / "config.toml").read_text()


def test_a_moved_shipped_problem_is_found_only_when_it_is_the_same_file(tmp_path, capsys):
    """The fixture's problem path (a checkout that is gone) is replaced by the shipped file
    only when the stored SHA-256 matches; another file is refused, naming the lost path."""
    where = tmp_path / "solve"
    shutil.copytree(FIXTURES / "solve-2of4", where)
    config = where / "config.toml"
    text = config.read_text()
    sha = text.split('sha256 = "')[1].split('"')[0]
    config.write_text(text.replace(sha, "0" * 64))
    code = cli.main(["solve", "--resume", str(where), "--iterations", "4", "--threads", "1",
                     "--json"])
    assert code == cli.EXIT_USAGE
    assert "is gone" in capsys.readouterr().err


@pytest.mark.slow  # over a second (docs/testing.md)
def test_a_reproduction_from_before_fusion_ran_as_a_flow_resumes_to_its_numbers(
        tmp_path, capsys, monkeypatch):
    """Its fusion seeds have checkpoints and no config.toml: seed 1 resumes as it began (the
    library's fusion), seed 0 runs through the fuse flow; the tables and every fitness
    number are those of the uninterrupted run (tests/fixtures/reproduce-before-flows).
    First a Ctrl-C inside that fuse flow: the flow names its own sub-run, reproduce
    reports its own resume command instead."""
    from stratagem import fusion
    from stratagem.experiments import paper  # bound to the real fusion before the patch

    assert paper.fuse is fusion.fuse
    fixture = Path(__file__).parent / "fixtures" / "reproduce-before-flows"
    where = tmp_path / "run"
    shutil.copytree(fixture / "run", where)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(fusion, "fuse", interrupted)
        code = cli.main(["reproduce", "--resume", str(where)])
    err = capsys.readouterr().err
    assert code == cli.EXIT_INTERRUPTED, err
    assert f"stratagem reproduce --resume {where}" in err and "fuse --resume" not in err
    code = cli.main(["reproduce", "--resume", str(where), "--json"])
    out, err = capsys.readouterr()
    assert code == cli.EXIT_OK, err
    for name in ("table2.csv", "table3_all.csv"):
        assert (where / name).read_text() == (fixture / name).read_text(), name
    got = json.loads((where / "result.json").read_text())
    want = json.loads((fixture / "reference.json").read_text())
    assert got["checks"] == want["checks"]
    assert got["fitness"] == want["fitness"] and got["theory"] == want["theory"]
    # the new seed is a fuse run directory, the resumed one stays as it was
    assert '[run]\ncommand = "fuse"' in (where / "fusion/sampled/seed0/config.toml").read_text()
    assert not (where / "fusion/sampled/seed1/config.toml").exists()


@pytest.mark.slow  # over a second (docs/testing.md)
def test_a_setting_added_at_schema_3_is_filled_for_older_runs_only(tmp_path, capsys):
    """``[train] blind`` came with schema 3: a schema-2 train run without it resumes seeing
    (and says so); a schema-3 one without it was edited and is refused."""
    tiny = ["--nodes", "2", "--samples", "6", "--elites", "2", "--episodes", "4",
            "--final-episodes", "20", "--threads", "1", "--no-compare", "--json"]
    run = tmp_path / "t"
    assert cli.main(["train", "--opponent", "E3", "--iterations", "1", "--out", str(run),
                     *tiny]) == cli.EXIT_OK
    capsys.readouterr()
    config = run / "config.toml"
    text = config.read_text()
    assert "blind = false" in text and f"schema = {SCHEMA}" in text
    without = "\n".join(ln for ln in text.splitlines() if not ln.startswith("blind")) + "\n"
    config.write_text(without)
    assert cli.main(["train", "--resume", str(run), "--iterations", "2", "--json"]) == 2
    assert "lacks the settings blind" in capsys.readouterr().err
    config.write_text(without.replace(f"schema = {SCHEMA}", "schema = 2"))
    assert cli.main(["train", "--resume", str(run), "--iterations", "2", "--json"]) == 0
    out, err = capsys.readouterr()
    assert "[train] blind = False" in err and json.loads(out)["iterations"] == 2
    assert "blind = false" in config.read_text()

