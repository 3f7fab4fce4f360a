"""The ``train`` run: G-DICE against one capture-the-flag opponent, a stratagem (paper
Section III), compared with scripted teams and random controllers."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

from stratagem.errors import StratagemError
from stratagem.runs import ctf, session
from stratagem.runs.specs import TrainSpec
from stratagem.runs.tabular import as_given

CTF_DOMAIN = "ctf"


def _settings(given: Mapping[str, Any]):
    """Every setting of this train run, its (checked) run directory, the game and the domain."""
    from stratagem.domains.ctf.configfile import SWITCHING, parse_domain_config

    domain_name = given.get("domain") or CTF_DOMAIN
    if domain_name != CTF_DOMAIN:
        raise session.UsageError(f"--domain {domain_name}: train optimises capture-the-flag "
                                 f"stratagems (--domain ctf); for a tabular problem use "
                                 f"'stratagem solve {domain_name} --nodes K'")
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
        domain = spec.opponent(settings["opponent"], config.seed)
        settings.update(team_size=spec.ctf.n_blue, horizon=spec.ctf.horizon,
                        config=given.get("config") or "",
                        name=settings.get("name") or ctf.stratagem_name(settings["opponent"]))
        return settings, run, spec, domain
    settings, run, doc = session.open_run(TrainSpec, "train", given,
                                          required=("opponent", "name"))
    if not isinstance(doc.get("domain"), dict):
        raise StratagemError(f"{run.config_path}: lacks the settings [domain]")
    session.gdice_config(settings)
    spec = parse_domain_config(doc["domain"], f"{run.config_path} [domain]")
    return settings, run, spec, spec.opponent(settings["opponent"], settings["seed"])


def train(given: Mapping[str, Any] | TrainSpec, say: Callable[[str], None] | None = None,
          progress: bool = False) -> dict[str, Any]:
    """A stratagem into a run directory; returns what result.json holds."""
    t_start = time.perf_counter()
    given = as_given(given)
    sim = session.sim_options(given)
    settings, run, spec, domain = _settings(given)
    config = session.gdice_config(settings)
    name, opponent = settings["name"], settings["opponent"]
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
        compare = (ctf.baselines(domain, config, result.value, result.stderr, backend)
                   if settings["compare"] else {})
        return result, compare

    header = (f"{name}: G-DICE against {opponent} on {domain.name} (horizon {domain.horizon}), "
              f"{config.n_nodes} nodes per agent")
    (result, compare), threads = session.optimise(run, sim, doc, "train", header, work, say)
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
        "team_size": spec.ctf.n_blue,
        "horizon": domain.horizon,
        "config_file": settings["config"] or None,
        **session.optimisation_result(run, result, config, t_start, threads, sim),
        "learning_curve_path": str(curve) if curve else None,
    }
    run.write_result(out)
    return out
