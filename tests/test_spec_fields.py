"""Every nested setting (G-DICE, polish) reaches the run, whichever way it is given.

Generated over the fields of ``GDiceConfig`` and ``PolishConfig``: each one set to a value
other than its default through the Python API (``SolveSpec(gdice=GDiceConfig(...),
polish_config=PolishConfig(...))``) and through the command line gives the same
``config.toml`` and the same numbers; a field that a command's spec neither takes nor
declares as set by its flow fails here, so a new field cannot be dropped silently.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, fields, replace

import pytest

import stratagem
from stratagem import cli
from stratagem.gdice import GDiceConfig
from stratagem.polish import PolishConfig
from stratagem.runs import specs

BASE = GDiceConfig(n_nodes=2, iterations=3, n_samples=6, n_elites=2, n_episodes=5,
                   final_episodes=20, seed=3)

# One value other than BASE's for each field (with what it needs beside it). A new field
# of GDiceConfig must be added here, or every test below fails on it.
OTHER = {
    "n_nodes": dict(n_nodes=3),
    "iterations": dict(iterations=4),
    "n_samples": dict(n_samples=7),
    "n_elites": dict(n_elites=3),
    "alpha": dict(alpha=0.35),
    "n_episodes": dict(n_episodes=6),
    "final_episodes": dict(final_episodes=21),
    "seed": dict(seed=4),
    "entropy_floor": dict(entropy_floor=0.05),
    "crn": dict(crn=True),
    "learn_start": dict(learn_start=True),
    "restart": dict(restart=False),
    "collapse_entropy": dict(collapse_entropy=0.99, stall_iterations=1),
    "stall_iterations": dict(stall_iterations=1, collapse_entropy=0.99),
    "restart_width": dict(restart_width=0.5, collapse_entropy=0.99, stall_iterations=1),
    "update": dict(update="read"),
    "tied_iterations": dict(tied_iterations=2),
    "share_rows": dict(share_rows=2.0, update="read"),
}


POLISH_BASE = PolishConfig(restarts=2, max_evaluations=200)
POLISH_OTHER = {
    "restarts": dict(restarts=3),
    "kick": dict(kick=2),
    "max_evaluations": dict(max_evaluations=150),
    "max_work": dict(max_work=1e5),
    "rel_tol": dict(rel_tol=1e-6),
    "episodes": dict(episodes=50),
    "confirm_episodes": dict(confirm_episodes=300),
    "confirm_ratio": dict(confirm_ratio=3),
    "mc_share": dict(mc_share=0.5),
    "z": dict(z=2.5),
    "candidates": dict(candidates=2),
    "sideways": dict(sideways=1),
    "pair_limit": dict(pair_limit=10),
    "insert_limit": dict(insert_limit=0),
    "node_moves": dict(node_moves=True),
    "race": dict(race=False),
    "race_first": dict(race_first=4),
    "race_keep": dict(race_keep=0.5),
}


def _argv(cls: type, objects: dict) -> list[str]:
    """The command line that sets every nested field of ``cls`` to its value in ``objects``."""
    argv = []
    for f in specs.nested_fields(cls):
        value = getattr(objects[f.metadata["nested"]], f.metadata["field"])
        label = specs.option_label(f)
        if isinstance(value, bool):
            argv += [label] if label.startswith("--no-") != value else []
        else:
            argv += [label, str(value)]
    return argv


@pytest.mark.parametrize("cls,options,other,base", [
    (GDiceConfig, specs.GDICE_OPTIONS, OTHER, BASE),
    (PolishConfig, specs.POLISH_OPTIONS, POLISH_OTHER, POLISH_BASE)], ids=["gdice", "polish"])
def test_every_nested_field_has_a_command_line_form_and_a_test_value(cls, options, other, base):
    names = {f.name for f in fields(cls)}
    assert set(options) == names, f"the options table must cover every {cls.__name__} field"
    fixed = set(specs.Polished.POLISH_FIXED) if cls is PolishConfig else set()
    assert set(other) | fixed == names, f"give each new {cls.__name__} field a test value here"
    for name, change in other.items():
        assert getattr(replace(base, **change), name) != getattr(base, name), name


def test_an_options_table_names_every_field_once_in_field_order():
    @dataclass(frozen=True)
    class Small:
        count: int = 1
        on: bool = False
        share: float = 0.5

    table = specs.options(Small, share="share:S", flag="on", positive_int="count")
    assert list(table.items()) == [("count", ("positive_int", "N")), ("on", (None, None)),
                                   ("share", ("share", "S"))]
    with pytest.raises(TypeError, match=r"missing \['share'\]"):  # a field left unwired
        specs.options(Small, flag="on", positive_int="count")
    with pytest.raises(TypeError, match=r"unknown \['size'\]"):
        specs.options(Small, share="share", flag="on", positive_int="count size")
    with pytest.raises(TypeError, match="Small.count is given two parsers"):
        specs.options(Small, share="share count", flag="on", positive_int="count")


@pytest.mark.parametrize("spec", [specs.SolveSpec, specs.TrainSpec, specs.FuseSpec],
                         ids=lambda c: c.__name__)
def test_each_command_takes_every_nested_field_or_says_its_flow_sets_it(spec):
    for nest, taken in specs.nested(spec):
        fixed = set(specs.fixed(spec, nest))
        assert not set(taken) & fixed
        assert set(taken) | fixed == {f.name for f in fields(nest.cls)}
    assert [n.attr for n, _ in specs.nested(spec)] == (
        ["gdice"] + (["polish_config"] if issubclass(spec, specs.Polished) else []))


def test_a_setting_the_flow_fixes_is_refused_not_dropped():
    from stratagem.errors import ConfigError
    from stratagem.runs.tabular import as_given

    with pytest.raises(ConfigError, match="learn_start"):
        as_given(specs.FuseSpec(gdice=GDiceConfig(learn_start=True)))
    with pytest.raises(ConfigError, match="polish_config sets seed"):
        as_given(specs.TrainSpec(polish_config=PolishConfig(seed=9)))
    given = as_given(specs.TrainSpec(gdice=GDiceConfig(restart=False, stall_iterations=3)))
    assert (given["restart"], given["stall_iterations"]) == (False, 3)


def _solve_cli(tmp_path, config: GDiceConfig, pconfig: PolishConfig, capsys):
    out = tmp_path / "cli"
    argv = _argv(specs.SolveSpec, {"gdice": config, "polish_config": pconfig})
    code = cli.main(["solve", "dectiger", "--discount", "0.9", *argv, "--out", str(out),
                     "--json"])
    text, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(text), tomllib.loads((out / "config.toml").read_text())


def _solve_api(tmp_path, config: GDiceConfig, pconfig: PolishConfig):
    out = tmp_path / "api"
    result = stratagem.run_solve(stratagem.SolveSpec(problem="dectiger", discount=0.9,
                                                     out=str(out), gdice=config,
                                                     polish_config=pconfig))
    return result, tomllib.loads((out / "config.toml").read_text())


CASES = [("gdice", n) for n in sorted(OTHER)] + [("polish", n) for n in sorted(POLISH_OTHER)]


@pytest.mark.parametrize("table,name", CASES, ids=[f"{t}.{n}" for t, n in CASES])
def test_a_nested_field_set_through_the_api_or_the_cli_gives_the_same_run(table, name, tmp_path,
                                                                          capsys):
    config, pconfig = BASE, POLISH_BASE
    if table == "gdice":
        config = replace(BASE, **OTHER[name])
    else:
        pconfig = replace(POLISH_BASE, **POLISH_OTHER[name])
    from_cli, toml_cli = _solve_cli(tmp_path, config, pconfig, capsys)
    from_api, toml_api = _solve_api(tmp_path, config, pconfig)
    for section in ("gdice", "polish", "solve"):
        assert toml_cli[section] == toml_api[section], section
    assert toml_cli[table][name] == getattr(config if table == "gdice" else pconfig, name)
    for key in ("value_mc", "best_training_score", "iterations"):
        assert from_api[key] == pytest.approx(from_cli[key]), key
    assert from_api["polish"]["config"] == from_cli["polish"]["config"]
    if table == "polish":  # and the polish ran with it (solve's exact polish changes none)
        assert from_cli["polish"]["config"][name] == getattr(pconfig, name)


def test_the_fusion_defaults_are_one_object_for_the_cli_the_api_and_reproduce():
    import inspect

    from stratagem import fusion
    from stratagem.adversary import DEFAULT_STAY
    from stratagem.experiments.paper import ReproduceConfig

    default = fusion.DEFAULT_SWITCH_PRIOR
    assert specs.defaults(specs.FuseSpec)["switch_prior"] == default
    assert inspect.signature(fusion.fuse).parameters["switch_prior"].default == default
    assert inspect.signature(fusion.fusion_prior).parameters["switch_prior"].default == default
    assert ReproduceConfig().switch_prior == default
    assert ReproduceConfig().stay == DEFAULT_STAY
    helptext = specs.field_docs(specs.FuseSpec)["stay"]
    assert f"else {DEFAULT_STAY:g})" in helptext
