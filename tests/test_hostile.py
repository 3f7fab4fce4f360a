"""A hostile user's cases that need real processes or several commands in a row: Ctrl-C
while the command starts, a pipe whose reader is gone, a full disk, a run that fails before
its first checkpoint, a simulator edited before ``--resume`` (docs/validation.md, the
rows naming these tests; each test checks the message of its row).

"Nothing lost" everywhere: the earlier run directories keep every byte (hashed before and
after), and the failed run is either absent or resumable.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from stratagem import cli
from test_cli import _env, run_cli
from test_validation import row_phrase

PACKAGE = Path(cli.__file__).resolve().parents[1]  # src/stratagem
SIM = '''
import random
from stratagem.domains.python import python_domain

BROKEN = False  # the tests flip this line to make every step raise


class Guess:
    """Two agents guess a biased coin; +1 per agent that guesses it, 6 steps."""

    def __init__(self, bias):
        self.bias = bias

    def reset(self, seed):
        self.rng = random.Random(seed)
        self.t = 0

    def step(self, actions):
        if BROKEN:
            raise ValueError("the simulator is broken")
        coin = int(self.rng.random() < self.bias)
        reward = sum(1.0 for a in actions.values() if a == coin)
        self.t += 1
        return {k: coin for k in ("a", "b")}, reward, self.t >= 6, 1


def make(bias=0.5):
    from functools import partial
    return python_domain(f"guess-{bias}", partial(Guess, float(bias)), ("a", "b"),
                         (("tails", "heads"),) * 2, (("saw-tails", "saw-heads"),) * 2,
                         horizon=6)
'''
TINY = ("--nodes", "2", "--iterations", "2", "--samples", "6", "--elites", "2", "--episodes",
        "4", "--final-episodes", "20", "--checkpoint-seconds", "0")


def hashes(directory: Path) -> dict[str, str]:
    """SHA-256 of every file under ``directory`` (the lock aside), by relative path."""
    return {str(p.relative_to(directory)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(directory.rglob("*")) if p.is_file() and p.name != ".lock"}


@pytest.fixture
def sim(tmp_path) -> Path:
    path = tmp_path / "guess_sim.py"
    path.write_text(SIM)
    return path


def train(capsys, sim: Path, out: Path, *extra: str) -> tuple[int, str, str]:
    return run_cli(capsys, "train", "--domain", f"{sim}:make", "--domain-arg", "bias=0.8",
                   *TINY, "--out", out, "--quiet", *extra)


def train_process(sim: Path, out: Path, **env: str) -> tuple[int, str, str]:
    """``train`` in a process of its own (a fresh import of the simulator file)."""
    p = subprocess.run([sys.executable, "-m", "stratagem", "train", "--domain", f"{sim}:make",
                        "--domain-arg", "bias=0.8", *TINY, "--out", str(out), "--quiet"],
                       env={**_env(), **env}, capture_output=True, text=True, timeout=600)
    return p.returncode, p.stdout, p.stderr


def one_error(code: int, err: str, phrase: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == cli.EXIT_USAGE, err
    assert len(lines) == 1 and lines[0].startswith("stratagem: error: "), err
    assert phrase in lines[0], (phrase, lines[0])
    return lines[0]


# --- several commands in a row ------------------------------------------------------------


@pytest.mark.slow  # over a second (docs/testing.md)
def test_a_run_that_fails_before_its_first_checkpoint_leaves_nothing(capsys, tmp_path, sim):
    earlier = tmp_path / "earlier"
    code, _, err = train(capsys, sim, earlier)
    assert code == 0, err
    kept = hashes(earlier)
    sim.write_text(SIM.replace("BROKEN = False", "BROKEN = True"))
    run = tmp_path / "nested" / "run"
    code, _, err = train_process(sim, run)
    one_error(code, err, row_phrase("run-fails-at-first-iteration"))
    assert not run.exists() and not run.parent.exists(), "a half-made run was left"
    given = tmp_path / "given"  # a directory the user made, empty: it stays, empty
    given.mkdir()
    code, _, err = train_process(sim, given)
    one_error(code, err, row_phrase("run-fails-at-first-iteration"))
    assert given.is_dir() and not any(given.iterdir())
    sim.write_text(SIM)
    limited = tmp_path / "limited"  # a limit met inside the first iteration: the same
    code, _, err = train_process(sim, limited, STRATAGEM_MAX_STEPS="10")
    one_error(code, err, "is more than the limit 10")
    assert not limited.exists(), "a half-made run was left"
    assert hashes(earlier) == kept
    for out in (run, given, limited):  # fixed: the very same command line now just works
        code, _, err = train_process(sim, out)
        assert code == 0, err
        assert (out / "controller.json").is_file()
    assert hashes(earlier) == kept


def test_a_simulator_edited_before_resume_is_refused(capsys, tmp_path, sim):
    run = tmp_path / "run"
    code, _, err = train(capsys, sim, run)
    assert code == 0, err
    kept = hashes(run)
    sim.write_text(SIM.replace("self.t >= 6", "self.t >= 5"))
    code, _, err = run_cli(capsys, "train", "--resume", run, "--iterations", "3", "--quiet")
    line = one_error(code, err, row_phrase("resume-edited-simulator"))
    assert str(sim) in line
    assert hashes(run) == kept, "a refused resume changed the run"
    sim.unlink()
    code, _, err = run_cli(capsys, "train", "--resume", run, "--iterations", "3", "--quiet")
    one_error(code, err, "is gone")
    sim.write_text(SIM)  # put back as it was: the run resumes
    code, out, err = run_cli(capsys, "train", "--resume", run, "--iterations", "3", "--json")
    assert code == 0, err
    assert json.loads(out)["iterations"] == 3


def test_an_edited_config_toml_is_checked_before_any_work(capsys, tmp_path, sim):
    """A whole stored run whose config.toml is edited: each edit refused with the check of
    the option that sets it, naming file, line and key, the run untouched; the original
    file back, the run resumes."""
    run = tmp_path / "run"
    code, _, err = train(capsys, sim, run)
    assert code == 0, err
    config = run / "config.toml"
    original = config.read_text()
    kept = hashes(run)
    for old, new, phrase in [
            ("alpha = 0.2", "alpha = 7", "[gdice] alpha: must lie in (0, 1], got 7.0"),
            ('backend = "local"', 'backend = "gpu"',
             "[train] backend: expected one of local, ray, pool, got 'gpu'"),
            ("n_samples = 6", "n_samples = -6", "[gdice] n_samples: must be a positive integer"),
            ("crn = false", 'crn = "no"', "[gdice] crn: expected true or false, got 'no'")]:
        assert old in original, old
        config.write_text(original.replace(old, new))
        code, _, err = run_cli(capsys, "train", "--resume", run, "--iterations", "3", "--quiet")
        line = one_error(code, err, phrase)
        assert f"{config}:" in line and row_phrase("resume-edited-config") in line
        config.write_text(original)
        assert hashes(run) == kept, "a refused resume changed the run"
    code, out, err = run_cli(capsys, "train", "--resume", run, "--iterations", "3", "--json")
    assert code == 0, err
    assert json.loads(out)["iterations"] == 3


# --- real processes ------------------------------------------------------------------------


def _closed_pipe() -> int:
    """The write end of a pipe whose reader is already gone (``| head -1`` once it exited)."""
    read, write = os.pipe()
    os.close(read)
    return write


@pytest.mark.parametrize("argv, closed, code", [
    (["problems"], "stdout", 0),
    (["problems", "--json"], "stdout", 0),
    (["--help"], "stdout", 0),
    (["solve", "--help"], "stdout", 0),
    (["solve", "dectiger", "--nodes", "x"], "stderr", 2),
])
@pytest.mark.slow  # over a second (docs/testing.md)
def test_output_into_a_pipe_whose_reader_is_gone_ends_quietly(argv, closed, code):
    pipe = _closed_pipe()
    streams = {"stdout": pipe} if closed == "stdout" else {"stderr": pipe,
                                                          "stdout": subprocess.PIPE}
    other = "stderr" if closed == "stdout" else "stdout"
    streams.setdefault(other, subprocess.PIPE)
    try:
        p = subprocess.run([sys.executable, "-m", "stratagem", *argv], env=_env(), timeout=300,
                           **streams)
    finally:
        os.close(pipe)
    left = (p.stderr if closed == "stdout" else p.stdout).decode()
    assert p.returncode == code, left
    assert left == row_phrase("output-reader-gone"), left  # nothing: no traceback, no note


def _console_script(tmp_path: Path) -> Path:
    """A console script as pip writes it, named ``stratagem``."""
    script = tmp_path / "bin" / "stratagem"
    script.parent.mkdir()
    script.write_text(f"#!{sys.executable}\nimport re\nimport sys\n"
                      "from stratagem.__main__ import entry\n"
                      "if __name__ == '__main__':\n"
                      "    sys.argv[0] = re.sub(r'(-script\\.pyw|\\.exe)?$', '', sys.argv[0])\n"
                      "    sys.exit(entry())\n")
    return script


INJECT = '''
import os, signal, sys
_AT = os.environ.get("STRATAGEM_TEST_SIGINT_AT")


class _SigintOnImport:
    """Ctrl-C (SIGINT to this process) when module _AT is first looked for."""

    def find_spec(self, name, path=None, target=None):
        if name == _AT:
            sys.meta_path.remove(self)
            os.kill(os.getpid(), signal.SIGINT)
        return None


if _AT:
    sys.meta_path.insert(0, _SigintOnImport())
'''


@pytest.mark.parametrize("form", ["console-script", "python -m"])
@pytest.mark.slow  # over a second (docs/testing.md)
def test_ctrl_c_while_the_command_starts_is_exit_130(tmp_path, form):
    """Ctrl-C delivered at each stage of start-up, from the package's first import on (a
    ``sitecustomize`` sends SIGINT when a module is first imported), then at random moments
    of the first 200 ms: exit 130 and one line, never a traceback from stratagem's code."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(INJECT)
    env = _env()
    env["PYTHONPATH"] = str(site) + os.pathsep + env["PYTHONPATH"]
    command = ([sys.executable, str(_console_script(tmp_path))] if form == "console-script"
               else [sys.executable, "-m", "stratagem"])
    for module in ("typing", "stratagem.__main__", "stratagem.cli", "numpy",
                   "stratagem.runs.session"):
        p = subprocess.run([*command, "problems"], env={**env, "STRATAGEM_TEST_SIGINT_AT": module},
                           capture_output=True, timeout=300)
        err = p.stderr.decode()
        assert p.returncode == cli.EXIT_INTERRUPTED and "Traceback" not in err, (module, err)
        assert err.strip() == row_phrase("ctrl-c-at-start"), (module, err)
    rng = random.Random(0)
    for _ in range(10):  # real Ctrl-C at random moments: Python's own start-up included
        p = subprocess.Popen([*command, "problems"], env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE)
        time.sleep(rng.uniform(0.0, 0.2))
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=300)
        err = err.decode()
        # before the hold only Python's own start-up runs (and the package's first lines, up
        # to the hold): a Ctrl-C there ends the process by the signal (a shell shows 130
        # too); never a traceback from stratagem's code after it
        assert not _after_the_hold(err), err
        assert p.returncode in (0, cli.EXIT_INTERRUPTED, -signal.SIGINT, 1), err


