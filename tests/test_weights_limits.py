"""Switching-weights files are read within the input limit, archives included: a file over
it, or a small .npz whose array unpacks past it, is refused naming the file, before any of
it is loaded."""

from __future__ import annotations

import numpy as np
import pytest

from stratagem.domains.ctf.weights import load_weights
from stratagem.errors import ConfigError

TACTICS = ("E1", "E2", "E3", "E4")


def _u():
    return np.full((3, 4, 4), 0.25)


def test_a_weights_file_within_the_limit_loads(tmp_path, monkeypatch):
    path = tmp_path / "u.npz"
    np.savez(path, weights=_u())
    monkeypatch.setenv("STRATAGEM_MAX_INPUT_BYTES", "100000")
    assert load_weights(path, 3, TACTICS).shape == (1, 3, 4, 4)


def test_a_weights_file_over_the_limit_is_refused(tmp_path, monkeypatch):
    path = tmp_path / "u.json"
    path.write_text("[" + " " * 5000 + "]")
    monkeypatch.setenv("STRATAGEM_MAX_INPUT_BYTES", "1000")
    with pytest.raises(ConfigError, match=r"u\.json.*1000"):
        load_weights(path, 3, TACTICS)


def test_a_small_archive_of_a_huge_array_is_refused_before_it_is_unpacked(tmp_path, monkeypatch):
    path = tmp_path / "bomb.npz"
    np.savez_compressed(path, weights=np.zeros((200, 3, 4, 4), dtype=np.float64))
    assert path.stat().st_size < 2000  # zeros compress to almost nothing
    monkeypatch.setenv("STRATAGEM_MAX_INPUT_BYTES", "20000")  # the array is 76800 bytes
    with pytest.raises(ConfigError, match=r"bomb\.npz.*unpacks to \d+ bytes"):
        load_weights(path, 3, TACTICS)
