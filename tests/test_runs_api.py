"""The run layer is what the CLI runs: the Python API's ``run_*`` with a spec gives the
numbers the command gives for the same settings."""

from __future__ import annotations

import json

import pytest

import stratagem
from stratagem import cli

TINY = dict(n_nodes=2, iterations=2, n_samples=4, n_elites=2, n_episodes=5, final_episodes=20,
            seed=3)


def test_api_solve_gives_the_cli_numbers(tmp_path, capsys):
    code = cli.main(["solve", "dectiger", "--nodes", "2", "--iterations", "2", "--samples", "4",
                     "--elites", "2", "--episodes", "5", "--final-episodes", "20", "--seed",
                     "3", "--discount", "0.9", "--out", str(tmp_path / "cli"), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    from_cli = json.loads(out)
    spec = stratagem.SolveSpec(problem="dectiger", discount=0.9, out=str(tmp_path / "api"),
                               gdice=stratagem.GDiceConfig(**TINY))
    from_api = stratagem.run_solve(spec)
    for key in ("value_mc", "stderr_mc", "best_training_score", "value_exact", "iterations"):
        assert from_api[key] == pytest.approx(from_cli[key]), key
    stored = json.loads((tmp_path / "api" / "result.json").read_text())
    assert stored["value_mc"] == pytest.approx(from_api["value_mc"])


def test_a_spec_declares_each_option_once():
    from dataclasses import fields

    from stratagem.runs.specs import GDICE_OPTIONS, TrainSpec, stored_fields

    names = [f.name for f in fields(TrainSpec)]
    assert len(names) == len(set(names))
    assert not set(names) & set(GDICE_OPTIONS)  # G-DICE settings are GDiceConfig's, not mirrored
    assert stored_fields(TrainSpec)["n_samples"] == ("gdice", "n_samples", "--samples")
