"""``train`` / ``fuse`` / ``evaluate-matrix --domain MODULE:FACTORY``: your own simulator
through the ordinary commands (issue 13)."""

from __future__ import annotations

import hashlib
import json
import tomllib
from pathlib import Path

import pytest

from stratagem import cli
from stratagem.runs.pydomain import parse_args, parse_value

SIM = '''
import random
from stratagem.domains.python import python_domain

class Guess:
    """Two agents guess a biased coin; +1 per agent that guesses it, 6 steps."""

    def __init__(self, bias):
        self.bias = bias

    def reset(self, seed):
        self.rng = random.Random(seed)
        self.t = 0

    def step(self, actions):
        coin = int(self.rng.random() < self.bias)
        reward = sum(1.0 for a in actions.values() if a == coin)
        self.t += 1
        return {k: coin for k in ("a", "b")}, reward, self.t >= 6, 1

def make(bias=0.5, label="guess"):
    from functools import partial
    return python_domain(f"{label}-{bias}", partial(Guess, float(bias)), ("a", "b"),
                         (("tails", "heads"),) * 2, (("saw-tails", "saw-heads"),) * 2,
                         horizon=6)
'''
TINY = ("--nodes", "2", "--iterations", "2", "--samples", "6", "--elites", "2", "--episodes",
        "4", "--final-episodes", "20")


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def sim(tmp_path) -> str:
    path = tmp_path / "guess_sim.py"
    path.write_text(SIM)
    return f"{path}:make"


def train(capsys, tmp_path, sim, bias, *extra):
    out = tmp_path / f"t{bias}{'-'.join(extra)}".replace("/", "_")
    code, stdout, err = run_cli(capsys, "train", "--domain", sim, "--domain-arg", f"bias={bias}",
                                *TINY, "--out", out, "--json", *extra)
    assert code == 0, err
    return json.loads(stdout)


def test_domain_arg_values_are_typed_like_they_look():
    assert parse_value("3") == 3 and isinstance(parse_value("3"), int)
    assert parse_value("0.25") == 0.25 and parse_value("1e3") == 1000.0
    assert parse_value("true") is True and parse_value("False") is False
    assert parse_value("flee") == "flee" and parse_value("") == ""
    assert parse_args(["tactic=flee", "period=4", "a=b=c"]) == {"tactic": "flee", "period": 4,
                                                                 "a": "b=c"}
    for bad in ("novalue", "=3", "2x=1", "a-b=1"):
        with pytest.raises(ValueError, match="KEY=VALUE"):
            parse_args([bad])


def test_train_stores_the_factory_and_resumes_from_it(capsys, tmp_path, sim):
    out = train(capsys, tmp_path, sim, 0.8)
    assert out["domain"] == "guess-0.8" and out["opponent"] == "guess-0.8"
    assert out["name"] == "C[guess-0.8]" and out["team_size"] == 2 and out["horizon"] == 6
    assert list(out["compare"]) == ["random (20 controllers)"]  # no capture-the-flag teams
    cfg = tomllib.loads(Path(out["config_path"]).read_text())
    sha = hashlib.sha256(Path(sim.rpartition(":")[0]).read_bytes()).hexdigest()
    assert cfg["domain"] == {"name": sim, "args": {"bias": 0.8}, "sha256": sha}
    meta = json.loads(Path(out["controller_path"]).read_text())["meta"]
    assert meta["domain_spec"] == sim and meta["domain_args"] == {"bias": 0.8}
    assert meta["domain_sha256"] == sha
    assert meta["name"] == "C[guess-0.8]"
    # resume: the domain comes back from config.toml, nothing else given
    code, stdout, err = run_cli(capsys, "train", "--resume", out["run_dir"], "--iterations", "3",
                                "--json")
    assert code == 0, err
    again = json.loads(stdout)
    assert again["resumed"] and again["iterations"] == 3 and again["domain"] == "guess-0.8"
    code, _, err = run_cli(capsys, "train", "--resume", out["run_dir"], "--domain-arg",
                           "bias=0.3")
    assert code == 2 and "contradicts the run's stored" in err
    # evaluate CONTROLLER.json: the stored domain, the final re-scoring's stream
    code, stdout, err = run_cli(capsys, "evaluate", out["controller_path"], "--episodes", "20",
                                "--json")
    assert code == 0, err
    ev = json.loads(stdout)
    assert ev["domain"] == "guess-0.8" and ev["domain_args"] == {"bias": 0.8}
    assert ev["value_mc"] == again["value_mc"] and ev["stderr_mc"] == again["stderr_mc"]
    code, stdout, err = run_cli(capsys, "evaluate", out["controller_path"], "--domain-arg",
                                "bias=0.1", "--episodes", "20", "--json")
    assert code == 0, err
    assert json.loads(stdout)["domain"] == "guess-0.1"


