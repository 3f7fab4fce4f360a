"""The command line under concurrency, a hostile environment and Ctrl-C (issue 12).

Every run command holds its run directory's lock for the whole run, so a
second writer or resumer exits 2 naming the owner (real processes); the
environment's refusals (no space, no permission, names that are not UTF-8) are
exit 2 with the path and the reason, not "internal error"; Ctrl-C while the
command is still importing is exit 130 without a traceback; ``evaluate`` uses
the controller file's horizon and discount and refuses another problem's
controller unless ``--by-index``. The size limits and bad metrics files are
rows of docs/validation.md (``tests/test_validation.py``).
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from stratagem import cli
from stratagem.runs import rundir
from test_cli import _env, assert_usage_error, run_cli

HOLDER = textwrap.dedent("""
    import sys
    from stratagem.runs import rundir
    run = rundir.RunDir(rundir.Path(sys.argv[1]), sys.argv[2], resumed=sys.argv[3] == "resume")
    run.ensure()
    print("locked", flush=True)
    sys.stdin.readline()  # hold the lock until told to go
""")


class _Holder:
    """A real process holding ``path``'s lock as ``stratagem COMMAND`` until ``release``."""

    def __init__(self, path: Path, command: str, mode: str):
        self.p = subprocess.Popen([sys.executable, "-c", HOLDER, str(path), command, mode],
                                  env=_env(), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        assert self.p.stdout.readline().strip() == "locked", self.p.stderr.read()

    def release(self) -> None:
        self.p.communicate("\n", timeout=60)
        assert self.p.returncode == 0


# Each run command, new (``--out DIR``) and resumed (``--resume DIR``). The other
# arguments are enough to reach the run directory; the lock is checked before
# any input file is read, so the files need not exist.
NEW = {
    "solve": ["solve", "dectiger", "--nodes", "1"],
    "train": ["train", "--opponent", "E1"],
    "fuse": ["fuse", "a.json", "b.json", "--opponent-switching", "known"],
    "evaluate-matrix": ["evaluate-matrix", "a.json", "--opponents", "E1"],
    "reproduce": ["reproduce", "--quick"],
}


@pytest.mark.parametrize("command", list(NEW))
def test_every_run_command_refuses_a_directory_another_process_writes(command, tmp_path, capsys):
    d = tmp_path / "run"
    holder = _Holder(d, command, "new")
    try:
        code, out, err = run_cli(capsys, *NEW[command], "--out", d)
        assert_usage_error(code, err, f"run directory {d} is in use by 'stratagem {command}' "
                                      f"(pid {holder.p.pid}")
        assert out == ""
        assert sorted(p.name for p in d.iterdir()) == [rundir.LOCK], "nothing written"
    finally:
        holder.release()
    assert not d.exists() or not any(d.iterdir())


@pytest.mark.parametrize("command", [c for c in NEW if c != "evaluate-matrix"])
def test_every_resumable_command_refuses_a_second_resumer(command, tmp_path, capsys):
    d = tmp_path / "run"
    d.mkdir()
    (d / rundir.CONFIG).write_text(f'[run]\ncommand = "{command}"\n')
    (d / "state.npz").write_bytes(b"")
    before = {p.name: p.read_bytes() for p in d.iterdir()}
    holder = _Holder(d, command, "resume")
    try:
        code, _, err = run_cli(capsys, command, "--resume", d)
        assert_usage_error(code, err, f"--resume {d}: run directory {d} is in use by "
                                      f"'stratagem {command}' (pid {holder.p.pid}")
    finally:
        holder.release()
    assert {p.name: p.read_bytes() for p in d.iterdir()} == before


def test_a_resumed_run_is_locked_before_its_files_are_read(tmp_path, capsys):
    """``open_run`` takes the lock of a resumed run at once (not just before the work), so a
    second resumer cannot read the same checkpoint in between."""
    from stratagem.runs import session
    from stratagem.runs.specs import SolveSpec

    d = tmp_path / "run"
    code, _, err = run_cli(capsys, "solve", "dectiger", "--nodes", "1", "--iterations", "1",
                           "--samples", "4", "--elites", "2", "--episodes", "4", "--out", d,
                           "--quiet")
    assert code == 0, err
    _, run, _ = session.open_run(SolveSpec, "solve", {"resume": str(d)},
                                 required=("problem",))
    with run:
        assert run.locked
        assert json.loads((d / rundir.LOCK).read_text())["pid"] == os.getpid()
        probe = subprocess.run([sys.executable, "-c", "import sys; from stratagem.runs import "
                                "rundir; print(rundir.lock_owner(sys.argv[1])['pid'])", str(d)],
                               env=_env(), capture_output=True, text=True, timeout=60)
        assert probe.stdout.strip() == str(os.getpid()), probe.stderr
    assert not (d / rundir.LOCK).exists()


def _solve(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "stratagem", "solve", *args, "--quiet"],
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


@pytest.mark.slow  # over a second (docs/testing.md)
def test_two_resumes_of_one_directory_the_second_exits_2_and_nothing_is_lost(tmp_path):
    """Was: both ran, 115 metrics lines for 60 iterations. The first resumer is stopped
    (SIGSTOP) while it holds the lock, so the second meets it however fast either runs."""
    d = tmp_path / "run"
    first = _solve("dectiger", "--nodes", "2", "--samples", "20", "--elites", "5", "--episodes",
                   "20", "--iterations", "3", "--out", str(d))
    assert first.wait(timeout=300) == 0, first.stderr.read()
    a = _solve("--resume", str(d), "--iterations", "30")
    try:
        deadline = time.monotonic() + 120
        while (rundir.lock_owner(d) or {}).get("pid") != a.pid:
            assert a.poll() is None, a.communicate()
            assert time.monotonic() < deadline, "the resumer never took the lock"
            time.sleep(0.01)
        a.send_signal(signal.SIGSTOP)
        b = _solve("--resume", str(d), "--iterations", "30")
        _, err = b.communicate(timeout=300)
        assert b.returncode == 2, err
        lines = [x for x in err.splitlines() if x.strip()]
        assert len(lines) == 1 and "Traceback" not in err, err
        assert f"--resume {d}: run directory {d} is in use by 'stratagem solve' (pid {a.pid}" \
            in lines[0], err
    finally:
        a.send_signal(signal.SIGCONT)
    _, err = a.communicate(timeout=300)
    assert a.returncode == 0, err
    rows = [json.loads(x) for x in (d / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == list(range(1, 31)), "lost or doubled iterations"
    assert json.loads((d / "result.json").read_text())["iterations"] == 30
    assert not (d / rundir.LOCK).exists()


# --- the environment's refusals ----------------------------------------------------------


@pytest.mark.parametrize("name", ["ENOSPC", "EACCES", "EROFS", "EDQUOT", "EFBIG", "EPERM"])
def test_an_environment_oserror_is_exit_2_with_path_and_reason(name, tmp_path, capsys,
                                                               monkeypatch):
    import stratagem.training

    code_ = getattr(errno, name)
    path = str(tmp_path / "r" / "metrics.jsonl")

    def refused(*a, **k):
        raise OSError(code_, os.strerror(code_), path)

    monkeypatch.setattr(stratagem.training, "train", refused)
    code, _, err = run_cli(capsys, "solve", "dectiger", "--nodes", "1", "--out", tmp_path / "r")
    assert_usage_error(code, err, f"{path}: {os.strerror(code_)} ({name})")
    assert "internal error" not in err and "bug" not in err


def test_a_full_disk_without_a_file_name_is_exit_2_and_other_oserrors_stay_bugs(
        tmp_path, capsys, monkeypatch):
    import stratagem.training

    errors = iter([OSError(errno.ENOSPC, "No space left on device"),
                   OSError(errno.ECONNRESET, "Connection reset by peer")])

    def refused(*a, **k):
        raise next(errors)

    monkeypatch.setattr(stratagem.training, "train", refused)
    code, _, err = run_cli(capsys, "solve", "dectiger", "--nodes", "1", "--out", tmp_path / "a")
    assert_usage_error(code, err, "No space left on device (ENOSPC)")
    code, _, err = run_cli(capsys, "solve", "dectiger", "--nodes", "1", "--out", tmp_path / "b")
    assert code == cli.EXIT_INTERNAL and "Traceback" in err  # not the environment: a bug


def test_a_unicode_error_is_exit_2(tmp_path, capsys, monkeypatch):
    import stratagem.training

    def refused(*a, **k):
        os.fsdecode(b"x\xff").encode("utf-8")

    monkeypatch.setattr(stratagem.training, "train", refused)
    code, _, err = run_cli(capsys, "solve", "dectiger", "--nodes", "1", "--out", tmp_path / "r")
    assert_usage_error(code, err, "is not UTF-8", "x\\xff")


def test_a_non_utf8_out_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    """Was: the run finished, then printing its directory was an internal error."""
    monkeypatch.chdir(tmp_path)
    bad = os.fsdecode(b"run-\xfe")
    code, out, err = run_cli(capsys, "solve", "dectiger", "--nodes", "1", "--out", bad)
    assert_usage_error(code, err, "argument --out: 'run-\\xfe' is not UTF-8 text")
    assert out == "" and list(tmp_path.iterdir()) == []


# --- Ctrl-C while starting ----------------------------------------------------------------


@pytest.mark.parametrize("delay", [0.0, 0.02, 0.05, 0.1, 0.2, 0.4])
def test_ctrl_c_while_starting_is_exit_130_without_a_traceback(delay, tmp_path):
    """SIGINT at several moments of the first ~0.5 s: imports, option parsing, the start of
    the work. ``-X importtime`` marks the moment: the first import reported after the
    ``stratagem`` package's is one ``python -m stratagem`` makes (python's own start, its
    ``site`` and runpy come before and are not ours to guard)."""
    argv = [sys.executable, "-X", "importtime", "-m", "stratagem", "solve", "dectiger",
            "--nodes", "2", "--iterations", "100000", "--out", str(tmp_path / "r"), "--quiet"]
    p = subprocess.Popen(argv, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    seen = []
    try:
        package = False
        for line in p.stderr:
            seen.append(line)
            if package:
                break
            package = line.rstrip().endswith("| stratagem")
        time.sleep(delay)
        p.send_signal(signal.SIGINT)
        rest, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    err = "".join(seen) + err
    assert p.returncode == cli.EXIT_INTERRUPTED, err[-3000:]
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-3000:]
    assert "stratagem: interrupted" in err or "resume with" in err, err[-3000:]


def test_main_turns_ctrl_c_in_argument_parsing_into_130(capsys, monkeypatch):
    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["solve", "dectiger"]) == cli.EXIT_INTERRUPTED
    assert capsys.readouterr().err.strip() == "stratagem: interrupted"


# --- evaluate: the controller file's horizon and discount; another problem's controller -----


def test_evaluate_gives_the_api_number_of_a_controller_saved_from_python(tmp_path, capsys):
    """Was: no horizon / discount in meta, so evaluate used 100 and 1 without a note."""
    import stratagem

    domain = stratagem.load_problem("dectiger").to_domain(7, 0.9)
    config = stratagem.GDiceConfig(n_nodes=2, iterations=2, n_samples=10, n_elites=2,
                                   n_episodes=10, final_episodes=300, seed=4)
    result = stratagem.train(domain, config)
    path = tmp_path / "api.json"
    stratagem.save_controller(path, result.controller)
    meta = json.loads(path.read_text())["meta"]
    assert meta["horizon"] == 7 and meta["discount"] == 0.9
    code, out, err = run_cli(capsys, "evaluate", "dectiger", path, "--episodes", "300",
                             "--seed", "4", "--json")
    assert code == 0, err
    res = json.loads(out)
    assert res["horizon"] == 7 and res["discount"] == 0.9
    assert res["value_mc"] == pytest.approx(result.value, rel=1e-12, abs=1e-12)
    assert f"{path}: using the controller file's horizon 7 and discount 0.9" in err
    code, out, err = run_cli(capsys, "evaluate", "dectiger", path, "--horizon", "5", "--json")
    assert code == 0 and json.loads(out)["horizon"] == 5
    assert "using the controller file's discount 0.9" in err and "horizon 7" not in err


def test_evaluate_says_when_the_file_records_no_horizon(tmp_path, capsys):
    path = _tiger_file(tmp_path)
    assert "meta" not in json.loads(path.read_text())
    code, out, err = run_cli(capsys, "evaluate", "dectiger", path, "--episodes", "10", "--json")
    assert code == 0, err
    assert json.loads(out)["horizon"] == 100
    assert "records no horizon or discount; using horizon 100 and the model's discount 1" in err


def _tiger_file(tmp_path: Path, **changes) -> Path:
    from stratagem.controller import Controller
    from stratagem.controller_io import controller_to_dict, dumps

    model = __import__("stratagem").load_problem("dectiger")
    c = Controller(np.zeros((2, 2), dtype=np.int64), np.zeros((2, 2, 2), dtype=np.int64),
                   np.zeros(2, dtype=np.int64), agent_names=tuple(model.agent_names),
                   action_names=tuple(model.action_names), obs_names=tuple(model.obs_names))
    doc = controller_to_dict(c)
    doc["domain"] = "dectiger"
    doc.update(changes)
    path = tmp_path / "c.json"
    path.write_text(dumps(doc))
    return path


def test_evaluate_refuses_another_problems_controller_unless_by_index(tmp_path, capsys):
    path = _tiger_file(tmp_path)
    doc = json.loads(path.read_text())
    for agent in doc["agents"]:
        agent["actions"] = ["a0", "a1", "a2"]
    path.write_text(json.dumps(doc))
    code, _, err = run_cli(capsys, "evaluate", "dectiger", path, "--episodes", "10")
    assert_usage_error(code, err, f"{path}: agent 0 (agent0) has the actions a0, a1, a2 in the "
                                  f"controller, listen, open-left, open-right in dectiger",
                       "--by-index")
    code, out, err = run_cli(capsys, "evaluate", "dectiger", path, "--episodes", "10",
                             "--by-index", "--json")
    assert code == 0, err
    assert "evaluating by index" in err and json.loads(out)["value_mc"] is not None
    other = _tiger_file(tmp_path, domain="recycling")
    code, _, err = run_cli(capsys, "evaluate", "dectiger", other)
    assert_usage_error(code, err, "the controller was made for 'recycling', not 'dectiger'")


def _ctf_file(tmp_path: Path, edit=None) -> Path:
    from stratagem.controller import Controller
    from stratagem.controller_io import controller_to_dict, dumps
    from stratagem.domains import ctf

    d = ctf.make_domain(opponent="E1")
    c = Controller(np.zeros((d.n_agents, 1), dtype=np.int64),
                   np.zeros((d.n_agents, 1, d.n_obs), dtype=np.int64),
                   np.zeros(d.n_agents, dtype=np.int64), agent_names=tuple(d.agent_names),
                   action_names=tuple(d.action_names), obs_names=tuple(d.obs_names))
    doc = controller_to_dict(c)
    if edit is not None:
        edit(doc)
    path = tmp_path / "ctf.json"
    path.write_text(dumps(doc))
    return path


def _rename_observation(doc):
    for agent in doc["agents"]:
        agent["observations"][0] = "something-else"


@pytest.mark.parametrize("command", ["render", "evaluate-matrix"])
def test_ctf_commands_refuse_a_controller_of_other_observations(command, tmp_path, capsys):
    """The same sizes are not the same game: the observation names must match too."""
    path = _ctf_file(tmp_path, _rename_observation)
    argv = ([command, path, "--opponent", "E1", "--out", tmp_path / "x.png"]
            if command == "render" else [command, path, "--opponents", "E1", "--out",
                                         tmp_path / "m"])
    code, _, err = run_cli(capsys, *argv)
    assert_usage_error(code, err, f"{path}: agent 0 (blue1): macro-observation 0 is "
                                  f"'something-else' in the controller")
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "m").exists()


def test_render_refuses_an_out_that_is_a_symbolic_link_before_any_work(tmp_path, capsys,
                                                                       monkeypatch):
    """Was: the link's target was overwritten."""
    import stratagem.engine

    def trap(*a, **k):  # pragma: no cover - reaching it is the failure
        raise AssertionError("the episode was simulated before --out was checked")

    monkeypatch.setattr(stratagem.engine, "trace", trap)
    target = tmp_path / "precious.gif"
    target.write_bytes(b"keep")
    (tmp_path / "out.gif").symlink_to(target)
    code, _, err = run_cli(capsys, "render", _ctf_file(tmp_path), "--opponent", "E1", "--out",
                           tmp_path / "out.gif")
    assert_usage_error(code, err, f"cannot write {tmp_path / 'out.gif'}: it is a symbolic link")
    assert target.read_bytes() == b"keep"
