"""The tabular runs: ``solve`` (G-DICE on a ``.dpomdp`` model) and ``evaluate`` (a saved
controller's Monte Carlo and exact values), for the CLI and the Python API alike."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from stratagem import limits
from stratagem.errors import ConfigError, StratagemError
from stratagem.runs import rundir, session
from stratagem.runs.results import RunResult
from stratagem.runs.specs import (
    DEFAULT_HORIZON,
    EvaluateSpec,
    Simulation,
    SolveSpec,
    defaults,
    fixed,
    nested,
)

EXACT_REPORT_PAIRS = 200_000  # (state, joint node) pairs up to which the exact value is reported
EXACT_MAX_ENTRIES = 2**24  # S x joint nodes x S x joint obs: the dense table exact.py builds


def load_model(file: str, validate: bool = True):
    """Resolve a problem name or path and parse it; returns ``(model, path)``."""
    from stratagem.domains.dpomdp import load_dpomdp, problem_path
    from stratagem.errors import ParseError

    if os.sep in file and not Path(file).exists():  # clearly a path, not a problem name
        raise ParseError("no such file", file)
    path = Path(problem_path(file))
    model = load_dpomdp(path, validate=validate)
    return model, path


def warn_if_invalid(model) -> None:
    """A note on what a model loaded with ``--no-validate`` gets wrong."""
    try:
        model.validate()
    except StratagemError as exc:
        text = " ".join(str(exc).split()).replace(
            " (load with --no-validate to use it anyway)", "")
        session.note(f"loaded without validation: {text}; results are undefined")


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


def problems(given: Mapping[str, Any] | None = None) -> RunResult:
    """One row per built-in problem: its sizes and discount, or why it does not validate."""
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
            row.update(valid=False, error=" ".join(str(exc).split()))
        rows.append(row)
    return RunResult.of({"command": "problems", "problems": rows})


# --- solve ------------------------------------------------------------------------------


def _solve_settings(given: Mapping[str, Any]) -> tuple[dict[str, Any], rundir.RunDir]:
    """Every setting of this solve run, and its (checked, not yet created) run directory."""
    if given.get("resume") is None:
        if given.get("problem") is None:
            raise session.UsageError("solve needs FILE (a .dpomdp file or a built-in problem "
                                     "name), or --resume DIR (see 'stratagem solve --help')")
        if given.get("n_nodes") is None:
            raise session.UsageError("solve needs --nodes K, the controller nodes per agent "
                                     "(see 'stratagem solve --help')")
        settings, run, _ = session.open_run(SolveSpec, "solve", given)
        session.gdice_config(settings)  # every option checked before anything else happens
        limits.check_horizon(settings["horizon"], "--horizon")
        return settings, run
    rest = {k: v for k, v in given.items() if k != "problem"}
    settings, run, _ = session.open_run(SolveSpec, "solve", rest,
                                        required=("problem", "problem_path", "discount"))
    if given.get("problem") is not None:
        from stratagem.domains.dpomdp import problem_path

        if (Path(problem_path(given["problem"])).resolve()
                != Path(settings.get("problem_path", "")).resolve()):
            raise ConfigError(f"--resume {run.path}: FILE {given['problem']} is not the run's "
                              f"problem {settings.get('problem')} ({settings.get('problem_path')})")
    session.gdice_config(settings)
    limits.check_horizon(settings["horizon"], "--horizon")
    return settings, run


def _shipped_instead(settings: dict[str, Any], gone: Path, run: rundir.RunDir) -> Path:
    """A run of a shipped problem resumes where the package is now (a new checkout, another
    virtual environment) when the file there is the stored one, byte for byte."""
    from stratagem.domains.dpomdp import builtin_problems, problem_path

    name = str(settings.get("problem") or "")
    if name in builtin_problems() and settings.get("problem_sha256"):
        here = problem_path(name)
        if rundir.file_sha256(here) == settings["problem_sha256"]:
            session.note(f"the run's problem file {gone} is gone; the shipped {name} "
                         f"({here}) is the same file, used instead")
            settings["problem_path"] = str(here.resolve())
            return here
    raise StratagemError(f"--resume {run.path}: the run's problem file {gone} is gone")


def _solve_model(settings: dict[str, Any], run: rundir.RunDir):
    """The run's model: the stored file, unchanged, on resume; else the given one."""
    if run.resumed:
        path = Path(settings["problem_path"])
        if not path.is_file():
            path = _shipped_instead(settings, path, run)
        if settings.get("problem_sha256") and rundir.file_sha256(path) != settings["problem_sha256"]:
            raise StratagemError(f"--resume {run.path}: the problem file {path} changed since "
                                 f"the run started; start a new run")
        model, _ = load_model(str(path), settings["validate"])
    else:
        model, path = load_model(settings["problem"], settings["validate"])
        settings["problem_path"] = str(path.resolve())
        settings["problem_sha256"] = rundir.file_sha256(path)
    if not settings["validate"]:
        warn_if_invalid(model)
    if settings["discount"] is None:
        settings["discount"] = float(model.discount)
    return model


