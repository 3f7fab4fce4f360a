"""Checkpoint and resume end to end (issue 6 §1): nothing lost, whatever stops the run.

A real ``python -m stratagem solve`` runs in a subprocess; the test waits until
it has written a few iterations to ``metrics.jsonl``, stops it (SIGKILL, or
SIGINT as Ctrl-C does), resumes it with ``--resume DIR`` and checks that the
final controller file, its values and the per-iteration metrics are exactly
those of a run that was never stopped. Also: a checkpoint torn between its two
files, a damaged or missing ``state.json`` beside a good ``state.npz``, a corrupt
checkpoint (refused before the run directory changes), and resuming a finished run.

The reference runs and the resumes run in-process (``cli.main``, two numba
threads where there are two), the stopped runs in a subprocess with one, so
the comparison also spans thread counts. Every wait polls with a generous
deadline, for a loaded machine.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np
import pytest

from stratagem import cli, gdice
from stratagem.checkpoint import load_state, save_state
from stratagem.runs.schema import SCHEMA

ITERATIONS = 24
SETTINGS = ["recycling", "--horizon", "50", "--nodes", "3", "--samples", "20", "--elites", "4",
            "--episodes", "2000", "--final-episodes", "500", "--seed", "3"]
STOP_AFTER = 3  # iterations written before the run is stopped
THREADS = str(min(2, numba.config.NUMBA_NUM_THREADS))  # in-process runs; the stopped ones use 1
DEADLINE = 180.0  # seconds any one wait may take (a cold numba cache compiles first)


@pytest.fixture(autouse=True)
def _keep_thread_count():
    """``--threads`` in-process changes numba's count for the process; put it back."""
    old = numba.get_num_threads()
    yield
    numba.set_num_threads(old)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    src = str(Path(cli.__file__).resolve().parents[2])
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    return env


def solve(capsys, *argv: str) -> dict:
    """``stratagem solve ... --json`` in-process; the JSON it printed."""
    code = cli.main(["solve", *map(str, argv), "--threads", THREADS, "--json"])
    out, err = capsys.readouterr()
    assert code == cli.EXIT_OK, err
    return json.loads(out)


def metrics(run: Path) -> list[dict]:
    """The run's per-iteration metrics without wall times."""
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in row.items() if k != "seconds"} for row in rows]


def assert_same_result(run: Path, res: dict, ref_run: Path, ref: dict) -> None:
    """Same controller file (byte for byte), same values, same metrics, every iteration once."""
    assert (run / "controller.json").read_text() == (ref_run / "controller.json").read_text()
    for key in ("value_mc", "stderr_mc", "value_exact", "best_training_score", "iterations"):
        assert res[key] == ref[key], key
    assert metrics(run) == metrics(ref_run)
    assert [row["iteration"] for row in metrics(run)] == list(range(1, ITERATIONS + 1))


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[Path, dict]:
    """The run that is never stopped."""
    run = tmp_path_factory.mktemp("resume") / "reference"
    code = cli.main(["solve", *SETTINGS, "--iterations", str(ITERATIONS), "--out", str(run),
                     "--threads", THREADS, "--quiet", "--json"])
    assert code == cli.EXIT_OK
    return run, json.loads((run / "result.json").read_text())


def start_and_stop(run: Path, sig: int) -> subprocess.CompletedProcess:
    """Start the run in a subprocess, send ``sig`` once it has done STOP_AFTER iterations."""
    argv = [sys.executable, "-m", "stratagem", "solve", *SETTINGS, "--iterations",
            str(ITERATIONS), "--threads", "1", "--out", str(run), "--quiet",
            "--checkpoint-every", "1"]  # metrics lines appear at checkpoints: watch each one
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env())
    try:
        deadline = time.monotonic() + DEADLINE
        lines = run / "metrics.jsonl"
        while not (lines.exists() and lines.read_text().count("\n") >= STOP_AFTER):
            if proc.poll() is not None:
                pytest.fail(f"the run ended before it was stopped: {proc.communicate()}")
            assert time.monotonic() < deadline, f"no {STOP_AFTER} iterations in {DEADLINE} s"
            time.sleep(0.01)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=DEADLINE)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return subprocess.CompletedProcess(argv, proc.returncode, out, err)


