"""``python -m stratagem.warm`` (run by ``make install``): each part runs the code of the
commands whose kernels it compiles, so a change to those commands' API that breaks it
shows here, and a failing part is reported without failing the whole."""

from __future__ import annotations

import pytest

from stratagem import warm


@pytest.mark.slow  # over a second (docs/testing.md): a tiny reproduction
def test_each_part_runs_the_commands_it_compiles_for():
    assert "reproduce" in warm._reproduction()
    assert "tabular" in warm._late_kernels()


def test_a_failing_part_is_reported_and_the_other_still_runs(monkeypatch, capsys):
    class Inline:  # runs each part here, in order
        def __init__(self, **_):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def submit(self, fn):
            from concurrent.futures import Future

            fut = Future()
            try:
                fut.set_result(fn())
            except Exception as exc:  # noqa: BLE001
                fut.set_exception(exc)
            return fut

    def broken():
        raise RuntimeError("no such kernel")

    ran = []
    monkeypatch.setattr(warm, "ProcessPoolExecutor", Inline)
    monkeypatch.setattr(warm, "_reproduction", broken)
    monkeypatch.setattr(warm, "_late_kernels", lambda: ran.append(1) or "late")
    assert warm.main([]) == 1
    out, err = capsys.readouterr()
    assert ran == [1] and "compiled: late" in out
    assert "a part failed (RuntimeError: no such kernel)" in err
    monkeypatch.setattr(warm, "_reproduction", lambda: "fine")
    assert warm.main(["--quiet"]) == 0
    assert capsys.readouterr() == ("", "")