def solve(given: Mapping[str, Any] | SolveSpec, say: Callable[[str], None] | None = None,
          progress: bool = False) -> RunResult:
    """G-DICE on a tabular Dec-POMDP into a run directory; returns its result (``runs.results``).

    ``given``: a ``SolveSpec`` or its settings by field name (None: not given), with
    ``out`` / ``resume``. ``say``: where the progress lines go (None: nowhere).
    """
    t_start, given, sim = begin(given)
    settings, run = _solve_settings(given)
    config = session.gdice_config(settings)
    model = _solve_model(settings, run)
    discount, horizon = float(settings["discount"]), int(settings["horizon"])
    domain = model.to_domain(horizon, discount)
    session.check_before_work(run, config, domain)
    scorer = None
    if settings["score"] == "exact":
        from stratagem.engine.exact import MAX_PAIRS, exact_scorer

        why = exact_infeasible(model, config.n_nodes, MAX_PAIRS)
        if why is not None:
            raise ConfigError(f"--score exact with {config.n_nodes} nodes on {model.name}: {why}; "
                              f"use --score mc or fewer --nodes")
        scorer = exact_scorer(model, discount, horizon)

    def work(backend):
        from stratagem import training

        # with --score exact, the rows an elite reads are counted on its Monte Carlo episodes
        reader = training.mc_reader(domain, config) if config.update == "read" else None
        return training.train(domain, config, scorer=scorer, reader=reader, run_dir=run.path,
                              resume=run.resumed,
                              checkpoint_every=settings.get("checkpoint_every"),
                              checkpoint_seconds=float(settings["checkpoint_seconds"]),
                              progress=progress, label=f"G-DICE {model.name}", backend=backend,
                              polish=session.polish_config(settings))

    header = (f"{model.name}: {model.n_agents} agents, {model.n_states} states; horizon "
              f"{horizon}, discount {discount:g}; {config.n_nodes} nodes per agent")
    result, threads = session.optimise(run, sim, session.sections(SolveSpec, settings, config),
                                       "solve", header, work, say)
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
        **upper_bounds(model, discount, horizon),
        **session.optimisation_result(run, result, config, t_start, threads, sim),
    }
    run.write_result(out)
    return RunResult.of(out)


def upper_bounds(model, discount: float, horizon: int) -> dict[str, float | None]:
    """The value of the fully observable MDP under the model (no controller can beat it), for
    the horizon and, when ``discount < 1``, for the infinite horizon (``upper_bound``)."""
    from stratagem.upper_bound import mdp_upper_bound

    return {"upper_bound_mdp": mdp_upper_bound(model, discount, horizon),
            "upper_bound_mdp_infinite": (mdp_upper_bound(model, discount) if discount < 1
                                         else None)}


def begin(given: Mapping[str, Any] | Any) -> tuple[float, dict[str, Any], Simulation]:
    """What every flow starts with: its clock, its settings by name (``as_given``) and its
    simulation options (backend, threads, workers), checked."""
    start = time.perf_counter()
    settings = as_given(given)
    return start, settings, session.sim_options(settings)