@pytest.mark.slow  # over a second (docs/testing.md)
def test_sigkill_then_resume_gives_the_uninterrupted_result(reference, tmp_path, capsys):
    ref_run, ref = reference
    run = tmp_path / "killed"
    proc = start_and_stop(run, signal.SIGKILL)
    assert proc.returncode == -signal.SIGKILL
    done = load_state(run)[0].iteration
    assert STOP_AFTER - 1 <= done < ITERATIONS, "the kill did not land part way through"
    assert not (run / "result.json").exists()
    res = solve(capsys, "--resume", run)
    assert res["resumed"] is True
    assert_same_result(run, res, ref_run, ref)


@pytest.mark.slow  # over a second (docs/testing.md)
def test_ctrl_c_stops_cleanly_says_how_to_resume_and_resumes_exactly(reference, tmp_path, capsys):
    ref_run, ref = reference
    run = tmp_path / "interrupted"
    proc = start_and_stop(run, signal.SIGINT)
    assert proc.returncode == cli.EXIT_INTERRUPTED, proc.stderr
    assert "Traceback" not in proc.stderr
    assert f"resume with: stratagem solve --resume {run}" in proc.stderr, proc.stderr
    assert proc.stdout == ""
    state, _ = load_state(run)
    assert STOP_AFTER <= state.iteration < ITERATIONS
    # the iteration under way when Ctrl-C came was finished and checkpointed: nothing lost
    assert len(metrics(run)) == state.iteration
    assert json.loads((run / "state.json").read_text())["iteration"] == state.iteration
    res = solve(capsys, "--resume", run)
    assert_same_result(run, res, ref_run, ref)


def test_resuming_a_finished_run_repeats_its_result(reference, tmp_path, capsys):
    ref_run, ref = reference
    run = tmp_path / "finished"
    shutil.copytree(ref_run, run)
    res = solve(capsys, "--resume", run)
    assert_same_result(run, res, ref_run, ref)


@pytest.mark.slow  # over a second (docs/testing.md)
def test_a_checkpoint_torn_between_its_files_resumes_exactly(reference, tmp_path, capsys):
    """A kill between the renames of state.npz and state.json: the .npz (k + 1) wins."""
    ref_run, ref = reference
    k = 5
    older, newer = tmp_path / "older", tmp_path / "torn"
    solve(capsys, *SETTINGS, "--iterations", k, "--out", older)
    solve(capsys, *SETTINGS, "--iterations", k + 1, "--out", newer)
    shutil.copy(older / "state.json", newer / "state.json")  # json of k, npz of k + 1
    (newer / "result.json").unlink()
    assert json.loads((newer / "state.json").read_text())["iteration"] == k
    assert load_state(newer)[0].iteration == k + 1
    res = solve(capsys, "--resume", newer, "--iterations", ITERATIONS)
    # everything but the stored iteration count (k + 1, extended on resume) is the reference's
    assert (newer / "controller.json").read_text() == (
        (ref_run / "controller.json").read_text())
    assert res["value_mc"] == ref["value_mc"] and res["value_exact"] == ref["value_exact"]
    assert metrics(newer) == metrics(ref_run)


@pytest.mark.parametrize("damage", ["garbage-json", "no-json"])
@pytest.mark.slow  # over a second (docs/testing.md)
def test_the_npz_alone_resumes_whatever_state_json_holds(damage, reference, tmp_path, capsys):
    """state.json is only a readable copy of the counters: garbage there, or no file, does not
    block the checkpoint in state.npz."""
    ref_run, ref = reference
    run = tmp_path / damage
    solve(capsys, *SETTINGS, "--iterations", 5, "--out", run)
    (run / "result.json").unlink()
    if damage == "garbage-json":
        (run / "state.json").write_text('{"iteration": ')
    else:
        (run / "state.json").unlink()
    res = solve(capsys, "--resume", run, "--iterations", ITERATIONS)
    assert (run / "controller.json").read_text() == (ref_run / "controller.json").read_text()
    assert res["value_mc"] == ref["value_mc"] and metrics(run) == metrics(ref_run)


