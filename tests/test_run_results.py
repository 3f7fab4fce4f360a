"""Every flow returns a frozen result dataclass of its command (``stratagem.runs.results``):
typed fields that equal what result.json holds, the whole record by key, nothing writable."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import stratagem
from stratagem.runs import results
from stratagem.runs.fuse import fuse
from stratagem.runs.matrix import evaluate_matrix
from stratagem.runs.plot import plot
from stratagem.runs.replay import render
from stratagem.runs.tabular import evaluate, problems, solve
from stratagem.runs.train import train

TINY = dict(n_nodes=2, iterations=2, n_samples=4, n_elites=2, n_episodes=5, final_episodes=20,
            seed=3)


def _typed_fields_match_the_file(res: results.RunResult) -> dict:
    """Each typed field is its record value (converted), and the record is result.json."""
    stored = json.loads(Path(res["result_path"]).read_text()) if "result_path" in res else None
    for f in dataclasses.fields(res):
        if f.name == "record":
            continue
        value, raw = getattr(res, f.name), res[f.name]
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, np.array(raw))
            assert not value.flags.writeable, f.name
        elif isinstance(value, Path):
            assert value == Path(raw), f.name
        elif isinstance(value, tuple):
            assert list(value) == [type(v)(r) if isinstance(v, Path) else r
                                   for v, r in zip(value, raw, strict=True)], f.name
        else:
            assert value == raw, f.name
    if stored is not None:
        assert json.loads(json.dumps(res.to_dict())) == stored
    return stored


def _frozen(res: results.RunResult) -> None:
    name = next(f.name for f in dataclasses.fields(res) if f.name != "record")
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(res, name, None)
    with pytest.raises(TypeError):
        res.record["command"] = "changed"  # type: ignore[index]
    key = next((k for k, v in res.items() if isinstance(v, dict | list) and v), None)
    if key is not None:  # what was read is a copy
        got = res[key]
        if isinstance(got, dict):
            got["planted"] = 1
        else:
            got.append("planted")
        assert "planted" not in res[key]


def test_solve_and_evaluate_return_their_results(tmp_path):
    res = solve(stratagem.SolveSpec(problem="dectiger", discount=0.9, out=str(tmp_path / "s"),
                                    gdice=stratagem.GDiceConfig(**TINY)))
    assert type(res) is results.SolveRun and res.command == "solve"
    _typed_fields_match_the_file(res)
    _frozen(res)
    assert res.controller_path == tmp_path / "s" / "controller.json"
    assert res.value_exact is not None and res.upper_bound_mdp >= res.value_exact - 1e-9
    ev = evaluate({"problem": "dectiger", "controller": str(res.controller_path),
                   "episodes": 300})
    assert type(ev) is results.EvaluateRun and ev.episodes == 300
    _typed_fields_match_the_file(ev)
    assert ev.value_exact == pytest.approx(res.value_exact)


def test_problems_returns_its_result():
    res = problems()
    assert type(res) is results.ProblemsRun
    assert len(res.problems) == len(res["problems"]) > 5
    _frozen(res)


@pytest.mark.slow  # over a second (docs/testing.md)
def test_train_fuse_matrix_render_and_plot_return_their_results(tmp_path):
    gd = stratagem.GDiceConfig(**{**TINY, "n_episodes": 4, "final_episodes": 10})
    paths = []
    for opp in ("E1", "E4"):  # two stratagems, trained against different tactics
        res = train(stratagem.TrainSpec(opponent=opp, out=str(tmp_path / opp), compare=False,
                                        gdice=gd))
        assert type(res) is results.TrainRun and res.opponent == opp
        _typed_fields_match_the_file(res)
        _frozen(res)
        paths.append(str(res.controller_path))
    fused = fuse(stratagem.FuseSpec(stratagems=paths, opponent_switching="sampled",
                                    weights_samples=2, out=str(tmp_path / "f"), compare=False,
                                    gdice=stratagem.GDiceConfig(iterations=1, n_samples=4,
                                                                n_elites=2, n_episodes=4,
                                                                final_episodes=10)))
    assert type(fused) is results.FuseRun and fused.opponent_switching == "sampled"
    assert fused.stratagem_names == tuple(fused["stratagem_names"]) and len(paths) == 2
    _typed_fields_match_the_file(fused)
    m = evaluate_matrix(stratagem.MatrixSpec(controllers=[*paths, str(fused.controller_path)],
                                             opponents=["E1", "E2"], episodes=20,
                                             out=str(tmp_path / "m")))
    assert type(m) is results.MatrixRun and m.mean.shape == (3, 2) == m.stderr.shape
    assert m.cols == ("E1", "E2")
    _typed_fields_match_the_file(m)
    _frozen(m)
    r = render({"controller": paths[0], "opponent": "E2", "out": str(tmp_path / "r.png")})
    assert type(r) is results.RenderRun and r.path.is_file()
    assert r.outcome == r["outcome"] and r.outcome["steps"] >= 1
    p = plot({"run_dir": str(tmp_path / "E1")})
    assert type(p) is results.PlotRun and p.figures and all(f.is_file() for f in p.figures)


def test_a_record_missing_a_field_of_its_class_fails_by_name():
    with pytest.raises(KeyError, match="value_mc"):
        results.RunResult.of({"command": "evaluate", "stderr_mc": 1.0, "episodes": 3,
                              "value_exact": None, "controller_path": "c.json",
                              "seconds": 0.1})
    with pytest.raises(ValueError, match="no result class"):
        results.RunResult.of({"command": "dance"})


def test_every_command_of_the_cli_has_a_result_class():
    from stratagem import cli

    flows = {c.name for c in cli.COMMANDS}
    assert flows <= set(results._BY_COMMAND), flows - set(results._BY_COMMAND)
