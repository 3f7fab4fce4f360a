"""Worker pools start by re-running the main script: refuse to start one from its unguarded
top level (a script pasted without ``if __name__ == "__main__":``), with the line to fix.

Used by ``stratagem.domains.python_pool.PythonPool`` before any worker spawns.
"""

from __future__ import annotations

import ast
import os
import sys

from stratagem.errors import ConfigError


class PoolStartError(ConfigError):
    """Worker processes cannot be started from here (the script lacks its ``__main__`` guard)."""


def _guarded_lines(source: str) -> list[tuple[int, int]]:
    """Line ranges (first, last) of the code under ``if __name__ == "__main__":`` in ``source``."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.If) or not isinstance(node.test, ast.Compare):
            continue
        test = node.test
        sides = [test.left, *test.comparators]
        names = {n.id for n in sides if isinstance(n, ast.Name)}
        consts = {n.value for n in sides if isinstance(n, ast.Constant)}
        if names != {"__name__"} or consts != {"__main__"} or len(test.ops) != 1:
            continue
        block = node.body if isinstance(test.ops[0], ast.Eq) else (
            node.orelse if isinstance(test.ops[0], ast.NotEq) else [])
        if block:
            out.append((block[0].lineno, max(b.end_lineno or b.lineno for b in block)))
    return out


def main_guard_problem() -> tuple[str, int] | None:
    """(script, line) when this call comes from the main script's top level outside its
    ``if __name__ == "__main__":`` block (a spawned worker would re-run that line);
    (name, 0) when the main module names no file workers could re-run (``<stdin>``);
    else None.

    Only a main module with a source file is re-run by spawned workers; an interactive
    session, ``python -c`` and a notebook are not (``_sendable`` refuses a domain that
    needs their code), and a script whose source cannot be parsed is not judged.
    """
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if main is None or not path:
        return None
    if not os.path.isfile(path):
        return str(path), 0  # "<stdin>": a main module that workers cannot re-run at all
    frame = sys._getframe(1)
    while frame is not None and not (frame.f_globals is main.__dict__
                                     and frame.f_code.co_name == "<module>"):
        frame = frame.f_back
    if frame is None:
        return None  # the main module has finished its top level (a callback, a thread)
    try:
        with open(path, encoding="utf-8") as f:
            guarded = _guarded_lines(f.read())
    except (OSError, UnicodeError, SyntaxError, ValueError):
        return None
    line = frame.f_lineno
    if any(lo <= line <= hi for lo, hi in guarded):
        return None
    return str(path), line


def check_main_guard() -> None:
    """Refuse to start worker processes from unguarded top-level code of the main script."""
    problem = main_guard_problem()
    if problem is None:
        return
    path, line = problem
    if line == 0:
        raise PoolStartError(
            f"the main module is {path}, not a file: worker processes start by re-running the "
            f"main script and cannot re-run this one. Save the code as a script file, with the "
            f"code that trains, fuses or simulates under `if __name__ == \"__main__\":`, and run "
            f"that; or run with one worker (workers=1 runs episodes in this process)")
    raise PoolStartError(
        f"{path}:{line}: this line starts worker processes from the top level of the script, "
        f"outside an `if __name__ == \"__main__\":` block. Each worker starts by re-running "
        f"the script's top level, so every worker would start workers of its own and fail. Put "
        f"the code that trains, fuses or simulates under the guard:\n\n"
        f"    if __name__ == \"__main__\":\n"
        f"        with PythonPool(workers=4) as pool:\n"
        f"            result = stratagem.train(domain, config, backend=pool)\n\n"
        f"(definitions of the simulator and the domain may stay at the top level), "
        f"or run with one worker (workers=1 runs episodes in this process)")
