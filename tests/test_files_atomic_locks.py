"""Files: whose a run directory's lock is, and where a temporary file lives.

A lock is live while a process holds its ``flock``, whatever pid the file names: a
dead process's pid can come back as another live process, and a live holder's file may
name anything (a hand-edited or half-copied lock). So a lock naming a live pid but held
by nobody is taken over, and a held lock naming a dead pid is refused. An atomic write
renames a temporary file over its target, which is atomic only within one folder: the
temporary file must live beside the target (not in the working or the system's
temporary folder), and no failure may leave it behind.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest

from stratagem import atomic
from stratagem.errors import RunLockedError, UserEnvironmentError
from stratagem.runs import rundir

SRC = str(Path(__file__).resolve().parents[1] / "src")
ENV = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
NO_SUCH_PID = 2**22 + 1  # above the largest pid_max Linux allows: no process has it

# holds a hand-written lock file (naming pid argv[2]) with flock, until stdin closes
HOLD_FILE = textwrap.dedent("""
    import fcntl, json, os, sys
    path = sys.argv[1]
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    os.write(fd, json.dumps({"pid": int(sys.argv[2]), "command": "train"}).encode())
    fcntl.flock(fd, fcntl.LOCK_EX)
    print("held", flush=True)
    sys.stdin.readline()
""")

ASK_OWNER = "import sys; from stratagem.runs import rundir; print(rundir.lock_owner(sys.argv[1]))"


def others(d: Path) -> list[str]:
    """What the run directory holds besides its lock file."""
    return sorted(p.name for p in d.iterdir() if p.name != rundir.LOCK)


def test_a_lock_naming_a_live_pid_but_held_by_nobody_is_taken_over(tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    live = os.getppid()  # a process that is alive (pytest's parent), but holds no flock
    (d / rundir.LOCK).write_text(json.dumps({"pid": live, "command": "solve"}))
    assert rundir.lock_owner(d) is None
    with rundir.RunDir(d, "solve").ensure() as run:
        assert run.locked
        assert json.loads((d / rundir.LOCK).read_text())["pid"] == os.getpid()
        # another process sees the lock live, and ours
        seen = subprocess.run([sys.executable, "-c", ASK_OWNER, str(d)], env=ENV,
                              capture_output=True, text=True, timeout=60)
        assert f"'pid': {os.getpid()}" in seen.stdout, seen.stderr
        assert others(d) == []  # the private temporary lock file is gone
    assert not (d / rundir.LOCK).exists()


@pytest.mark.parametrize("content", [b"", b"\x00\xffnot json", b"[1, 2]"])
def test_a_broken_lock_file_held_by_nobody_is_taken_over(tmp_path, content):
    d = tmp_path / "run"
    d.mkdir()
    (d / rundir.LOCK).write_bytes(content)
    with rundir.RunDir(d, "solve").ensure():
        assert json.loads((d / rundir.LOCK).read_text())["pid"] == os.getpid()
        assert others(d) == []


def test_a_held_lock_is_live_whatever_pid_it_names(tmp_path):
    d = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-c", HOLD_FILE, str(d / rundir.LOCK),
                          str(NO_SUCH_PID)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "held", p.stderr.read()
        with pytest.raises(RunLockedError, match=rf"in use by 'stratagem train' \(pid {NO_SUCH_PID}\)"):
            rundir.RunDir(d, "solve").ensure()
        assert rundir.lock_owner(d) == {"pid": NO_SUCH_PID, "command": "train"}
        assert others(d) == []  # the refused attempt left no temporary file
        assert json.loads((d / rundir.LOCK).read_text())["pid"] == NO_SUCH_PID  # untouched
    finally:
        p.stdin.close()
        p.wait(timeout=30)
    with rundir.RunDir(d, "solve").ensure():  # its holder gone: stale, taken over
        assert json.loads((d / rundir.LOCK).read_text())["pid"] == os.getpid()


# --- where the temporary file of an atomic write lives ----------------------------------


def test_the_temporary_file_is_beside_the_target_not_in_the_working_or_temp_folder(tmp_path,
                                                                                  monkeypatch):
    elsewhere, out = tmp_path / "cwd", tmp_path / "out" / "deep"
    elsewhere.mkdir()
    out.mkdir(parents=True)
    monkeypatch.chdir(elsewhere)
    monkeypatch.setattr(tempfile, "tempdir", str(elsewhere))  # the system's temporary folder
    renames = []
    real = os.replace

    def spy(src, dst):
        renames.append((Path(src), Path(dst)))
        return real(src, dst)

    monkeypatch.setattr(os, "replace", spy)
    target = Path(os.path.relpath(out / "table.md", elsewhere))  # a relative target
    atomic.atomic_write_text(target, "new")
    (src, dst), = renames
    assert src.resolve().parent == out.resolve() and dst == target
    assert src.name.startswith(".table.md.") and src.name.endswith(".tmp.md")
    with atomic.atomic_path(out / "fig.png") as tmp:
        assert tmp.parent == out and tmp.suffix == ".png"
        tmp.write_bytes(b"png")
    assert (out / "table.md").read_text() == "new" and (out / "fig.png").read_bytes() == b"png"
    assert sorted(p.name for p in out.iterdir()) == ["fig.png", "table.md"]
    assert list(elsewhere.iterdir()) == []


def test_no_failure_leaves_the_temporary_file_behind(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("old")
    # the rename fails: the target is a folder
    (out / "taken").mkdir()
    with pytest.raises(UserEnvironmentError, match=rf"^cannot write {out / 'taken'}: "):
        atomic.atomic_write_text(out / "taken", "x")
    # the writer is interrupted (Ctrl-C is no Exception)
    with pytest.raises(KeyboardInterrupt), atomic.atomic_path(out / "keep.txt") as tmp:
        tmp.write_text("half")
        raise KeyboardInterrupt
    # the writer fails
    with pytest.raises(ValueError), atomic.atomic_path(out / "new.txt") as tmp:
        tmp.write_text("half")
        raise ValueError("bad data")
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt", "taken"]
    assert (out / "keep.txt").read_text() == "old" and list((out / "taken").iterdir()) == []
