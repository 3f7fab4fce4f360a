"""The progress line a user sees in a terminal: it appears, it updates, it says the seconds
per iteration and the time left, and it is absent with ``--json``; a long run says so once."""

from __future__ import annotations

import json
import os
import pty
import re
import select
import subprocess
import sys
import time

import pytest

from stratagem import gdice_loop

ARGS = ["solve", "dectiger", "--nodes", "3", "--iterations", "25", "--samples", "60",
        "--episodes", "200", "--final-episodes", "50", "--no-polish", "--threads", "1"]


def _in_terminal(argv: list[str], tmp_path) -> tuple[str, int]:
    """Run ``python -m stratagem ARGV`` with stdout and stderr on a pseudo-terminal."""
    leader, follower = pty.openpty()
    env = {**os.environ, "COLUMNS": "160", "TERM": "xterm"}
    env.pop("NO_COLOR", None)
    p = subprocess.Popen([sys.executable, "-m", "stratagem", *argv, "--out", str(tmp_path / "r")],
                         stdin=follower, stdout=follower, stderr=follower, env=env,
                         cwd=tmp_path, close_fds=True)
    os.close(follower)
    chunks, deadline = [], time.monotonic() + 300
    while time.monotonic() < deadline:
        ready, _, _ = select.select([leader], [], [], 1.0)
        if ready:
            try:
                data = os.read(leader, 65536)
            except OSError:  # the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        elif p.poll() is not None:
            break
    code = p.wait(timeout=60)
    os.close(leader)
    text = b"".join(chunks).decode("utf-8", "replace")
    return re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", text), code  # the terminal's colours and moves


@pytest.mark.slow  # over a second (docs/testing.md)
def test_the_progress_line_appears_and_updates_in_a_terminal(tmp_path):
    text, code = _in_terminal(ARGS, tmp_path)
    assert code == 0, text[-2000:]
    shown = {int(m) for m in re.findall(r"(\d+)/25 best", text)}
    assert len(shown) >= 2, text[-2000:]  # redrawn as the iterations go (not only at the end)
    assert 25 in shown
    assert re.search(r"elite mean -?\d+\.\d\d  \d+\.\d\d s/it  ETA \d+:\d\d", text), text[-2000:]


@pytest.mark.slow  # over a second (docs/testing.md)
def test_json_shows_no_progress_line(tmp_path):
    text, code = _in_terminal([*ARGS, "--json"], tmp_path)
    assert code == 0, text[-2000:]
    assert "s/it" not in text and "ETA" not in text
    json.loads(text.replace("\r\n", "\n"))  # the terminal holds the JSON object and nothing else


def test_a_run_estimated_over_ten_minutes_says_so_once_with_how_to_shorten_it(monkeypatch,
                                                                             capsys):
    clock = iter([0.0, 40.0, 80.0, 120.0])  # 40 s per iteration, 100 iterations
    monkeypatch.setattr(gdice_loop.time, "perf_counter", lambda: next(clock))
    with gdice_loop._Progress("G-DICE x", 100, 0, enabled=True) as bar:
        for i in (1, 2, 3):
            bar.update({"iteration": i, "best_ever": 1.0, "elite_mean": 0.5})
    err = capsys.readouterr().err
    assert err.count("note: about") == 1
    assert "1:06:00 to go at 40.0 s per iteration" in err  # 99 iterations left x 40 s
    assert "--iterations" in err and "--resume" in err


def test_a_short_run_prints_no_note(monkeypatch, capsys):
    clock = iter([0.0, 1.0, 2.0])
    monkeypatch.setattr(gdice_loop.time, "perf_counter", lambda: next(clock))
    with gdice_loop._Progress("G-DICE x", 100, 0, enabled=True) as bar:
        for i in (1, 2):
            bar.update({"iteration": i, "best_ever": 1.0, "elite_mean": 0.5})
    assert "note:" not in capsys.readouterr().err


def test_the_episode_bar_of_a_worker_pool_leaves_nothing_in_a_log_file(capfd):
    """A bar that erases itself is for terminals: written to a file it left blank lines."""
    from stratagem.domains.python_pool import _Bar

    with _Bar(True, "episodes of a domain", 10) as bar:
        bar.advance(10)
    assert bar._progress is None
    assert capfd.readouterr().err == ""


def test_the_episode_bar_of_a_worker_pool_counts_episodes_in_a_terminal(monkeypatch):
    """In a terminal the bar shows its label and the episodes done of the total as they
    advance, and erases itself at the end (transient); disabled, it shows nothing."""
    import io

    import rich.console

    from stratagem.domains.python_pool import _Bar

    screen = io.StringIO()

    class Terminal(rich.console.Console):
        def __init__(self, **kw):
            kw.pop("stderr", None)
            super().__init__(file=screen, force_terminal=True, width=100, **kw)

    monkeypatch.setattr(rich.console, "Console", Terminal)
    with _Bar(True, "episodes of a domain", 12) as bar:
        assert bar._progress is not None
        bar.advance(5)
        bar.advance(2)
        bar._progress.refresh()
        shown = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", screen.getvalue())
        assert "episodes of a domain" in shown and "7/12" in shown, shown
        assert bar._progress.live.transient
    with _Bar(False, "episodes of a domain", 12) as off:
        off.advance(3)
    assert off._progress is None
