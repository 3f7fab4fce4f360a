"""The ``fuse`` run: stratagem fusion (paper Section IV), C(w) against one known u or
C(w-hat) against u(1..m) drawn from pi(u)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from stratagem import limits
from stratagem.errors import ConfigError, StratagemError
from stratagem.runs import ctf, pydomain, rundir, session
from stratagem.runs.results import RunResult
from stratagem.runs.specs import DEFAULT_WEIGHTS_SAMPLES, FuseSpec
from stratagem.runs.tabular import begin


def _weights(given: Mapping[str, Any], settings: dict[str, Any], spec, seed: int):
    """The training switching weights ``(m, opponents, S, S)`` of a new fuse run."""
    from stratagem.domains.ctf.configfile import load_weights

    mode = settings["opponent_switching"]
    c, s = settings.get("concentration"), settings.get("stay")
    if given.get("weights") is not None:
        ws = load_weights(given["weights"], spec.ctf.n_red, spec.team_tactic_names)
        if mode == "known" and len(ws) != 1:
            raise ConfigError(f"--weights {given['weights']} holds {len(ws)} sets of switching "
                              f"weights; --opponent-switching known trains against one (pick "
                              f"one with FILE.npz:NAME, or use sampled)")
        m = given.get("weights_samples")
        if m is not None and m != len(ws):
            raise ConfigError(f"--weights-samples {m} contradicts --weights "
                              f"{given['weights']}, which holds {len(ws)} sets")
        return ws
    if mode == "known":
        return spec.known_weights(seed, c, s)[None]
    return spec.training_weights(settings["weights_samples"], seed, c, s)


def _python_settings(given: Mapping[str, Any], typed: dict[str, Any], found, controllers):
    """``_settings`` of a fusion over a factory domain: the training opponents are the domain
    (``--domain-arg``) or its ``--variant`` s; no switching weights (the factory has them)."""
    if given.get("resume") is None:
        pydomain.refuse_ctf_options(given, ("config", "team_size", "horizon", "weights",
                                            "weights_samples", "concentration", "stay"))
        base = found.args
        variants = [base | pydomain.parse_variant(v) for v in given.get("variant") or ()] or [base]
        mode = given.get("opponent_switching") or ("known" if len(variants) == 1 else "sampled")
        if mode == "known" and len(variants) > 1:
            raise session.UsageError(f"--opponent-switching known trains against one opponent; "
                                     f"{len(variants)} --variant given (use sampled)")
        settings, run, _ = session.open_run(FuseSpec, "fuse", dict(typed, opponent_switching=mode))
        names = (ctf.names_for(given.get("names"), controllers, "stratagem")
                 if given.get("names") is not None else None)
        settings.update(
            names=names or ctf.unique([ctf.controller_label(p, c) for p, c in controllers]),
            stratagem_sha256=[rundir.file_sha256(Path(p)) for p, _ in controllers],
            weights_samples=len(variants), config="", weights="",
            name=settings.get("name") or ("C(w)" if mode == "known" else "C(w-hat)"))
        recipe = found
    else:
        settings, run, stored = session.open_run(
            FuseSpec, "fuse", typed,
            required=("opponent_switching", "stratagems", "names", "stratagem_sha256"))
        doc = stored.get("domain")
        recipe = pydomain.recipe_of(doc, f"{run.config_path} [domain]")
        variants = doc.get("variants") or [recipe.args]
        pydomain.check_same(given, recipe, f"--resume {run.path}")
        settings["stratagems"] = ctf.relocated(run, settings["stratagems"],
                                               settings["stratagem_sha256"])
        ctf.check_unchanged(run, settings["stratagems"], settings["stratagem_sha256"])
        controllers = ctf.load_controllers(settings["stratagems"])
    ctf.check_team(controllers, "fusion")
    settings["n_nodes"] = sum(c.n_nodes for _, c in controllers)
    config = session.gdice_config(settings)
    built = [pydomain.build(pydomain.Recipe(recipe.name, v, recipe.sha256)) for v in variants]
    domains = [d for d, _ in built]
    made = built[0][1]  # its name as stored and the hash of its file
    doc = pydomain.domain_doc(pydomain.Recipe(made.name, recipe.args, made.sha256),
                              variants=variants)
    settings.update(team_size=domains[0].n_agents, horizon=domains[0].horizon)
    return settings, run, doc, controllers, domains, config


def _stores_factory(paths) -> bool:
    """The first stratagem file names its domain factory (unreadable: no, the checks of the
    capture-the-flag path report it in their order)."""
    if not paths:
        return False
    try:
        return pydomain.from_controllers(ctf.load_controllers(paths[:1])) is not None
    except (StratagemError, OSError):
        return False


def _settings(given: Mapping[str, Any]):
    """Settings, run directory, game, stratagems and training weights of this fuse run."""
    from stratagem.domains.ctf.configfile import load_weights, parse_domain_config

    pydomain.check_domain(given)
    paths = list(given.get("stratagems") or [])
    typed = dict(given, config=ctf.config_path(given),
                 stratagems=[str(Path(p).resolve()) for p in paths] or None,
                 weights=(str(Path(given["weights"]).resolve())
                          if given.get("weights") is not None else None))
    if given.get("resume") is None:
        if len(paths) < 2:  # fusion switches between stratagems: of every domain alike
            raise session.UsageError(f"fuse needs two or more STRATAGEM.json files, got "
                                     f"{len(paths)}")
        if pydomain.is_factory(given.get("domain")) or (
                given.get("domain") is None and _stores_factory(paths)):
            controllers = ctf.load_controllers(paths)
            found = pydomain.game_of(given, controllers)
            if found is not None:
                return _python_settings(given, typed, found, controllers)
        if given.get("variant"):
            raise session.UsageError("--variant needs --domain MODULE:FACTORY")
        mode = given.get("opponent_switching")
        if mode is None:
            raise session.UsageError("fuse needs --opponent-switching known or sampled (see "
                                     "'stratagem fuse --help')")
        if mode == "known" and given.get("weights_samples") is not None:
            raise session.UsageError("--weights-samples is for --opponent-switching sampled; "
                                     "known trains against one u")
        if given.get("weights_samples") is not None:  # before any file is read
            limits.check("MAX_WEIGHTS", given["weights_samples"], "--weights-samples",
                         "switching weights to draw, each an opponent simulated every "
                         "iteration")
        settings, run, _ = session.open_run(FuseSpec, "fuse", typed)
        settings.setdefault("weights_samples", DEFAULT_WEIGHTS_SAMPLES)
        if settings["weights_samples"] is None:
            settings["weights_samples"] = DEFAULT_WEIGHTS_SAMPLES
        controllers = ctf.load_controllers(paths)
        names = (ctf.names_for(given.get("names"), controllers, "stratagem")
                 if given.get("names") is not None else None)
    else:
        stored = rundir.open_for_resume(given["resume"], "fuse").read_config().get("domain")
        if pydomain.is_doc(stored):
            return _python_settings(given, typed, None, [])
        settings, run, doc = session.open_run(
            FuseSpec, "fuse", typed,
            required=("opponent_switching", "stratagems", "names", "stratagem_sha256"))
        if not isinstance(doc.get("domain"), dict):
            raise StratagemError(f"{run.config_path}: lacks the settings [domain]")
        settings["stratagems"] = ctf.relocated(run, settings["stratagems"],
                                               settings["stratagem_sha256"])
        ctf.check_unchanged(run, settings["stratagems"], settings["stratagem_sha256"])
        controllers = ctf.load_controllers(settings["stratagems"])
    ctf.check_team(controllers, "fusion")
    settings["n_nodes"] = sum(c.n_nodes for _, c in controllers)  # the unified controller's
    config = session.gdice_config(settings)
    if given.get("resume") is None:
        spec = ctf.game(given, controllers)
        ws = _weights(given, settings, spec, config.seed)
        default_name = "C(w)" if settings["opponent_switching"] == "known" else "C(w-hat)"
        settings.update(
            names=names or ctf.unique([ctf.controller_label(p, c) for p, c in controllers]),
            stratagem_sha256=[rundir.file_sha256(Path(p)) for p, _ in controllers],
            weights_samples=len(ws), team_size=spec.ctf.n_blue, horizon=spec.ctf.horizon,
            config=typed.get("config") or "", weights=typed.get("weights") or "",
            name=settings.get("name") or default_name)
    else:
        spec = parse_domain_config(doc["domain"], f"{run.config_path} [domain]", stored=True)
        ws = load_weights(run.file(ctf.WEIGHTS_FILE), spec.ctf.n_red, spec.team_tactic_names)
    return settings, run, spec, controllers, ws, config


def fuse(given: Mapping[str, Any] | FuseSpec, say: Callable[[str], None] | None = None,
         progress: bool = False, backend: Any = None) -> RunResult:
    """Fuse a run's stratagems into one controller (DESIGN §8); returns the run's result.

    ``backend`` as for ``train``."""
    from stratagem.domains.ctf.configfile import weights_doc

    t_start, given, sim = begin(given)
    settings, run, spec, controllers, ws, config = _settings(given)
    factory = pydomain.is_doc(spec)  # then spec is the [domain] table, ws the domains
    stratagems = [c for _, c in controllers]
    domains = ws if factory else [spec.switching(u) for u in ws]
    for path, c in controllers:
        ctf.check_fits_domain(domains[0], c, path)
    session.check_before_work(run, config, domains[0])
    mode, name, names = settings["opponent_switching"], settings["name"], settings["names"]
    doc = session.sections(FuseSpec, settings, config,
                           domain=spec if factory else spec.to_doc())

    def write_weights():
        if not run.resumed and not factory:
            from stratagem.atomic import atomic_write_text

            atomic_write_text(run.file(ctf.WEIGHTS_FILE), weights_doc(
                ws, spec.team_tactic_names, mode=mode, opponents=spec.ctf.n_red))

    def work(backend):
        from stratagem import fusion

        result = fusion.fuse(stratagems, domains, config, names=names,
                             switch_prior=settings["switch_prior"], run_dir=run.path,
                             resume=run.resumed, progress=progress, backend=backend,
                             label=f"fusion {name}")
        compare = (ctf.stratagems_alone(stratagems, names, domains, config, result, backend)
                   if settings["compare"] else {})
        return result, compare

    header = (f"{name}: fusing {', '.join(names)} against {len(ws)} switching "
              f"weight{'s' if len(ws) > 1 else ''} ({mode}) on {domains[0].name}, "
              f"{config.n_nodes} nodes per agent")
    (result, compare), threads = session.optimise(run, sim, doc, "fuse", header, work, say,
                                                  before=write_weights, backend=backend)
    controller = result.controller
    fusion_meta = {**controller.meta.get("fusion", {}), "mode": mode}
    if factory:
        recipe = pydomain.recipe_of(spec, "[domain]")
        first = pydomain.Recipe(recipe.name, (spec.get("variants") or [recipe.args])[0],
                                recipe.sha256)
        pydomain.save_controller(run, controller, first, name=name,
                                 opponent=domains[0].name if mode == "known" else "sampled",
                                 domain=domains[0], stratagem_files=list(settings["stratagems"]),
                                 fusion=fusion_meta)
    else:
        stored_spec = spec.with_weights(ws[0]) if mode == "known" else spec
        ctf.save_ctf_controller(run, controller, stored_spec, name=name, opponent="E(u)",
                                horizon=domains[0].horizon,
                                stratagem_files=list(settings["stratagems"]), fusion=fusion_meta)
    curve = session.learning_curve(run.metrics_path, run.path,
                                   f"{name}: fusion of {', '.join(names)}")
    out = {
        "command": "fuse",
        "name": name,
        "opponent_switching": mode,
        "stratagems": list(settings["stratagems"]),
        "stratagem_names": list(names),
        "weights_samples": len(ws),
        "compare": compare,
        "nodes": controller.n_nodes,
        "team_size": domains[0].n_agents,
        "horizon": domains[0].horizon,
        "switch_prior": settings["switch_prior"],
        **session.optimisation_result(run, result, config, t_start, threads, sim),
        "weights_path": None if factory else str(run.file(ctf.WEIGHTS_FILE)),
        "learning_curve_path": str(curve) if curve else None,
    }
    run.write_result(out)
    return RunResult.of(out)
