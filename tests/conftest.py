"""Shared fixtures: the benchmark problems, loaded once per session.

Also: a suite started in the background by a shell without job control (``make test &``
in a script, ``nohup``) runs with SIGINT ignored, and every child it starts inherits
that, so the Ctrl-C tests' children could not be interrupted at all (two fresh-clone
runs failed so). The suite's own process gets Python's default handler back here; a
user's ``nohup stratagem ...`` still ignores Ctrl-C, as it should.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import ipaddress
import signal
import tempfile
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[2] / "shared"
PROBLEMS = SHARED / "problems" / "dpomdp"

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

_RAY_DEPTH = [0]


@contextlib.contextmanager
def ray_turn():
    """Wait for this machine's turn to start Ray. Two Ray clusters started at once (two
    pytest workers of ``make test``'s ``-n auto``, or two checkouts' suites) starved each
    other's worker processes on 2 cores ("Failed to startup worker after retrying 5
    times"), so every test that starts Ray holds one machine-wide lock (re-entrant here)."""
    if _RAY_DEPTH[0]:
        _RAY_DEPTH[0] += 1
        try:
            yield
        finally:
            _RAY_DEPTH[0] -= 1
        return
    with open(Path(tempfile.gettempdir()) / "stratagem-tests-ray.lock", "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        _RAY_DEPTH[0] = 1
        try:
            yield
        finally:
            _RAY_DEPTH[0] = 0
            fcntl.flock(f, fcntl.LOCK_UN)


def _children() -> dict[int, list[int]]:
    """Every process's children, from /proc (Linux)."""
    kids: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue  # it ended
        ppid = int(text.rsplit(")", 1)[1].split()[1])
        kids.setdefault(ppid, []).append(int(stat.parent.name))
    return kids


def listening_addresses(root: int) -> dict[str, list[int]]:
    """The local addresses (``ip:port``) that process ``root`` and its descendants listen
    on over TCP, each with the pids listening there: read from /proc/net/tcp{,6} and the
    processes' socket descriptors (Linux; no psutil)."""
    kids = _children()
    pids, todo = set(), [root]
    while todo:
        pid = todo.pop()
        if pid not in pids:
            pids.add(pid)
            todo.extend(kids.get(pid, []))
    inodes: dict[str, set[int]] = {}
    for pid in pids:
        try:
            fds = list(Path(f"/proc/{pid}/fd").iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                target = fd.readlink().name
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.setdefault(target[8:-1], set()).add(pid)
    found: dict[str, list[int]] = {}
    for table, v6 in (("tcp", False), ("tcp6", True)):
        try:
            lines = Path(f"/proc/net/{table}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if f[3] != "0A" or f[9] not in inodes:  # 0A: LISTEN
                continue
            hexip, hexport = f[1].split(":")
            raw = bytes.fromhex(hexip)
            # /proc prints each 32-bit word in host (little-endian) order
            raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
            ip = ipaddress.ip_address(raw)
            if v6 and ip.ipv4_mapped is not None:
                ip = ip.ipv4_mapped
            found[f"{ip}:{int(hexport, 16)}"] = sorted(inodes[f[9]])
    return found


def not_loopback(addresses: dict[str, list[int]]) -> dict[str, list[int]]:
    """The entries of ``listening_addresses`` on any address but the loopback one."""
    return {a: p for a, p in addresses.items()
            if not ipaddress.ip_address(a.rsplit(":", 1)[0]).is_loopback}


@pytest.fixture(autouse=True)
def _ray_turn(request):
    """Tests marked ``ray`` start a Ray cluster: one at a time (``ray_turn``)."""
    if request.node.get_closest_marker("ray") is None:
        yield
    else:
        with ray_turn():
            yield


@functools.cache
def load_problem(name: str, discount: float | None = None):
    """A TabularModel of a shipped benchmark problem (cached)."""
    from stratagem.domains.dpomdp import load_dpomdp, problem_path

    model = load_dpomdp(problem_path(name))
    return model if discount is None else model.with_discount(discount)


@pytest.fixture(scope="session")
def problem():
    """Fixture form of ``load_problem``."""
    return load_problem


# The files that take longest under ``make test`` (``--durations=0`` on a fresh clone, 2
# cores), longest first. ``-n auto --dist loadfile`` hands whole files to the workers in
# collection order, so these go first: a long file started last would run on alone while
# the other worker sits idle (longest-first scheduling).
LONGEST_FILES = ("test_readme.py", "test_cli_ctf.py", "test_mpe_example.py",
                 "test_contract.py", "test_hostile.py", "test_python_domain.py",
                 "test_polish.py", "test_user_code.py", "test_ctf_measure.py", "test_ray.py")


def pytest_collection_modifyitems(config, items):
    """Put the longest files first (each file's tests stay together and in order)."""
    rank = {name: i for i, name in enumerate(LONGEST_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))
