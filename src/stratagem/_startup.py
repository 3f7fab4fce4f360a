"""Ctrl-C while the ``stratagem`` command is starting: held, then exit code 130.

The command's first lines of Python (the package, ``stratagem.__main__``, the
command line's imports) take some tens of milliseconds; a Ctrl-C there used to
end in a start-up traceback. ``hold`` (called first thing by the package, and
only in the process that *is* the command: the ``stratagem`` console script or
``python -m stratagem``, read from ``sys.orig_argv``) installs a handler that
only notes the signal; ``stratagem.__main__.run`` takes over from it and exits
130 if one came. A program that imports stratagem as a library keeps Python's
own Ctrl-C. Python's own start-up before our first line (``site``, the console
script's ``import re``) is beyond any package's reach: a Ctrl-C there ends the
process by the signal itself, which a shell also reports as 130.

``interrupted`` tells a Ctrl-C (or an error it caused) from other errors, for
``stratagem.__main__`` and the command line (``stratagem.cli``).

Standard library built-ins only (``_signal``, ``sys``, ``os``): nothing here may
take time to import.
"""

from __future__ import annotations

import _signal
import os
import sys

PENDING: list[int] = []  # one entry per Ctrl-C held while the command started
COMMAND = "stratagem"


def held(signum, frame) -> None:
    """The start-up handler: remember the Ctrl-C, raise nothing."""
    PENDING.append(signum)


def hold() -> None:
    """Hold Ctrl-C until ``stratagem.__main__`` takes over, if this process is the command."""
    if not is_command(getattr(sys, "orig_argv", None) or []):
        return
    try:
        _signal.signal(_signal.SIGINT, held)
    except (ValueError, OSError):  # not the main thread: not the command's start-up
        pass


def is_command(argv: list[str]) -> bool:
    """Whether the interpreter's command line ``argv`` runs the stratagem command."""
    i = 1
    while i < len(argv):
        arg = argv[i]
        if arg == "-m":
            return i + 1 < len(argv) and argv[i + 1] == COMMAND
        if arg.startswith("-m"):
            return arg[2:] == COMMAND
        if arg in ("-X", "-W", "--check-hash-based-pycs"):
            i += 2
            continue
        if arg == "-c" or arg.startswith("-c"):
            return False
        if arg.startswith("-") and arg != "-":
            i += 1
            continue
        return os.path.basename(arg) == COMMAND  # a script: the console script is 'stratagem'
    return False


def interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` is Ctrl-C, or an error raised because of it: numpy, for one, turns
    a KeyboardInterrupt during its import into an ImportError."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False
