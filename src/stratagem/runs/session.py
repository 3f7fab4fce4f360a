"""What every run does around its work, written once: new or resumed run directory,
settings, backend, Ctrl-C, the result fields.

``open_run`` is the new-or-resume step of every command that writes a run
directory: a new run takes the spec's defaults and the given settings and a
checked (not yet created) directory; ``--resume DIR`` reads ``DIR/config.toml``
back and reconciles it with the given settings (``rundir.reconcile``).
``optimise`` opens the simulation backend, writes ``config.toml`` and runs the
work, turning Ctrl-C into ``RunInterrupted`` with the command that resumes.
"""

from __future__ import annotations

import contextlib
import math
import shlex
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from stratagem import limits
from stratagem.errors import ConfigError, StratagemError
from stratagem.gdice import GDiceConfig
from stratagem.runs import rundir, schema
from stratagem.runs.specs import (
    POLISH,
    Polished,
    Simulation,
    defaults,
    nested_fields,
    nested_object,
    stored_fields,
)

PROG = "stratagem"


class UsageError(StratagemError):
    """A command line (or a run's settings) that cannot work as given; exit code 2."""


class RunInterrupted(Exception):
    """Ctrl-C with a checkpoint: carries the message and the command that resumes."""

    def __init__(self, message: str, resume: str | None):
        super().__init__(message)
        self.resume = resume


def note(message: str) -> None:
    """A remark for the user on stderr (never on stdout, which ``--json`` owns)."""
    print(f"{PROG}: note: {message}", file=sys.stderr)


def given_only(given: Mapping[str, Any]) -> dict[str, Any]:
    """The settings actually given (None: not given)."""
    return {k: v for k, v in given.items() if v is not None}


def open_run(cls: type, command: str, given: Mapping[str, Any], *, need_checkpoint: bool = True,
             required: Sequence[str] = ()) -> tuple[dict[str, Any], rundir.RunDir, dict]:
    """Settings, run directory (checked, not created) and stored config of a new or resumed run.

    A resumed run's directory is locked here, before its config.toml and checkpoint
    are read, and stays locked until the returned ``RunDir`` is released (``with run:``,
    or when the flow returns and drops it); a new run's is created and locked by
    ``RunDir.ensure`` just before the work, so that a refused command leaves nothing.

    ``given`` holds the spec's settings (None: not given) and ``out`` / ``resume``.
    A new run: the spec's defaults under the given settings. ``resume``: the stored
    settings, which the given ones must not contradict (but for ``cls.FREE``); every
    one of ``required`` and of the spec's defaults must be stored.
    """
    out, resume = given.get("out"), given.get("resume")
    fields = stored_fields(cls)
    settings_given = {k: given[k] for k in fields if k in given}
    if resume is None:
        return defaults(cls) | given_only(settings_given), rundir.prepare(out, command), {}
    if out is not None and Path(out).resolve() != Path(resume).resolve():
        raise UsageError(f"--out {out} and --resume {resume} name different "
                         f"directories; a resumed run stays in its own directory")
    run = rundir.open_for_resume(resume, command, need_checkpoint=need_checkpoint)
    run.ensure()  # the lock, held for the whole run: a second resumer is refused (exit 2)
    doc = run.read_config()
    from stratagem.inputfile import read_text
    from stratagem.runs.checks import check_stored

    check_stored(cls, doc, str(run.config_path), read_text(run.config_path, "TOML file"))
    stored = {}
    for key, (section, name, _) in fields.items():
        table = doc.get(section, {})
        if name in table:
            stored[key] = table[name]
    settings = rundir.reconcile(stored, settings_given,
                                labels={k: v[2] for k, v in fields.items()},
                                free=getattr(cls, "FREE", ()), where=f"--resume {run.path}: ")
    # a setting (of the command, of G-DICE, of the polish) added after an older run was
    # stored takes the value the run computed with then (runs.schema), and the user is told
    version = schema.version_of(doc, str(run.config_path))
    if version < schema.SCHEMA:
        filled = {}
        nested_keys = {f.name for f in nested_fields(cls)}
        for name, default in defaults(cls).items():
            if name in fields and name not in settings and (
                    name in nested_keys or default is not None) and (
                    version < schema.stored_since(*fields[name][:2])):
                section, key, _ = fields[name]
                settings[name] = filled[f"[{section}] {key}"] = schema.before(
                    section, key, default)
        if filled:
            note(f"{run.config_path} is of schema {version} (this stratagem writes "
                 f"{schema.SCHEMA}); it lacks settings added since, resumed as the run began: "
                 + ", ".join(f"{k} = {v!r}" for k, v in filled.items()))
    wanted = [k for k, v in defaults(cls).items() if k in fields and v is not None]
    missing = [k for k in (*wanted, *required) if k not in settings]
    if missing:
        raise StratagemError(f"{run.config_path}: lacks the settings {', '.join(missing)}")
    polish_config(settings)  # the nested settings together, before any work
    if need_checkpoint:
        done = checkpoint_iteration(run)
        if settings["iterations"] < done:
            raise ConfigError(f"--resume {run.path}: --iterations {settings['iterations']} is "
                              f"fewer than the {done} iterations the run has already completed")
    return settings, run, doc


