"""What the commands print: the ``--json`` object, notes on stderr, numbers as text."""

from __future__ import annotations

import contextlib
import json
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from typing import Any

from stratagem.runs import rundir
from stratagem.runs.session import note  # noqa: F401 - the one way to print a note

PROG = "stratagem"


class Owned:
    """A stream of the tool (stdout, stderr) whose reader may go away (``| head -1``): the
    first write that finds the pipe closed points the file descriptor at ``/dev/null``, and
    the command carries on quietly to its end (its run directory keeps everything)."""

    def __init__(self, stream):
        self._stream = stream
        self.reader_gone = False

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self._gone()
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._gone()

    def _gone(self) -> None:
        self.reader_gone = True
        with contextlib.suppress(OSError, ValueError, AttributeError):  # no fd: nothing to move
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, self._stream.fileno())
            os.close(null)

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


@contextlib.contextmanager
def owned_streams() -> Iterator[None]:
    """``sys.stdout`` and ``sys.stderr`` as ``Owned`` streams while a command runs."""
    saved = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = Owned(sys.stdout), Owned(sys.stderr)
    try:
        yield
    finally:
        for owned in (sys.stdout, sys.stderr):
            if isinstance(owned, Owned):
                owned.flush()
        sys.stdout, sys.stderr = saved


def emit_json(obj: dict[str, Any]) -> None:
    """The one JSON object of ``--json`` (non-finite numbers become null)."""
    sys.stdout.write(json.dumps(rundir.json_safe(obj)) + "\n")
    sys.stdout.flush()


@contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """While a ``--json`` command works, whatever else writes to stdout (a user's factory or
    simulator, its worker processes, which inherit the descriptor) writes to stderr: stdout
    then holds the one JSON object alone."""
    saved, saved_fd = sys.stdout, None
    with suppress(OSError, ValueError, AttributeError):
        saved.flush()
        saved_fd = os.dup(1)
        os.dup2(2, 1)
    sys.stdout = sys.stderr
    try:
        yield
    finally:
        with suppress(OSError, ValueError):
            sys.stderr.flush()
        sys.stdout = saved
        if saved_fd is not None:
            os.dup2(saved_fd, 1)
            os.close(saved_fd)


def say(message: str) -> None:
    """A progress line on stdout (not under ``--json`` / ``--quiet``)."""
    print(message, flush=True)


def fmt(x: float | None) -> str:
    """A value with 4 decimals (6 significant digits when large); ``n/a`` for None.

    A value that rounds to zero prints as ``0.0000``, never ``-0.0000``.
    """
    if x is None:
        return "n/a"
    if abs(x) >= 1e6:
        return f"{x:.6g}"
    return f"{round(x, 4) + 0.0:.4f}"  # + 0.0 turns -0.0 into 0.0


def count(n: int, word: str, plural: str | None = None) -> str:
    """``1 seed``, ``3 seeds``: a count and its noun in the right number."""
    return f"{n} {word if n == 1 else (plural or word + 's')}"


def versus_text(name: str, z: float) -> str:
    """``NAME ahead by 2.1 s.e.``, ``NAME behind by 0.4 s.e.``, or ``level`` when ``z``
    rounds to 0.0 (no signed zero)."""
    if round(abs(z), 1) == 0.0:
        return f"{name} level (within 0.05 s.e.)"
    return f"{name} {'ahead' if z > 0 else 'behind'} by {abs(z):.1f} s.e."


def pm(mean: float, se: float) -> str:
    """``mean ± se``."""
    return f"{fmt(mean)} ± {fmt(se)}"


def print_polish(out: dict[str, Any]) -> None:
    """What polish changed (nothing printed when it was off)."""
    p = out.get("polish")
    if p:
        print(f"  polish: {fmt(p['value_before'])} -> {fmt(p['value_after'])} "
              f"({p.get('scored', 'exact')}, {p.get('evaluations', '?')} evaluations)")


def print_exact(out: dict[str, Any]) -> None:
    """The exact values of a tabular result (or why they were skipped)."""
    if out["value_exact"] is None:
        if "exact_skipped" in out:
            print(f"  exact value: skipped ({out['exact_skipped']})")
        return
    print(f"  value, exact (horizon {out['horizon']}): {fmt(out['value_exact'])}")
    if out["value_exact_infinite"] is not None:
        print(f"  value, exact (infinite horizon, discount {out['discount']:g}): "
              f"{fmt(out['value_exact_infinite'])}")
    if out.get("upper_bound_mdp") is not None:
        inf = out.get("upper_bound_mdp_infinite")
        print(f"  upper bound, fully observable MDP: {fmt(out['upper_bound_mdp'])}"
              + (f" (infinite horizon: {fmt(inf)})" if inf is not None else "")
              + "; no controller of any size beats it")


def print_comparisons(name: str, rows: dict[str, dict]) -> None:
    """Baselines as ``label: mean ± se (NAME ahead by z s.e.)``."""
    width = max((len(k) for k in rows), default=0)
    for label, r in rows.items():
        print(f"  {label + ':':<{width + 1}} {pm(r['mean'], r['stderr'])}  "
              f"({versus_text(name, r['z'])})")


def print_optimised(out: dict[str, Any], headline: str, value: str, files: str) -> None:
    """What an optimising command found: ``headline``, the value (``value``: on which
    episodes), the baselines, the run directory and the controller."""
    print(headline)
    print(f"  {value}: {pm(out['value_mc'], out['stderr_mc'])}")
    print_polish(out)
    print_comparisons(out["name"], out["compare"])
    print_run(out, files)


def print_run(out: dict[str, Any], files: str) -> None:
    """The closing lines of an optimising command: the run directory and the controller."""
    print(f"run directory: {out['run_dir']} ({files})")
    print(f"controller: {out['controller_path']}")


def one_line(exc: BaseException) -> str:
    """An exception's message on one line."""
    text = str(exc) or type(exc).__name__
    return " ".join(text.split())
