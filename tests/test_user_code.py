"""A user's simulator code on the command line (``--domain FILE.py:FACTORY``, ``--domain-arg``):
whatever it does wrong is reported as the user's (exit 2, the file and line), its prints
stay off the ``--json`` stdout, its arguments are checked when parsed, and a file is the
file given even when its name is an installed module's."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from stratagem import cli
from stratagem.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
TINY = ("--nodes", "2", "--iterations", "1", "--samples", "4", "--elites", "2", "--episodes",
        "3", "--final-episodes", "6")

SIM = '''
import random
from functools import partial
from stratagem.domains.python import python_domain

class Guess:
    def __init__(self, bias, chatty):
        self.bias, self.chatty = bias, chatty
    def reset(self, seed):
        self.rng, self.t = random.Random(seed), 0
        if self.chatty:
            print("reset says hello")
    def step(self, actions):
        coin = int(self.rng.random() < self.bias)
        self.t += 1
        if self.chatty:
            print("step says hello")
        return {k: coin for k in AGENTS}, float(coin), self.t >= 4, 1

AGENTS = ("a", "b")

def make(bias=0.5, horizon=4, chatty=False, agents=AGENTS, label=__name__):
    if chatty:
        print("factory says hello")
    return python_domain(label, partial(Guess, float(bias), chatty), tuple(agents),
                         (("t", "h"),) * len(agents), (("st", "sh"),) * len(agents),
                         horizon=horizon)
'''


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def refused(capsys, tmp_path, *argv) -> str:
    """Run ``train`` with ``argv``; it must exit 2 with one line, no traceback, no run dir."""
    code, _, err = run_cli(capsys, "train", *argv, *TINY, "--out", tmp_path / "run")
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("stratagem: error: "), err
    assert "bug" not in err and "Traceback" not in err
    assert not (tmp_path / "run").exists()
    return lines[0]


@pytest.fixture
def sim(tmp_path) -> Path:
    path = tmp_path / "guess.py"
    path.write_text(SIM)
    return path


@pytest.mark.parametrize("source, line, words", [
    (b"x = 1\ndef make(:\n    pass\n", 2, "syntax error"),
    (b"x = 1\n# caf\xe9\ndef make(): pass\n", 2, "not UTF-8 text (byte 0xe9"),
    (b"import os\n\nraise RuntimeError('no licence server')\n", 3,
     "raised RuntimeError: no licence server"),
    (b"import sys\nsys.exit(0)\n", 2, "called sys.exit(0)"),
    (b"import sys\ndef make():\n    sys.exit(0)\n", 3, "called sys.exit(0)"),
    (b"def make():\n    return {}[1]\n", 2, "raised KeyError"),
])
def test_a_broken_domain_file_is_the_users_error_with_its_line(capsys, tmp_path, source, line,
                                                              words):
    path = tmp_path / "broken.py"
    path.write_bytes(source)
    message = refused(capsys, tmp_path, "--domain", f"{path}:make")
    assert f"{path.resolve()}:{line}: " in message and words in message


def test_prints_of_the_factory_and_simulator_go_to_stderr_under_json(capsys, tmp_path, sim):
    code, out, err = run_cli(capsys, "train", "--domain", f"{sim}:make", "--domain-arg",
                             "chatty=true", *TINY, "--out", tmp_path / "run", "--json")
    assert code == 0, err
    assert json.loads(out)["command"] == "train" and out.count("\n") == 1
    assert "factory says hello" in err and "step says hello" in err


@pytest.mark.slow  # over a second (docs/testing.md)
def test_prints_of_pool_workers_go_to_stderr_under_json(tmp_path, sim):
    """Real processes: the workers inherit the descriptors of the command."""
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    done = subprocess.run(
        [sys.executable, "-m", "stratagem", "train", "--domain", f"{sim}:make", "--domain-arg",
         "chatty=true", *TINY, "--backend", "pool", "--workers", "2", "--out",
         str(tmp_path / "run"), "--json"], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["workers"] == 2 and done.stdout.count("\n") == 1
    assert "step says hello" in done.stderr


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e400", "NaN"])
def test_a_domain_arg_that_is_not_a_finite_number_is_refused_when_parsed(capsys, tmp_path, sim,
                                                                        value):
    message = refused(capsys, tmp_path, "--domain", f"{sim}:make", "--domain-arg",
                      f"bias={value}")
    assert "argument --domain-arg" in message and "not a finite number" in message


def test_duplicate_agent_names_are_refused_up_front(capsys, tmp_path, sim):
    (tmp_path / "twins.py").write_text(
        f"import sys\nsys.path.insert(0, {str(sim.parent)!r})\n"
        "from guess import make as base\n"
        "def make():\n    return base(agents=('a', 'a'))\n")
    message = refused(capsys, tmp_path, "--domain", f"{tmp_path / 'twins.py'}:make")
    assert "agent names must differ; 'a' named more than once" in message


def test_a_horizon_that_is_not_whole_is_refused_not_truncated(capsys, tmp_path, sim):
    message = refused(capsys, tmp_path, "--domain", f"{sim}:make", "--domain-arg", "horizon=2.5")
    assert "horizon must be a whole number of steps, got 2.5" in message


def test_a_repeated_domain_arg_key_is_refused(capsys, tmp_path, sim):
    message = refused(capsys, tmp_path, "--domain", f"{sim}:make", "--domain-arg", "bias=0.2",
                      "--domain-arg", "bias=0.9")
    assert "--domain-arg: bias given twice" in message
    from stratagem.runs.pydomain import parse_variant

    with pytest.raises(ConfigError, match="bias given twice"):  # a --variant / --column
        parse_variant("bias=0.2,bias=0.3")


@pytest.mark.parametrize("extra", [(), ("--opponent", "E1")])
def test_domain_args_with_capture_the_flag_name_the_option(capsys, tmp_path, extra):
    message = refused(capsys, tmp_path, "--domain", "ctf", "--domain-arg", "bias=1", *extra)
    assert "--domain-arg bias: capture the flag (--domain ctf) takes no domain arguments" \
        in message


@pytest.mark.parametrize("stem", ["json", "numpy", "stratagem", "random"])
def test_a_file_named_like_an_installed_module_is_the_file_given(capsys, tmp_path, monkeypatch,
                                                                 stem):
    import importlib

    shadow = tmp_path / "shadow"
    shadow.mkdir()
    (shadow / f"{stem}.py").write_text(SIM.replace("label=__name__", f"label='from-{stem}-py'"))
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(capsys, "train", "--domain", f"shadow/{stem}.py:make", *TINY,
                             "--out", tmp_path / "run", "--json")
    assert code == 0, err
    assert json.loads(out)["domain"] == f"from-{stem}-py"
    installed = importlib.import_module(stem)  # and the installed module is still itself
    assert Path(getattr(installed, "__file__", "") or "").parent != shadow.resolve()


def test_a_domain_file_edited_before_resume_is_refused(capsys, tmp_path, sim):
    code, out, err = run_cli(capsys, "train", "--domain", f"{sim}:make", *TINY, "--out",
                             tmp_path / "run", "--json")
    assert code == 0, err
    sim.write_text(SIM.replace("float(coin)", "2.0 * coin"))
    code, _, err = run_cli(capsys, "train", "--resume", tmp_path / "run", "--iterations", "2")
    assert code == 2 and "changed since this domain's recipe was stored" in err, err


def test_a_run_stored_before_recipes_resumes(capsys, tmp_path, sim):
    """A config.toml whose [domain] table is ``python = SPEC`` and ``args`` (no name, no hash)."""
    import tomllib

    import tomli_w

    code, out, err = run_cli(capsys, "train", "--domain", f"{sim}:make", "--domain-arg",
                             "bias=0.7", *TINY, "--out", tmp_path / "run", "--json")
    assert code == 0, err
    config = tmp_path / "run" / "config.toml"
    doc = tomllib.loads(config.read_text())
    doc["domain"] = {"python": doc["domain"]["name"], "args": doc["domain"]["args"]}
    config.write_text(tomli_w.dumps(doc))
    code, out, err = run_cli(capsys, "train", "--resume", tmp_path / "run", "--iterations", "2",
                             "--json")
    assert code == 0, err
    assert json.loads(out)["domain_args"] == {"bias": 0.7}


@pytest.mark.slow  # starts Ray (~20 s)
@pytest.mark.ray
def test_ray_workers_import_the_files_beside_a_simulator_but_no_shadow(capsys, tmp_path):
    """A simulator importing a neighbour file, beside a ``json.py``: Ray's workers find the
    neighbour (the folder is on their path) and still import the standard library's json."""
    pytest.importorskip("ray", reason="the Ray extra is not installed (pip install 'stratagem[ray]')")
    folder = tmp_path / "sim"
    folder.mkdir()
    (folder / "json.py").write_text("raise ImportError('the json.py beside guess.py')\n")
    (folder / "neighbour.py").write_text("LABEL = 'from-the-neighbour'\n")
    (folder / "guess.py").write_text(
        "import neighbour\n" + SIM.replace("float(coin)", "float(coin) * len(neighbour.LABEL)")
        .replace("label=__name__", "label=neighbour.LABEL"))
    runs = {}
    for backend in ("local", "ray"):
        code, out, err = run_cli(capsys, "train", "--domain", f"{folder / 'guess.py'}:make",
                                 *TINY, "--backend", backend, "--out", tmp_path / backend,
                                 "--json")
        assert code == 0, err
        runs[backend] = json.loads(out)
    from test_validation import row_phrase

    assert runs["ray"]["domain"] == row_phrase("ray-worker-shadow")
    assert runs["ray"]["value_mc"] == runs["local"]["value_mc"] != 0
