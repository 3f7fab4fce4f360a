"""The command line: ``stratagem <command> ...`` (DESIGN.md §9 for run directories).

Each command is one module of this package (listed in ``COMMANDS``, imported only
when it runs or its ``--help`` is asked for) that parses its options (generated
from its spec in ``stratagem.runs.specs`` by ``stratagem.cli.options``), calls
its flow in ``stratagem.runs`` and prints (``stratagem.cli.output``):

- ``solve FILE --nodes K ...``: G-DICE on a tabular Dec-POMDP, into a run directory.
- ``evaluate FILE CONTROLLER.json``: score a saved controller on a model.
- ``problems``: list the built-in problems.
- ``train --domain ctf --opponent E1``: a stratagem (paper Section III).
- ``render CONTROLLER.json --opponent E1 --out FILE.gif``: one episode, drawn.
- ``fuse STRATAGEM.json... --opponent-switching known|sampled``: stratagem fusion (Section IV).
- ``evaluate-matrix CONTROLLERS... --opponents ...``: Tables 2-3 style matrices.
- ``reproduce [--quick]``: the paper's experiments (``stratagem.experiments.paper``).
- ``plot RUN_DIR``: remake a run's figures from its files.

Rules every command follows:

- Exit codes: 0 ok; 2 bad input or usage (any ``StratagemError``, an argparse
  error, an option out of range) and the environment's refusals (an ``OSError``
  of ``ENVIRONMENT_ERRNOS`` or naming a file, a ``UnicodeError``), printed as one
  line ``stratagem: error: ...`` on stderr without a traceback; 1 an internal
  error (a bug: a short message and the traceback); 130 interrupted (Ctrl-C, at
  any moment, imports included), with the command that resumes.
- A run directory is locked by the one process that writes it (``runs.rundir``).
- Every option is checked before any work starts, and so is the output path.
- ``--json`` prints exactly one JSON object on stdout and nothing else there.
- ``--resume DIR`` continues a run with the settings stored in ``DIR/config.toml``;
  options given with it must agree with them (``stratagem.runs.session.open_run``).
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import functools
import importlib
import os
import sys
import traceback
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

from stratagem._startup import interrupted
from stratagem._version import __version__
from stratagem.cli import options, output
from stratagem.cli.output import PROG, one_line
from stratagem.errors import StratagemError, show_path
from stratagem.runs.session import RunInterrupted, UsageError
from stratagem.runs.specs import DEFAULT_HORIZON  # noqa: F401 - tests and docs read it here

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

# OSErrors that are the user's environment (a full disk, no permission, a read-only
# mount, a quota, a file too large, an operation the file system refuses): exit 2
ENVIRONMENT_ERRNOS = frozenset(
    getattr(errno, name) for name in ("ENOSPC", "EACCES", "EROFS", "EDQUOT", "EFBIG", "EPERM")
    if hasattr(errno, name))


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors become one-line ``UsageError``s, and which takes options
    only spelt out in full: an abbreviation (``--opponent`` for ``--opponent-switching``) is
    an unknown option, named with the options it could have meant."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # noqa: D401 - argparse's hook
        raise UsageError(f"{message}{self._meant(message)} (see '{self.prog} --help')")

    def _meant(self, message: str) -> str:
        """``; options are spelt out in full: --opponent-switching?`` for an abbreviation."""
        if not message.startswith("unrecognized arguments:"):
            return ""
        known = _long_options(self)
        for word in message.split(":", 1)[1].split():
            flag = word.split("=", 1)[0]
            longer = sorted(o for o in known if o.startswith(flag) and o != flag)
            if flag.startswith("--") and longer:
                return (f"; options are not abbreviated: {flag} is the start of "
                        f"{' or '.join(longer)}")
        return ""


@dataclass(frozen=True)
class Command:
    """One subcommand: its name, its module in this package, one-line help, epilog."""

    name: str
    module: str  # stratagem.cli.<module>: its SPEC, FLOW ("module:function") and show(out)
    help: str
    epilog: str | None = None  # shown at the end of the command's --help


COMMANDS: list[Command] = [
    Command("solve", "solve", "optimise joint controllers for a Dec-POMDP with G-DICE",
            "writes the run directory: config.toml (every setting), metrics.jsonl (one line per "
            "iteration), controller.json (the best joint controller), result.json (what --json "
            "prints) and the checkpoint state.json / state.npz"),
    Command("evaluate", "evaluate", "score a saved controller on a model"),
    Command("problems", "problems", "list the built-in problems"),
    Command("train", "train", "G-DICE against one opponent tactic of capture the flag: a "
            "stratagem", "writes the run directory: config.toml (every setting, the game under "
            "[domain]), metrics.jsonl, controller.json (the stratagem, its game in meta), "
            "learning_curve.png, result.json and the checkpoint"),
    Command("render", "render", "draw one episode of a controller against an opponent (GIF or "
            "PNG)"),
    Command("fuse", "fuse", "stratagem fusion: one controller that switches between stratagems",
            "writes the run directory: config.toml, weights.json (the training switching "
            "weights), metrics.jsonl, controller.json (the fused controller: which node belongs "
            "to which stratagem), learning_curve.png, result.json and the checkpoint"),
    Command("evaluate-matrix", "matrix", "every controller against every opponent: mean ± s.e. "
            "table", "writes the run directory: matrix.md, matrix.csv, heatmap.png, weights.json "
            "(of the E(u) columns), config.toml, result.json"),
    Command("reproduce", "reproduce", "the paper's experiments: Tables 2-3, Figures 3-4, "
            "Theorem 1, report", "writes the run directory: report.md, table2.md/.csv, "
            "table3.md/.csv, fig3_stratagems.png, fig4_fusion.png, heatmaps, the replay, "
            "switching_weights.npz, stratagems/ and fusion/ sub-runs, config.toml, result.json"),
    Command("plot", "plot", "remake a run's figures from its files"),
]


def _long_options(parser: argparse.ArgumentParser) -> list[str]:
    """Every ``--option`` of ``parser`` and of its subcommands' parsers."""
    out = []
    for action in parser._actions:
        out += [o for o in action.option_strings if o.startswith("--")]
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                out += _long_options(sub)
    return out


