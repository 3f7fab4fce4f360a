"""The command line: ``stratagem <command> ...`` (issues 2-6; DESIGN.md §9 for run directories).

Commands (each one a ``Command`` in ``COMMANDS``; a new command adds one entry):

- ``solve FILE --nodes K ...``: G-DICE on a tabular Dec-POMDP (a ``.dpomdp`` file
  or a built-in problem name), writing a run directory (``stratagem.rundir``).
- ``evaluate FILE CONTROLLER.json``: score a saved controller on a model.
- ``problems``: list the built-in problems.
- ``train --domain ctf --opponent E1``: a stratagem, G-DICE against one opponent
  tactic of capture the flag (paper Section III), compared with scripted and
  random teams.
- ``render CONTROLLER.json --opponent E1 --out FILE.gif``: one episode, drawn.
- ``fuse STRATAGEM.json... --opponent-switching known|sampled``: stratagem fusion
  (Section IV): C(w) against one known u, C(w-hat) against u(1..m) from pi(u).
- ``evaluate-matrix CONTROLLERS... --opponents ...``: mean ± standard error of
  every controller against every opponent (Tables 2-3), as Markdown, CSV, heatmap.
- ``reproduce [--quick]``: the paper's experiments (``stratagem.experiments.paper``).
- ``plot RUN_DIR``: remake a run's figures from its files.

Capture-the-flag commands read the game from ``--config FILE.toml``
(``stratagem.configfile``) or from the ``domain_config`` a controller file
carries in its meta, with ``--team-size`` and ``--horizon`` on top. Commands
that simulate take ``--backend {local,ray}`` and ``--address``; Ray is imported
only for ``--backend ray``, and a runtime this process started is shut down at
the end.

Rules every command follows (so later commands inherit them):

- Exit codes: 0 ok; 2 bad input or usage (any ``StratagemError``, an argparse
  error, an option out of range), printed as one line ``stratagem: error: ...``
  on stderr without a traceback; 1 an internal error (a bug: a short message and
  the traceback); 130 interrupted (Ctrl-C), with the command that resumes.
- Every option is checked before any work starts, and so is the output path:
  an unwritable or occupied run directory fails at once.
- ``--json`` prints exactly one JSON object on stdout and nothing else there;
  progress and notes go elsewhere or are off.
- ``--resume DIR`` continues a run with the settings stored in ``DIR/config.toml``;
  options given with it must agree with them (see ``stratagem.rundir.reconcile``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shlex
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stratagem import __version__
from stratagem.runs import rundir
from stratagem.errors import ConfigError, StratagemError

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

PROG = "stratagem"
DEFAULT_HORIZON = 100  # primitive steps per episode for tabular problems
DEFAULT_EVAL_EPISODES = 1000  # episodes of `evaluate` (DESIGN.md §9: 1000 per cell)
EXACT_REPORT_PAIRS = 200_000  # (state, joint node) pairs up to which the exact value is reported
EXACT_MAX_ENTRIES = 2**24  # S x joint nodes x S x joint obs: the dense table exact.py builds
SEED_MAX = 2**63 - 1


class UsageError(StratagemError):
    """A command line argparse (or a command) refuses; exit code 2."""


class _Interrupted(Exception):
    """Ctrl-C with a checkpoint: carries the message and the command that resumes."""

    def __init__(self, message: str, resume: str | None):
        super().__init__(message)
        self.resume = resume


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors become one-line ``UsageError``s."""

    def error(self, message: str):  # noqa: D401 - argparse's hook
        raise UsageError(f"{message} (see '{self.prog} --help')")


# --- option types -----------------------------------------------------------------------


