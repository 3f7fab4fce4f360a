"""Every file a command writes is written atomically, never through a symlink (issue 12)."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from stratagem import atomic
from stratagem.errors import StratagemError, UserEnvironmentError

SRC = str(Path(__file__).resolve().parents[1] / "src")
ENV = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}


def test_a_symlink_target_is_refused_and_what_it_points_at_is_untouched(tmp_path):
    victim = tmp_path / "precious.txt"
    victim.write_text("keep me")
    link = tmp_path / "out.gif"
    link.symlink_to(victim)
    with pytest.raises(UserEnvironmentError, match="out.gif: it is a symbolic link"):
        atomic.atomic_write_text(link, "new")
    assert victim.read_text() == "keep me" and link.is_symlink()
    assert isinstance(UserEnvironmentError("x", "y"), StratagemError)  # the CLI exits 2


def test_a_symlink_target_of_a_figure_is_refused(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    victim = tmp_path / "precious.png"
    victim.write_bytes(b"keep")
    link = tmp_path / "fig.png"
    link.symlink_to(victim)
    fig = plt.figure()
    with pytest.raises(UserEnvironmentError, match="symbolic link"):
        atomic.save_figure(fig, link)
    plt.close(fig)
    assert victim.read_bytes() == b"keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png", "precious.png"]


def test_disk_full_keeps_the_old_file_and_names_path_and_reason(tmp_path, monkeypatch):
    target = tmp_path / "table.md"
    target.write_text("old table")

    real_fsync = os.fsync

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(UserEnvironmentError) as info:
        atomic.atomic_write_text(target, "new table")
    monkeypatch.setattr(os, "fsync", real_fsync)
    assert str(info.value) == f"cannot write {target}: No space left on device"
    assert info.value.path == target and info.value.reason == "No space left on device"
    assert target.read_text() == "old table"
    assert [p.name for p in tmp_path.iterdir()] == ["table.md"], "temp file left behind"


def test_a_name_that_is_not_utf8_is_an_environment_error(tmp_path):
    bad = Path(os.fsdecode(bytes(tmp_path) + b"/no-such-dir-\xff/out.png"))
    with pytest.raises(UserEnvironmentError) as info:
        atomic.atomic_write_text(bad, "x")
    msg = str(info.value)
    assert "\\xff" in msg and "No such file or directory" in msg
    msg.encode("utf-8")  # printable: no lone surrogates


def test_a_writer_error_that_is_not_the_environment_passes_through(tmp_path):
    target = tmp_path / "x.png"
    with pytest.raises(ZeroDivisionError), atomic.atomic_path(target):
        1 / 0  # noqa: B018
    assert not list(tmp_path.iterdir())


GIF_ON_FULL_DISK = textwrap.dedent("""
    import resource, signal, sys
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of a kill, as on a full disk
    from stratagem.domains import ctf
    from stratagem.domains.ctf.render import render_gif
    from stratagem.engine import trace
    from stratagem.errors import UserEnvironmentError
    d = ctf.make_domain(ctf.CTFConfig(horizon=12), opponent="E2")
    tr = trace(d, ctf.scripted_controller(d, "sweep"), seed=0, episode=1)
    resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))
    try:
        render_gif(d, tr, sys.argv[1])
    except UserEnvironmentError as exc:
        print(exc)
        sys.exit(2)
""")


@pytest.mark.slow  # over a second (docs/testing.md)
def test_render_over_an_existing_gif_on_a_full_disk_keeps_the_old_gif(tmp_path):
    gif = tmp_path / "episode.gif"
    gif.write_bytes(b"GIF89a old replay")
    p = subprocess.run([sys.executable, "-c", GIF_ON_FULL_DISK, str(gif)], env=ENV,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2, p.stderr
    assert p.stdout.strip() == f"cannot write {gif}: File too large", p.stdout
    assert gif.read_bytes() == b"GIF89a old replay", "the old GIF was destroyed"
    assert [x.name for x in tmp_path.iterdir()] == ["episode.gif"], "a torn file was left"