def checkpoint_iteration(run: rundir.RunDir) -> int:
    """Iterations done by the run's checkpoint, read by ``load_state`` (which checks it whole)."""
    from stratagem.checkpoint import load_state

    return load_state(run.path)[0].iteration


def gdice_config(settings: Mapping[str, Any]) -> GDiceConfig:
    """The ``GDiceConfig`` of a run's settings (its G-DICE fields), checked."""
    if settings["n_elites"] > settings["n_samples"]:
        raise ConfigError(f"--elites ({settings['n_elites']}) must not exceed --samples "
                          f"({settings['n_samples']})")
    d = GDiceConfig().to_dict()
    return GDiceConfig(**{k: settings.get(k, v) for k, v in d.items()}).validate()


def sections(cls: type, settings: Mapping[str, Any], config: GDiceConfig | None = None,
             **extra: Mapping[str, Any]) -> dict[str, dict]:
    """config.toml sections: each stored setting under its (section, key), ``[gdice]`` the
    whole ``GDiceConfig``, then the ``extra`` tables."""
    out: dict[str, dict] = {}
    for key, (section, name, _) in stored_fields(cls).items():
        if section != "gdice":
            out.setdefault(section, {})[name] = settings.get(key)
    if config is not None:
        out["gdice"] = config.to_dict()
    for section, table in extra.items():
        out.setdefault(section, {}).update(table)
    return out


def check_before_work(run: rundir.RunDir, config: GDiceConfig, domain) -> None:
    """Before the run directory is touched: the distribution tables fit in memory and, on
    ``--resume``, the checkpoint fits this run (not another run's)."""
    from stratagem import gdice, training

    gdice.check_table_size(config, domain.n_agents, domain.n_actions, domain.n_obs)
    if run.resumed:
        training.load_checkpoint(run.path, domain, config)


# --- the simulation backend -------------------------------------------------------------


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


def sim_options(given: Mapping[str, Any]) -> Simulation:
    """The ``Simulation`` options of ``given``, checked: ``--address`` needs ``--backend ray``."""
    sim = Simulation(**{k: given.get(k) for k in ("backend", "address", "threads", "workers")})
    if sim.address and sim.backend != "ray":
        raise UsageError("--address names a Ray cluster; it needs --backend ray")
    if sim.workers is not None and sim.backend != "pool":
        raise UsageError("--workers counts the worker processes of --backend pool; it needs "
                         "--backend pool")
    if sim.workers is not None:
        limits.check_workers(sim.workers, "--workers")
    elif sim.backend == "pool":
        from stratagem.domains.python_pool import default_workers

        default_workers()  # STRATAGEM_WORKERS, checked against the same limit
    return sim


@contextmanager
def open_backend(sim: Simulation) -> Iterator[Any]:
    """The backend object of ``--backend`` (None: local threads); a Ray runtime stops at the end.

    Ray is imported only here and only for ``--backend ray``.
    """
    if (sim.backend or "local") == "local":
        yield None
        return
    from stratagem.engine.backends import make_backend

    try:
        if sim.backend == "pool":  # worker processes for Python domains (numba: local threads)
            from stratagem.domains.python_pool import PythonPool

            backend = PythonPool(workers=sim.workers)
        else:
            backend = make_backend(sim.backend, sim.address)
    except StratagemError:
        raise
    except Exception as exc:  # noqa: BLE001 - Ray's own errors (no cluster, bad address)
        where = f" at {sim.address}" if sim.address else ""
        text = " ".join((str(exc) or type(exc).__name__).split())
        raise StratagemError(f"--backend ray: cannot start or join Ray{where}: "
                             f"{type(exc).__name__}: {text}") from None
    try:
        yield backend
    finally:  # a Ray backend shuts down, a PythonPool closes its worker processes
        stop = getattr(backend, "shutdown", None) or backend.close
        stop()