def _int_at_least(low: int, high: int | None = None) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low:
            what = "a positive integer" if low == 1 else f"an integer >= {low}"
            raise argparse.ArgumentTypeError(f"must be {what}, got {value}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"must be at most {high}, got {value}")
        return value

    return parse


def _float_in(low: float, high: float, low_open: bool, high_open: bool) -> Callable[[str], float]:
    interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        ok = math.isfinite(value) and (value > low if low_open else value >= low) and (
            value < high if high_open else value <= high)
        if not ok:
            raise argparse.ArgumentTypeError(f"must lie in {interval}, got {text}")
        return value

    return parse


positive_int = _int_at_least(1)
seed_int = _int_at_least(0, SEED_MAX)
alpha_float = _float_in(0.0, 1.0, low_open=True, high_open=False)
discount_float = _float_in(0.0, 1.0, low_open=False, high_open=False)
floor_float = _float_in(0.0, 1.0, low_open=False, high_open=True)


# --- shared option groups (reused by later commands: train, fuse, reproduce) ------------


def add_output_options(p: argparse.ArgumentParser, quiet: bool = True) -> None:
    """``--json`` (one JSON object on stdout, nothing else) and ``--quiet``."""
    p.add_argument("--json", action="store_true",
                   help="print exactly one JSON object on stdout (implies --quiet)")
    if quiet:
        p.add_argument("--quiet", action="store_true", help="no progress display")


def add_threads_option(p: argparse.ArgumentParser) -> None:
    """``--threads T``: numba threads for simulation (results do not depend on it)."""
    p.add_argument("--threads", type=positive_int, metavar="T",
                   help="numba threads for simulation (default: all cores; results are the "
                        "same for any count)")


def add_problem_options(p: argparse.ArgumentParser, required: bool = True) -> None:
    """FILE (a .dpomdp path or built-in name), ``--discount``, ``--horizon``, ``--no-validate``."""
    p.add_argument("file", metavar="FILE", nargs=None if required else "?",
                   help="a .dpomdp file, or the name of a built-in problem (see 'stratagem "
                        "problems')")
    p.add_argument("--discount", type=discount_float, metavar="G",
                   help="discount factor in [0, 1] (default: the file's)")
    p.add_argument("--horizon", type=positive_int, metavar="H",
                   help=f"primitive steps per episode (default {DEFAULT_HORIZON})")
    p.add_argument("--no-validate", dest="validate", action="store_const", const=False,
                   help="load a model whose rows do not sum to one (results are then undefined)")


def add_gdice_options(p: argparse.ArgumentParser, nodes: str | None = "required") -> None:
    """The G-DICE settings (``stratagem.gdice.GDiceConfig``); defaults are its defaults.

    ``nodes``: "required" (``--nodes`` needed for a new run), "default" (it
    defaults to ``GDiceConfig.n_nodes``) or None (no ``--nodes``: fusion sets it).
    """
    from stratagem.gdice import GDiceConfig

    d = GDiceConfig()
    g = p.add_argument_group("G-DICE")
    if nodes is not None:
        g.add_argument("--nodes", type=positive_int, metavar="K",
                       help="controller nodes per agent (required for a new run)"
                       if nodes == "required" else
                       f"controller nodes per agent (default {d.n_nodes})")
    g.add_argument("--iterations", type=positive_int, metavar="N",
                   help=f"G-DICE iterations (default {d.iterations}; on --resume a larger "
                        f"value extends the run)")
    g.add_argument("--samples", type=positive_int, metavar="N",
                   help=f"joint controllers sampled per iteration (default {d.n_samples})")
    g.add_argument("--elites", type=positive_int, metavar="N",
                   help=f"best samples kept for the update, at most --samples "
                        f"(default {d.n_elites})")
    g.add_argument("--episodes", type=positive_int, metavar="N",
                   help=f"simulated episodes per sample (default {d.n_episodes})")
    g.add_argument("--alpha", type=alpha_float, metavar="A",
                   help=f"learning rate in (0, 1] (default {d.alpha:g})")
    g.add_argument("--seed", type=seed_int, metavar="S", help=f"random seed (default {d.seed})")
    g.add_argument("--final-episodes", type=positive_int, metavar="N",
                   help=f"fresh episodes re-scoring the best controller (default "
                        f"{d.final_episodes})")
    g.add_argument("--entropy-floor", type=floor_float, metavar="E",
                   help="mix this share of uniform into every row after an update, in [0, 1) "
                        f"(default {d.entropy_floor:g})")
    g.add_argument("--crn", action="store_const", const=True,
                   help="common random numbers: the same episodes for every sample")


def add_run_options(p: argparse.ArgumentParser, resume: bool = True,
                    checkpoints: bool = True) -> None:
    """``--out DIR``, ``--resume DIR``, ``--checkpoint-every K``."""
    g = p.add_argument_group("run directory")
    g.add_argument("--out", metavar="DIR",
                   help="run directory to create (default: runs/<command>-<timestamp>); "
                        "must not exist or be empty")
    if resume:
        g.add_argument("--resume", metavar="DIR",
                       help="continue the run in DIR from its checkpoint, with its stored "
                            "settings")
    if checkpoints:
        g.add_argument("--checkpoint-every", type=positive_int, metavar="K",
                       help="checkpoint every K iterations (default 1; always at the end and "
                            "on Ctrl-C)")


def add_backend_options(p: argparse.ArgumentParser) -> None:
    """``--backend {local,ray}`` and ``--address ADDR`` (results are the same on both)."""
    g = p.add_argument_group("simulation backend")
    g.add_argument("--backend", choices=("local", "ray"),
                   help="where simulations run: local = numba threads in this process "
                        "(default), ray = Ray tasks (pip install 'stratagem[ray]'); the same "
                        "seed gives the same numbers on both")
    g.add_argument("--address", metavar="ADDR",
                   help="with --backend ray: the cluster to join ('auto' on a cluster node, "
                        "or 'ray://HOST:10001'); default: start a local Ray runtime for this "
                        "command and stop it at the end")


def add_ctf_options(p: argparse.ArgumentParser, stored_game: bool = True) -> None:
    """``--config FILE.toml``, ``--team-size N``, ``--horizon H`` (capture the flag).

    ``stored_game``: the command reads controllers, whose stored game is the default.
    """
    default = ("the game stored in the (first) controller file, else the default game"
               if stored_game else "the default game")
    g = p.add_argument_group("capture the flag")
    g.add_argument("--config", metavar="FILE.toml",
                   help="domain config file ([ctf] fields, own tactics and team tactics, "
                        "[switching]; see docs/cli.md), or a shipped one by name: "
                        f"ctf-default, ctf-custom-tactic (default: {default})")
    g.add_argument("--team-size", type=positive_int, metavar="N",
                   help="robots per team, ours and theirs (default: the config's, 3)")
    g.add_argument("--horizon", type=positive_int, metavar="H",
                   help="primitive steps per episode (default: the config's, 100)")


# --- shared helpers ---------------------------------------------------------------------


def set_threads(n: int | None) -> int:
    """Apply ``--threads`` (checked against numba's pool); returns the count in use."""
    import numba

    if n is not None:
        limit = int(numba.config.NUMBA_NUM_THREADS)
        if n > limit:
            raise ConfigError(
                f"--threads {n} is more than the {limit} threads numba can use here "
                f"(NUMBA_NUM_THREADS = {limit})"
            )
        numba.set_num_threads(n)
    return int(numba.get_num_threads())


def load_model(file: str, validate: bool = True):
    """Resolve a problem name or path and parse it; returns ``(model, path)``."""
    from stratagem.domains.dpomdp import load_dpomdp, problem_path
    from stratagem.errors import ParseError

    if os.sep in file and not Path(file).exists():  # clearly a path, not a problem name
        raise ParseError("no such file", file)
    path = Path(problem_path(file))
    model = load_dpomdp(path, validate=validate)
    return model, path


def exact_infeasible(model, n_nodes: int, max_pairs: int = EXACT_REPORT_PAIRS) -> str | None:
    """Why the exact value of an ``n_nodes`` controller is out of reach here (None: it is not).

    ``engine.exact`` solves over (state, joint node) pairs and builds a dense
    (S, joint nodes, S, joint observations) table on the way, so both are bounded.
    """
    joint_nodes = n_nodes**model.n_agents
    pairs = model.n_states * joint_nodes
    entries = pairs * model.n_states * math.prod(model.n_obs)
    if pairs > max_pairs:
        return (f"{pairs} (state, joint node) pairs exceed the limit of {max_pairs} for exact "
                f"evaluation")
    if entries > EXACT_MAX_ENTRIES:
        return (f"the exact evaluation's table would hold {entries} entries, more than the limit "
                f"of {EXACT_MAX_ENTRIES}")
    return None


def exact_values(model, controller, discount: float, horizon: int) -> dict[str, Any]:
    """Finite-horizon and (if discount < 1) infinite-horizon exact values, where feasible."""
    out: dict[str, Any] = {"value_exact": None, "value_exact_infinite": None}
    why = exact_infeasible(model, controller.n_nodes)
    if why is not None:
        out["exact_skipped"] = why
        return out
    from stratagem.engine.exact import exact_value

    out["value_exact"] = exact_value(model, controller, discount, horizon)
    if discount < 1.0:
        out["value_exact_infinite"] = exact_value(model, controller, discount)
    return out


def emit_json(obj: dict[str, Any]) -> None:
    """The one JSON object of ``--json`` (non-finite numbers become null)."""
    sys.stdout.write(json.dumps(rundir.json_safe(obj)) + "\n")
    sys.stdout.flush()


def note(message: str) -> None:
    """A remark for the user on stderr (never on stdout, which ``--json`` owns)."""
    print(f"{PROG}: note: {message}", file=sys.stderr)


def _fmt(x: float | None) -> str:
    if x is None:
        return "n/a"
    return f"{x:.4f}" if abs(x) < 1e6 else f"{x:.6g}"


def _pm(mean: float, se: float) -> str:
    return f"{_fmt(mean)} ± {_fmt(se)}"


def check_backend_args(args: argparse.Namespace) -> None:
    """``--address`` only with ``--backend ray`` (checked before any work)."""
    if getattr(args, "address", None) and getattr(args, "backend", None) != "ray":
        raise UsageError("--address names a Ray cluster; it needs --backend ray")


@contextmanager
def open_backend(args: argparse.Namespace) -> Iterator[Any]:
    """The backend object of ``--backend`` (None: local threads); a Ray runtime stops at the end.

    Ray is imported only here and only for ``--backend ray``.
    """
    check_backend_args(args)
    name = getattr(args, "backend", None) or "local"
    if name == "local":
        yield None
        return
    from stratagem.engine.backends import make_backend

    address = getattr(args, "address", None)
    try:
        backend = make_backend(name, address)
    except StratagemError:
        raise
    except Exception as exc:  # noqa: BLE001 - Ray's own errors (no cluster, bad address)
        where = f" at {address}" if address else ""
        raise StratagemError(f"--backend ray: cannot start or join Ray{where}: "
                             f"{type(exc).__name__}: {_one_line(exc)}") from None
    try:
        yield backend
    finally:
        backend.shutdown()


def _check_out_vs_resume(args: argparse.Namespace) -> None:
    if args.out is not None and Path(args.out).resolve() != Path(args.resume).resolve():
        raise UsageError(f"--out {args.out} and --resume {args.resume} name different "
                         f"directories; a resumed run stays in its own directory")


def _interruptible(run: rundir.RunDir, fn: Callable[[], Any]) -> Any:
    """Run ``fn`` (a G-DICE run); Ctrl-C becomes exit 130 with the command that resumes."""
    from stratagem.training import Interrupted

    resume = f"{PROG} {run.command} --resume {shlex.quote(str(run.path))}"
    try:
        return fn()
    except Interrupted as exc:
        raise _Interrupted(str(exc), resume) from None
    except KeyboardInterrupt:  # a second Ctrl-C, or one outside the G-DICE loop
        raise _Interrupted("interrupted", resume if run.has_checkpoint() else None) from None


def _option_labels(fields: dict[str, tuple[str, str]]) -> dict[str, str]:
    return {k: "--" + k.replace("_", "-") for k in fields}


def _given(args: argparse.Namespace, fields: dict[str, tuple[str, str]]) -> dict[str, Any]:
    """The settings of ``fields`` the command line gave (None: not given)."""
    return {k: getattr(args, k) for k in fields if hasattr(args, k)}


def _sections(settings: dict[str, Any], fields: dict[str, tuple[str, str]],
              **extra: dict[str, Any]) -> dict[str, dict]:
    """config.toml sections: each setting under its (section, key), then ``extra`` tables."""
    out: dict[str, dict] = {}
    for key, (section, name) in fields.items():
        out.setdefault(section, {})[name] = settings.get(key)
    for section, table in extra.items():
        out.setdefault(section, {}).update(table)
    return out


def _resume_settings(args: argparse.Namespace, command: str, fields: dict[str, tuple[str, str]],
                     free: Sequence[str], given: dict[str, Any],
                     need_checkpoint: bool = True) -> tuple[dict[str, Any], rundir.RunDir, dict]:
    """Reopen ``--resume DIR`` and merge its stored settings with ``given`` (contradictions fail)."""
    _check_out_vs_resume(args)
    run = rundir.open_for_resume(args.resume, command, need_checkpoint=need_checkpoint)
    doc = run.read_config()
    stored = _stored_settings(doc, fields)
    settings = rundir.reconcile(stored, given, labels=_option_labels(fields), free=free,
                                where=f"--resume {run.path}: ")
    return settings, run, doc


def _check_iterations(run: rundir.RunDir, settings: dict[str, Any]) -> None:
    done = _checkpoint_iteration(run)
    if settings["iterations"] < done:
        raise ConfigError(f"--resume {run.path}: --iterations {settings['iterations']} is fewer "
                          f"than the {done} iterations the run has already completed")


def _learning_curve(metrics: Path, out: Path, title: str) -> Path | None:
    """``out/learning_curve.png`` from a run's metrics (elite mean per iteration); None if empty."""
    from stratagem import plots

    rows = plots.read_metrics(metrics) if metrics.exists() else []
    if not rows:
        return None
    return plots.learning_curves({"elite mean": [[r["elite_mean"] for r in rows]]},
                                 out / "learning_curve.png", title=title,
                                 ylabel="elite mean return")


# --- solve ------------------------------------------------------------------------------

# setting -> (config.toml section, key). The settings a solve run stores and reconciles.
_SOLVE_FIELDS = {
    "problem": ("problem", "file"),
    "problem_path": ("problem", "path"),
    "problem_sha256": ("problem", "sha256"),
    "validate": ("problem", "validate"),
    "horizon": ("problem", "horizon"),
    "discount": ("problem", "discount"),
    "nodes": ("gdice", "n_nodes"),
    "iterations": ("gdice", "iterations"),
    "samples": ("gdice", "n_samples"),
    "elites": ("gdice", "n_elites"),
    "episodes": ("gdice", "n_episodes"),
    "alpha": ("gdice", "alpha"),
    "seed": ("gdice", "seed"),
    "final_episodes": ("gdice", "final_episodes"),
    "entropy_floor": ("gdice", "entropy_floor"),
    "crn": ("gdice", "crn"),
    "score": ("solve", "score"),
    "checkpoint_every": ("solve", "checkpoint_every"),
}
_OPTION = {k: "--" + k.replace("_", "-") for k in _SOLVE_FIELDS}
_OPTION.update(validate="--no-validate", problem="FILE")
# options that may differ on --resume: they do not change the run's trajectory
_FREE_ON_RESUME = ("iterations", "checkpoint_every")


def _add_solve(p: argparse.ArgumentParser) -> None:
    add_problem_options(p, required=False)
    add_gdice_options(p)
    p.add_argument("--score", choices=("mc", "exact"),
                   help="how G-DICE scores samples: mc = Monte Carlo mean over --episodes "
                        "(default), exact = the exact finite-horizon value (tabular models)")
    add_run_options(p)
    add_backend_options(p)
    add_threads_option(p)
    add_output_options(p)


def _solve_defaults() -> dict[str, Any]:
    from stratagem.gdice import GDiceConfig

    d = GDiceConfig()
    return {"validate": True, "horizon": DEFAULT_HORIZON, "discount": None,
            "iterations": d.iterations, "samples": d.n_samples, "elites": d.n_elites,
            "episodes": d.n_episodes, "alpha": d.alpha, "seed": d.seed,
            "final_episodes": d.final_episodes, "entropy_floor": d.entropy_floor,
            "crn": d.crn, "score": "mc", "checkpoint_every": 1}


def _stored_settings(stored: dict[str, Any],
                     fields: dict[str, tuple[str, str]] | None = None) -> dict[str, Any]:
    out = {}
    for key, (section, name) in (fields or _SOLVE_FIELDS).items():
        table = stored.get(section, {})
        if name in table:
            out[key] = table[name]
    return out


def _settings_sections(settings: dict[str, Any], config, threads: int) -> dict[str, dict]:
    sections: dict[str, dict] = {"problem": {}, "gdice": config.to_dict(), "solve": {}}
    for key, (section, name) in _SOLVE_FIELDS.items():
        if section != "gdice":
            sections[section][name] = settings.get(key)
    sections["solve"]["threads"] = threads  # informational: results do not depend on it
    return sections


def _gdice_config(s: dict[str, Any]):
    from stratagem.gdice import GDiceConfig

    if s["elites"] > s["samples"]:
        raise ConfigError(f"--elites ({s['elites']}) must not exceed --samples ({s['samples']})")
    return GDiceConfig(
        n_nodes=s["nodes"], iterations=s["iterations"], n_samples=s["samples"],
        n_elites=s["elites"], alpha=float(s["alpha"]), n_episodes=s["episodes"],
        final_episodes=s["final_episodes"], seed=s["seed"],
        entropy_floor=float(s["entropy_floor"]), crn=bool(s["crn"]),
    ).validate()


def _checkpoint_iteration(run: rundir.RunDir) -> int:
    """Iterations done by the run's checkpoint, read by ``load_state`` (which checks it whole)."""
    from stratagem.checkpoint import load_state

    return load_state(run.path)[0].iteration


def _check_before_work(run: rundir.RunDir, config, domain) -> None:
    """Before the run directory is touched: the distribution tables fit in memory and, on
    ``--resume``, the checkpoint fits this run (not another run's)."""
    from stratagem import gdice, training

    gdice.check_table_size(config, domain.n_agents, domain.n_actions, domain.n_obs)
    if run.resumed:
        training.load_checkpoint(run.path, domain, config)


def _solve_settings(args: argparse.Namespace) -> tuple[dict[str, Any], rundir.RunDir]:
    """Every setting of this solve run, and its (checked, not yet created) run directory."""
    given = {k: getattr(args, k, None) for k in _SOLVE_FIELDS if hasattr(args, k)}
    if args.resume is None:
        if args.file is None:
            raise UsageError("solve needs FILE (a .dpomdp file or a built-in problem name), "
                             "or --resume DIR (see 'stratagem solve --help')")
        if args.nodes is None:
            raise UsageError("solve needs --nodes K, the controller nodes per agent "
                             "(see 'stratagem solve --help')")
        settings = _solve_defaults() | {k: v for k, v in given.items() if v is not None}
        settings["problem"] = args.file
        run = rundir.prepare(args.out, "solve")
        _gdice_config(settings)  # every option checked before anything else happens
        return settings, run
    _check_out_vs_resume(args)
    run = rundir.open_for_resume(args.resume, "solve")
    stored = _stored_settings(run.read_config())
    where = f"--resume {run.path}: "
    if args.file is not None:
        from stratagem.domains.dpomdp import problem_path

        if Path(problem_path(args.file)).resolve() != Path(stored.get("problem_path", "")).resolve():
            raise ConfigError(f"{where}FILE {args.file} is not the run's problem "
                              f"{stored.get('problem')} ({stored.get('problem_path')})")
    given.pop("problem", None)
    settings = rundir.reconcile(stored, given, labels=_OPTION, free=_FREE_ON_RESUME, where=where)
    missing = [k for k in _solve_defaults() if k not in settings] + [
        k for k in ("problem", "problem_path", "nodes") if k not in settings]
    if missing:
        raise StratagemError(f"{run.config_path}: lacks the settings {', '.join(missing)}")
    done = _checkpoint_iteration(run)
    if settings["iterations"] < done:
        raise ConfigError(f"{where}--iterations {settings['iterations']} is fewer than the "
                          f"{done} iterations the run has already completed")
    _gdice_config(settings)
    return settings, run


def cmd_solve(args: argparse.Namespace) -> int:
    """G-DICE on a tabular Dec-POMDP; writes a run directory; prints the best value."""
    t_start = time.perf_counter()
    check_backend_args(args)
    settings, run = _solve_settings(args)
    config = _gdice_config(settings)
    threads = set_threads(args.threads)
    quiet = args.quiet or args.json

    if run.resumed:
        path = Path(settings["problem_path"])
        if not path.is_file():
            raise StratagemError(f"--resume {run.path}: the run's problem file {path} is gone")
        if settings.get("problem_sha256") and rundir.file_sha256(path) != settings["problem_sha256"]:
            raise StratagemError(f"--resume {run.path}: the problem file {path} changed since "
                                 f"the run started; start a new run")
        model, _ = load_model(str(path), settings["validate"])
    else:
        model, path = load_model(settings["problem"], settings["validate"])
        settings["problem_path"] = str(path.resolve())
        settings["problem_sha256"] = rundir.file_sha256(path)
    if not settings["validate"]:
        _warn_if_invalid(model)
    if settings["discount"] is None:
        settings["discount"] = float(model.discount)
    discount, horizon = float(settings["discount"]), int(settings["horizon"])
    domain = model.to_domain(horizon, discount)
    _check_before_work(run, config, domain)

    scorer = None
    if settings["score"] == "exact":
        from stratagem.engine.exact import MAX_PAIRS, exact_scorer

        why = exact_infeasible(model, config.n_nodes, MAX_PAIRS)
        if why is not None:
            raise ConfigError(f"--score exact with {config.n_nodes} nodes on {model.name}: {why}; "
                              f"use --score mc or fewer --nodes")
        scorer = exact_scorer(model, discount, horizon)

    sections = _settings_sections(settings, config, threads)
    sections["solve"]["backend"] = args.backend or "local"
    with open_backend(args) as backend:
        run.ensure()
        run.write_config(sections)
        if not quiet:
            print(f"{model.name}: {model.n_agents} agents, {model.n_states} states; horizon "
                  f"{horizon}, discount {discount:g}; {config.n_nodes} nodes per agent; "
                  f"{'resuming ' if run.resumed else ''}run directory {run.path}", flush=True)

        from stratagem import training

        result = _interruptible(run, lambda: training.train(
            domain, config, scorer=scorer, run_dir=run.path, resume=run.resumed,
            checkpoint_every=int(settings["checkpoint_every"]), progress=not quiet,
            label=f"G-DICE {model.name}", backend=backend))

    from stratagem.controller_io import save_controller

    controller = result.controller
    exact = exact_values(model, controller, discount, horizon)
    controller.meta.update(problem=settings["problem"], horizon=horizon, discount=discount,
                           value_exact=exact["value_exact"],
                           value_exact_infinite=exact["value_exact_infinite"])
    controller.meta = {k: v for k, v in controller.meta.items() if v is not None}
    save_controller(run.controller_path, controller)
    out = {
        "command": "solve",
        "problem": settings["problem"],
        "problem_path": settings["problem_path"],
        **exact,
        "nodes": config.n_nodes,
        "horizon": horizon,
        "discount": discount,
        "score": settings["score"],
        **_optimisation_result(args, run, result, config, t_start, threads),
    }
    run.write_result(out)
    if args.json:
        emit_json(out)
        return EXIT_OK
    print(f"best joint controller ({config.n_nodes} nodes per agent) after "
          f"{out['iterations']} G-DICE iterations ({out['train_seconds']:.1f} s):")
    print(f"  value, Monte Carlo ({config.final_episodes} fresh episodes): "
          f"{_pm(result.value, result.stderr)}")
    _print_exact(exact, horizon, discount)
    print(f"run directory: {run.path} (config.toml, metrics.jsonl, controller.json, "
          f"result.json, checkpoint)")
    print(f"controller: {run.controller_path}")
    return EXIT_OK


def _optimisation_result(args: argparse.Namespace, run, result, config, t_start: float,
                         threads: int) -> dict[str, Any]:
    """The fields every optimising command (solve, train, fuse) puts in result.json."""
    return {
        "value_mc": result.value,
        "stderr_mc": result.stderr,
        "final_episodes": config.final_episodes,
        "best_training_score": result.state.best_value,
        "iterations": result.state.iteration,
        "seconds": time.perf_counter() - t_start,
        "train_seconds": float(sum(row.get("seconds", 0.0) for row in result.state.history)),
        "seed": config.seed,
        "threads": threads,
        "backend": args.backend or "local",
        "resumed": run.resumed,
        "run_dir": str(run.path),
        "controller_path": str(run.controller_path),
        "config_path": str(run.config_path),
        "metrics_path": str(run.metrics_path),
        "result_path": str(run.result_path),
    }


def _print_exact(exact: dict[str, Any], horizon: int, discount: float) -> None:
    if exact["value_exact"] is None:
        if "exact_skipped" in exact:
            print(f"  exact value: skipped ({exact['exact_skipped']})")
        return
    print(f"  value, exact (horizon {horizon}): {_fmt(exact['value_exact'])}")
    if exact["value_exact_infinite"] is not None:
        print(f"  value, exact (infinite horizon, discount {discount:g}): "
              f"{_fmt(exact['value_exact_infinite'])}")


def _warn_if_invalid(model) -> None:
    try:
        model.validate()
    except StratagemError as exc:
        text = _one_line(exc).replace(" (load with --no-validate to use it anyway)", "")
        note(f"loaded without validation: {text}; results are undefined")


# --- evaluate ---------------------------------------------------------------------------


def _add_evaluate(p: argparse.ArgumentParser) -> None:
    add_problem_options(p)
    p.add_argument("controller", metavar="CONTROLLER.json", help="a controller file")
    p.add_argument("--episodes", type=positive_int, metavar="N",
                   default=DEFAULT_EVAL_EPISODES,
                   help=f"simulated episodes (default {DEFAULT_EVAL_EPISODES})")
    p.add_argument("--seed", type=seed_int, metavar="S", default=0,
                   help="random seed (default 0; the stream of a solve run's final re-scoring, "
                        "so the same seed and episode count reproduce its value_mc)")
    add_backend_options(p)
    add_threads_option(p)
    add_output_options(p, quiet=False)


def check_fits(model, controller, where: str) -> None:
    """Raise ``ValidationError`` unless the controller's agents, actions and observations fit."""
    from stratagem.controller import ControllerDistribution
    from stratagem.errors import ValidationError

    stochastic = isinstance(controller, ControllerDistribution)
    n_agents = controller.n_agents
    if n_agents != model.n_agents:
        raise ValidationError(f"{where}: the controller has {n_agents} agents, the model "
                              f"{model.name} has {model.n_agents}")
    names = getattr(controller, "action_names", ()) or ()
    obs_names = getattr(controller, "obs_names", ()) or ()
    for k in range(n_agents):
        agent = model.agent_names[k]
        n_act, n_obs = model.n_actions[k], model.n_obs[k]
        if names:
            c_act, c_obs = len(names[k]), len(obs_names[k])
        elif stochastic:
            c_act, c_obs = controller.p_action.shape[2], controller.p_next.shape[2]
        else:
            c_act, c_obs = int(controller.action[k].max()) + 1, controller.next.shape[2]
        if (c_act > n_act) if not names else (c_act != n_act):
            raise ValidationError(
                f"{where}: agent {k} ({agent}) has {c_act} macro-actions in the controller, "
                f"{n_act} in the model {model.name} ({', '.join(model.action_names[k])})")
        if (c_obs < n_obs) if not names else (c_obs != n_obs):
            raise ValidationError(
                f"{where}: agent {k} ({agent}) has {c_obs} observations in the controller, "
                f"{n_obs} in the model {model.name} ({', '.join(model.obs_names[k])})")
        if names and (tuple(names[k]) != tuple(model.action_names[k])
                      or tuple(obs_names[k]) != tuple(model.obs_names[k])):
            note(f"agent {k} ({agent}): the controller's action or observation names differ "
                 f"from the model's; evaluating by index")


def _add_problems(p: argparse.ArgumentParser) -> None:
    add_output_options(p, quiet=False)


def cmd_evaluate(args: argparse.Namespace) -> int:
    """Score a saved controller on a model: Monte Carlo mean ± SE, and exact where tabular."""
    from stratagem.controller import Controller
    from stratagem.controller_io import load_controller
    from stratagem.engine import FINAL_ITERATION, simulate, simulate_stochastic

    t_start = time.perf_counter()
    check_backend_args(args)
    threads = set_threads(args.threads)
    model, path = load_model(args.file, validate=args.validate is not False)
    if args.validate is False:
        _warn_if_invalid(model)
    controller = load_controller(args.controller)
    check_fits(model, controller, args.controller)
    meta = dict(getattr(controller, "meta", {}) or {})
    horizon = args.horizon or _meta_number(meta, "horizon", int) or DEFAULT_HORIZON
    discount = args.discount
    if discount is None:
        stored = _meta_number(meta, "discount", float)
        discount = stored if stored is not None and 0.0 <= stored <= 1.0 else model.discount
    discount = float(discount)
    domain = model.to_domain(horizon, discount)
    if isinstance(controller, Controller):
        with open_backend(args) as backend:
            sim = simulate(domain, controller, args.episodes, seed=args.seed,
                           iteration=FINAL_ITERATION, backend=backend)
        exact = exact_values(model, controller, discount, horizon)
    else:
        if args.backend == "ray":
            note("a stochastic controller is simulated on local threads (--backend ray "
                 "runs deterministic controllers only)")
        sim = simulate_stochastic(domain, controller, args.episodes, seed=args.seed,
                                  iteration=FINAL_ITERATION)
        exact = {"value_exact": None, "value_exact_infinite": None,
                 "exact_skipped": "a stochastic controller has no exact value here"}
    out = {
        "command": "evaluate",
        "problem": args.file,
        "problem_path": str(path.resolve()),
        "controller_path": str(args.controller),
        "kind": "deterministic" if isinstance(controller, Controller) else "stochastic",
        "value_mc": float(sim.mean[0]),
        "stderr_mc": float(sim.stderr[0]),
        "episodes": args.episodes,
        **exact,
        "horizon": horizon,
        "discount": discount,
        "seed": args.seed,
        "threads": threads,
        "backend": args.backend or "local",
        "seconds": time.perf_counter() - t_start,
    }
    if args.json:
        emit_json(out)
        return EXIT_OK
    print(f"{args.controller} on {model.name} (horizon {horizon}, discount {discount:g}):")
    print(f"  value, Monte Carlo ({args.episodes} episodes, seed {args.seed}): "
          f"{_pm(out['value_mc'], out['stderr_mc'])}")
    _print_exact(exact, horizon, discount)
    return EXIT_OK


def _meta_number(meta: dict, key: str, kind: type):
    value = meta.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    if kind is int and (value != int(value) or value < 1):
        return None
    return kind(value)


# --- problems ---------------------------------------------------------------------------


def cmd_problems(args: argparse.Namespace) -> int:
    """List the built-in problems (names usable wherever a FILE is expected)."""
    from stratagem.domains.dpomdp import builtin_problems, load_dpomdp, problem_path

    rows = []
    for name in builtin_problems():
        path = problem_path(name)
        row: dict[str, Any] = {"name": name, "path": str(path)}
        try:
            m = load_dpomdp(path)
            row.update(agents=m.n_agents, states=m.n_states, actions=list(m.n_actions),
                       observations=list(m.n_obs), discount=float(m.discount), valid=True)
        except StratagemError as exc:
            row.update(valid=False, error=_one_line(exc))
        rows.append(row)
    if args.json:
        emit_json({"command": "problems", "problems": rows})
        return EXIT_OK
    width = max((len(r["name"]) for r in rows), default=4)
    print(f"{'name':<{width}}  agents  states  actions  observations  discount")
    for r in rows:
        if r["valid"]:
            acts = ",".join(map(str, r["actions"]))
            obs = ",".join(map(str, r["observations"]))
            print(f"{r['name']:<{width}}  {r['agents']:>6}  {r['states']:>6}  {acts:>7}  "
                  f"{obs:>12}  {r['discount']:>8g}")
        else:
            print(f"{r['name']:<{width}}  not a valid model (a syntax test; loads with "
                  f"--no-validate)")
    return EXIT_OK


# --- capture the flag: the game, controllers that fit it --------------------------------

CTF_DOMAIN = "ctf"
RANDOM_BASELINES = 20  # random controllers a trained stratagem is compared with
SCRIPTED_BASELINES = ("middle-flag", "sweep")  # ctf.scripted_controller kinds compared with
DEFAULT_WEIGHTS_SAMPLES = 8  # m: training weights of good-for-all fusion (as in reproduce)
DEFAULT_SWITCH_PRIOR = 0.05  # prior mass on inter-controller transitions (as in reproduce)
positive_float = _float_in(0.0, math.inf, low_open=True, high_open=True)
nonneg_float = _float_in(0.0, math.inf, low_open=False, high_open=True)
switch_prior_float = _float_in(0.0, 1.0, low_open=False, high_open=True)


def ctf_spec(args: argparse.Namespace, controllers: Sequence[tuple[str, Any]] = ()):
    """The game: ``--config``, else the first controller's stored ``domain_config``, else
    the default game (with our team as large as the first controller's); then
    ``--team-size`` and ``--horizon``."""
    from stratagem.domains.ctf.configfile import DomainSpec, load_domain_config, parse_domain_config
    from stratagem.domains.ctf import CTFConfig

    team_size = getattr(args, "team_size", None)
    if getattr(args, "config", None):
        spec = load_domain_config(args.config)
    else:
        spec, first, first_path = None, None, None
        for path, c in controllers:
            doc = (getattr(c, "meta", None) or {}).get("domain_config")
            if not isinstance(doc, dict):
                continue
            if spec is None:
                spec = parse_domain_config(doc, f"{path}: meta.domain_config")
                first, first_path = doc, path
            elif doc.get("ctf") != first.get("ctf") or doc.get("tactics") != first.get("tactics"):
                note(f"{path} was made for another game than {first_path}; every controller "
                     f"plays {first_path}'s here (--config chooses another)")
        if spec is None:
            spec = DomainSpec(CTFConfig())
            if team_size is None and controllers:
                team_size = controllers[0][1].n_agents
    try:
        return spec.resize(team_size, getattr(args, "horizon", None))
    except ConfigError as exc:  # out of CTFConfig's bounds: name the option that set the field
        m = re.match(r"CTFConfig\.(n_blue|n_red|horizon) (.*)", str(exc))
        option = None if m is None else "horizon" if m.group(1) == "horizon" else "team_size"
        if option is None or getattr(args, option, None) is None:
            raise
        raise ConfigError(f"argument --{option.replace('_', '-')}: {m.group(2)} "
                          f"(CTFConfig.{m.group(1)})") from None


def check_fits_domain(domain, controller, where: str) -> None:
    """Raise ``ValidationError`` unless ``controller`` can drive our team in ``domain``."""
    from stratagem.controller import Controller
    from stratagem.errors import ValidationError

    if not isinstance(controller, Controller):
        raise ValidationError(f"{where}: a stochastic controller (a distribution over "
                              f"controllers); this command needs a deterministic one, such as "
                              f"the controller.json of a train or fuse run")
    if controller.n_agents != domain.n_agents:
        raise ValidationError(f"{where}: the controller drives {controller.n_agents} agents, the "
                              f"game {domain.name} has {domain.n_agents} robots in our team "
                              f"(--team-size sets it)")
    for k in range(domain.n_agents):
        agent = domain.agent_names[k]
        want_a, want_o = tuple(domain.action_names[k]), tuple(domain.obs_names[k])
        have_a = tuple(controller.action_names[k]) if controller.action_names else ()
        have_o = tuple(controller.obs_names[k]) if controller.obs_names else ()
        if have_a and len(have_a) != len(want_a):
            raise ValidationError(f"{where}: agent {k} ({agent}) has {len(have_a)} macro-actions "
                                  f"in the controller, {len(want_a)} in the game {domain.name} "
                                  f"({', '.join(want_a[:3])}, ...)")
        if have_a != want_a and have_a:
            i = next(i for i, (a, b) in enumerate(zip(have_a, want_a, strict=True)) if a != b)
            raise ValidationError(f"{where}: agent {k} ({agent}): macro-action {i} is "
                                  f"{have_a[i]!r} in the controller, {want_a[i]!r} in the game "
                                  f"{domain.name} (a controller for another field layout?)")
        if not have_a and int(controller.action[k].max()) >= len(want_a):
            raise ValidationError(f"{where}: agent {k} ({agent}) uses macro-action indices beyond "
                                  f"the {len(want_a)} of the game {domain.name}")
        n_obs = len(have_o) if have_o else controller.n_obs
        if n_obs != len(want_o):
            raise ValidationError(f"{where}: agent {k} ({agent}) handles {n_obs} macro-"
                                  f"observations in the controller, the game {domain.name} "
                                  f"emits {len(want_o)}")


def load_controllers(paths: Sequence[str]) -> list[tuple[str, Any]]:
    """``(path, controller)`` for every file (each validated on loading)."""
    from stratagem.controller_io import load_controller

    return [(str(p), load_controller(p)) for p in paths]


def controller_label(path: str, controller) -> str:
    """A controller's name: its meta ``name``, else its run directory's, else the file stem."""
    name = (getattr(controller, "meta", None) or {}).get("name")
    if isinstance(name, str) and name.strip():
        return name.strip()
    p = Path(path)
    return p.parent.name if p.name == rundir.CONTROLLER and p.parent.name else p.stem


def _unique(names: Sequence[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for n in names:
        seen[n] = seen.get(n, 0) + 1
        out.append(n if seen[n] == 1 else f"{n}#{seen[n]}")
    return out


def _names_option(text: str | None, count: int, what: str) -> list[str] | None:
    if text is None:
        return None
    names = [n.strip() for n in text.split(",")]
    if len(names) != count or not all(names):
        raise UsageError(f"--names {text!r}: expected {count} comma-separated names, one per "
                         f"{what}")
    if len(set(names)) != len(names):
        raise UsageError(f"--names {text!r}: names must differ")
    return names


def _stratagem_name(opponent: str) -> str:
    """C1 for E1 (the paper's C^s answers E^s), C[NAME] for any other opponent."""
    m = re.fullmatch(r"E(\d+)", opponent)
    return f"C{m.group(1)}" if m else f"C[{opponent}]"


def _vs(mean: float, stderr: float, value: float, value_se: float) -> dict[str, float]:
    """A baseline's mean ± s.e. and by how many combined s.e. ``value`` beats it."""
    z = (value - mean) / max(math.hypot(stderr, value_se), 1e-12)
    return {"mean": float(mean), "stderr": float(stderr), "z": float(z)}


def _baselines(domain, config, value: float, value_se: float, backend) -> dict[str, dict]:
    """Scripted teams and random controllers on the stratagem's fresh episodes (same stream)."""
    import numpy as np

    from stratagem.controller import ControllerDistribution
    from stratagem.domains import ctf
    from stratagem.engine import FINAL_ITERATION, simulate

    n, seed = config.final_episodes, config.seed
    out = {}
    for kind in SCRIPTED_BASELINES:
        res = simulate(domain, ctf.scripted_controller(domain, kind), n, seed=seed,
                       iteration=FINAL_ITERATION, crn=True, backend=backend)
        out[f"scripted {kind}"] = _vs(res.mean[0], res.stderr[0], value, value_se)
    dist = ControllerDistribution.uniform(domain.n_agents, config.n_nodes, domain.n_actions,
                                          domain.n_obs, domain.action_mask(), domain.obs_counts())
    batch = dist.sample(RANDOM_BASELINES, np.random.default_rng([seed, 3]))
    means = simulate(domain, batch, n, seed=seed, iteration=FINAL_ITERATION, crn=True,
                     backend=backend).mean
    out[f"random ({RANDOM_BASELINES} controllers)"] = _vs(
        means.mean(), means.std(ddof=1) / math.sqrt(means.size), value, value_se)
    return out


def _print_comparisons(name: str, rows: dict[str, dict]) -> None:
    width = max((len(k) for k in rows), default=0)
    for label, r in rows.items():
        verdict = (f"{name} ahead by {r['z']:.1f} s.e." if r["z"] > 0 else
                   f"{name} behind by {-r['z']:.1f} s.e.")
        print(f"  {label + ':':<{width + 1}} {_pm(r['mean'], r['stderr'])}  ({verdict})")


# --- train ------------------------------------------------------------------------------

_GDICE_FIELDS = {k: v for k, v in _SOLVE_FIELDS.items() if v[0] == "gdice"}
_TRAIN_FIELDS = {
    "opponent": ("train", "opponent"),
    "team_size": ("train", "team_size"),
    "horizon": ("train", "horizon"),
    "config": ("train", "config_file"),
    "name": ("train", "name"),
    "compare": ("train", "compare"),
    **_GDICE_FIELDS,
    "checkpoint_every": ("train", "checkpoint_every"),
}
_TRAIN_FREE = (*_FREE_ON_RESUME, "compare", "name")


def _add_train(p: argparse.ArgumentParser) -> None:
    p.add_argument("--domain", default=CTF_DOMAIN, metavar="DOMAIN",
                   help="the game: ctf, capture the flag (the default and, for now, the only "
                        "one; for a tabular .dpomdp problem use 'stratagem solve')")
    p.add_argument("--opponent", metavar="NAME",
                   help="the tactic to train against: a team tactic E1..E4 (paper Table 1) or "
                        "one of the config file's, an individual tactic (DL, DR, DC, AS, AA: "
                        "every opponent plays it) or E(u), the config's switching opponent")
    p.add_argument("--name", metavar="NAME",
                   help="the stratagem's name in its file (default: C1 for E1 ... C[NAME] "
                        "for other opponents)")
    add_ctf_options(p, stored_game=False)
    add_gdice_options(p, nodes="default")
    p.add_argument("--no-compare", dest="compare", action="store_const", const=False,
                   help="skip the comparison with scripted teams and random controllers")
    add_run_options(p)
    add_backend_options(p)
    add_threads_option(p)
    add_output_options(p)


def _train_defaults() -> dict[str, Any]:
    from stratagem.gdice import GDiceConfig

    solve = _solve_defaults()
    out = {k: solve[k] for k in _GDICE_FIELDS if k in solve}
    return out | {"nodes": GDiceConfig().n_nodes, "checkpoint_every": 1, "compare": True}


def _config_given(args: argparse.Namespace, given: dict[str, Any]) -> None:
    if getattr(args, "config", None) is not None:
        from stratagem.domains.ctf.configfile import resolve_config_path

        given["config"] = str(resolve_config_path(args.config).resolve())


def _train_settings(args: argparse.Namespace):
    """Every setting of this train run, its (checked) run directory, the game and the domain."""
    from stratagem.domains.ctf.configfile import SWITCHING, parse_domain_config

    if args.domain != CTF_DOMAIN:
        raise UsageError(f"--domain {args.domain}: train optimises capture-the-flag stratagems "
                         f"(--domain ctf); for a tabular problem use 'stratagem solve "
                         f"{args.domain} --nodes K'")
    given = _given(args, _TRAIN_FIELDS)
    _config_given(args, given)
    if args.resume is None:
        if args.opponent is None:
            raise UsageError("train needs --opponent NAME, the tactic to train against (E1..E4, "
                             "DL, DR, DC, AS, AA, E(u); see 'stratagem train --help')")
        settings = _train_defaults() | {k: v for k, v in given.items() if v is not None}
        run = rundir.prepare(args.out, "train")
        config = _gdice_config(settings)
        spec = ctf_spec(args)
        if settings["opponent"] == SWITCHING:  # fix u now, so that the run directory holds it
            spec = spec.with_weights(spec.known_weights(config.seed))
        domain = spec.opponent(settings["opponent"], config.seed)
        settings.update(team_size=spec.ctf.n_blue, horizon=spec.ctf.horizon,
                        config=given.get("config") or "",
                        name=settings.get("name") or _stratagem_name(settings["opponent"]))
        return settings, run, spec, domain
    settings, run, doc = _resume_settings(args, "train", _TRAIN_FIELDS, _TRAIN_FREE, given)
    missing = [k for k in (*_train_defaults(), "opponent", "name") if k not in settings]
    if missing or not isinstance(doc.get("domain"), dict):
        raise StratagemError(f"{run.config_path}: lacks the settings "
                             f"{', '.join(missing or ['[domain]'])}")
    _check_iterations(run, settings)
    _gdice_config(settings)
    spec = parse_domain_config(doc["domain"], f"{run.config_path} [domain]")
    return settings, run, spec, spec.opponent(settings["opponent"], settings["seed"])


def cmd_train(args: argparse.Namespace) -> int:
    """G-DICE against one opponent tactic of capture the flag: a stratagem and its metrics."""
    t_start = time.perf_counter()
    check_backend_args(args)
    settings, run, spec, domain = _train_settings(args)
    config = _gdice_config(settings)
    threads = set_threads(args.threads)
    quiet = args.quiet or args.json
    name, opponent = settings["name"], settings["opponent"]
    _check_before_work(run, config, domain)
    sections = _sections(settings, _TRAIN_FIELDS, gdice=config.to_dict(),
                         train={"threads": threads, "backend": args.backend or "local"})
    sections["domain"] = spec.to_doc()
    with open_backend(args) as backend:
        run.ensure()
        run.write_config(sections)
        if not quiet:
            print(f"{name}: G-DICE against {opponent} on {domain.name} (horizon "
                  f"{domain.horizon}), {config.n_nodes} nodes per agent; "
                  f"{'resuming ' if run.resumed else ''}run directory {run.path}", flush=True)

        from stratagem import training

        result = _interruptible(run, lambda: training.train(
            domain, config, run_dir=run.path, resume=run.resumed,
            checkpoint_every=int(settings["checkpoint_every"]), progress=not quiet,
            backend=backend, label=f"G-DICE {name} vs {opponent}"))
        compare = (_baselines(domain, config, result.value, result.stderr, backend)
                   if settings["compare"] else {})

    from stratagem.controller_io import save_controller

    controller = result.controller
    controller.meta.update(name=name, opponent=opponent, team_size=spec.ctf.n_blue,
                           opponents=spec.ctf.n_red, horizon=domain.horizon,
                           domain_config=spec.to_doc())
    save_controller(run.controller_path, controller)
    curve = _learning_curve(run.metrics_path, run.path, f"{name} against {opponent}: G-DICE")
    out = {
        "command": "train",
        "domain": domain.name,
        "name": name,
        "opponent": opponent,
        "compare": compare,
        "nodes": config.n_nodes,
        "team_size": spec.ctf.n_blue,
        "horizon": domain.horizon,
        "config_file": settings["config"] or None,
        **_optimisation_result(args, run, result, config, t_start, threads),
        "learning_curve_path": str(curve) if curve else None,
    }
    run.write_result(out)
    if args.json:
        emit_json(out)
        return EXIT_OK
    print(f"{name} against {opponent} ({config.n_nodes} nodes per agent, {out['iterations']} "
          f"G-DICE iterations, {out['train_seconds']:.1f} s):")
    print(f"  value ({config.final_episodes} fresh episodes): "
          f"{_pm(result.value, result.stderr)}")
    _print_comparisons(name, compare)
    print(f"run directory: {run.path} (config.toml, metrics.jsonl, controller.json, "
          f"learning_curve.png, result.json, checkpoint)")
    print(f"controller: {run.controller_path}")
    return EXIT_OK


# --- render -----------------------------------------------------------------------------


def _add_render(p: argparse.ArgumentParser) -> None:
    p.add_argument("controller", metavar="CONTROLLER.json",
                   help="a deterministic controller file (of train or fuse)")
    p.add_argument("--opponent", metavar="NAME", required=True,
                   help="the opponent: E1..E4, a tactic (DL, DR, DC, AS, AA), a team tactic of "
                        "the config, or E(u)")
    p.add_argument("--seed", type=seed_int, default=0, metavar="S",
                   help="random seed (default 0)")
    p.add_argument("--episode", type=_int_at_least(0), default=0, metavar="E",
                   help="which episode of that seed's stream (default 0): the episode "
                        "'simulate' runs as number E")
    add_ctf_options(p)
    p.add_argument("--out", metavar="FILE", required=True,
                   help="the picture: FILE.gif (an animated replay) or FILE.png (a still of the "
                        "field with every robot's path)")
    add_threads_option(p)
    add_output_options(p, quiet=False)


def _check_out_file(path: Path, suffixes: Sequence[str]) -> None:
    """Fail now unless ``path`` has one of ``suffixes`` and can be written."""
    if path.suffix.lower() not in suffixes:
        raise UsageError(f"--out {path}: expected a file name ending in "
                         f"{' or '.join(suffixes)}")
    if path.is_dir():
        raise StratagemError(f"--out {path} is a directory; give a file name")
    parent = path.parent
    while not parent.exists() and parent.parent != parent:
        parent = parent.parent
    if not parent.is_dir():
        raise StratagemError(f"--out {path}: {parent} is a file, not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise StratagemError(f"--out {path}: {parent} is not writable")


def cmd_render(args: argparse.Namespace) -> int:
    """Trace one episode of a controller against an opponent and draw it (GIF or PNG)."""
    from stratagem.domains import ctf
    from stratagem.engine import trace

    out_path = Path(args.out)
    _check_out_file(out_path, (".gif", ".png"))
    threads = set_threads(args.threads)
    ((path, controller),) = load_controllers([args.controller])
    spec = ctf_spec(args, [(path, controller)])
    domain = spec.opponent(args.opponent, args.seed)
    check_fits_domain(domain, controller, path)
    try:
        from stratagem.domains.ctf import render as ctf_render
    except ImportError as exc:
        raise StratagemError(f"rendering needs stratagem.domains.ctf.render, which this "
                             f"installation cannot import ({exc})") from None
    fn_name = "render_gif" if out_path.suffix.lower() == ".gif" else "render_still"
    draw = getattr(ctf_render, fn_name, None)
    if not callable(draw):
        raise StratagemError(f"stratagem.domains.ctf.render has no {fn_name}(); this "
                             f"installation cannot draw {out_path.suffix} files")
    tr = trace(domain, controller, seed=args.seed, episode=args.episode)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    written = Path(draw(domain, tr, out_path) or out_path)
    outcome = ctf.episode_outcome(domain, tr.snapshots)
    name = controller_label(path, controller)
    out = {"command": "render", "path": str(written), "controller_path": path, "name": name,
           "opponent": args.opponent, "domain": domain.name, "seed": args.seed,
           "episode": args.episode, "return": tr.total, "outcome": outcome, "threads": threads}
    if controller.node_owner is not None:
        import numpy as np

        from stratagem.fusion import stratagem_of

        owner = stratagem_of(controller, tr.nodes)  # (T, agents)
        names = list(controller.stratagem_names)
        out["stratagem_share"] = {n: float(np.mean(owner == i)) for i, n in enumerate(names)}
    if args.json:
        emit_json(out)
        return EXIT_OK
    print(f"{written}: {name} against {args.opponent} on {domain.name}, episode {args.episode} "
          f"(seed {args.seed}): return {tr.total:.0f} over {outcome['steps']} steps; "
          f"we captured {outcome['blue_captured']}, they captured {outcome['red_captured']}; "
          f"tags {outcome['blue_tags']} by us, {outcome['red_tags']} by them")
    if "stratagem_share" in out:
        shares = ", ".join(f"{n} {100 * v:.0f}%" for n, v in out["stratagem_share"].items())
        print(f"  time in each stratagem (robot-steps): {shares}")
    return EXIT_OK


# --- fuse -------------------------------------------------------------------------------

_FUSE_FIELDS = {
    "opponent_switching": ("fuse", "opponent_switching"),
    "stratagems": ("fuse", "stratagems"),
    "stratagem_sha256": ("fuse", "stratagem_sha256"),
    "names": ("fuse", "names"),
    "weights": ("fuse", "weights_file"),
    "weights_samples": ("fuse", "weights_samples"),
    "concentration": ("fuse", "concentration"),
    "stay": ("fuse", "stay"),
    "switch_prior": ("fuse", "switch_prior"),
    "team_size": ("fuse", "team_size"),
    "horizon": ("fuse", "horizon"),
    "config": ("fuse", "config_file"),
    "name": ("fuse", "name"),
    "compare": ("fuse", "compare"),
    **_GDICE_FIELDS,
    "checkpoint_every": ("fuse", "checkpoint_every"),
}
_FUSE_FREE = (*_FREE_ON_RESUME, "compare", "name")
WEIGHTS_FILE = "weights.json"


def _add_fuse(p: argparse.ArgumentParser) -> None:
    p.add_argument("stratagems", nargs="*", metavar="STRATAGEM.json",
                   help="two or more stratagems of one team (controller files of train)")
    p.add_argument("--opponent-switching", choices=("known", "sampled"),
                   help="known: good-for-one C(w) against one u (from --weights, the config's "
                        "[switching] weights, or one draw from pi(u)); sampled: good-for-all "
                        "C(w-hat) against u(1..m) drawn from pi(u) (or all sets of --weights)")
    p.add_argument("--weights-samples", type=positive_int, metavar="M",
                   help=f"m, the training weights drawn for sampled (default "
                        f"{DEFAULT_WEIGHTS_SAMPLES})")
    p.add_argument("--weights", metavar="FILE",
                   help="switching weights u to train against: .json or .npz (one u for "
                        "known, a stack for sampled; FILE.npz:NAME picks an array)")
    p.add_argument("--concentration", type=positive_float, metavar="C",
                   help="pi(u): Dirichlet concentration on every tactic (default: the "
                        "config's [switching.prior], else 1)")
    p.add_argument("--stay", type=nonneg_float, metavar="S",
                   help="pi(u): extra concentration on keeping the current tactic (default: "
                        "the config's, else 8)")
    p.add_argument("--switch-prior", type=switch_prior_float, metavar="P",
                   help=f"prior mass on the inter-controller transitions, in [0, 1) (default "
                        f"{DEFAULT_SWITCH_PRIOR:g})")
    p.add_argument("--names", metavar="N1,N2,...",
                   help="the stratagems' names (default: from the files: C1..C4 for stratagems "
                        "against E1..E4)")
    p.add_argument("--name", metavar="NAME",
                   help="the fused controller's name (default C(w) for known, C(w-hat) for "
                        "sampled)")
    add_ctf_options(p)
    add_gdice_options(p, nodes=None)
    p.add_argument("--no-compare", dest="compare", action="store_const", const=False,
                   help="skip scoring each stratagem alone on the training weights")
    add_run_options(p)
    add_backend_options(p)
    add_threads_option(p)
    add_output_options(p)


def _fuse_defaults() -> dict[str, Any]:
    out = _train_defaults()
    out.pop("nodes")
    return out | {"switch_prior": DEFAULT_SWITCH_PRIOR}


def _check_team(controllers: Sequence[tuple[str, Any]], what: str) -> None:
    """All controllers deterministic and of one team size."""
    from stratagem.controller import Controller
    from stratagem.errors import ValidationError

    for path, c in controllers:
        if not isinstance(c, Controller):
            raise ValidationError(f"{path}: a stochastic controller; {what} needs "
                                  f"deterministic controllers")
    sizes = {c.n_agents for _, c in controllers}
    if len(sizes) > 1:
        listed = ", ".join(f"{p} drives {c.n_agents} agents" for p, c in controllers)
        raise ValidationError(f"the controllers have different team sizes ({listed}); "
                              f"{what} needs controllers of one team")


def _fuse_weights(args, settings: dict[str, Any], spec, seed: int):
    """The training switching weights ``(m, opponents, S, S)`` of a new fuse run."""
    from stratagem.domains.ctf.configfile import load_weights

    mode = settings["opponent_switching"]
    c, s = settings.get("concentration"), settings.get("stay")
    if args.weights is not None:
        ws = load_weights(args.weights, spec.ctf.n_red, spec.team_tactic_names)
        if mode == "known" and len(ws) != 1:
            raise ConfigError(f"--weights {args.weights} holds {len(ws)} sets of switching "
                              f"weights; --opponent-switching known trains against one (pick "
                              f"one with FILE.npz:NAME, or use sampled)")
        if args.weights_samples is not None and args.weights_samples != len(ws):
            raise ConfigError(f"--weights-samples {args.weights_samples} contradicts --weights "
                              f"{args.weights}, which holds {len(ws)} sets")
        return ws
    if mode == "known":
        return spec.known_weights(seed, c, s)[None]
    return spec.training_weights(settings["weights_samples"], seed, c, s)


def _fuse_settings(args: argparse.Namespace):
    """Settings, run directory, game, stratagems and training weights of this fuse run."""
    from stratagem.domains.ctf.configfile import load_weights, parse_domain_config

    given = _given(args, _FUSE_FIELDS)
    _config_given(args, given)
    if args.names is not None:
        given["names"] = [n.strip() for n in args.names.split(",")]
    given["stratagems"] = [str(Path(p).resolve()) for p in args.stratagems] or None
    if args.weights is not None:
        given["weights"] = str(Path(args.weights).resolve())
    names = None
    if args.resume is None:
        if args.opponent_switching is None:
            raise UsageError("fuse needs --opponent-switching known or sampled (see "
                             "'stratagem fuse --help')")
        if len(args.stratagems) < 2:
            raise UsageError(f"fuse needs two or more STRATAGEM.json files, got "
                             f"{len(args.stratagems)}")
        if args.opponent_switching == "known" and args.weights_samples is not None:
            raise UsageError("--weights-samples is for --opponent-switching sampled; known "
                             "trains against one u")
        names = _names_option(args.names, len(args.stratagems), "stratagem")
        settings = _fuse_defaults() | {k: v for k, v in given.items() if v is not None}
        settings.setdefault("weights_samples", DEFAULT_WEIGHTS_SAMPLES)
        run = rundir.prepare(args.out, "fuse")
        controllers = load_controllers(args.stratagems)
    else:
        settings, run, doc = _resume_settings(args, "fuse", _FUSE_FIELDS, _FUSE_FREE, given)
        missing = [k for k in (*_fuse_defaults(), "opponent_switching", "stratagems", "names",
                               "stratagem_sha256") if k not in settings]
        if missing or not isinstance(doc.get("domain"), dict):
            raise StratagemError(f"{run.config_path}: lacks the settings "
                                 f"{', '.join(missing or ['[domain]'])}")
        _check_iterations(run, settings)
        for path, digest in zip(settings["stratagems"], settings["stratagem_sha256"],
                                strict=True):
            if not Path(path).is_file():
                raise StratagemError(f"--resume {run.path}: the stratagem file {path} is gone")
            if rundir.file_sha256(Path(path)) != digest:
                raise StratagemError(f"--resume {run.path}: the stratagem file {path} changed "
                                     f"since the run started; start a new run")
        controllers = load_controllers(settings["stratagems"])
    _check_team(controllers, "fusion")
    settings["nodes"] = sum(c.n_nodes for _, c in controllers)  # the unified controller's
    config = _gdice_config(settings)
    if args.resume is None:
        spec = ctf_spec(args, controllers)
        ws = _fuse_weights(args, settings, spec, config.seed)
        default_name = "C(w)" if settings["opponent_switching"] == "known" else "C(w-hat)"
        settings.update(
            names=names or _unique([controller_label(p, c) for p, c in controllers]),
            stratagem_sha256=[rundir.file_sha256(Path(p)) for p, _ in controllers],
            weights_samples=len(ws), team_size=spec.ctf.n_blue, horizon=spec.ctf.horizon,
            config=given.get("config") or "", weights=given.get("weights") or "",
            name=settings.get("name") or default_name)
    else:
        spec = parse_domain_config(doc["domain"], f"{run.config_path} [domain]")
        ws = load_weights(run.file(WEIGHTS_FILE), spec.ctf.n_red, spec.team_tactic_names)
    return settings, run, spec, controllers, ws


def cmd_fuse(args: argparse.Namespace) -> int:
    """Stratagem fusion: one controller per robot over all stratagems, switching learned."""
    from stratagem.domains.ctf.configfile import weights_doc

    t_start = time.perf_counter()
    check_backend_args(args)
    settings, run, spec, controllers, ws = _fuse_settings(args)
    config = _gdice_config(settings)
    stratagems = [c for _, c in controllers]
    domains = [spec.switching(u) for u in ws]
    for path, c in controllers:
        check_fits_domain(domains[0], c, path)
    _check_before_work(run, config, domains[0])
    threads = set_threads(args.threads)
    quiet = args.quiet or args.json
    mode, name, names = settings["opponent_switching"], settings["name"], settings["names"]
    sections = _sections(settings, _FUSE_FIELDS, gdice=config.to_dict(),
                         fuse={"threads": threads, "backend": args.backend or "local"})
    sections["domain"] = spec.to_doc()
    with open_backend(args) as backend:
        run.ensure()
        run.write_config(sections)
        if not run.resumed:
            from stratagem.atomic import atomic_write_text

            atomic_write_text(run.file(WEIGHTS_FILE), weights_doc(
                ws, spec.team_tactic_names, mode=mode, opponents=spec.ctf.n_red))
        if not quiet:
            print(f"{name}: fusing {', '.join(names)} against {len(ws)} switching "
                  f"weight{'s' if len(ws) > 1 else ''} ({mode}) on {domains[0].name}, "
                  f"{config.n_nodes} nodes per agent; {'resuming ' if run.resumed else ''}"
                  f"run directory {run.path}", flush=True)

        from stratagem import fusion

        result = _interruptible(run, lambda: fusion.fuse(
            stratagems, domains, config, names=names, switch_prior=settings["switch_prior"],
            run_dir=run.path, resume=run.resumed, progress=not quiet, backend=backend,
            label=f"fusion {name}"))
        compare = (_stratagems_alone(stratagems, names, domains, config, result, backend)
                   if settings["compare"] else {})

    from stratagem.controller_io import save_controller

    controller = result.controller
    stored_spec = spec.with_weights(ws[0]) if mode == "known" else spec
    controller.meta.update(name=name, opponent="E(u)", team_size=spec.ctf.n_blue,
                           opponents=spec.ctf.n_red, horizon=domains[0].horizon,
                           domain_config=stored_spec.to_doc(),
                           stratagem_files=list(settings["stratagems"]))
    controller.meta["fusion"] = {**controller.meta.get("fusion", {}), "mode": mode}
    save_controller(run.controller_path, controller)
    curve = _learning_curve(run.metrics_path, run.path, f"{name}: fusion of {', '.join(names)}")
    out = {
        "command": "fuse",
        "name": name,
        "opponent_switching": mode,
        "stratagems": list(settings["stratagems"]),
        "stratagem_names": list(names),
        "weights_samples": len(ws),
        "compare": compare,
        "nodes": controller.n_nodes,
        "team_size": spec.ctf.n_blue,
        "horizon": domains[0].horizon,
        "switch_prior": settings["switch_prior"],
        **_optimisation_result(args, run, result, config, t_start, threads),
        "weights_path": str(run.file(WEIGHTS_FILE)),
        "learning_curve_path": str(curve) if curve else None,
    }
    run.write_result(out)
    if args.json:
        emit_json(out)
        return EXIT_OK
    print(f"{name}: {len(names)} stratagems fused, {controller.n_nodes} nodes per agent, "
          f"{out['iterations']} G-DICE iterations ({out['train_seconds']:.1f} s)")
    print(f"  value on the {len(ws)} training weight{'s' if len(ws) > 1 else ''} "
          f"({config.final_episodes} fresh episodes each): {_pm(result.value, result.stderr)}")
    _print_comparisons(name, compare)
    print(f"run directory: {run.path} (config.toml, weights.json, metrics.jsonl, "
          f"controller.json, learning_curve.png, result.json, checkpoint)")
    print(f"controller: {run.controller_path}")
    return EXIT_OK


def _stratagems_alone(stratagems, names, domains, config, result, backend) -> dict[str, dict]:
    """Each stratagem on the fused controller's final episodes of the training weights."""
    import numpy as np

    from stratagem.engine import FINAL_ITERATION, simulate

    out = {}
    for n, c in zip(names, stratagems, strict=True):
        r = np.concatenate([simulate(d, c, config.final_episodes, seed=config.seed,
                                     iteration=FINAL_ITERATION, backend=backend).returns[0]
                            for d in domains])
        out[f"{n} alone"] = _vs(r.mean(), r.std(ddof=1) / math.sqrt(r.size), result.value,
                                result.stderr)
    return out


# --- evaluate-matrix --------------------------------------------------------------------


def _add_evaluate_matrix(p: argparse.ArgumentParser) -> None:
    p.add_argument("controllers", nargs="+", metavar="CONTROLLER.json",
                   help="controller files (of train or fuse), one row each")
    p.add_argument("--opponents", nargs="+", default=[], metavar="NAME",
                   help="stationary opponents, one column each: E1..E4, tactics, the config's "
                        "team tactics; E(u) is the config's (or a fused C(w)'s) switching "
                        "opponent")
    p.add_argument("--switching-weights", nargs="+", default=[], metavar="FILE",
                   help="columns E(u) with these weights (.json / .npz, one u or a stack; "
                        "e.g. a fuse run's weights.json)")
    p.add_argument("--unseen", type=positive_int, metavar="N",
                   help="N columns E(u'1..N) against weights drawn from pi(u) on a stream "
                        "training never uses")
    p.add_argument("--concentration", type=positive_float, metavar="C",
                   help="pi(u) of --unseen: Dirichlet concentration (default: the config's, "
                        "else 1)")
    p.add_argument("--stay", type=nonneg_float, metavar="S",
                   help="pi(u) of --unseen: extra concentration on the current tactic "
                        "(default: the config's, else 8)")
    p.add_argument("--names", metavar="N1,N2,...",
                   help="row names (default: each file's stored name, else its run directory)")
    p.add_argument("--episodes", type=positive_int, default=DEFAULT_EVAL_EPISODES, metavar="N",
                   help=f"episodes per cell (default {DEFAULT_EVAL_EPISODES})")
    p.add_argument("--seed", type=seed_int, default=0, metavar="S",
                   help="random seed of the evaluation episodes and of --unseen (default 0)")
    add_ctf_options(p)
    add_run_options(p, resume=False, checkpoints=False)
    add_backend_options(p)
    add_threads_option(p)
    add_output_options(p)


def _matrix_columns(args, spec) -> tuple[dict[str, Any], dict[str, Any]]:
    """Column name -> Domain, and column name -> switching weights of the E(u) columns."""
    import numpy as np

    from stratagem.domains.ctf.configfile import SWITCHING, load_weights

    cols: dict[str, Any] = {}
    weights: dict[str, np.ndarray] = {}
    for name in args.opponents:
        if name in cols:
            raise UsageError(f"--opponents lists {name} twice")
        cols[name] = spec.opponent(name, args.seed)
        if name == SWITCHING:
            weights[name] = spec.known_weights(args.seed)
    files = [load_weights(f, spec.ctf.n_red, spec.team_tactic_names)
             for f in args.switching_weights]
    stack = [u for ws in files for u in ws]
    for i, u in enumerate(stack):
        name = SWITCHING if len(stack) == 1 and SWITCHING not in cols else f"E(u{i + 1})"
        cols[name], weights[name] = spec.switching(u), u
    if args.unseen:
        for i, u in enumerate(spec.unseen_weights(args.unseen, args.seed, args.concentration,
                                                  args.stay)):
            cols[f"E(u'{i + 1})"], weights[f"E(u'{i + 1})"] = spec.switching(u), u
    if not cols:
        raise UsageError("evaluate-matrix needs columns: --opponents NAME..., "
                         "--switching-weights FILE... and/or --unseen N")
    return cols, weights


def cmd_evaluate_matrix(args: argparse.Namespace) -> int:
    """Every controller against every opponent: mean ± s.e. as Markdown, CSV and a heatmap."""
    import numpy as np

    from stratagem.domains.ctf.configfile import weights_doc

    t_start = time.perf_counter()
    check_backend_args(args)
    run = rundir.prepare(args.out, "evaluate-matrix")
    controllers = load_controllers(args.controllers)
    _check_team(controllers, "evaluate-matrix")
    names = (_names_option(args.names, len(controllers), "controller")
             or _unique([controller_label(p, c) for p, c in controllers]))
    spec = ctf_spec(args, controllers)
    cols, weights = _matrix_columns(args, spec)
    first = next(iter(cols.values()))
    for path, c in controllers:
        check_fits_domain(first, c, path)
    threads = set_threads(args.threads)
    settings = {"controllers": [str(Path(p).resolve()) for p, _ in controllers], "names": names,
                "opponents": list(cols), "episodes": args.episodes, "seed": args.seed,
                "unseen": args.unseen, "concentration": args.concentration, "stay": args.stay,
                "switching_weights": [str(Path(f).resolve()) for f in args.switching_weights],
                "threads": threads, "backend": args.backend or "local"}

    from stratagem import plots
    from stratagem.atomic import atomic_write_text
    from stratagem.evaluation import evaluate_matrix

    with open_backend(args) as backend:
        run.ensure()
        run.write_config({"evaluate_matrix": settings, "domain": spec.to_doc()})
        if weights:
            atomic_write_text(run.file(WEIGHTS_FILE), weights_doc(
                np.array(list(weights.values())), spec.team_tactic_names,
                columns=list(weights), opponents=spec.ctf.n_red))
        matrix = evaluate_matrix(dict(zip(names, (c for _, c in controllers), strict=True)),
                                 cols, args.episodes, seed=args.seed, backend=backend)
    md, csv_path = run.file("matrix.md"), run.file("matrix.csv")
    atomic_write_text(md, matrix.to_markdown())
    atomic_write_text(csv_path, matrix.to_csv())
    heat = plots.heatmap(matrix.rows, matrix.cols, matrix.mean, matrix.stderr,
                         run.file("heatmap.png"),
                         title=f"mean return (± s.e.), {args.episodes} episodes per cell")
    out = {
        "command": "evaluate-matrix",
        "rows": matrix.rows,
        "cols": matrix.cols,
        "mean": matrix.mean.tolist(),
        "stderr": matrix.stderr.tolist(),
        "episodes": args.episodes,
        "seed": args.seed,
        "domain": first.name,
        "threads": threads,
        "backend": args.backend or "local",
        "seconds": time.perf_counter() - t_start,
        "run_dir": str(run.path),
        "markdown_path": str(md),
        "csv_path": str(csv_path),
        "heatmap_path": str(heat),
        "weights_path": str(run.file(WEIGHTS_FILE)) if weights else None,
        "result_path": str(run.result_path),
    }
    run.write_result(out)
    if args.json:
        emit_json(out)
        return EXIT_OK
    print(f"mean return ± standard error, {args.episodes} episodes per cell (bold: best in "
          f"the column):\n")
    print(matrix.to_markdown())
    print(f"run directory: {run.path} (matrix.md, matrix.csv, heatmap.png, "
          f"{'weights.json, ' if weights else ''}config.toml, result.json)")
    return EXIT_OK


# --- reproduce --------------------------------------------------------------------------


def _add_reproduce(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_const", const=True,
                   help="small budgets that show the whole pipeline in under 2 minutes (the "
                        "paper's result shapes are then not expected to hold)")
    add_run_options(p, checkpoints=False)
    add_backend_options(p)
    add_threads_option(p)
    add_output_options(p)


def _reproduce_config(doc: Any, where: str):
    """A ``ReproduceConfig`` back from its stored table."""
    from stratagem.experiments.paper import ReproduceConfig
    from stratagem.gdice import GDiceConfig

    try:
        d = dict(doc)
        return ReproduceConfig(**{**d, "stratagem": GDiceConfig(**d["stratagem"]),
                                  "fusion": GDiceConfig(**d["fusion"])})
    except (TypeError, KeyError, ValueError) as exc:
        raise StratagemError(f"{where}: not a reproduce configuration ({exc})") from None


def cmd_reproduce(args: argparse.Namespace) -> int:
    """The paper's experiments: stratagems, fusion, Tables 2-3, Figures 3-4, Theorem 1, report."""
    import json as _json

    from stratagem.experiments import paper

    t_start = time.perf_counter()
    check_backend_args(args)
    if args.resume is None:
        quick = bool(args.quick)
        config = paper.ReproduceConfig.quick() if quick else paper.ReproduceConfig()
        run = rundir.prepare(args.out, "reproduce")
    else:
        _check_out_vs_resume(args)
        run = rundir.open_for_resume(args.resume, "reproduce", need_checkpoint=False)
        doc = run.read_config()
        quick = bool(doc.get("reproduce", {}).get("quick", False))
        if args.quick and not quick:
            raise ConfigError(f"--resume {run.path}: --quick contradicts the run's stored "
                              f"config.toml (a full run); leave it out")
        config = _reproduce_config(doc.get("experiment", {}), f"{run.config_path} [experiment]")
    threads = set_threads(args.threads)
    quiet = args.quiet or args.json
    with open_backend(args) as backend:
        run.ensure()
        run.write_config({"reproduce": {"quick": quick, "threads": threads,
                                        "backend": args.backend or "local"},
                          "experiment": config.to_dict()})
        if not quiet:
            print(f"{'resuming ' if run.resumed else ''}reproduce{' --quick' if quick else ''}: "
                  f"4 stratagems x {config.seeds} seeds, fusion known / sampled x "
                  f"{config.seeds} seeds, Tables 2-3; run directory {run.path}", flush=True)
        resume = f"{PROG} reproduce --resume {shlex.quote(str(run.path))}"
        try:
            result = paper.reproduce(config, run.path, progress=not quiet, quick=quick,
                                     backend=backend)
        except (StratagemError, KeyboardInterrupt) as exc:
            from stratagem.training import Interrupted

            if isinstance(exc, Interrupted | KeyboardInterrupt):
                raise _Interrupted("interrupted; every finished part of the reproduction is "
                                   "saved in the run directory", resume) from None
            raise
    stored = {}
    try:
        stored = _json.loads(run.result_path.read_text())
    except (OSError, ValueError):
        pass
    files = sorted(p.name for p in run.path.iterdir() if p.is_file())
    out = {
        "command": "reproduce",
        "quick": quick,
        "report": str(result.report),
        "checks": result.checks,
        "held": int(sum(result.checks.values())),
        "total": len(result.checks),
        "theory": stored.get("theory"),
        "seconds": time.perf_counter() - t_start,
        "experiment_seconds": result.seconds,
        "threads": threads,
        "backend": args.backend or "local",
        "resumed": run.resumed,
        "run_dir": str(run.path),
        "tables": [str(run.file(f)) for f in files if f.endswith(".md") and f != "report.md"],
        "figures": [str(run.file(f)) for f in files if f.endswith((".png", ".gif"))],
        "result_path": str(run.result_path),
    }
    run.write_result(out)
    if args.json:
        emit_json(out)
        return EXIT_OK
    kind = ("quick run: small budgets, the shapes are not expected to hold"
            if quick else "full run")
    print(f"which of the paper's result shapes held ({kind}):")
    for name, ok in result.checks.items():
        print(f"  [{'x' if ok else ' '}] {name}")
    print(f"{out['held']} of {out['total']} held; {out['seconds']:.0f} s")
    print(f"report: {result.report}")
    return EXIT_OK


# --- plot -------------------------------------------------------------------------------


def _add_plot(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory of any command")
    p.add_argument("--out", metavar="DIR",
                   help="where to write the figures (default: RUN_DIR itself, replacing them)")
    add_output_options(p, quiet=False)


def _read_matrix_csv(path: Path):
    """Rows, columns, mean and s.e. of a long-form matrix CSV (``Matrix.to_csv``)."""
    import csv

    import numpy as np

    try:
        with open(path, newline="") as f:
            records = list(csv.DictReader(f))
        rows = list(dict.fromkeys(r["controller"] for r in records))
        cols = list(dict.fromkeys(r["opponent"] for r in records))
        mean = np.full((len(rows), len(cols)), np.nan)
        se = np.full_like(mean, np.nan)
        for r in records:
            i, j = rows.index(r["controller"]), cols.index(r["opponent"])
            mean[i, j], se[i, j] = float(r["mean"]), float(r["stderr"])
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise StratagemError(f"{path}: not a matrix CSV of stratagem (controller, opponent, "
                             f"mean, stderr columns): {exc}") from None
    if not rows:
        raise StratagemError(f"{path}: the matrix CSV holds no rows")
    return rows, cols, mean, se


def _plot_reproduce(run: Path, out: Path) -> list[Path]:
    """Figures 3 and 4 from the sub-runs' metrics (``stratagem.experiments.paper.figures``)."""
    from stratagem.experiments.paper import figures

    return figures(run, out)


def cmd_plot(args: argparse.Namespace) -> int:
    """Remake a run's figures from its files: learning curves, controller graphs, heatmaps."""
    from stratagem import plots
    from stratagem.controller import Controller
    from stratagem.controller_io import load_controller

    run = Path(args.run_dir)
    if not run.exists():
        raise StratagemError(f"{run}: no such run directory")
    if not run.is_dir():
        raise StratagemError(f"{run}: not a directory; give a run directory")
    out = Path(args.out) if args.out else run
    if args.out and not out.is_dir():
        rundir.check_new(out)  # a path we can create
        out.mkdir(parents=True)
    if not os.access(out, os.W_OK | os.X_OK):
        raise StratagemError(f"{out}: not writable")
    written: list[Path] = []
    if (run / "stratagems").is_dir() or (run / "fusion").is_dir():
        written += _plot_reproduce(run, out)
    curve = _learning_curve(run / rundir.METRICS, out, f"{run.name}: G-DICE")
    if curve is not None:
        written.append(curve)
    if (run / rundir.CONTROLLER).is_file():
        controller = load_controller(run / rundir.CONTROLLER)
        if isinstance(controller, Controller):
            for k in range(controller.n_agents):
                agent = controller.agent_names[k] if controller.agent_names else f"agent{k}"
                safe = re.sub(r"[^A-Za-z0-9_.-]", "_", agent)
                written.append(plots.controller_graph(controller, k, out / f"controller_{safe}.png"))
        else:
            note(f"{run / rundir.CONTROLLER} is stochastic; its graph is not drawn")
    titles = {"matrix": "mean return (± s.e.)", "table2": "Table 2", "table3": "Table 3",
              "table3_training": "Table 3, training weights"}
    for csv_path in sorted([*run.glob("matrix.csv"), *run.glob("table*.csv")]):
        rows, cols, mean, se = _read_matrix_csv(csv_path)
        name = "heatmap.png" if csv_path.stem == "matrix" else f"{csv_path.stem}_heatmap.png"
        written.append(plots.heatmap(rows, cols, mean, se, out / name,
                                     title=titles.get(csv_path.stem, csv_path.stem)))
    if not written:
        found = ", ".join(sorted(p.name for p in run.iterdir())[:6]) or "nothing"
        raise StratagemError(f"{run} is not a run directory with anything to plot: it holds no "
                             f"metrics.jsonl, controller.json, matrix.csv or table*.csv, and no "
                             f"stratagems/ or fusion/ sub-runs (found: {found})")
    paths = [str(p) for p in written]
    if args.json:
        emit_json({"command": "plot", "run_dir": str(run), "out": str(out), "figures": paths})
        return EXIT_OK
    print(f"{len(paths)} figure{'s' if len(paths) > 1 else ''} from {run}:")
    for p in paths:
        print(f"  {p}")
    return EXIT_OK


# --- the command table and main ---------------------------------------------------------


@dataclass(frozen=True)
class Command:
    """One subcommand: its name, one-line help, options and what runs it."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    epilog: str | None = None  # shown at the end of the command's --help


COMMANDS: list[Command] = [
    Command("solve", "optimise joint controllers for a Dec-POMDP with G-DICE", _add_solve,
            cmd_solve, "writes the run directory: config.toml (every setting), metrics.jsonl "
            "(one line per iteration), controller.json (the best joint controller), result.json "
            "(what --json prints) and the checkpoint state.json / state.npz"),
    Command("evaluate", "score a saved controller on a model", _add_evaluate, cmd_evaluate),
    Command("problems", "list the built-in problems", _add_problems, cmd_problems),
    Command("train", "G-DICE against one opponent tactic of capture the flag: a stratagem",
            _add_train, cmd_train, "writes the run directory: config.toml (every setting, the "
            "game under [domain]), metrics.jsonl, controller.json (the stratagem, its game in "
            "meta), learning_curve.png, result.json and the checkpoint"),
    Command("render", "draw one episode of a controller against an opponent (GIF or PNG)",
            _add_render, cmd_render),
    Command("fuse", "stratagem fusion: one controller that switches between stratagems",
            _add_fuse, cmd_fuse, "writes the run directory: config.toml, weights.json (the "
            "training switching weights), metrics.jsonl, controller.json (the fused controller: "
            "which node belongs to which stratagem), learning_curve.png, result.json and the "
            "checkpoint"),
    Command("evaluate-matrix", "every controller against every opponent: mean ± s.e. table",
            _add_evaluate_matrix, cmd_evaluate_matrix, "writes the run directory: matrix.md, "
            "matrix.csv, heatmap.png, weights.json (of the E(u) columns), config.toml, "
            "result.json"),
    Command("reproduce", "the paper's experiments: Tables 2-3, Figures 3-4, Theorem 1, report",
            _add_reproduce, cmd_reproduce, "writes the run directory: report.md, table2.md/.csv, "
            "table3.md/.csv, fig3_stratagems.png, fig4_fusion.png, heatmaps, the replay, "
            "switching_weights.npz, stratagems/ and fusion/ sub-runs, config.toml, result.json"),
    Command("plot", "remake a run's figures from its files", _add_plot, cmd_plot),
]


def build_parser() -> argparse.ArgumentParser:
    """The ``stratagem`` argument parser with every command of ``COMMANDS``."""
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
        cmd.add_arguments(p)
        p.add_argument("--debug", action="store_true",
                       help="show the traceback of every error, also of bad input")
        p.set_defaults(_run=cmd.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``stratagem`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    parser = build_parser()
    debug = bool(os.environ.get("STRATAGEM_DEBUG"))
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        return _main(parser, argv, debug)


def _main(parser: argparse.ArgumentParser, argv: Sequence[str] | None, debug: bool) -> int:
    try:
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help, --version
            return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_USAGE
        if getattr(args, "_run", None) is None:
            print(f"{PROG}: error: give a command (see '{PROG} --help')", file=sys.stderr)
            return EXIT_USAGE
        debug = debug or args.debug
        return args._run(args)
    except _Interrupted as exc:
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
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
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
    print(f"{PROG}: warning: {_one_line(message)}", file=sys.stderr)


def _internal(exc: BaseException) -> int:
    traceback.print_exc()
    print(f"{PROG}: internal error: {type(exc).__name__}: {_one_line(exc)}\n"
          f"{PROG}: this is a bug in stratagem; please report it with the command line and "
          f"the traceback above", file=sys.stderr)
    return EXIT_INTERNAL


def _one_line(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    return " ".join(text.split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
