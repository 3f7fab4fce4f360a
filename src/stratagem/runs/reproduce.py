"""The ``reproduce`` run: the paper's experiments (``stratagem.experiments.paper``) in a
run directory, new or resumed."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping
from typing import Any

from stratagem.errors import ConfigError, StratagemError
from stratagem.runs import session
from stratagem.runs.results import RunResult
from stratagem.runs.specs import ReproduceSpec
from stratagem.runs.tabular import begin


def _stored_config(doc: Any, where: str, version: int):
    """A ``ReproduceConfig`` back from its stored table (of config.toml schema ``version``).

    A table without ``game`` was written before the game was a setting, when the only
    game was version 2 (the touch rule): it resumes as that game. One without ``polish``
    was written before the polish was a setting: it resumes with the polish of then (at
    schema 1 without racing, ``runs.schema.BEFORE``; the default otherwise)."""
    from stratagem.domains.ctf.config import VERSION2
    from stratagem.experiments.config import ReproduceConfig
    from stratagem.gdice import GDiceConfig
    from stratagem.polish import PolishConfig
    from stratagem.runs import schema

    try:
        d = dict(doc)
        game = _game(d["game"]) if "game" in d else _game(VERSION2)
        if "polish" in d:
            polish = PolishConfig(**d["polish"])
        else:
            polish = PolishConfig()
            if version < 2:  # stored whole from schema 2 on
                polish = PolishConfig(race=schema.before("polish", "race", polish.race))
        return ReproduceConfig(**{**d, "stratagem": GDiceConfig(**d["stratagem"]),
                                  "fusion": GDiceConfig(**d["fusion"]), "game": game,
                                  "polish": polish.validate()})
    except (TypeError, KeyError, ValueError, ConfigError) as exc:
        raise StratagemError(f"{where}: not a reproduce configuration ({exc})") from None


def _game(table: Mapping[str, Any]):
    """A ``CTFConfig`` from a stored table (TOML lists back as the fields' tuples)."""
    from stratagem.domains.ctf import CTFConfig
    from stratagem.domains.ctf.config import stored_game

    def tup(v):
        return tuple(tup(x) for x in v) if isinstance(v, list | tuple) else v

    return CTFConfig(**{k: tup(v) for k, v in stored_game(table).items()})


def _file_game(path: str):
    """The game of a ``--config`` file: its ``[ctf]`` table (reproduce plays E1..E4)."""
    from stratagem.runs.ctf import load_config

    spec = load_config(path)
    extra = [name for name, given in (("[tactics]", spec.tactics),
                                      ("[team_tactics]", spec.team_tactics),
                                      ("[switching]", spec.weights is not None))
             if given]
    if extra:
        raise ConfigError(f"{spec.source}: reproduce plays the paper's team tactics E1..E4 and "
                          f"draws its own switching weights; the file's {', '.join(extra)} "
                          f"would be ignored: give a file with a [ctf] table only")
    return spec.ctf


def reproduce(given: Mapping[str, Any] | ReproduceSpec,
              say: Callable[[str], None] | None = None, progress: bool = False
              ) -> RunResult:
    """Stratagems, fusion, Tables 2-3, Figures 3-4, Theorem 1 and the report."""
    from stratagem.experiments import paper

    t_start, given, sim = begin(given)
    settings, run, doc = session.open_run(ReproduceSpec, "reproduce", given,
                                          need_checkpoint=False)
    if run.resumed:
        quick = bool(doc.get("reproduce", {}).get("quick", False))
        if given.get("quick") and not quick:
            raise ConfigError(f"--resume {run.path}: --quick contradicts the run's stored "
                              f"config.toml (a full run); leave it out")
        from stratagem.runs import schema

        config = _stored_config(doc.get("experiment", {}), f"{run.config_path} [experiment]",
                                schema.version_of(doc, str(run.config_path)))
        n_seeds = int(doc.get("reproduce", {}).get("seeds", 1))
    else:
        from dataclasses import replace

        quick = bool(settings["quick"])
        config = paper.ReproduceConfig.quick() if quick else paper.ReproduceConfig()
        config = replace(config, seed=int(settings["seed"]))
        if settings.get("config"):
            config = replace(config, game=_file_game(settings["config"]))
        n_seeds = int(settings["seeds"])
    threads = session.set_threads(sim.threads)
    with session.open_backend(sim) as backend:
        run.ensure()
        run.write_config({"reproduce": {"quick": quick, "seed": config.seed, "seeds": n_seeds,
                                        "threads": threads,
                                        "backend": sim.backend or "local"},
                          "experiment": config.to_dict()})
        if say is not None:
            seeds = f"{config.seeds} seed{'s' if config.seeds != 1 else ''}"
            many = f"master seeds {config.seed}..{config.seed + n_seeds - 1}, " if n_seeds > 1 else ""
            say(f"{'resuming ' if run.resumed else ''}reproduce{' --quick' if quick else ''}: "
                f"{many}4 stratagems x {seeds}, fusion known / sampled x {seeds}, Tables 2-3, "
                f"fitness; run directory {run.path}")
        try:
            if n_seeds > 1:
                summary = paper.reproduce_seeds(config, run.path, n_seeds, progress=progress,
                                                quick=quick, backend=backend)
            else:
                result = paper.reproduce(config, run.path, progress=progress, quick=quick,
                                         backend=backend)
        except (StratagemError, KeyboardInterrupt, session.RunInterrupted) as exc:
            from stratagem.training import Interrupted

            # (a fusion seed runs the fuse flow, which reports its own sub-run's resume)
            if isinstance(exc, Interrupted | KeyboardInterrupt | session.RunInterrupted):
                raise session.RunInterrupted("interrupted; every finished part of the "
                                             "reproduction is saved in the run directory",
                                             session.resume_command(run)) from None
            raise
    if n_seeds > 1:
        return _write_summary(run, quick, summary, n_seeds, t_start, threads, sim)
    stored = {}
    try:
        stored = json.loads(run.result_path.read_text())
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
        "seed": config.seed,
        "check_stats": stored.get("check_stats"),
        "fitness": stored.get("fitness"),
        "seconds": time.perf_counter() - t_start,
        "experiment_seconds": result.seconds,
        "threads": threads,
        "backend": sim.backend or "local",
        "resumed": run.resumed,
        "run_dir": str(run.path),
        "tables": [str(run.file(f)) for f in files if f.endswith(".md") and f != "report.md"],
        "figures": [str(run.file(f)) for f in files if f.endswith((".png", ".gif"))],
        "result_path": str(run.result_path),
    }
    run.write_result(out)
    return RunResult.of(out)


def _write_summary(run, quick: bool, summary: dict, n_seeds: int, t_start: float, threads: int,
                   sim) -> RunResult:
    """result.json of a ``--seeds N`` run: the summary across master seeds."""
    held = summary["checks_held"]
    out = {
        "command": "reproduce",
        "quick": quick,
        "seeds": summary["seeds"],
        "report": str(run.file("summary.md")),
        "checks_held": held,
        "summary": summary,
        "seconds": time.perf_counter() - t_start,
        "threads": threads,
        "backend": sim.backend or "local",
        "resumed": run.resumed,
        "run_dir": str(run.path),
        "seed_dirs": [str(run.file(f"seed{s}")) for s in summary["seeds"]],
        "result_path": str(run.result_path),
    }
    out["n_seeds"] = n_seeds
    run.write_result(out)
    return RunResult.of(out)