@pytest.mark.slow  # over a second (docs/testing.md)
def test_pool_workers_give_the_numbers_of_one_worker(capsys, tmp_path, sim):
    one = train(capsys, tmp_path, sim, 0.7, "--backend", "pool", "--workers", "1")
    two = train(capsys, tmp_path, sim, 0.7, "--backend", "pool", "--workers", "2")
    local = train(capsys, tmp_path, sim, 0.7)
    assert one["workers"] == 1 and two["workers"] == 2
    for key in ("value_mc", "stderr_mc", "best_training_score", "compare"):
        assert one[key] == two[key] == local[key], key
    ctrl = [json.loads(Path(r["controller_path"]).read_text()) for r in (one, two)]
    assert ctrl[0]["agents"] == ctrl[1]["agents"]


@pytest.mark.slow  # over a second (docs/testing.md)
def test_fuse_and_matrix_over_the_factory(capsys, tmp_path, sim):
    low, high = train(capsys, tmp_path, sim, 0.1), train(capsys, tmp_path, sim, 0.9)
    paths = [low["controller_path"], high["controller_path"]]
    # the domain comes from the first stratagem's meta; --domain-arg changes it
    code, stdout, err = run_cli(capsys, "fuse", *paths, "--domain-arg", "bias=0.5",
                                "--iterations", "1", "--samples", "4", "--elites", "2",
                                "--episodes", "4", "--final-episodes", "10",
                                "--out", tmp_path / "fused", "--json")
    assert code == 0, err
    fused = json.loads(stdout)
    assert fused["opponent_switching"] == "known" and fused["weights_path"] is None
    assert fused["name"] == "C(w)" and fused["nodes"] == 4
    meta = json.loads(Path(fused["controller_path"]).read_text())["meta"]
    assert meta["domain_args"] == {"bias": 0.5} and meta["opponent"] == "guess-0.5"
    code, stdout, err = run_cli(capsys, "fuse", *paths, "--domain", sim, "--variant", "bias=0.2",
                                "--variant", "bias=0.8,label=g", "--iterations", "1",
                                "--samples", "4", "--elites", "2", "--out", tmp_path / "fused2",
                                "--json")
    assert code == 0, err
    assert json.loads(stdout)["opponent_switching"] == "sampled"
    code, stdout, err = run_cli(capsys, "evaluate-matrix", *paths, fused["controller_path"],
                                "--column", "bias=0.1", "--column", "bias=0.9",
                                "--episodes", "200", "--out", tmp_path / "m", "--json")
    assert code == 0, err
    m = json.loads(stdout)
    assert m["cols"] == ["bias=0.1", "bias=0.9"] and m["domain"] == "guess-0.1"
    assert m["rows"] == ["C[guess-0.1]", "C[guess-0.9]", "C(w)"]
    # each stratagem is best against the coin it was trained on
    assert m["mean"][0][0] > m["mean"][1][0] and m["mean"][1][1] > m["mean"][0][1]
    cfg = tomllib.loads((tmp_path / "m" / "config.toml").read_text())
    assert cfg["domain"]["columns"]["bias=0.9"] == {"bias": 0.9}


@pytest.mark.parametrize("argv, words", [
    (("train", "--domain", "{sim}", "--domain-arg", "novalue"), ("--domain-arg", "KEY=VALUE")),
    (("train", "--domain", "nosuch.py:make"), ("no file", "nosuch.py")),
    (("train", "--domain", "{sim}", "--opponent", "E1"), ("--opponent", "factory domain")),
    (("train", "--domain", "{sim}", "--domain-arg", "colour=red"), ("unexpected keyword",)),
    (("train", "--domain", "dectiger", "--opponent", "E1"), ("--opponent", "--domain dectiger",
                                                              "solve dectiger")),
    (("train", "--domain", "nosuchdomain"), ("not a registered domain", "dectiger", "ctf",
                                            "MODULE:FACTORY")),
    (("train", "--opponent", "E1", "--workers", "2"), ("--workers", "--backend pool")),
    (("evaluate", "dectiger"), ("evaluate needs FILE CONTROLLER.json", "dectiger")),
    (("evaluate", "{ctrl}", "--horizon", "3"), ("--horizon", "factory domain")),
    (("evaluate-matrix", "{ctrl}", "--domain", "ctf", "--column", "bias=1"), ("--column",)),
    (("evaluate-matrix", "{ctrl}", "--opponents", "E1"), ("--opponents", "factory domain")),
    (("fuse", "{ctrl}", "{ctrl}", "--variant", "bias=1", "--variant", "bias=2",
      "--opponent-switching", "known"), ("known", "sampled")),
])
def test_bad_input_exits_2_with_one_line(capsys, tmp_path, sim, argv, words):
    ctrl = tmp_path / "c.json"
    if "{ctrl}" in argv:
        ctrl = train(capsys, tmp_path, sim, 0.5)["controller_path"]
    argv = [a.replace("{sim}", sim).replace("{ctrl}", str(ctrl)) for a in argv]
    out = [] if argv[0] == "evaluate" else ["--out", tmp_path / "bad"]
    code, _, err = run_cli(capsys, *argv, *out)
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("stratagem: error: "), err
    for w in words:
        assert w in lines[0], err
    assert not (tmp_path / "bad").exists()