def resume_command(run: rundir.RunDir) -> str:
    """The command line that continues ``run``."""
    return f"{PROG} {run.command} --resume {shlex.quote(str(run.path))}"


def interruptible(run: rundir.RunDir, fn: Callable[[], Any]) -> Any:
    """Run ``fn`` (a G-DICE run); Ctrl-C becomes ``RunInterrupted`` with the command that resumes."""
    from stratagem.training import Interrupted

    try:
        return fn()
    except Interrupted as exc:
        raise RunInterrupted(str(exc), resume_command(run)) from None
    except KeyboardInterrupt:  # a second Ctrl-C, or one outside the G-DICE loop
        raise RunInterrupted("interrupted", resume_command(run) if run.has_checkpoint()
                             else None) from None


def optimise(run: rundir.RunDir, sim: Simulation, doc: dict[str, dict], section: str,
             header: str, work: Callable[[Any], Any], say: Callable[[str], None] | None = None,
             before: Callable[[], None] | None = None, backend: Any = None) -> tuple[Any, int]:
    """Open the backend (or use ``backend``, one already open: a flow called by another,
    as ``reproduce`` calls ``fuse``), create the run directory, write ``config.toml``
    (``doc``, with the thread count and backend in ``[section]``), then ``work(backend)``;
    returns its value and the thread count."""
    threads = set_threads(sim.threads)
    doc.setdefault(section, {}).update(threads=threads, backend=sim.backend or "local")
    opened = open_backend(sim) if backend is None else contextlib.nullcontext(backend)
    with opened as backend:
        run.ensure()
        with run.kept_if_resumable():  # a new run that fails before its first checkpoint: gone
            run.write_config(doc)
            if before is not None:
                before()
            if say is not None:
                say(f"{header}; {'resuming ' if run.resumed else ''}run directory {run.path}")
            return interruptible(run, lambda: work(backend)), threads


def polish_config(settings: Mapping[str, Any]):
    """The ``PolishConfig`` of a run's settings, checked (``None``: ``--no-polish``; a run
    stored before polish existed resumes without it, as it ran)."""
    if not settings.get("polish", False):
        return None
    return nested_object(Polished, POLISH, settings).validate()


def optimisation_result(run: rundir.RunDir, result, config: GDiceConfig, t_start: float,
                        threads: int, sim: Simulation) -> dict[str, Any]:
    """The fields every optimising command (solve, train, fuse) puts in result.json."""
    return {
        "value_mc": result.value,
        "stderr_mc": result.stderr,
        "final_episodes": config.final_episodes,
        "best_training_score": result.state.best_value,
        "polish": result.polish,
        "iterations": result.state.iteration,
        "seconds": time.perf_counter() - t_start,
        "train_seconds": float(sum(row.get("seconds", 0.0) for row in result.state.history)),
        "seed": config.seed,
        "threads": threads,
        "backend": sim.backend or "local",
        **({"workers": sim.workers} if sim.backend == "pool" else {}),
        "resumed": run.resumed,
        "run_dir": str(run.path),
        "controller_path": str(run.controller_path),
        "config_path": str(run.config_path),
        "metrics_path": str(run.metrics_path),
        "result_path": str(run.result_path),
    }


def learning_curve(metrics: Path, out: Path, title: str) -> Path | None:
    """``out/learning_curve.png`` from a run's metrics (elite mean per iteration, restarts
    marked); None if empty."""
    from stratagem import plots

    rows = plots.read_metrics(metrics) if metrics.exists() else []
    if not rows:
        return None
    return plots.learning_curves({"elite mean": [[r["elite_mean"] for r in rows]]},
                                 out / "learning_curve.png", title=title,
                                 ylabel="elite mean return",
                                 events={"elite mean": plots.metric_events(rows)})


def versus(mean: float, stderr: float, value: float, value_se: float) -> dict[str, float]:
    """A baseline's mean ± s.e. and by how many combined s.e. ``value`` beats it."""
    z = (value - mean) / max(math.hypot(stderr, value_se), 1e-12)
    return {"mean": float(mean), "stderr": float(stderr), "z": float(z)}
