"""``python -m stratagem``: the same as the ``stratagem`` console script.

The command's modules (numpy, numba, ...) take a good part of a second to
import; Ctrl-C during that time is exit code 130 without a traceback, like
Ctrl-C at any later point. So the import happens inside ``run``.
"""

import sys

from stratagem._startup import interrupted


def run() -> int:
    """Import the command line and run it; Ctrl-C while importing is exit code 130.

    While the command line is imported Ctrl-C is only noted (``_startup.held``, as from the
    package's first line): a KeyboardInterrupt raised inside an import can land in a
    callback of the import system (reported as "Exception ignored" with a traceback) or
    turn into an ImportError that a library takes for an optional module missing. The
    imports take well under a second; a Ctrl-C noted during them ends the command then.
    """
    try:
        import signal

        from stratagem import _startup

        try:
            previous = signal.signal(signal.SIGINT, _startup.held)
        except ValueError:  # not the main thread: nothing of ours to install
            previous = None
        if previous is _startup.held:  # the package held Ctrl-C while the command started
            previous = signal.default_int_handler
        try:
            if not _startup.PENDING:
                from stratagem.cli import main
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
        if _startup.PENDING:
            raise KeyboardInterrupt
        return main()
    except BaseException as exc:  # noqa: BLE001 - sorted out just below
        if not interrupted(exc):
            raise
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
    _quiet_exit_on_sigint()
    if code == 130:
        _exit_now(code)
    # CPython (3.11, 3.12) remembers a KeyboardInterrupt raised inside code run by exec()
    # of a string (dataclasses makes its methods so) even when it was caught, and then
    # exits by SIGINT instead of with our code; running exec() once more clears the mark.
    exec("pass")  # noqa: S102 - a constant
    sys.exit(code)


def _exit_now(code: int) -> None:
    """After Ctrl-C: flush every open file of the process (a simulator's own logs
    included), run the exit handlers (the run lock, worker pools, Ray, temporary files),
    and end the process without the interpreter's teardown of every module, which takes
    0.3-0.6 s once numba and the simulators are loaded (``benchmarks/bench_ctrl_c.py``).
    What a run keeps is on disk by then: checkpoints and outputs are written atomically
    before the interrupt is reported, and worker pools were ended when it was."""
    import atexit
    import gc
    import io
    import os

    streams = [sys.stdout, sys.stderr]
    try:
        streams += [f for f in gc.get_objects() if isinstance(f, io.IOBase)]
    except Exception:  # noqa: BLE001 - flushing what can be found is all this is for
        pass
    for stream in streams:
        try:
            if not stream.closed and stream.writable():
                stream.flush()
        except (OSError, ValueError, AttributeError):  # a closed pipe, a detached stream
            pass
    try:
        atexit._run_exitfuncs()
    finally:
        os._exit(code)


def _quiet_exit_on_sigint() -> None:
    """From here to the end of the process (the exit code decided, the interpreter shutting
    down), Ctrl-C ends it at once with 130 instead of a traceback from the way out."""
    import os
    import signal

    try:
        signal.signal(signal.SIGINT, lambda signum, frame: os._exit(130))
    except (ValueError, OSError):  # not the main thread
        pass


if __name__ == "__main__":
    entry()
