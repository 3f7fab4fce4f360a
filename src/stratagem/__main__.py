"""``python -m stratagem``: the same as the ``stratagem`` console script.

The command's modules (numpy, numba, ...) take a good part of a second to
import; Ctrl-C during that time is exit code 130 without a traceback, like
Ctrl-C at any later point (issue 12). So the import happens inside ``run``.
"""

import sys


def run() -> int:
    """Import the command line and run it; Ctrl-C while importing is exit code 130."""
    try:
        from stratagem.cli import main

        return main()
    except KeyboardInterrupt:
        try:
            sys.stderr.write("stratagem: interrupted\n")
        except (KeyboardInterrupt, OSError, ValueError):
            pass
        return 130


def entry() -> None:
    """The console script: ``run`` and exit with its code (Ctrl-C on the way out too)."""
    try:
        code = run()
    except KeyboardInterrupt:
        code = 130
    sys.exit(code)


if __name__ == "__main__":
    entry()