@pytest.mark.parametrize("damage", ["truncate-npz", "garbage-npz", "empty-npz", "flip-npz",
                                    "no-npz", "wrong-shape"])
def test_a_corrupt_checkpoint_is_one_clear_error(damage, reference, tmp_path, capsys):
    """... before anything in the run directory changes (config.toml's resume count too)."""
    ref_run, _ = reference
    run = tmp_path / "damaged"
    shutil.copytree(ref_run, run)
    npz = run / "state.npz"
    raw = npz.read_bytes()
    if damage == "truncate-npz":
        npz.write_bytes(raw[: len(raw) // 2])
    elif damage == "garbage-npz":
        npz.write_bytes(b"not a zip file at all")
    elif damage == "empty-npz":
        npz.write_bytes(b"")
    elif damage == "flip-npz":
        flipped = bytearray(raw)
        flipped[len(raw) // 3] ^= 0xFF
        npz.write_bytes(bytes(flipped))
    elif damage == "no-npz":
        npz.unlink()
    else:  # another run's checkpoint: 2 nodes where the run has 3
        config = gdice.GDiceConfig(n_nodes=2, n_samples=4, n_elites=2)
        state = gdice.init(config, 2, 3, 2)
        save_state(run, gdice.tell(state, config, gdice.ask(state, config), np.arange(4.0))[0])
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    code = cli.main(["solve", "--resume", str(run), "--json"])
    out, err = capsys.readouterr()
    assert code == cli.EXIT_USAGE, err
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before
    assert out == "" and "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("stratagem: error: "), err
    assert "state." in lines[0] or "checkpoint" in lines[0], lines[0]


def test_a_run_stored_before_a_g_dice_field_existed_resumes_with_its_old_behaviour(
        reference, tmp_path, capsys):
    """config.toml of an older version (schema 1: no schema key, no share_rows or
    tied_iterations in [gdice]); those fields' defaults are how G-DICE ran before them,
    so the resume repeats the result, says what it filled in, and stores schema 2."""
    ref_run, ref = reference
    run = tmp_path / "older"
    shutil.copytree(ref_run, run)
    config = run / "config.toml"
    lines = config.read_text().splitlines()
    kept = [ln for ln in lines if not ln.startswith(("share_rows", "tied_iterations", "schema"))]
    assert len(kept) == len(lines) - 3
    config.write_text("\n".join(kept) + "\n")
    code = cli.main(["solve", "--resume", str(run), "--threads", THREADS, "--json"])
    out, err = capsys.readouterr()
    assert code == cli.EXIT_OK, err
    assert "schema 1" in err and "[gdice] share_rows = 0.0" in err
    assert_same_result(run, json.loads(out), ref_run, ref)
    assert f"schema = {SCHEMA}" in config.read_text()


def test_a_run_of_todays_schema_that_lacks_a_setting_is_refused(reference, tmp_path, capsys):
    """A config.toml of today's schema stores every setting: one missing means the file was
    edited."""
    ref_run, _ = reference
    run = tmp_path / "edited"
    shutil.copytree(ref_run, run)
    config = run / "config.toml"
    config.write_text("\n".join(ln for ln in config.read_text().splitlines()
                                if not ln.startswith("share_rows")) + "\n")
    code = cli.main(["solve", "--resume", str(run), "--threads", THREADS, "--json"])
    assert code == cli.EXIT_USAGE
    assert "lacks the settings share_rows" in capsys.readouterr().err


def test_a_run_of_a_newer_schema_is_refused(reference, tmp_path, capsys):
    ref_run, _ = reference
    run = tmp_path / "newer"
    shutil.copytree(ref_run, run)
    config = run / "config.toml"
    config.write_text(config.read_text().replace(f"schema = {SCHEMA}",
                                                 f"schema = {SCHEMA + 1}"))
    code = cli.main(["solve", "--resume", str(run), "--threads", THREADS, "--json"])
    assert code == cli.EXIT_USAGE
    assert "newer stratagem" in capsys.readouterr().err
