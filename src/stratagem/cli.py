"""The command line: ``stratagem <command> ...`` (issue 2 §6, with issue 6's rules).

Commands (each one a ``Command`` in ``COMMANDS``; a new command adds one entry):

- ``solve FILE --nodes K ...``: G-DICE on a tabular Dec-POMDP (a ``.dpomdp`` file
  or a built-in problem name), writing a run directory (``stratagem.rundir``).
- ``evaluate FILE CONTROLLER.json``: score a saved controller on a model.
- ``problems``: list the built-in problems.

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
import shlex
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stratagem import __version__, rundir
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


def add_gdice_options(p: argparse.ArgumentParser) -> None:
    """The G-DICE settings (``stratagem.gdice.GDiceConfig``); defaults are its defaults."""
    from stratagem.gdice import GDiceConfig

    d = GDiceConfig()
    g = p.add_argument_group("G-DICE")
    g.add_argument("--nodes", type=positive_int, metavar="K",
                   help="controller nodes per agent (required for a new run)")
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


def add_run_options(p: argparse.ArgumentParser) -> None:
    """``--out DIR``, ``--resume DIR``, ``--checkpoint-every K``."""
    g = p.add_argument_group("run directory")
    g.add_argument("--out", metavar="DIR",
                   help="run directory to create (default: runs/<command>-<timestamp>); "
                        "must not exist or be empty")
    g.add_argument("--resume", metavar="DIR",
                   help="continue the run in DIR from its checkpoint, with its stored settings")
    g.add_argument("--checkpoint-every", type=positive_int, metavar="K",
                   help="checkpoint every K iterations (default 1; always at the end and on "
                        "Ctrl-C)")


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


def _stored_settings(stored: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for key, (section, name) in _SOLVE_FIELDS.items():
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
    try:
        return int(json.loads(run.file("state.json").read_text())["iteration"])
    except (OSError, ValueError, KeyError, TypeError):
        raise StratagemError(f"{run.file('state.json')}: checkpoint is unreadable") from None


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
    if args.out is not None and Path(args.out).resolve() != Path(args.resume).resolve():
        raise UsageError(f"--out {args.out} and --resume {args.resume} name different "
                         f"directories; a resumed run stays in its own directory")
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

    scorer = None
    if settings["score"] == "exact":
        from stratagem.engine.exact import MAX_PAIRS, exact_scorer

        why = exact_infeasible(model, config.n_nodes, MAX_PAIRS)
        if why is not None:
            raise ConfigError(f"--score exact with {config.n_nodes} nodes on {model.name}: {why}; "
                              f"use --score mc or fewer --nodes")
        scorer = exact_scorer(model, discount, horizon)
    domain = model.to_domain(horizon, discount)

    run.ensure()
    run.write_config(_settings_sections(settings, config, threads))
    if not quiet:
        print(f"{model.name}: {model.n_agents} agents, {model.n_states} states; horizon "
              f"{horizon}, discount {discount:g}; {config.n_nodes} nodes per agent; "
              f"{'resuming ' if run.resumed else ''}run directory {run.path}", flush=True)

    from stratagem.training import Interrupted, train

    resume = f"{PROG} solve --resume {shlex.quote(str(run.path))}"
    try:
        result = train(domain, config, scorer=scorer, run_dir=run.path, resume=run.resumed,
                       checkpoint_every=int(settings["checkpoint_every"]),
                       progress=not quiet, label=f"G-DICE {model.name}")
    except Interrupted as exc:
        raise _Interrupted(str(exc), resume) from None
    except KeyboardInterrupt:  # a second Ctrl-C, or one outside the G-DICE loop
        raise _Interrupted("interrupted", resume if run.has_checkpoint() else None) from None

    from stratagem.controller_io import save_controller

    controller = result.controller
    exact = exact_values(model, controller, discount, horizon)
    controller.meta.update(problem=settings["problem"], horizon=horizon, discount=discount,
                           value_exact=exact["value_exact"],
                           value_exact_infinite=exact["value_exact_infinite"])
    controller.meta = {k: v for k, v in controller.meta.items() if v is not None}
    save_controller(run.controller_path, controller)
    history = result.state.history
    out = {
        "command": "solve",
        "problem": settings["problem"],
        "problem_path": settings["problem_path"],
        "value_mc": result.value,
        "stderr_mc": result.stderr,
        "final_episodes": config.final_episodes,
        **exact,
        "best_training_score": result.state.best_value,
        "iterations": result.state.iteration,
        "seconds": time.perf_counter() - t_start,
        "train_seconds": float(sum(row.get("seconds", 0.0) for row in history)),
        "nodes": config.n_nodes,
        "horizon": horizon,
        "discount": discount,
        "score": settings["score"],
        "seed": config.seed,
        "threads": threads,
        "resumed": run.resumed,
        "run_dir": str(run.path),
        "controller_path": str(run.controller_path),
        "config_path": str(run.config_path),
        "metrics_path": str(run.metrics_path),
        "result_path": str(run.result_path),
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
        sim = simulate(domain, controller, args.episodes, seed=args.seed,
                       iteration=FINAL_ITERATION)
        exact = exact_values(model, controller, discount, horizon)
    else:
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