def as_given(spec: Mapping[str, Any] | Any) -> dict[str, Any]:
    """A spec's settings by setting name (the fields of its nested ``gdice`` and
    ``polish_config`` objects, when given, by theirs: ``n_nodes``, ``polish_race``)."""
    if isinstance(spec, Mapping):
        return dict(spec)
    from dataclasses import fields

    out = {f.name: getattr(spec, f.name) for f in fields(spec)}
    cls = type(spec)
    for nest, taken in nested(cls):
        given = out.pop(nest.attr, None)
        if given is None:
            continue
        base = nest.cls()
        wrong = {k: why for k, why in fixed(cls, nest).items()
                 if getattr(given, k) != getattr(base, k)}
        if wrong:
            raise ConfigError(f"{cls.__name__}: {nest.attr} sets "
                              + ", ".join(f"{k} = {getattr(given, k)!r} ({why})"
                                          for k, why in wrong.items())
                              + ", which this command sets itself; leave it at its default")
        out.update({nest.key(k): getattr(given, k) for k in taken})
    return out


# --- evaluate ---------------------------------------------------------------------------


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


def horizon_discount(s: Mapping[str, Any], meta: Mapping[str, Any], model,
                     where: str) -> tuple[int, float]:
    """The horizon and discount of an evaluation: the options, else the controller file's
    ``meta`` (checked when it was loaded), else 100 and the model's; a note says which."""
    used, defaulted, picked = [], [], {}
    for key, cast, fallback, shown, shown_default in (
            ("horizon", int, DEFAULT_HORIZON, "horizon {}", "horizon {}"),
            ("discount", float, model.discount, "discount {:g}", "the model's discount {:g}")):
        value = s.get(key)
        if value is None and meta.get(key) is not None:
            value = cast(meta[key])
            used.append(shown.format(value))
        elif value is None:
            value = cast(fallback)
            defaulted.append(shown_default.format(value))
        picked[key] = value
    horizon, discount = picked["horizon"], picked["discount"]
    if used:
        session.note(f"{where}: using the controller file's {' and '.join(used)} (meta; "
                     f"--horizon / --discount override)")
    if defaulted:
        session.note(f"{where}: the controller file records no "
                     f"{' or '.join(x.split()[-2] for x in defaulted)}; using "
                     f"{' and '.join(defaulted)} (--horizon / --discount set them)")
    limits.check_horizon(horizon, "--horizon" if s.get("horizon") is not None else
                         f"{where}: meta.horizon")
    return int(horizon), float(discount)


def evaluate(given: Mapping[str, Any] | EvaluateSpec) -> RunResult:
    """Score a saved controller on a model: Monte Carlo mean ± SE, and exact where tabular."""
    from stratagem.controller import Controller
    from stratagem.controller_io import check_matches, load_controller
    from stratagem.engine import simulate, simulate_stochastic
    from stratagem.engine.rng import Stream

    t_start, given, sim = begin(given)
    s = defaults(EvaluateSpec) | session.given_only(given)
    if s["horizon"] is not None:  # before anything is loaded
        limits.check_horizon(s["horizon"], "--horizon")
    threads = session.set_threads(sim.threads)
    if s.get("controller") is None:
        return _evaluate_factory(s, sim, threads, t_start)
    if s.get("domain") is not None or s.get("domain_arg"):
        raise session.UsageError("--domain / --domain-arg take one file: 'stratagem evaluate "
                                 "CONTROLLER.json --domain MODULE:FACTORY'")
    model, path = load_model(s["problem"], validate=s["validate"] is not False)
    if s["validate"] is False:
        warn_if_invalid(model)
    controller = load_controller(s["controller"])
    check_fits(model, controller, s["controller"])
    for line in check_matches(controller, model, s["controller"], by_index=bool(s["by_index"])):
        session.note(line)
    meta = dict(getattr(controller, "meta", {}) or {})
    horizon, discount = horizon_discount(s, meta, model, s["controller"])
    domain = model.to_domain(horizon, discount)
    if isinstance(controller, Controller):
        with session.open_backend(sim) as backend:
            res = simulate(domain, controller, s["episodes"], seed=s["seed"],
                           iteration=Stream.FINAL, backend=backend)
        exact = exact_values(model, controller, discount, horizon)
    else:
        if sim.backend == "ray":
            session.note("a stochastic controller is simulated on local threads (--backend ray "
                         "runs deterministic controllers only)")
        res = simulate_stochastic(domain, controller, s["episodes"], seed=s["seed"],
                                  iteration=Stream.FINAL)
        exact = {"value_exact": None, "value_exact_infinite": None,
                 "exact_skipped": "a stochastic controller has no exact value here"}
    return RunResult.of({
        "command": "evaluate",
        "problem": s["problem"],
        "problem_path": str(path.resolve()),
        "controller_path": str(s["controller"]),
        **_scored(controller, res, s["episodes"]),
        **exact,
        "horizon": horizon,
        "discount": discount,
        "seed": s["seed"],
        "threads": threads,
        "backend": sim.backend or "local",
        "seconds": time.perf_counter() - t_start,
        "_model": model.name,  # for the text output, not the JSON object
    })


