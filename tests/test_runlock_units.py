"""``stratagem.runs.runlock`` line by line, in this process: the owner written into the
lock, the refusal's message with and without each part of the owner, what a lock file
that is not an owner reads as, and the hold shared within a process (mutation-tested;
the processes that race for a lock are in test_rundir_lock.py)."""

from __future__ import annotations

import fcntl
import json
import os
import socket

import pytest

from stratagem.errors import RunLockedError, StratagemError
from stratagem.runs import runlock


def test_the_lock_names_this_process_and_goes_when_dropped(tmp_path):
    lock = runlock._Lock.acquire(tmp_path, "train --opponent E1")
    path = tmp_path / runlock.LOCK
    owner = json.loads(path.read_text())
    assert set(owner) == {"pid", "host", "command", "started"}
    assert owner["pid"] == os.getpid() and owner["host"] == socket.gethostname()
    assert owner["command"] == "train --opponent E1"
    assert owner["started"][:4].isdigit() and owner["started"][10] == "T"
    assert owner["started"][-6] in "+-" and len(owner["started"]) == 25  # seconds, an offset
    assert path.read_text().endswith("}\n")
    assert runlock.lock_owner(tmp_path) is None  # held here: nobody else
    assert runlock._Lock.acquire(tmp_path, "other") is lock  # the same process: one hold
    assert lock.valid()
    lock.drop()
    assert not lock.valid() and not path.exists()
    assert sorted(tmp_path.iterdir()) == []  # no temporary file left either


def test_a_lock_held_elsewhere_is_reported_with_its_owner(tmp_path):
    path = tmp_path / runlock.LOCK
    owner = {"pid": 4242, "host": "robot-7", "command": "fuse a b", "started": "2026-12-24T10:00:00+00:00"}
    path.write_text(json.dumps(owner))
    fd = os.open(path, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)  # another open file description holds it: as another process
    try:
        assert runlock.lock_owner(tmp_path) == owner
        with pytest.raises(RunLockedError) as info:
            runlock.check_unlocked(tmp_path, "--resume: ")
        assert info.value.owner == owner
        assert str(info.value) == (
            f"--resume: run directory {tmp_path} is in use by 'stratagem fuse a b' (pid 4242 on "
            f"robot-7, started 2026-12-24T10:00:00+00:00); only one process may write a run "
            f"directory at a time: wait for that run to finish or stop it, or choose another "
            f"--out (a lock left by a process that died is taken over automatically)")
        with pytest.raises(RunLockedError) as again:
            runlock.check_unlocked(tmp_path)  # no prefix by default
        assert str(again.value).startswith(f"run directory {tmp_path} is in use by 'stratagem")
        with pytest.raises(RunLockedError) as taken:
            runlock._Lock.acquire(tmp_path, "train")
        assert str(taken.value).startswith(f"run directory {tmp_path} is in use by 'stratagem "
                                           f"fuse a b' (pid 4242 on robot-7")
        assert json.loads(path.read_text()) == owner  # the live owner's lock untouched
    finally:
        os.close(fd)
    lock = runlock._Lock.acquire(tmp_path, "train")  # released: a stale lock, taken over
    assert json.loads(path.read_text())["command"] == "train"
    lock.drop()


@pytest.mark.parametrize("owner, who", [
    ({}, "a stratagem process (pid ?)"),
    ({"pid": 7}, "a stratagem process (pid 7)"),
    ({"pid": 7, "host": "h"}, "a stratagem process (pid 7 on h)"),
    ({"pid": 7, "command": "solve x", "started": "then"}, "'stratagem solve x' (pid 7, started then)"),
    ({"pid": 7, "host": "", "command": "", "started": ""}, "a stratagem process (pid 7)"),
])
def test_the_refusal_names_what_the_owner_wrote(tmp_path, owner, who):
    err = runlock._locked_error(tmp_path, owner)
    assert str(err).startswith(f"run directory {tmp_path} is in use by {who}; only one process")


