"""The domain registry (``stratagem.domains.make`` / ``register`` / ``registered``): every
shipped domain by name, a user's factory by name through the API and the CLI, and the
recipe that rebuilds each one."""

from __future__ import annotations

import json
import random
import tomllib
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from stratagem import cli, domains
from stratagem.domains.dpomdp import builtin_problems, load_dpomdp, problem_path
from stratagem.domains.python import python_domain
from stratagem.domains.registry import Recipe
from stratagem.engine.domain import Domain
from stratagem.errors import ConfigError

TINY = ("--nodes", "2", "--iterations", "2", "--samples", "6", "--elites", "2", "--episodes",
        "4", "--final-episodes", "20")


class Coin:
    """Two agents guess a biased coin; +1 per agent that guesses it, 6 steps."""

    def __init__(self, bias: float):
        self.bias = bias

    def reset(self, seed):
        self.rng, self.t = random.Random(seed), 0

    def step(self, actions):
        coin = int(self.rng.random() < self.bias)
        self.t += 1
        return {k: coin for k in ("a", "b")}, sum(float(a == coin) for a in actions.values()), \
            self.t >= 6, 1


def make_coin(bias: float = 0.5) -> Domain:
    """The coin game with that bias (a module-level factory: worker processes import it)."""
    return python_domain(f"coin-{bias}", partial(Coin, float(bias)), ("a", "b"),
                         (("tails", "heads"),) * 2, (("saw-tails", "saw-heads"),) * 2, horizon=6)


@pytest.fixture
def coin():
    domains.register("coin", make_coin, overwrite=True)
    yield "coin"
    domains.unregister("coin")


def same_domain(a: Domain, b: Domain) -> bool:
    """Equal fields, the parameter arrays compared by value (a Python domain's factory by
    what it builds)."""
    def equal(x, y) -> bool:
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            return np.array_equal(np.asarray(x), np.asarray(y))
        if isinstance(x, tuple | list) and isinstance(y, tuple | list):
            return len(x) == len(y) and all(equal(p, q) for p, q in zip(x, y, strict=True))
        if isinstance(x, partial) and isinstance(y, partial):
            return x.func is y.func and x.args == y.args and x.keywords == y.keywords
        return x == y

    return all(equal(getattr(a, f), getattr(b, f)) for f in (
        "name", "module", "params", "agent_names", "action_names", "obs_names", "horizon",
        "discount", "snapshot_size", "reward_range"))


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_registered_lists_ctf_every_shipped_problem_and_the_users(coin):
    names = domains.registered()
    assert names[0] == "ctf" and "coin" in names
    assert set(builtin_problems()) <= set(names)


@pytest.mark.parametrize("name", builtin_problems())
def test_make_builds_every_shipped_problem_and_its_recipe_rebuilds_it(name):
    domain, recipe = domains.make(name, horizon=7, validate=False)
    model = load_dpomdp(problem_path(name), validate=False)
    assert same_domain(domain, model.to_domain(7))
    assert recipe.name == name and recipe.args == {"horizon": 7, "validate": False}
    assert len(recipe.sha256) == 64
    assert same_domain(domains.make(recipe)[0], domain)
    assert same_domain(domains.make(recipe.name, **recipe.args)[0], domain)
    assert domains.make(name.upper(), horizon=7, validate=False)[1].name == name


def test_make_builds_capture_the_flag_and_its_recipe_rebuilds_it():
    from stratagem.domains import ctf
    from stratagem.domains.ctf.configfile import load_domain_config

    domain, recipe = domains.make("ctf", opponent="E2", horizon=40)
    assert same_domain(domain, ctf.make_domain(ctf.CTFConfig(horizon=40), "E2"))
    assert recipe == Recipe("ctf", {"opponent": "E2", "horizon": 40})
    assert same_domain(domains.make(recipe)[0], domain)
    # a config file: its hash in the recipe; a stored game (a [domain] table) the same game
    v2, v2_recipe = domains.make("ctf", config="ctf-v2", opponent="E1")
    assert len(v2_recipe.sha256) == 64 and v2.n_obs == 64
    game = load_domain_config("ctf-v2").to_doc()
    again, game_recipe = domains.make("ctf", game=game, opponent="E1")
    assert same_domain(again, v2) and same_domain(domains.make(game_recipe)[0], v2)
    # the recipe is a table config.toml holds
    import tomli_w

    doc = tomllib.loads(tomli_w.dumps({"domain": game_recipe.to_doc()}))["domain"]
    assert same_domain(domains.make(Recipe.from_doc(doc, "here"))[0], v2)


def test_a_registered_factory_trains_and_evaluates_through_the_api(coin):
    import stratagem

    domain, recipe = domains.make(coin, bias=0.9)
    assert domain.name == "coin-0.9" and recipe == Recipe("coin", {"bias": 0.9})
    assert domain.info["recipe"] == (f"{__name__}:make_coin", {"bias": 0.9})
    result = stratagem.train(domain, stratagem.GDiceConfig(n_nodes=2, iterations=3, n_samples=8,
                                                           n_elites=2, n_episodes=8))
    score = stratagem.evaluate(domains.make(recipe)[0], result.controller, episodes=200)
    assert score.mean[0] > 1.2  # guessing heads on a 0.9 coin: 2 x 0.9 x 6 steps at best


