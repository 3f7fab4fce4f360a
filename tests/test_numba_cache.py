"""stratagem.numba_cache: a package's numba cache is dropped when any of its files changed."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from stratagem import numba_cache


def _package(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "__pycache__").mkdir(parents=True)
    (pkg / "a.py").write_text("X = 1\n")
    (pkg / "b.py").write_text("Y = 2\n")
    return pkg


def _cached(pkg):
    for name in ("a.f-3.py311.nbi", "a.f-3.py311.1.nbc", "b.g-7.py311.nbi"):
        (pkg / "__pycache__" / name).write_bytes(b"old")
    (pkg / "__pycache__" / "a.cpython-311.pyc").write_bytes(b"bytecode")


def test_the_cache_goes_when_any_file_changes_and_stays_otherwise(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    pkg = _package(tmp_path)
    _cached(pkg)
    assert numba_cache.drop_stale(pkg)  # no stamp yet: dropped
    left = sorted(p.name for p in (pkg / "__pycache__").iterdir())
    assert left == ["a.cpython-311.pyc", numba_cache.STAMP]  # bytecode kept
    _cached(pkg)
    assert not numba_cache.drop_stale(pkg)  # unchanged sources: the cache stays
    assert len(list((pkg / "__pycache__").glob("*.nb[ic]"))) == 3
    (pkg / "b.py").write_text("Y = 3\n")  # only a callee's file changes
    assert numba_cache.drop_stale(pkg)
    assert not list((pkg / "__pycache__").glob("*.nb[ic]"))
    (pkg / "c.py").write_text("")  # a new file counts too
    assert numba_cache.drop_stale(pkg)


def test_nothing_is_touched_when_numba_caches_elsewhere(tmp_path, monkeypatch):
    pkg = _package(tmp_path)
    _cached(pkg)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert not numba_cache.drop_stale(pkg)
    assert len(list((pkg / "__pycache__").glob("*.nb[ic]"))) == 3


def test_a_cache_folder_that_cannot_be_written_is_no_error(tmp_path, monkeypatch):
    # a file where __pycache__ should be: no folder to write in, as on a read-only install
    # (chmod would not stop root, who runs CI)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    pkg = _package(tmp_path)
    (pkg / "__pycache__").rmdir()
    (pkg / "__pycache__").write_text("not a folder")
    assert not numba_cache.drop_stale(pkg)
    assert (pkg / "__pycache__").read_text() == "not a folder"


@pytest.mark.slow  # over a second (docs/testing.md)
def test_a_stale_caller_of_an_edited_callee_is_recompiled(tmp_path):
    # the real hazard: f in a.py calls g in b.py, both cached; b.py changes alone
    pkg = tmp_path / "hz"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        "from pathlib import Path\nfrom stratagem.numba_cache import drop_stale\n"
        "drop_stale(Path(__file__).parent)\n")
    (pkg / "a.py").write_text(textwrap.dedent("""
        from numba import njit
        from hz.b import g

        @njit(cache=True)
        def f(x):
            return g(x) + 1
    """))
    run = [sys.executable, "-c", "from hz.a import f; print(f(1))"]
    env = {"PYTHONPATH": f"{tmp_path}:{':'.join(sys.path)}", "PATH": "/usr/bin:/bin"}
    # different sizes, so that Python's own bytecode cache (mtime and size) sees the edit
    for value, expected in (("10", "11"), ("200", "201")):
        (pkg / "b.py").write_text("from numba import njit\n\n@njit(cache=True)\n"
                                  f"def g(x):\n    return x * {value}\n")
        out = subprocess.run(run, env=env, capture_output=True, text=True, check=True)
        assert out.stdout.strip() == expected, out.stderr
