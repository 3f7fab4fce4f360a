"""The command line: ``stratagem <command> ...`` (issues 2-6; DESIGN.md §9 for run directories).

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
  error, an option out of range), printed as one line ``stratagem: error: ...``
  on stderr without a traceback; 1 an internal error (a bug: a short message and
  the traceback); 130 interrupted (Ctrl-C), with the command that resumes.
- Every option is checked before any work starts, and so is the output path.
- ``--json`` prints exactly one JSON object on stdout and nothing else there.
- ``--resume DIR`` continues a run with the settings stored in ``DIR/config.toml``;
  options given with it must agree with them (``stratagem.runs.session.open_run``).
"""

from __future__ import annotations

import argparse
import functools
import importlib
import os
import sys
import traceback
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

from stratagem import __version__
from stratagem.cli import options, output
from stratagem.cli.output import PROG, one_line
from stratagem.errors import StratagemError
from stratagem.runs.session import RunInterrupted, UsageError
from stratagem.runs.specs import DEFAULT_HORIZON  # noqa: F401 - tests and docs read it here

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors become one-line ``UsageError``s."""

    def error(self, message: str):  # noqa: D401 - argparse's hook
        raise UsageError(f"{message} (see '{self.prog} --help')")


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
    """Run ``stratagem`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = bool(os.environ.get("STRATAGEM_DEBUG"))
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        return _main(argv, debug)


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
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except StratagemError as exc:
        if debug:
            traceback.print_exc()
        print(f"{PROG}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        if exc.filename is None:
            return _internal(exc)
        if debug:
            traceback.print_exc()
        print(f"{PROG}: error: {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as exc:  # a bug: say so, with the traceback
        return _internal(exc)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings (e.g. entries skipped by ``--no-validate``) as one ``stratagem: warning:`` line."""
    print(f"{PROG}: warning: {one_line(message)}", file=sys.stderr)


def _internal(exc: BaseException) -> int:
    traceback.print_exc()
    print(f"{PROG}: internal error: {type(exc).__name__}: {one_line(exc)}\n"
          f"{PROG}: this is a bug in stratagem; please report it with the command line and "
          f"the traceback above", file=sys.stderr)
    return EXIT_INTERNAL
