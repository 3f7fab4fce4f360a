"""A controller trained through the Python API on a domain of the registry carries the
domain's recipe, so the commands run it without --domain (as they do a CLI run's)."""

from __future__ import annotations

import json
from pathlib import Path

import stratagem
from stratagem import cli, domains
from stratagem.gdice import GDiceConfig
from stratagem.training import train

ECHO = str(Path(__file__).parent / "echo_sim.py") + ":echo_domain"
TINY = GDiceConfig(n_nodes=2, iterations=2, n_samples=6, n_elites=2, n_episodes=3,
                   final_episodes=10, seed=1)


def test_make_gives_the_domain_its_recipe_and_a_trained_controller_carries_it(tmp_path):
    domain, recipe = domains.make(ECHO, horizon=3, scale=0.5)
    assert domain.recipe == recipe.to_doc()
    c = train(domain, TINY, polish=None).controller
    assert (c.meta["domain_spec"], c.meta["domain_args"]) == (recipe.name, {"horizon": 3,
                                                                           "scale": 0.5})
    assert c.meta["domain_sha256"] == recipe.sha256


def test_an_api_controller_is_evaluated_by_the_command_without_domain(tmp_path, capsys):
    domain, _ = domains.make(ECHO, horizon=3, scale=0.5)
    c = train(domain, TINY, polish=None).controller
    path = tmp_path / "c.json"
    stratagem.save_controller(path, c)
    code = cli.main(["evaluate", str(path), "--episodes", "5", "--json"])
    out, err = capsys.readouterr()
    assert code == cli.EXIT_OK, err
    got = json.loads(out)
    want = stratagem.evaluate(domain, c, episodes=5)
    assert got["value_mc"] == want.mean[0]
    assert got["domain_args"] == {"horizon": 3, "scale": 0.5}


def test_a_domain_built_by_hand_carries_no_recipe():
    from echo_sim import echo_domain

    c = train(echo_domain(horizon=3), TINY, polish=None).controller
    assert "domain_spec" not in c.meta