def _module(cmd: Command):
    return importlib.import_module(f"stratagem.cli.{cmd.module}")


def _add_arguments(p: argparse.ArgumentParser, module) -> None:
    """The options of a command module's ``SPEC``, then ``--json`` (and ``--quiet``)."""
    if module.SPEC is not None:
        options.add_spec(p, module.SPEC, exclude=getattr(module, "EXCLUDE", ()),
                         gdice_help=getattr(module, "GDICE_HELP", None))
    progress = getattr(module, "PROGRESS", False)
    options.add_output_options(p, quiet=progress or getattr(module, "QUIET", False))


def _run(module, args: argparse.Namespace) -> int:
    """Parse into the spec's settings, call the flow, print its result (text or ``--json``)."""
    where, name = module.FLOW.split(":")
    flow = getattr(importlib.import_module(where), name)
    given = options.given(args, module.SPEC) if module.SPEC is not None else {}
    if module.SPEC is not None:
        options.check_utf8(given, module.SPEC)
        options.check_not_empty(given, module.SPEC)
    with output.stdout_to_stderr() if args.json else contextlib.nullcontext():
        if getattr(module, "PROGRESS", False):
            quiet = args.quiet or args.json
            out = flow(given, say=None if quiet else output.say, progress=not quiet)
        else:
            out = flow(given)
    if args.json:
        output.emit_json({k: v for k, v in out.items() if not k.startswith("_")})
    else:
        module.show(out)
    return EXIT_OK


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``stratagem`` parser; the options of command ``only`` (None: every command)."""
    parser = _Parser(
        prog=PROG,
        description="Plan team behaviour against adversaries that switch tactics: "
                    "finite-state controllers optimised with G-DICE (Hoang et al., ICRA 2018).",
        epilog="exit codes: 0 ok, 1 internal error, 2 bad input or usage, 130 interrupted",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for cmd in COMMANDS:
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.help, epilog=cmd.epilog)
        if only is None or only == cmd.name:
            module = _module(cmd)
            _add_arguments(p, module)
            p.set_defaults(_run=functools.partial(_run, module))
        p.add_argument("--debug", action="store_true",
                       help="show the traceback of every error, also of bad input")
    return parser


def _command_of(argv: Sequence[str]) -> str | None:
    names = {c.name for c in COMMANDS}
    return next((a for a in argv if a in names), None)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``stratagem`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code.

    Ctrl-C at any point (also while the command's modules are imported or the
    options parsed) is exit code 130 without a traceback.
    """
    try:
        argv = list(sys.argv[1:] if argv is None else argv)
        debug = bool(os.environ.get("STRATAGEM_DEBUG"))
        with warnings.catch_warnings(), output.owned_streams():
            warnings.showwarning = _show_warning
            return _main(argv, debug)
    except KeyboardInterrupt:
        return _interrupted()