def _scored(controller, res, episodes: int) -> dict[str, Any]:
    """The fields of an evaluation's result that say what was scored and how it did."""
    from stratagem.controller import Controller

    return {"kind": "deterministic" if isinstance(controller, Controller) else "stochastic",
            "value_mc": float(res.mean[0]), "stderr_mc": float(res.stderr[0]),
            "episodes": episodes}


def _evaluate_factory(s: Mapping[str, Any], sim, threads: int, t_start: float) -> RunResult:
    """``evaluate CONTROLLER.json``: a controller of a factory domain on that domain (stored in
    its meta, or ``--domain``), with the stream of the training run's final re-scoring."""
    from stratagem.controller import Controller
    from stratagem.engine import simulate, simulate_stochastic
    from stratagem.engine.rng import Stream
    from stratagem.runs import ctf, pydomain

    pydomain.check_domain(s)
    if pydomain.registry.is_ctf(s.get("domain")):
        raise session.UsageError("evaluate scores tabular and factory domains; for capture the "
                                 "flag use 'stratagem evaluate-matrix CONTROLLER.json "
                                 "--opponents NAME'")
    path = s["problem"]
    if s.get("domain") is None and not (str(path).endswith(".json") and Path(path).is_file()):
        raise session.UsageError(f"evaluate needs FILE CONTROLLER.json, got only {path} (a "
                                 f"controller file alone is scored on the domain factory it "
                                 f"stores; see 'stratagem evaluate --help')")
    controllers = ctf.load_controllers([path])
    found = pydomain.game_of(s, controllers)
    if found is None:
        raise session.UsageError(f"evaluate needs FILE CONTROLLER.json; {path} alone must be a "
                                 f"controller of a --domain MODULE:FACTORY run (it stores no "
                                 f"domain factory; give --domain MODULE:FACTORY)")
    pydomain.refuse_ctf_options(s, ("horizon", "discount"))
    domain, recipe = pydomain.build(found)
    controller = controllers[0][1]
    if isinstance(controller, Controller):
        ctf.check_fits_domain(domain, controller, path)
        with session.open_backend(sim) as backend:
            res = simulate(domain, controller, s["episodes"], seed=s["seed"],
                           iteration=Stream.FINAL, backend=backend)
    else:
        res = simulate_stochastic(domain, controller, s["episodes"], seed=s["seed"],
                                  iteration=Stream.FINAL)
    return RunResult.of({
        "command": "evaluate",
        "problem": None,
        "domain": domain.name,
        "domain_spec": recipe.name,
        "domain_args": recipe.args,
        "controller_path": str(path),
        **_scored(controller, res, s["episodes"]),
        "value_exact": None,
        "value_exact_infinite": None,
        "exact_skipped": "not a tabular model",
        "horizon": domain.horizon,
        "discount": domain.discount,
        "seed": s["seed"],
        "threads": threads,
        "backend": sim.backend or "local",
        "seconds": time.perf_counter() - t_start,
        "_model": domain.name,
    })
