"""Every G-DICE setting reaches the run, whichever way it is given.

Generated over the fields of ``GDiceConfig``: each one set to a value other than its
default through the Python API (``SolveSpec(gdice=GDiceConfig(...))``) and through the
command line gives the same ``config.toml`` and the same numbers; a field that a command's
spec neither takes nor declares as set by its flow fails here, so a new field cannot be
dropped silently.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import fields, replace

import pytest

import stratagem
from stratagem import cli
from stratagem.gdice import GDiceConfig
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


def _flag(name: str, value) -> list[str]:
    f = next(f for f in fields(GDiceConfig) if f.name == name)
    label = specs.option_label(f)
    if isinstance(value, bool):
        return [label] if label.startswith("--no-") != value else []
    return [label, str(value)]


def _argv(config: GDiceConfig) -> list[str]:
    argv = []
    for f in fields(GDiceConfig):
        argv += _flag(f.name, getattr(config, f.name))
    return argv


def test_every_gdice_field_has_a_command_line_form_and_a_test_value():
    names = {f.name for f in fields(GDiceConfig)}
    assert set(specs.GDICE_OPTIONS) == names, "GDICE_OPTIONS must cover every GDiceConfig field"
    assert set(OTHER) == names, "give each new GDiceConfig field a non-default value in OTHER"
    for name, change in OTHER.items():
        assert getattr(replace(BASE, **change), name) != getattr(BASE, name), name


@pytest.mark.parametrize("spec", [specs.SolveSpec, specs.TrainSpec, specs.FuseSpec],
                         ids=lambda c: c.__name__)
def test_each_command_takes_every_gdice_field_or_says_its_flow_sets_it(spec):
    taken, fixed = set(spec.GDICE), set(getattr(spec, "GDICE_FIXED", {}))
    assert not taken & fixed
    assert taken | fixed == {f.name for f in fields(GDiceConfig)}


def test_a_setting_the_flow_fixes_is_refused_not_dropped():
    from stratagem.errors import ConfigError
    from stratagem.runs.tabular import as_given

    with pytest.raises(ConfigError, match="learn_start"):
        as_given(specs.FuseSpec(gdice=GDiceConfig(learn_start=True)))
    given = as_given(specs.TrainSpec(gdice=GDiceConfig(restart=False, stall_iterations=3)))
    assert (given["restart"], given["stall_iterations"]) == (False, 3)


def _solve_cli(tmp_path, config: GDiceConfig, capsys) -> tuple[dict, dict]:
    out = tmp_path / "cli"
    code = cli.main(["solve", "dectiger", "--discount", "0.9", *_argv(config), "--out", str(out),
                     "--json", "--no-polish"])
    text, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(text), tomllib.loads((out / "config.toml").read_text())


def _solve_api(tmp_path, config: GDiceConfig) -> tuple[dict, dict]:
    out = tmp_path / "api"
    result = stratagem.run_solve(stratagem.SolveSpec(problem="dectiger", discount=0.9,
                                                     polish=False, out=str(out), gdice=config))
    return result, tomllib.loads((out / "config.toml").read_text())


@pytest.mark.parametrize("name", sorted(OTHER))
def test_a_gdice_field_set_through_the_api_or_the_cli_gives_the_same_run(name, tmp_path, capsys):
    config = replace(BASE, **OTHER[name])
    from_cli, toml_cli = _solve_cli(tmp_path, config, capsys)
    from_api, toml_api = _solve_api(tmp_path, config)
    assert toml_cli["gdice"] == toml_api["gdice"]
    assert toml_cli["gdice"][name] == getattr(config, name)  # stored as given, not the default
    assert {k: v for k, v in toml_cli["solve"].items()} == toml_api["solve"]
    for key in ("value_mc", "best_training_score", "iterations"):
        assert from_api[key] == pytest.approx(from_cli[key]), key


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
