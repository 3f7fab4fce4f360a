"""The wording of what the commands print: no signed zero, counts in the right number."""

from __future__ import annotations

import pytest

from stratagem.cli import output


@pytest.mark.parametrize("x, text", [(0.0, "0.0000"), (-0.0, "0.0000"), (-1e-7, "0.0000"),
                                     (-0.00004, "0.0000"), (-0.5, "-0.5000"), (2.25, "2.2500"),
                                     (-3e6, "-3e+06"), (None, "n/a")])
def test_fmt_never_prints_a_signed_zero(x, text):
    assert output.fmt(x) == text


@pytest.mark.parametrize("z, text", [
    (0.0, "C1 level (within 0.05 s.e.)"), (-0.0, "C1 level (within 0.05 s.e.)"),
    (-0.04, "C1 level (within 0.05 s.e.)"), (0.049, "C1 level (within 0.05 s.e.)"),
    (2.1, "C1 ahead by 2.1 s.e."), (-0.4, "C1 behind by 0.4 s.e.")])
def test_versus_text(z, text):
    assert output.versus_text("C1", z) == text


def test_comparisons_of_equal_values_say_level(capsys):
    rows = {"random": {"mean": -5.0, "stderr": 0.0, "z": -0.0},
            "best stratagem": {"mean": 3.0, "stderr": 0.2, "z": -1.25}}
    output.print_comparisons("C(w)", rows)
    out = capsys.readouterr().out
    assert "-0.0" not in out
    assert "C(w) level" in out and "C(w) behind by 1.2 s.e." in out


@pytest.mark.parametrize("n, text", [(1, "1 seed"), (0, "0 seeds"), (3, "3 seeds")])
def test_count(n, text):
    assert output.count(n, "seed") == text


@pytest.mark.parametrize("x, spec, text", [(0.0, ".3f", "0.000"), (-0.0, ".3f", "0.000"),
                                           (-0.0004, ".3f", "0.000"), (0.0004, ".1f", "0.0"),
                                           (-0.25, ".3f", "-0.250"), (1.5, ".1f", "+1.5"),
                                           (-2e-9, ".4g", "-2e-09")])
def test_report_signed_numbers_have_no_signed_zero(x, spec, text):
    from stratagem.experiments.report import _sgn

    assert _sgn(x, spec) == text


def _optimised(**fields):
    return {"name": "C(w)", "value_mc": 1.5, "stderr_mc": 0.25, "run_dir": "runs/x",
            "controller_path": "runs/x/controller.json", "train_seconds": 2.0,
            "compare": {"random": {"mean": 1.5, "stderr": 0.2, "z": 0.0}}, **fields}


def test_train_and_fuse_summaries_count_in_the_right_number(capsys):
    from stratagem.cli import fuse, train

    train.show(_optimised(opponent="E1", nodes=1, iterations=1, final_episodes=1))
    fuse.show(_optimised(stratagem_names=["C1", "C4"], nodes=1, iterations=3,
                         weights_samples=1, final_episodes=200))
    out = capsys.readouterr().out
    assert "(1 node per agent, 1 G-DICE iteration, 2.0 s)" in out
    assert "value (1 fresh episode): 1.5000 ± 0.2500" in out
    assert "2 stratagems fused, 1 node per agent, 3 G-DICE iterations" in out
    assert "value on the 1 training weight (200 fresh episodes each)" in out
    assert "C(w) level" in out and "nodes per agent" not in out