def _after_the_hold(err: str) -> list[str]:
    """The traceback frames of ``err`` in stratagem's code that runs once Ctrl-C is held:
    any file of the package but ``_startup.py``, and ``__init__.py`` after its hold line."""
    init = PACKAGE / "__init__.py"
    hold = next(n for n, line in enumerate(init.read_text().splitlines(), 1)
                if line.startswith("_startup.hold()"))
    frames = re.findall(r'File "([^"]+)", line (\d+)', err)
    return [f"{f}:{n}" for f, n in frames if f.startswith(str(PACKAGE)) and not (
        f == str(PACKAGE / "_startup.py") or (f == str(init) and int(n) <= hold))]


def _can_mount_tmpfs() -> bool:
    if shutil.which("unshare") is None:
        return False
    p = subprocess.run(["unshare", "-rm", "sh", "-c", "mount -t tmpfs -o size=4k tmpfs /mnt"],
                       capture_output=True)
    return p.returncode == 0


@pytest.mark.skipif(not _can_mount_tmpfs(), reason="needs unshare -rm and a tmpfs mount")
@pytest.mark.slow  # over a second (docs/testing.md)
def test_evaluate_matrix_on_a_full_disk_names_the_path_and_leaves_nothing(capsys, tmp_path, sim):
    """A real full disk: a tiny tmpfs mounted in a private mount namespace, growing until the
    matrix fits; every run that does not fit is exit 2 naming the file and the reason, and
    leaves nothing on the disk."""
    earlier = tmp_path / "earlier"
    code, _, err = train(capsys, sim, earlier)
    assert code == 0, err
    kept = hashes(earlier)
    disk = tmp_path / "disk"
    disk.mkdir()
    full = 0
    for size in ("filled", "4k", "8k", "16k", "32k", "64k", "256k"):
        out = disk / "m"
        fill = f"head -c 1M /dev/zero > {disk}/fill 2>/dev/null; " if size == "filled" else ""
        script = (f"mount -t tmpfs -o size={'4k' if fill else size} tmpfs {disk} || exit 99; "
                  f"{fill}{sys.executable} -m stratagem evaluate-matrix "
                  f"{earlier / 'controller.json'} --episodes 10 --out {out} >/dev/null; "
                  f"echo rc=$? >&2; find {disk} -mindepth 1 >&2")
        p = subprocess.run(["unshare", "-rm", "sh", "-c", script], env=_env(),
                           capture_output=True, timeout=300)
        err = p.stderr.decode()
        lines = err.splitlines()
        rc = next(int(line[3:]) for line in lines if line.startswith("rc="))
        left = lines[lines.index(f"rc={rc}") + 1:]
        if rc == 0:
            assert str(out / "matrix.md") in left
            break
        full += 1
        assert rc == cli.EXIT_USAGE, err
        errors = [line for line in lines if line.startswith("stratagem: error: ")]
        assert len(errors) == 1 and "Traceback" not in err, err
        assert row_phrase("matrix-full-disk") in errors[0] and str(out) in errors[0], errors
        assert left == ([f"{disk}/fill"] if fill else []), f"a full disk was left with {left}"
    assert full >= 1, "no size was too small: the test saw no full disk"
    assert hashes(earlier) == kept
