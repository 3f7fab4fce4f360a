"""The command line: solve / evaluate / problems, run directories, exit codes, resume.

Most tests call ``stratagem.cli.main`` in-process; the ``solved`` fixture and the
Ctrl-C test run ``python -m stratagem`` as a real subprocess. Settings are tiny
(a few G-DICE iterations on Dec-Tiger), so the suite stays fast once numba's
on-disk kernel cache holds the tabular kernel.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from stratagem import cli
from stratagem.errors import StratagemError

TINY = ["--iterations", "3", "--samples", "10", "--elites", "2", "--episodes", "20",
        "--final-episodes", "400"]
RUN_FILES = ("config.toml", "metrics.jsonl", "controller.json", "result.json",
             "state.json", "state.npz")
JSON_KEYS = ("value_mc", "stderr_mc", "value_exact", "value_exact_infinite", "controller_path",
             "iterations", "seconds", "run_dir")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    src = str(Path(cli.__file__).resolve().parents[2])
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    return env


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    """``main(argv)`` in-process: (exit code, stdout, stderr)."""
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_usage_error(code: int, err: str, *words: str) -> None:
    """Exit code 2, one line ``stratagem: error: ...`` on stderr naming ``words``, no traceback."""
    assert code == cli.EXIT_USAGE, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("stratagem: error: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.fixture(scope="module")
def solved(tmp_path_factory) -> dict:
    """A real ``python -m stratagem solve dectiger ... --json`` run (subprocess)."""
    out = tmp_path_factory.mktemp("cli") / "run"
    argv = [sys.executable, "-m", "stratagem", "solve", "dectiger", "--nodes", "2",
            "--discount", "0.9", "--threads", "1", *TINY, "--out", str(out), "--json"]
    proc = subprocess.run(argv, capture_output=True, text=True, env=_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 1, proc.stdout  # exactly one JSON object, nothing else
    return {"json": json.loads(lines[0]), "dir": out, "stderr": proc.stderr}


# --- solve -------------------------------------------------------------------------------


@pytest.mark.slow  # over a second (docs/testing.md)
def test_solve_json_and_run_directory(solved):
    res, run = solved["json"], solved["dir"]
    for key in JSON_KEYS:
        assert key in res, key
    for name in RUN_FILES:
        assert (run / name).is_file(), name
    assert res["iterations"] == 3 and res["seconds"] > 0
    assert Path(res["controller_path"]) == run / "controller.json"
    assert Path(res["run_dir"]) == run
    assert json.loads((run / "result.json").read_text()) == res
    assert len((run / "metrics.jsonl").read_text().splitlines()) == 3
    # Monte Carlo agrees with the exact finite-horizon value of the same controller
    tol = 4 * res["stderr_mc"] + 1e-9 * (1 + abs(res["value_exact"]))
    assert abs(res["value_mc"] - res["value_exact"]) <= tol
    assert res["value_exact_infinite"] is not None  # discount 0.9 < 1


def test_solve_config_toml_holds_every_setting(solved):
    cfg = tomllib.loads((solved["dir"] / "config.toml").read_text())
    assert cfg["run"]["command"] == "solve"
    assert cfg["problem"]["file"] == "dectiger" and cfg["problem"]["discount"] == 0.9
    assert cfg["problem"]["horizon"] == cli.DEFAULT_HORIZON
    g = cfg["gdice"]
    assert (g["n_nodes"], g["iterations"], g["n_samples"], g["n_elites"], g["n_episodes"],
            g["final_episodes"]) == (2, 3, 10, 2, 20, 400)
    assert cfg["solve"]["score"] == "mc" and cfg["solve"]["threads"] == 1


def test_solve_text_output_and_exact_scorer(tmp_path, capsys):
    (tmp_path / "r").mkdir()  # an existing empty directory is a fine --out
    code, out, err = run_cli(capsys, "solve", "dectiger", "--nodes", "1", "--discount", "0.9",
                             *TINY, "--score", "exact", "--quiet", "--out", tmp_path / "r")
    assert code == 0, err
    assert "±" in out and "exact" in out and str(tmp_path / "r") in out
    assert (tmp_path / "r" / "controller.json").is_file()


def test_solve_default_run_directory(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(capsys, "solve", "dectiger", "--nodes", "1", *TINY, "--json")
    assert code == 0, err
    run = Path(json.loads(out)["run_dir"])
    assert run.parent == Path("runs") and run.name.startswith("solve-")
    assert (tmp_path / run / "result.json").is_file()


# --- evaluate ----------------------------------------------------------------------------


def test_evaluate_reproduces_the_solve_value(solved, capsys):
    ctrl = solved["dir"] / "controller.json"
    code, out, err = run_cli(capsys, "evaluate", "dectiger", ctrl, "--episodes", "400", "--json")
    assert code == 0, err
    res = json.loads(out)
    # horizon and discount come from the controller file; the default seed and
    # episode count are those of solve's final re-scoring, so the value repeats exactly
    assert res["horizon"] == cli.DEFAULT_HORIZON and res["discount"] == 0.9
    assert res["value_mc"] == pytest.approx(solved["json"]["value_mc"], rel=1e-12, abs=1e-12)
    assert res["value_exact"] == pytest.approx(solved["json"]["value_exact"], rel=1e-9)


def test_evaluate_text_output(solved, capsys):
    code, out, err = run_cli(capsys, "evaluate", "dectiger", solved["dir"] / "controller.json",
                             "--episodes", "50", "--seed", "3")
    assert code == 0, err
    assert "±" in out and "exact" in out


def test_evaluate_rejects_a_controller_that_does_not_fit(solved, capsys):
    # broadcastChannel's agents have 2 macro-actions; the Dec-Tiger controller has 3
    code, _, err = run_cli(capsys, "evaluate", "broadcastChannel",
                           solved["dir"] / "controller.json")
    assert_usage_error(code, err, "controller.json", "macro-actions", "broadcastChannel")


def test_evaluate_rejects_a_broken_controller_file(tmp_path, capsys):
    bad = tmp_path / "ctrl.json"
    bad.write_text('{"format": "stratagem.controller/1", "kind": "deterministic", "agents": [')
    code, _, err = run_cli(capsys, "evaluate", "dectiger", bad)
    assert_usage_error(code, err, str(bad))


# --- problems ----------------------------------------------------------------------------


@pytest.mark.slow  # over a second (docs/testing.md)
def test_problems_lists_the_builtin_problems(capsys):
    code, out, err = run_cli(capsys, "problems")
    assert code == 0, err
    assert "dectiger" in out and "recycling" in out
    code, out, _ = run_cli(capsys, "problems", "--json")
    rows = {r["name"]: r for r in json.loads(out)["problems"]}
    assert rows["dectiger"]["states"] == 2 and rows["example"]["valid"] is False


# --- bad input: exit code 2, one line, no traceback ---------------------------------------


def _bad_dpomdp(tmp_path: Path) -> Path:
    p = tmp_path / "broken.dpomdp"
    p.write_text("agents: 2\ndiscount: 1\nvalues: reward\nstates: 2\nstart: uniform\n"
                 "actions:\n2\n2\nobservations:\n2\n2\nT: * : * : banana\n")
    return p


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["solve", "{tmp}/missing.dpomdp", "--nodes", "1"], ["missing.dpomdp", "no such file"]),
        (["solve", "{broken}", "--nodes", "1"], ["broken.dpomdp:"]),
        (["solve", "example", "--nodes", "1"], ["example.dpomdp", "--no-validate"]),
        (["solve", "no-such-problem", "--nodes", "1"], ["no-such-problem"]),
        (["solve", "dectiger", "--nodes", "1", "--elites", "6", "--samples", "5"],
         ["--elites", "--samples"]),
        (["solve", "dectiger", "--nodes", "1", "--iterations", "-3"], ["--iterations", "-3"]),
        (["solve", "dectiger", "--nodes", "1", "--alpha", "0"], ["--alpha", "(0, 1]"]),
        (["solve", "dectiger", "--nodes", "1", "--alpha", "1.5"], ["--alpha", "(0, 1]"]),
        (["solve", "dectiger", "--nodes", "0"], ["--nodes"]),
        (["solve", "dectiger", "--nodes", "1", "--discount", "1.2"], ["--discount"]),
        (["solve", "dectiger", "--nodes", "1", "--episodes", "many"], ["--episodes", "many"]),
        (["solve", "dectiger", "--nodes", "1", "--threads", "100000"], ["--threads"]),
        (["solve", "dectiger"], ["--nodes"]),
        (["solve", "dectiger", "--nodes", "1", "--score", "magic"], ["--score"]),
        (["solve", "dectiger", "--nodes", "1", "--out", "{file}/run"], ["{file}"]),
        (["solve", "dectiger", "--nodes", "1", "--out", "{file}"], ["{file}"]),
        (["solve", "--resume", "{tmp}/nowhere"], ["nowhere"]),
        (["solve", "Mars", "--nodes", "40", "--score", "exact"], ["--score exact", "Mars"]),
        (["evaluate", "dectiger", "{tmp}/none.json"], ["none.json"]),
        (["evaluate", "dectiger", "{file}"], ["{file}", "not valid JSON"]),
        (["frobnicate"], ["frobnicate"]),
    ],
)
def test_bad_input_exits_2_with_one_line(argv, words, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a default run directory would appear here
    regular = tmp_path / "a-file"
    regular.write_text("not a directory")
    fill = {"tmp": str(tmp_path), "broken": str(_bad_dpomdp(tmp_path)), "file": str(regular)}
    argv = [a.format(**fill) for a in argv]
    code, out, err = run_cli(capsys, *argv)
    assert_usage_error(code, err, *(w.format(**fill) for w in words))
    assert out == ""
    assert not (tmp_path / "runs").exists()


def test_no_validate_loads_example(tmp_path, capsys):
    code, out, err = run_cli(capsys, "solve", "example", "--no-validate", "--nodes", "1",
                             "--iterations", "1", "--samples", "2", "--elites", "1",
                             "--episodes", "2", "--final-episodes", "2", "--out", tmp_path / "r",
                             "--json")
    assert code == 0, err
    assert json.loads(out)["iterations"] == 1
    assert "Traceback" not in err and "loaded without validation" in err


def test_unwritable_out_fails_before_any_work(tmp_path, capsys, monkeypatch):
    import stratagem.training

    def never(*a, **k):  # pragma: no cover - reaching it is the failure
        raise AssertionError("training started despite a bad --out")

    monkeypatch.setattr(stratagem.training, "train", never)
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    code, _, err = run_cli(capsys, "solve", "dectiger", "--nodes", "1", "--out", blocker / "x")
    assert_usage_error(code, err, str(blocker), "not a directory")


def test_check_new_tries_the_directory_instead_of_trusting_its_mode_bits(tmp_path, monkeypatch):
    """``os.access`` says yes to root everywhere; check_new creates and removes a probe."""
    from stratagem.runs import rundir

    monkeypatch.setattr(os, "access", lambda *a, **k: True)  # as root sees every directory
    rundir.check_new(tmp_path / "new" / "run")
    empty = tmp_path / "empty"
    empty.mkdir()
    rundir.check_new(empty)
    assert list(tmp_path.iterdir()) == [empty] and not list(empty.iterdir())  # probes removed
    if not Path("/proc/self").is_dir():  # pragma: no cover - not Linux
        pytest.skip("needs a directory nobody can create entries in (/proc/self)")
    with pytest.raises(StratagemError, match="cannot create run directory /proc/self/run: "
                                             "/proc/self is not writable"):
        rundir.check_new(Path("/proc/self/run"))


def test_refuses_to_overwrite_a_run(solved, capsys):
    code, _, err = run_cli(capsys, "solve", "dectiger", "--nodes", "1", "--out", solved["dir"])
    assert_usage_error(code, err, str(solved["dir"]), "not empty", "--resume")


def test_resume_without_checkpoint(solved, tmp_path, capsys):
    run = tmp_path / "half"
    run.mkdir()
    (run / "config.toml").write_text((solved["dir"] / "config.toml").read_text())
    code, _, err = run_cli(capsys, "solve", "--resume", run)
    assert_usage_error(code, err, str(run), "checkpoint")


# --- resume ------------------------------------------------------------------------------


def _copy_run(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for name in RUN_FILES:
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


def test_resume_extends_a_run_to_the_uninterrupted_result(solved, tmp_path, capsys):
    run = _copy_run(solved["dir"], tmp_path / "cont")
    code, out, err = run_cli(capsys, "solve", "--resume", run, "--iterations", "5", "--json")
    assert code == 0, err
    resumed = json.loads(out)
    assert resumed["iterations"] == 5 and resumed["resumed"] is True
    assert len((run / "metrics.jsonl").read_text().splitlines()) == 5
    cfg = tomllib.loads((run / "config.toml").read_text())
    assert cfg["gdice"]["iterations"] == 5 and cfg["run"]["resumed"] == 1
    tiny5 = [a if a != "3" else "5" for a in TINY]
    code, out, err = run_cli(capsys, "solve", "dectiger", "--nodes", "2", "--discount", "0.9",
                             *tiny5, "--out", tmp_path / "straight", "--json")
    assert code == 0, err
    straight = json.loads(out)
    assert straight["value_mc"] == resumed["value_mc"]
    assert ((tmp_path / "straight" / "controller.json").read_text()
            == (run / "controller.json").read_text())


def test_resume_refuses_contradicting_options(solved, capsys):
    code, _, err = run_cli(capsys, "solve", "--resume", solved["dir"], "--nodes", "4",
                           "--seed", "9")
    assert_usage_error(code, err, "--nodes 4", "--seed 9", "config.toml")
    code, _, err = run_cli(capsys, "solve", "recycling", "--resume", solved["dir"])
    assert_usage_error(code, err, "recycling")
    code, _, err = run_cli(capsys, "solve", "--resume", solved["dir"], "--iterations", "2")
    assert_usage_error(code, err, "--iterations 2")


def test_resume_with_matching_options_is_accepted(solved, tmp_path, capsys):
    run = _copy_run(solved["dir"], tmp_path / "same")
    code, out, err = run_cli(capsys, "solve", "dectiger", "--nodes", "2", "--discount", "0.9",
                             *TINY, "--out", run, "--resume", run, "--json")
    assert code == 0, err
    assert json.loads(out)["value_mc"] == solved["json"]["value_mc"]


# --- Ctrl-C and internal errors ----------------------------------------------------------


def test_interrupted_exits_130_with_the_resume_command(tmp_path, capsys, monkeypatch):
    import stratagem.training

    def interrupted(*a, **k):
        raise stratagem.training.Interrupted("interrupted after iteration 1/3; checkpoint saved")

    monkeypatch.setattr(stratagem.training, "train", interrupted)
    code, out, err = run_cli(capsys, "solve", "dectiger", "--nodes", "1", "--out", tmp_path / "r",
                             "--json")
    assert code == cli.EXIT_INTERRUPTED
    assert f"stratagem solve --resume {tmp_path / 'r'}" in err and out == ""


def test_internal_error_exits_1_with_traceback(tmp_path, capsys, monkeypatch):
    import stratagem.training

    def broken(*a, **k):
        raise RuntimeError("kaboom")

    monkeypatch.setattr(stratagem.training, "train", broken)
    code, _, err = run_cli(capsys, "solve", "dectiger", "--nodes", "1", "--out", tmp_path / "r")
    assert code == cli.EXIT_INTERNAL
    assert "Traceback" in err and "internal error: RuntimeError: kaboom" in err


@pytest.mark.slow  # over a second (docs/testing.md)
def test_sigint_stops_cleanly_and_resumes(tmp_path):
    """A real Ctrl-C: exit 130 after a checkpoint, the resume line, then --resume finishes."""
    run = tmp_path / "long"
    argv = [sys.executable, "-m", "stratagem", "solve", "dectiger", "--nodes", "2",
            "--iterations", "100000", "--samples", "10", "--elites", "2", "--episodes", "10",
            "--final-episodes", "50", "--out", str(run), "--quiet",
            "--checkpoint-every", "1"]  # metrics lines appear at checkpoints: watch each one
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env())
    try:
        deadline = time.monotonic() + 120
        metrics = run / "metrics.jsonl"
        while not (metrics.exists() and metrics.read_text().count("\n") >= 2):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no G-DICE iteration within 120 s"
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == cli.EXIT_INTERRUPTED, err
    assert f"stratagem solve --resume {run}" in err and "Traceback" not in err
    done = json.loads((run / "state.json").read_text())["iteration"]
    assert done >= 2
    code = cli.main(["solve", "--resume", str(run), "--iterations", str(done + 1), "--json"])
    assert code == 0
    assert json.loads((run / "result.json").read_text())["iterations"] == done + 1


# --- odds and ends -----------------------------------------------------------------------


def test_help_and_no_command(capsys):
    assert cli.main(["--help"]) == 0
    assert "solve" in capsys.readouterr().out
    code, _, err = run_cli(capsys)
    assert_usage_error(code, err, "command")


def test_every_stratagem_error_is_exit_2(capsys, monkeypatch):
    import stratagem.domains.dpomdp

    def boom():
        raise StratagemError("something the user can fix\nacross two lines")

    monkeypatch.setattr(stratagem.domains.dpomdp, "builtin_problems", boom)
    code, _, err = run_cli(capsys, "problems")
    assert_usage_error(code, err, "something the user can fix across two lines")


# --- stratagem.rundir on its own ----------------------------------------------------------


def test_rundir_reconcile_and_default_path(tmp_path):
    from stratagem.errors import ConfigError
    from stratagem.runs import rundir

    stored = {"nodes": 3, "alpha": 0.2, "crn": False, "iterations": 10}
    merged = rundir.reconcile(stored, {"nodes": 3, "alpha": None, "iterations": 20},
                              free=("iterations",))
    assert merged == {"nodes": 3, "alpha": 0.2, "crn": False, "iterations": 20}
    with pytest.raises(ConfigError, match="--nodes 4 .the run has 3.*--crn on .the run has off"):
        rundir.reconcile(stored, {"nodes": 4, "crn": True}, labels={"nodes": "--nodes",
                                                                     "crn": "--crn"})
    import datetime

    now = datetime.datetime(2024, 5, 6, 7, 8, 9)
    first = rundir.default_path("solve", root=tmp_path, now=now)
    assert first == tmp_path / "solve-20240506-070809"
    first.mkdir()
    assert rundir.default_path("solve", root=tmp_path, now=now) == tmp_path / (first.name + "-2")


def test_tied_iterations_reach_g_dice_and_the_polish(tmp_path, capsys):
    code, out, err = run_cli(capsys, "solve", "recycling", "--nodes", "2", "--discount", "0.9",
                             *TINY, "--tied-iterations", "3", "--quiet", "--out", tmp_path / "r")
    assert code == 0, err
    cfg = tomllib.loads((tmp_path / "r" / "config.toml").read_text())
    assert cfg["gdice"]["tied_iterations"] == 3
    result = json.loads((tmp_path / "r" / "result.json").read_text())
    controller = json.loads((tmp_path / "r" / "controller.json").read_text())
    assert "blind_phase" in controller["meta"]["polish"], (result, controller["meta"])
    code, _, err = run_cli(capsys, "solve", "recycling", "--nodes", "2", *TINY,
                           "--tied-iterations", "-1", "--out", tmp_path / "bad")
    assert_usage_error(code, err, "--tied-iterations")
