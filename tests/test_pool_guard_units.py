"""The main-guard check of worker pools (``stratagem.domains.pool_guard``), in this process.

``tests/test_pool_main_guard.py`` runs real scripts in subprocesses; here a script's top
level is executed in a stand-in ``__main__`` module (``exec`` of its code gives the
``<module>`` frame a worker would re-run), so each rule is checked line by line.
"""

from __future__ import annotations

import sys
import textwrap
import types

import pytest

from stratagem.domains import pool_guard
from stratagem.domains.pool_guard import PoolStartError, check_main_guard, main_guard_problem


def _run_as_main(monkeypatch, tmp_path, source: str, file: bool = True):
    """Execute ``source`` as the main script (saved to a file) and return what its call
    of ``main_guard_problem()`` (bound as ``probe``) returned, and the script's path."""
    path = tmp_path / "script.py"
    source = textwrap.dedent(source)
    path.write_text(source, encoding="utf-8")
    main = types.ModuleType("__main__")
    main.__file__ = str(path) if file else "<stdin>"
    main.__dict__["probe"] = main_guard_problem
    monkeypatch.setitem(sys.modules, "__main__", main)
    exec(compile(source, str(path), "exec"), main.__dict__)
    return main.__dict__.get("result", "not called"), str(path)


@pytest.mark.parametrize("source, line", [
    ("x = 1\nresult = probe()\n", 2),                             # the top level: this line
    ('if __name__ == "__main__":\n    result = probe()\n', None),   # the guard's first line
    ('"__main__" == __name__ or None\nif "__main__" == __name__:\n    result = probe()\n', None),
    ('if __name__ != "__main__":\n    pass\nelse:\n    result = probe()\n', None),  # its else
    ('if __name__ < "__main__":\n    pass\nelse:\n    result = probe()\n', 4),  # no guard
    ('if True:\n    pass\nif __name__ == "__main__":\n    x = 0\n    result = probe()\n', None),
    ('if __name__ == "__main__":\n    result = (\n        probe())\n', None),  # a long statement
    ('if __name__ == "__main__":\n    x = 0\nresult = probe()\n', 3),  # after the block
    ('if __name__ == "__main__" != 1:\n    result = probe()\n', 2),  # two comparisons: not it
    ('def go():\n    return probe()\n\n\nresult = go()\n', 5),    # from a function: its caller
])
def test_a_call_from_the_top_level_is_found_unless_guarded(monkeypatch, tmp_path, source, line):
    got, path = _run_as_main(monkeypatch, tmp_path, source)
    assert got == (None if line is None else (path, line))


def test_a_main_module_without_a_file_or_a_readable_script_is_not_judged(monkeypatch, tmp_path):
    got, _ = _run_as_main(monkeypatch, tmp_path, "result = probe()\n", file=False)
    assert got == ("<stdin>", 0)  # workers cannot re-run it at all
    no_file = types.ModuleType("__main__")  # an interactive session: no __file__
    monkeypatch.setitem(sys.modules, "__main__", no_file)
    assert main_guard_problem() is None
    no_file.__file__ = ""
    assert main_guard_problem() is None
    monkeypatch.delitem(sys.modules, "__main__")
    assert main_guard_problem() is None
    bad = tmp_path / "bad.py"  # a script that does not parse
    bad.write_text("result = probe()\ndef (:\n", encoding="utf-8")
    main = types.ModuleType("__main__")
    main.__file__ = str(bad)
    main.__dict__["probe"] = main_guard_problem
    monkeypatch.setitem(sys.modules, "__main__", main)
    exec(compile("result = probe()\n", str(bad), "exec"), main.__dict__)
    assert main.result is None


def test_a_call_after_the_main_scripts_top_level_has_finished_is_not_judged(monkeypatch,
                                                                             tmp_path):
    _run_as_main(monkeypatch, tmp_path, "x = 1\n")
    assert main_guard_problem() is None  # called from here (a callback): no <module> frame


def test_the_refusals_name_the_line_or_the_main_module(monkeypatch):
    monkeypatch.setattr(pool_guard, "main_guard_problem", lambda: None)
    check_main_guard()  # nothing to refuse
    monkeypatch.setattr(pool_guard, "main_guard_problem", lambda: ("run.py", 7))
    with pytest.raises(PoolStartError) as info:
        check_main_guard()
    assert str(info.value).startswith(
        "run.py:7: this line starts worker processes from the top level of the script, "
        "outside an `if __name__ == \"__main__\":` block.")
    assert "    if __name__ == \"__main__\":\n        with PythonPool(workers=4)" in str(info.value)
    monkeypatch.setattr(pool_guard, "main_guard_problem", lambda: ("<stdin>", 0))
    with pytest.raises(PoolStartError) as info:
        check_main_guard()
    assert str(info.value).startswith("the main module is <stdin>, not a file: worker "
                                      "processes start by re-running the main script")
    assert str(info.value).endswith("or run with one worker (workers=1 runs episodes in this "
                                    "process)")
    monkeypatch.setattr(pool_guard, "main_guard_problem", lambda: ("run.py", 1))
    with pytest.raises(PoolStartError, match=r"^run\.py:1: this line"):
        check_main_guard()
