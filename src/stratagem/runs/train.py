"""The ``train`` run: G-DICE against one capture-the-flag opponent, a stratagem (paper
Section III), compared with scripted teams and random controllers."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

from stratagem.errors import StratagemError
from stratagem.runs import ctf, pydomain, rundir, session
from stratagem.runs.results import RunResult
from stratagem.runs.specs import TrainSpec
from stratagem.runs.tabular import begin


def _settings(given: Mapping[str, Any]):
    """Every setting of this train run, its (checked) run directory, the game and the domain."""
    from stratagem.domains.ctf.configfile import SWITCHING, parse_domain_config

    pydomain.check_domain(given)
    if pydomain.is_factory(given.get("domain")) or given.get("domain_arg"):
        return _python_settings(given)
    if given.get("resume") is not None:
        doc = rundir.open_for_resume(given["resume"], "train").read_config().get("domain")
        if pydomain.is_doc(doc):
            return _python_settings(given)
    raw, given = given, dict(given, config=ctf.config_path(given))
    if given.get("resume") is None:
        if given.get("opponent") is None:
            raise session.UsageError("train needs --opponent NAME, the tactic to train against "
                                     "(E1..E4, DL, DR, DC, AS, AA, E(u); see 'stratagem train "
                                     "--help')")
        settings, run, _ = session.open_run(TrainSpec, "train", given)
        config = session.gdice_config(settings)
        spec = ctf.game(raw)
        if settings["opponent"] == SWITCHING:  # fix u now, so that the run directory holds it
            spec = spec.with_weights(spec.known_weights(config.seed))
        domain = spec.opponent(settings["opponent"], config.seed, blind=bool(settings["blind"]))
        settings.update(team_size=spec.ctf.n_blue, horizon=spec.ctf.horizon,
                        config=given.get("config") or "",
                        name=settings.get("name") or ctf.stratagem_name(settings["opponent"]))
        return settings, run, spec, domain
    settings, run, doc = session.open_run(TrainSpec, "train", given,
                                          required=("opponent", "name"))
    if not isinstance(doc.get("domain"), dict):
        raise StratagemError(f"{run.config_path}: lacks the settings [domain]")
    session.gdice_config(settings)
    spec = parse_domain_config(doc["domain"], f"{run.config_path} [domain]", stored=True)
    return settings, run, spec, spec.opponent(settings["opponent"], settings["seed"],
                                              blind=bool(settings.get("blind")))


def _python_settings(given: Mapping[str, Any]):
    """``_settings`` for ``--domain NAME`` of the registry (new) or a run that stored one
    (resume); the game is the domain's ``Recipe``."""
    if given.get("blind"):
        raise session.UsageError("--blind is an option of capture the flag (a factory "
                                 "domain's observations are its own)")
    if given.get("resume") is None:
        pydomain.refuse_ctf_options(given, ("opponent", "config", "team_size", "horizon"))
        found = pydomain.game_of(given)
        if found is None:
            raise session.UsageError("--domain-arg needs --domain NAME (a registered domain or "
                                     "MODULE:FACTORY)")
        domain, recipe = pydomain.build(found)
        settings, run, _ = session.open_run(TrainSpec, "train", dict(given, opponent=domain.name))
        settings.update(team_size=domain.n_agents, horizon=domain.horizon, config="",
                        name=settings.get("name") or f"C[{domain.name}]")
        return settings, run, recipe, domain
    settings, run, doc = session.open_run(TrainSpec, "train", given,
                                          required=("opponent", "name"))
    if not pydomain.is_doc(doc.get("domain")):
        raise StratagemError(f"{run.config_path}: [domain] does not name a domain factory")
    recipe = pydomain.recipe_of(doc["domain"], f"{run.config_path} [domain]")
    pydomain.check_same(given, recipe, f"--resume {run.path}")
    session.gdice_config(settings)
    domain, recipe = pydomain.build(recipe)
    return settings, run, recipe, domain


def tied(controller):
    """The controller whose next node after every observation is its next node after
    observation 0 (what a controller trained blind, which saw only 0, does anywhere)."""
    import numpy as np

    from stratagem.controller import Controller

    nxt = np.repeat(controller.next[:, :, :1], controller.next.shape[2], axis=2)
    return Controller(action=controller.action, next=np.ascontiguousarray(nxt),
                      start=controller.start, agent_names=controller.agent_names,
                      action_names=controller.action_names, obs_names=controller.obs_names,
                      meta={**controller.meta, "blind": True})


def train(given: Mapping[str, Any] | TrainSpec, say: Callable[[str], None] | None = None,
          progress: bool = False, backend: Any = None) -> RunResult:
    """A stratagem into a run directory; returns its result (``runs.results``).

    ``backend``: an open backend to run on (``reproduce`` passes its own); None opens the
    one the spec names."""
    t_start, given, sim = begin(given)
    settings, run, spec, domain = _settings(given)
    config = session.gdice_config(settings)
    name, opponent = settings["name"], settings["opponent"]
    factory = isinstance(spec, pydomain.Recipe)
    session.check_before_work(run, config, domain)
    doc = session.sections(TrainSpec, settings, config, domain=spec.to_doc())

    def work(backend):
        from stratagem import training

        result = training.train(domain, config, run_dir=run.path, resume=run.resumed,
                                checkpoint_every=settings.get("checkpoint_every"),
                              checkpoint_seconds=float(settings["checkpoint_seconds"]),
                                progress=progress, backend=backend,
                                label=f"G-DICE {name} vs {opponent}",
                                polish=session.polish_config(settings))
        compare = (ctf.baselines(domain, config, result.value, result.stderr, backend,
                                 scripted=not factory)
                   if settings["compare"] else {})
        return result, compare

    header = (f"{name}: G-DICE against {opponent} on {domain.name} (horizon {domain.horizon}), "
              f"{config.n_nodes} nodes per agent")
    (result, compare), threads = session.optimise(run, sim, doc, "train", header, work, say,
                                                  backend=backend)
    if settings.get("blind"):  # it saw only 0: its tables after 0, for whatever it sees
        result = dataclasses.replace(result, controller=tied(result.controller))
    if factory:
        pydomain.save_controller(run, result.controller, spec, name=name,
                                 opponent=opponent, domain=domain)
    else:
        ctf.save_ctf_controller(run, result.controller, spec, name=name, opponent=opponent,
                                horizon=domain.horizon)
    curve = session.learning_curve(run.metrics_path, run.path,
                                   f"{name} against {opponent}: G-DICE")
    out = {
        "command": "train",
        "domain": domain.name,
        "name": name,
        "opponent": opponent,
        "compare": compare,
        "nodes": config.n_nodes,
        "team_size": domain.n_agents,
        "horizon": domain.horizon,
        "config_file": settings["config"] or None,
        "domain_spec": spec.name if factory else None,
        "domain_args": spec.args if factory else None,
        **session.optimisation_result(run, result, config, t_start, threads, sim),
        "learning_curve_path": str(curve) if curve else None,
    }
    run.write_result(out)
    return RunResult.of(out)