@pytest.mark.slow  # over a second (docs/testing.md)
def test_a_registered_factory_trains_and_evaluates_through_the_cli(capsys, tmp_path, coin):
    runs = {}
    for how in (("--backend", "pool", "--workers", "2"), ()):
        out = tmp_path / f"run{len(runs)}"
        code, stdout, err = run_cli(capsys, "train", "--domain", coin, "--domain-arg", "bias=0.8",
                                    *TINY, *how, "--out", out, "--json")
        assert code == 0, err
        runs[how] = json.loads(stdout)
    pooled, local = runs.values()
    assert pooled["value_mc"] == local["value_mc"]  # workers rebuilt it by its import spec
    assert local["domain"] == "coin-0.8" and local["domain_spec"] == "coin"
    cfg = tomllib.loads(Path(local["config_path"]).read_text())
    assert cfg["domain"] == {"name": "coin", "args": {"bias": 0.8}}
    code, stdout, err = run_cli(capsys, "evaluate", local["controller_path"], "--episodes", "20",
                                "--json")
    assert code == 0, err
    assert json.loads(stdout)["value_mc"] == local["value_mc"]
    code, stdout, err = run_cli(capsys, "train", "--resume", local["run_dir"], "--iterations",
                                "3", "--json")
    assert code == 0, err
    assert json.loads(stdout)["domain"] == "coin-0.8"
    domains.unregister(coin)  # a name nobody registered in this process
    code, _, err = run_cli(capsys, "evaluate", local["controller_path"], "--json")
    assert code == 2 and "--domain coin: not a registered domain" in err


def test_a_tabular_problem_trains_by_name(capsys, tmp_path):
    code, stdout, err = run_cli(capsys, "train", "--domain", "dectiger", "--domain-arg",
                                "horizon=4", *TINY, "--out", tmp_path / "t", "--json")
    assert code == 0, err
    out = json.loads(stdout)
    assert out["domain"] == "dectiger" and out["horizon"] == 4 and out["team_size"] == 2
    meta = json.loads(Path(out["controller_path"]).read_text())["meta"]
    assert meta["domain_spec"] == "dectiger" and len(meta["domain_sha256"]) == 64


def test_register_refuses_names_it_cannot_keep_apart(coin):
    for bad in ("", " x", "a:b", "sim.py", "x.dpomdp", "ctf", "dectiger", 3):
        with pytest.raises(ConfigError, match="register"):
            domains.register(bad, make_coin)
    with pytest.raises(ConfigError, match="registered already"):
        domains.register(coin, lambda: None)
    domains.register(coin, make_coin)  # the same factory again: nothing changes
    with pytest.raises(ConfigError, match="callable"):
        domains.register("other", 3)


def test_arguments_a_recipe_cannot_store_are_refused(coin):
    for bad in (float("nan"), float("inf"), np.int64(1), object(), [1, float("-inf")]):
        with pytest.raises(ConfigError, match="argument bias"):
            domains.make(coin, bias=bad)
    with pytest.raises(ConfigError, match="not a registered domain"):
        domains.make("no-such-domain")


def test_a_recipe_whose_file_changed_is_refused(tmp_path):
    sim = tmp_path / "sim.py"
    sim.write_text(f"from {__name__} import make_coin as make\n")
    domain, recipe = domains.make(f"{sim}:make", bias=0.3)
    assert recipe.name == f"{sim.resolve()}:make" and len(recipe.sha256) == 64
    assert same_domain(domains.make(recipe)[0], domain)
    sim.write_text(f"from {__name__} import make_coin as make\n# edited\n")
    with pytest.raises(ConfigError, match="changed since"):
        domains.make(recipe)


def test_every_domain_meets_the_contract_when_built():
    good = dict(name="x", factory=Coin, agent_names=("a", "b"),
                action_names=(("m",),) * 2, obs_names=(("o",),) * 2, horizon=6)
    assert python_domain(**good | {"horizon": 6.0}).horizon == 6
    with pytest.raises(ConfigError, match="agent names must differ; 'a' named more than once"):
        python_domain(**good | {"agent_names": ("a", "a")})
    for horizon in (2.5, float("nan"), "6", True):
        with pytest.raises(ConfigError, match="horizon must be a whole number"):
            python_domain(**good | {"horizon": horizon})
    with pytest.raises(ConfigError, match="discount must lie in"):
        python_domain(**good | {"discount": 1.5})


def test_a_dpomdp_file_is_a_name_too(tmp_path, monkeypatch):
    (tmp_path / "tiger.dpomdp").write_bytes(problem_path("dectiger").read_bytes())
    monkeypatch.chdir(tmp_path)
    domain, recipe = domains.make("tiger.dpomdp", horizon=5)
    assert recipe.name == str((tmp_path / "tiger.dpomdp").resolve())
    assert recipe.sha256 == domains.make("dectiger", horizon=5)[1].sha256
    assert same_domain(domains.make(recipe)[0], domain) and domain.horizon == 5