@pytest.mark.parametrize("content, read", [
    (b'{"pid": 3}', {"pid": 3}), (b"[1, 2]", {}), (b"not json", {}), (b"", {}),
    (b"\xff\xfe", {}), (b'"text"', {}),
])
def test_a_lock_file_reads_as_its_owner_or_as_nobody_in_particular(tmp_path, content, read):
    path = tmp_path / "lock"
    path.write_bytes(content)
    fd = os.open(path, os.O_RDONLY)
    try:
        assert runlock._read_owner(fd) == read
    finally:
        os.close(fd)


def test_a_directory_without_a_lock_has_no_owner_and_cannot_be_locked_if_missing(tmp_path):
    assert runlock.lock_owner(tmp_path) is None
    runlock.check_unlocked(tmp_path)
    with pytest.raises(StratagemError) as info:
        runlock._Lock.acquire(tmp_path / "missing", "train")
    assert str(info.value) == (f"cannot lock run directory {tmp_path / 'missing'}: "
                               f"No such file or directory")


def test_a_stale_lock_is_replaced_only_while_it_is_the_same_file(tmp_path):
    path = tmp_path / runlock.LOCK
    path.write_text("{}")
    tmp = tmp_path / "ours.tmp"
    tmp.write_text('{"pid": 1}')
    assert runlock._Lock._take_over_stale(path, str(tmp), tmp_path) is True
    assert path.read_text() == '{"pid": 1}' and not tmp.exists()
    path.unlink()
    assert runlock._Lock._take_over_stale(path, str(tmp), tmp_path) is False  # gone meanwhile


def test_a_stale_lock_that_changed_meanwhile_is_looked_at_again(tmp_path, monkeypatch):
    path = tmp_path / runlock.LOCK
    path.write_text("{}")
    tmp = tmp_path / "ours.tmp"
    tmp.write_text("{}")
    real_stat = os.stat

    def gone(p, *a, **k):
        if str(p) == str(path):
            raise FileNotFoundError(p)
        return real_stat(p, *a, **k)

    monkeypatch.setattr(runlock.os, "stat", gone)  # removed after we opened it
    assert runlock._Lock._take_over_stale(path, str(tmp), tmp_path) is False
    other = tmp_path / "other"
    other.write_text("{}")

    def replaced(p, *a, **k):
        return real_stat(other if str(p) == str(path) else p, *a, **k)

    monkeypatch.setattr(runlock.os, "stat", replaced)  # another file there now
    assert runlock._Lock._take_over_stale(path, str(tmp), tmp_path) is False
    assert tmp.exists() and path.read_text() == "{}"  # nothing replaced


def test_a_lock_that_cannot_be_written_names_the_file_and_the_reason(tmp_path, monkeypatch):
    def full(fd, data):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(runlock.os, "write", full)
    with pytest.raises(StratagemError) as info:
        runlock._Lock.acquire(tmp_path, "train")
    assert str(info.value) == (f"cannot lock run directory {tmp_path}: cannot write "
                               f"{tmp_path / runlock.LOCK}: No space left on device")
    assert sorted(tmp_path.iterdir()) == []  # the private file removed


def test_a_lock_that_keeps_changing_is_given_up_after_a_hundred_tries(tmp_path, monkeypatch):
    """Each try links the private file as the lock; when a lock is there and is no stale one
    to take over (it appeared, or changed, meanwhile), the next try begins: after 100 the
    acquisition gives up with the directory named, the other lock untouched, no file left."""
    path = tmp_path / runlock.LOCK
    path.write_text('{"pid": 1, "host": "elsewhere"}\n')
    tries = []

    def changed(lock_path, tmp, directory):
        tries.append(lock_path)
        return False

    monkeypatch.setattr(runlock._Lock, "_take_over_stale", staticmethod(changed))
    with pytest.raises(StratagemError) as info:
        runlock._Lock.acquire(tmp_path, "train")
    assert str(info.value) == f"cannot lock run directory {tmp_path}: it keeps changing"
    assert tries == [path] * 100
    assert sorted(tmp_path.iterdir()) == [path]  # the private file removed
    assert path.read_text() == '{"pid": 1, "host": "elsewhere"}\n'
