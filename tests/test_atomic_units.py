"""``stratagem.atomic`` line by line: the figure format chosen from the suffix, the
messages of a refused target, text that cannot be encoded, the reasons given (each
checked against the file left behind; mutation-tested)."""

from __future__ import annotations

from pathlib import Path

import pytest

from stratagem import atomic
from stratagem.errors import UserEnvironmentError


class FakeFigure:
    """Records each ``savefig`` call and writes a file where it was told to."""

    def __init__(self):
        self.calls = []

    def savefig(self, target, **kwargs):
        self.calls.append((Path(target), kwargs))
        Path(target).write_bytes(b"figure:" + kwargs["format"].encode())


@pytest.mark.parametrize("name, given, fmt", [
    ("plot.png", {}, "png"), ("plot.PNG", {}, "png"), ("plot.svg", {}, "svg"),
    ("plot", {}, "png"), ("plot.png", {"format": "pdf"}, "pdf"), ("plot.Pdf", {}, "pdf"),
])
def test_save_figure_takes_the_format_from_the_suffix_else_png(tmp_path, name, given, fmt):
    fig = FakeFigure()
    target = tmp_path / name
    assert atomic.save_figure(fig, str(target), dpi=50, **given) == target
    ((written, kwargs),) = fig.calls
    assert kwargs == {"format": fmt, "dpi": 50}
    assert written.parent == tmp_path and written.name.endswith(".tmp" + target.suffix)
    assert written.name.startswith(f".{name}.")
    assert target.read_bytes() == b"figure:" + fmt.encode()
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]  # no temporary file left


def test_check_target_gives_a_path_and_refuses_links_with_the_reason(tmp_path):
    assert atomic.check_target(str(tmp_path / "a.json")) == tmp_path / "a.json"
    link = tmp_path / "link.json"
    link.symlink_to(tmp_path / "elsewhere.json")
    with pytest.raises(UserEnvironmentError) as info:
        atomic.check_target(link)
    assert str(info.value) == (
        f"cannot write {link}: it is a symbolic link; stratagem does not write through links "
        f"it did not create (remove the link or choose another path)")
    assert info.value.path == link
    long = tmp_path / ("x" * 300)
    with pytest.raises(UserEnvironmentError) as info:  # is_symlink itself fails
        atomic.check_target(long)
    assert info.value.reason == "File name too long" and info.value.path == long


def test_text_that_cannot_be_encoded_leaves_the_old_file(tmp_path):
    target = tmp_path / "notes.txt"
    target.write_text("old")
    with pytest.raises(UserEnvironmentError) as info:
        atomic.atomic_write_text(target, "half \udcff")
    assert info.value.path == target
    assert str(info.value) == (f"cannot write {target}: the name or text cannot be encoded on "
                               f"this system (not valid UTF-8)")
    assert target.read_text() == "old" and sorted(tmp_path.iterdir()) == [target]
    atomic.atomic_write_text(str(target), "naïve – ok")
    assert target.read_bytes() == "naïve – ok".encode()


def test_the_reason_is_the_systems_words_else_the_exception():
    assert atomic._reason(OSError(28, "No space left on device")) == "No space left on device"
    assert atomic._reason(OSError("no errno")) == "no errno"
    assert atomic._reason(ValueError("odd")) == "odd"
    assert atomic._reason(UnicodeEncodeError("utf-8", "x", 0, 1, "bad")) == (
        "the name or text cannot be encoded on this system (not valid UTF-8)")


def test_the_written_file_and_its_folder_are_synced(tmp_path, monkeypatch):
    synced = []
    real = atomic.os.fsync

    def fsync(fd):
        synced.append(fd)
        return real(fd)

    monkeypatch.setattr(atomic.os, "fsync", fsync)
    atomic.atomic_write_bytes(tmp_path / "x.bin", b"\x00\x01")
    assert (tmp_path / "x.bin").read_bytes() == b"\x00\x01"
    assert len(synced) == 2  # the file, then its folder