def _interrupted() -> int:
    try:
        print(f"{PROG}: interrupted", file=sys.stderr)
    except (KeyboardInterrupt, OSError, ValueError):
        pass
    return EXIT_INTERRUPTED


def _main(argv: list[str], debug: bool) -> int:
    try:
        parser = build_parser(_command_of(argv))
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help, --version
            return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_USAGE
        if getattr(args, "_run", None) is None:
            print(f"{PROG}: error: give a command (see '{PROG} --help')", file=sys.stderr)
            return EXIT_USAGE
        debug = debug or args.debug
        return args._run(args)
    except RunInterrupted as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        if exc.resume:
            print(f"{PROG}: resume with: {exc.resume}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:
        return _interrupted()
    except StratagemError as exc:
        return _usage(exc, debug)
    except OSError as exc:
        if exc.filename is None and exc.errno not in ENVIRONMENT_ERRNOS:
            return _internal(exc)
        return _usage(environment_message(exc), debug)
    except UnicodeError as exc:  # a name or a text that is not UTF-8: the user's, not a bug
        return _usage(unicode_message(exc), debug)
    except Exception as exc:  # a bug: say so, with the traceback
        if interrupted(exc):  # e.g. numpy's ImportError for Ctrl-C while it is imported
            return _interrupted()
        return _internal(exc)


def _usage(exc: BaseException | str, debug: bool) -> int:
    """Exit code 2: one line on stderr (the traceback too with ``--debug``)."""
    if debug:
        traceback.print_exc()
    print(f"{PROG}: error: {one_line(_printable(exc))}", file=sys.stderr)
    return EXIT_USAGE


def _printable(value) -> str:
    """``value`` as text stderr can take: undecodable bytes of names shown as ``\\xNN``."""
    text = str(value)
    try:
        return show_path(text)
    except UnicodeError:
        return text.encode("utf-8", "backslashreplace").decode("utf-8")


def environment_message(exc: OSError) -> str:
    """``cannot write PATH: REASON`` for an OSError of the environment (no space, no
    permission, ...); the path is left out when the error names none."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    code = errno.errorcode.get(exc.errno) if exc.errno is not None else None
    if code:
        reason = f"{reason} ({code})"
    if exc.filename is None:
        return f"the environment refused: {reason}"
    where = _printable(os.fsdecode(exc.filename) if isinstance(exc.filename, bytes)
                       else exc.filename)
    if exc.filename2 is not None:
        where += f" -> {_printable(exc.filename2)}"
    return f"{where}: {reason}"


def unicode_message(exc: UnicodeError) -> str:
    """A name or text that is not UTF-8 (a file name with a stray byte, a non-UTF-8 file)."""
    obj = getattr(exc, "object", None)
    shown = ""
    if isinstance(obj, str):
        shown = f" in '{_printable(obj)[:200]}'"
    elif isinstance(obj, bytes | bytearray):
        shown = f" in {bytes(obj[:200])!r}"
    reason = getattr(exc, "reason", None) or str(exc)
    return (f"a name or a text is not UTF-8{shown}: {reason}; use UTF-8 file names and files")


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings (e.g. entries skipped by ``--no-validate``) as one ``stratagem: warning:`` line."""
    print(f"{PROG}: warning: {one_line(message)}", file=sys.stderr)


def _internal(exc: BaseException) -> int:
    traceback.print_exc()
    print(f"{PROG}: internal error: {type(exc).__name__}: {one_line(exc)}\n"
          f"{PROG}: this is a bug in stratagem; please report it with the command line and "
          f"the traceback above", file=sys.stderr)
    return EXIT_INTERNAL
