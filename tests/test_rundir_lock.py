"""Run directories are owned by one process at a time (issue 12); real processes, real races."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from stratagem.errors import RunLockedError, StratagemError
from stratagem.runs import rundir

SRC = str(Path(__file__).resolve().parents[1] / "src")
ENV = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}

HOLDER = textwrap.dedent("""
    import sys
    from stratagem.runs import rundir
    run = rundir.RunDir(rundir.Path(sys.argv[1]), "solve", resumed=sys.argv[2] == "resume")
    run.ensure()
    print("locked", flush=True)
    sys.stdin.readline()  # hold the lock until told to go
""")


def _holder(path: Path, mode: str = "new") -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", HOLDER, str(path), mode], env=ENV,
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    line = p.stdout.readline()
    assert line.strip() == "locked", p.stderr.read()
    return p


def _finish(p: subprocess.Popen) -> None:
    p.stdin.write("\n")
    p.stdin.flush()
    assert p.wait(timeout=30) == 0, p.stderr.read()


def test_a_second_process_is_refused_naming_the_owner_and_gets_it_once_released(tmp_path):
    d = tmp_path / "run"
    owner = _holder(d)
    try:
        assert (d / rundir.LOCK).is_file()
        with pytest.raises(RunLockedError) as info:
            rundir.RunDir(d, "solve").ensure()
        msg = str(info.value)
        assert f"pid {owner.pid}" in msg and "in use by 'stratagem solve'" in msg, msg
        assert info.value.owner["pid"] == owner.pid
        with pytest.raises(RunLockedError):  # checked before any work, too
            rundir.check_new(d)
        assert rundir.lock_owner(d)["pid"] == owner.pid
    finally:
        _finish(owner)
    assert not (d / rundir.LOCK).exists(), "a clean exit leaves no lock behind"
    assert rundir.lock_owner(d) is None
    run = rundir.RunDir(d, "solve").ensure()  # free now
    assert json.loads((d / rundir.LOCK).read_text())["pid"] == os.getpid()
    run.release()
    assert not (d / rundir.LOCK).exists()


def test_a_resumer_is_refused_while_the_run_is_live(tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    (d / rundir.CONFIG).write_text('[run]\ncommand = "solve"\n')
    (d / "state.npz").write_bytes(b"")
    owner = _holder(d, "resume")
    try:
        with pytest.raises(RunLockedError, match=rf"--resume {d}: run directory .*\(pid {owner.pid} "):
            rundir.open_for_resume(d, "solve")
    finally:
        _finish(owner)
    run = rundir.open_for_resume(d, "solve").ensure()
    assert run.locked
    run.release()


def test_the_stale_lock_of_a_killed_process_is_taken_over(tmp_path):
    d = tmp_path / "run"
    owner = _holder(d)
    owner.send_signal(signal.SIGKILL)
    owner.wait(timeout=30)
    assert (d / rundir.LOCK).is_file(), "SIGKILL cannot clean up: the lock stays, stale"
    assert rundir.lock_owner(d) is None
    rundir.check_new(d)  # a stale lock alone is not content
    with rundir.RunDir(d, "solve").ensure() as run:
        assert run.locked
        assert json.loads((d / rundir.LOCK).read_text())["pid"] == os.getpid()
    assert not (d / rundir.LOCK).exists()


RACER = textwrap.dedent("""
    import os, sys, time
    from stratagem.runs import rundir
    from stratagem.errors import RunLockedError, StratagemError
    path, go, mode = rundir.Path(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
    while time.time() < go:
        pass
    try:
        if mode == "default":
            import datetime
            now = datetime.datetime(2026, 1, 2, 3, 4, 5)
            run = rundir.RunDir(rundir.default_path("solve", path, now=now), "solve",
                                default_name=True)
        else:
            run = rundir.prepare(path, "solve")
        run.ensure()
        (run.path / "mine").write_text(str(os.getpid()))
        time.sleep(0.5)
        print("OK", run.path, flush=True)
    except RunLockedError as exc:
        print("LOCKED", exc, flush=True)
    except StratagemError as exc:
        print("REFUSED", exc, flush=True)
""")


def _race(path: Path, mode: str, n: int = 4) -> list[str]:
    go = time.time() + 2.0
    procs = [subprocess.Popen([sys.executable, "-c", RACER, str(path), str(go), mode], env=ENV,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(n)]
    outs = []
    for p in procs:
        out, err = p.communicate(timeout=60)
        assert p.returncode == 0, err
        outs.append(out.strip())
    return outs


@pytest.mark.slow  # over a second (docs/testing.md)
def test_racing_writers_of_one_out_directory_one_wins(tmp_path):
    d = tmp_path / "out"
    outs = _race(d, "out")
    assert sum(o.startswith("OK") for o in outs) == 1, outs
    assert all(o.startswith(("OK", "LOCKED", "REFUSED")) for o in outs), outs
    assert [p.name for p in d.iterdir()] == ["mine"], "the losers wrote nothing"


@pytest.mark.slow  # over a second (docs/testing.md)
def test_default_run_names_are_unique_within_one_second(tmp_path):
    outs = _race(tmp_path, "default")
    assert all(o.startswith("OK") for o in outs), outs
    paths = {o.split()[1] for o in outs}
    assert len(paths) == len(outs), outs
    assert {Path(p).name for p in paths} == {"solve-20260102-030405", "solve-20260102-030405-2",
                                             "solve-20260102-030405-3",
                                             "solve-20260102-030405-4"}


def test_in_process_reentry_and_release(tmp_path):
    d = tmp_path / "run"
    a = rundir.RunDir(d, "solve").ensure()
    b = rundir.RunDir(d, "solve", resumed=True).ensure()  # the same process: allowed
    assert a.locked and b.locked
    del a, b  # garbage collection lets go of the lock
    assert not (d / rundir.LOCK).exists()
    with pytest.raises(StratagemError, match="not empty"):
        (d / "x").write_text("")
        rundir.RunDir(d, "solve").ensure()
    assert not (d / rundir.LOCK).exists(), "a refused ensure gives the lock back"


def _solve(out: Path, iterations: int, extra=()) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "stratagem", "solve", "dectiger", "--nodes", "2", "--samples", "20",
         "--elites", "5", "--episodes", "20", "--iterations", str(iterations), "--quiet",
         "--out", str(out), *extra],
        env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow  # over a second (docs/testing.md)
def test_two_solves_into_one_out_at_once(tmp_path):
    d = tmp_path / "out"
    procs = [_solve(d, 40), _solve(d, 40)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    codes = sorted(c for c, _ in results)
    assert codes == [0, 2], results
    err = next(e for c, e in results if c == 2)
    assert "in use by 'stratagem solve'" in err or "not empty" in err, err
    lines = (d / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["iteration"] for x in lines] == list(range(1, 41)), "interleaved"
    assert not (d / rundir.LOCK).exists()
