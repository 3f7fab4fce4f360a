"""``solve`` / ``train`` run polish after G-DICE by default (issue 10); ``--no-polish`` is
G-DICE alone; ``solve`` records and prints the fully observable MDP's value as a bound."""

from __future__ import annotations

import json
import tomllib

import pytest

from stratagem import cli


def _solve(capsys, tmp_path, *extra: str) -> dict:
    code = cli.main(["solve", "dectiger_skewed", "--nodes", "2", "--discount", "0.9",
                     "--iterations", "20", "--out", str(tmp_path), "--json", *extra])
    out = capsys.readouterr().out
    assert code == cli.EXIT_OK
    return json.loads(out)


def test_default_solve_polishes_to_the_two_node_optimum(capsys, tmp_path):
    out = _solve(capsys, tmp_path / "on")
    # -12 is the best 2-node joint controller (enumerated in test_polish); G-DICE alone
    # settles on always-listen (-20) here.
    assert out["value_exact"] == pytest.approx(-12.0, abs=1e-2)
    p = out["polish"]
    assert p["value_after"] >= p["value_before"] - 1e-9
    assert p["value_after"] == pytest.approx(out["value_exact"], rel=1e-6)
    assert out["value_exact"] <= out["upper_bound_mdp"] + 1e-9
    assert out["value_exact_infinite"] <= out["upper_bound_mdp_infinite"] + 1e-9
    stored = tomllib.loads((tmp_path / "on" / "config.toml").read_text())
    assert stored["solve"]["polish"] is True


def test_no_polish_is_gdice_alone_and_is_stored(capsys, tmp_path):
    off = _solve(capsys, tmp_path / "off", "--no-polish")
    assert off["polish"] is None
    assert off["value_exact"] == pytest.approx(-20.0, abs=1e-2)
    stored = tomllib.loads((tmp_path / "off" / "config.toml").read_text())
    assert stored["solve"]["polish"] is False
    # a resume must not silently switch polish on
    code = cli.main(["solve", "--resume", str(tmp_path / "off"), "--iterations", "21", "--json"])
    assert code == cli.EXIT_OK
    assert json.loads(capsys.readouterr().out)["polish"] is None


def test_text_output_shows_polish_and_the_bound(capsys, tmp_path):
    code = cli.main(["solve", "dectiger_skewed", "--nodes", "1", "--discount", "0.9",
                     "--iterations", "5", "--out", str(tmp_path / "t"), "--quiet"])
    text = capsys.readouterr().out
    assert code == cli.EXIT_OK
    assert "polish: " in text and "upper bound, fully observable MDP: 199.99" in text
