"""Capture-the-flag pieces every ctf run shares: the game of a run, controllers that fit
it, their names, and the baselines a result is compared with."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from stratagem.errors import ConfigError
from stratagem.runs import rundir, session

RANDOM_BASELINES = 20  # random controllers a trained stratagem is compared with
SCRIPTED_BASELINES = ("middle-flag", "sweep")  # ctf.scripted_controller kinds compared with
WEIGHTS_FILE = "weights.json"  # a fuse or matrix run's switching weights


def game(s: Mapping[str, Any], controllers: Sequence[tuple[str, Any]] = ()):
    """The game: ``config``, else the first controller's stored ``domain_config``, else
    the default game (with our team as large as the first controller's); then
    ``team_size`` and ``horizon``."""
    from stratagem.domains.ctf import CTFConfig
    from stratagem.domains.ctf.configfile import DomainSpec, parse_domain_config

    team_size = s.get("team_size")
    if s.get("config"):
        spec = load_config(s["config"])
    else:
        spec, first, first_path = None, None, None
        for path, c in controllers:
            doc = (getattr(c, "meta", None) or {}).get("domain_config")
            if not isinstance(doc, dict):
                continue
            if spec is None:
                spec = parse_domain_config(doc, f"{path}: meta.domain_config", stored=True)
                first, first_path = doc, path
            elif doc.get("ctf") != first.get("ctf") or doc.get("tactics") != first.get("tactics"):
                session.note(f"{path} was made for another game than {first_path}; every "
                             f"controller plays {first_path}'s here (--config chooses another)")
        if spec is None:
            spec = DomainSpec(CTFConfig())
            if team_size is None and controllers:
                team_size = controllers[0][1].n_agents
    try:
        return spec.resize(team_size, s.get("horizon"))
    except ConfigError as exc:  # out of CTFConfig's bounds: name the option that set the field
        m = re.match(r"CTFConfig\.(n_blue|n_red|horizon) (.*)", str(exc))
        option = None if m is None else "horizon" if m.group(1) == "horizon" else "team_size"
        if option is None or s.get(option) is None:
            raise
        raise ConfigError(f"argument --{option.replace('_', '-')}: {m.group(2)} "
                          f"(CTFConfig.{m.group(1)})") from None


def load_config(name: str):
    """The ``DomainSpec`` of a domain config file (a path or a shipped name), read with the
    input size limit (``stratagem.inputfile``): ``--config /dev/zero`` is refused."""
    from stratagem.domains.ctf.configfile import parse_domain_config, resolve_config_path
    from stratagem.inputfile import read_text
    from stratagem.tomlfile import parse_toml

    path = resolve_config_path(name)
    where = str(path)
    try:
        text = read_text(path, "config file", error=ConfigError)
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read the config file: {exc.strerror or exc}") from None
    return parse_domain_config(parse_toml(text, where), where, text)


def config_path(s: Mapping[str, Any]) -> str | None:
    """The resolved path of a given ``config`` (None: not given)."""
    if s.get("config") is None:
        return None
    from stratagem.domains.ctf.configfile import resolve_config_path

    return str(resolve_config_path(s["config"]).resolve())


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
        if have_o and have_o != want_o:  # the same count is not the same observations
            i = next(i for i, (a, b) in enumerate(zip(have_o, want_o, strict=True)) if a != b)
            raise ValidationError(f"{where}: agent {k} ({agent}): macro-observation {i} is "
                                  f"{have_o[i]!r} in the controller, {want_o[i]!r} in the game "
                                  f"{domain.name} (a controller for another game?)")


def load_controllers(paths: Sequence[str]) -> list[tuple[str, Any]]:
    """``(path, controller)`` for every file (each validated on loading)."""
    from stratagem.controller_io import load_controller

    return [(str(p), load_controller(p)) for p in paths]


def check_team(controllers: Sequence[tuple[str, Any]], what: str) -> None:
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


def controller_label(path: str, controller) -> str:
    """A controller's name: its meta ``name``, else its run directory's, else the file stem."""
    name = (getattr(controller, "meta", None) or {}).get("name")
    if isinstance(name, str) and name.strip():
        return name.strip()
    p = Path(path)
    return p.parent.name if p.name == rundir.CONTROLLER and p.parent.name else p.stem


def names_for(names: Sequence[str] | None, controllers: Sequence[tuple[str, Any]],
              what: str) -> list[str]:
    """The given ``names`` (checked: one per controller, all different), else the labels."""
    if names is None:
        return unique([controller_label(p, c) for p, c in controllers])
    text = ",".join(names)
    if len(names) != len(controllers) or not all(names):
        raise session.UsageError(f"--names {text!r}: expected {len(controllers)} "
                                 f"comma-separated names, one per {what}")
    if len(set(names)) != len(names):
        raise session.UsageError(f"--names {text!r}: names must differ")
    return list(names)


def unique(names: Sequence[str]) -> list[str]:
    """``names`` with repeats numbered: ``C1``, ``C1#2``."""
    seen: dict[str, int] = {}
    out = []
    for n in names:
        seen[n] = seen.get(n, 0) + 1
        out.append(n if seen[n] == 1 else f"{n}#{seen[n]}")
    return out


def relocated(run: rundir.RunDir, paths: Sequence[str], digests: Sequence[str]) -> list[str]:
    """The stored input ``paths``, each one that is gone looked for where it would be had
    it moved with the run directory (its place relative to the run's stored ``[run] path``,
    taken from the run's new place); a file found there counts only with the stored hash.
    ``reproduce`` moved to another folder so resumes its fusion seeds."""
    import os

    old = run.read_config().get("run", {}).get("path")
    here = run.path.resolve()
    if not isinstance(old, str) or Path(old) == here:
        return list(paths)
    out = []
    for path, digest in zip(paths, digests, strict=True):
        moved = here / os.path.relpath(path, old)
        if not Path(path).is_file() and moved.is_file() and rundir.file_sha256(moved) == digest:
            path = str(moved.resolve())
        out.append(path)
    return out


def check_unchanged(run: rundir.RunDir, paths: Sequence[str], digests: Sequence[str]) -> None:
    """On resume: every input file is still there, with the bytes the run started from."""
    from stratagem.errors import StratagemError

    for path, digest in zip(paths, digests, strict=True):
        if not Path(path).is_file():
            raise StratagemError(f"--resume {run.path}: the stratagem file {path} is gone")
        if rundir.file_sha256(Path(path)) != digest:
            raise StratagemError(f"--resume {run.path}: the stratagem file {path} changed "
                                 f"since the run started; start a new run")


def baselines(domain, config, value: float, value_se: float, backend,
              scripted: bool = True) -> dict[str, dict]:
    """Scripted teams (capture the flag: ``scripted``) and random controllers on the
    stratagem's fresh episodes (same stream)."""
    import numpy as np

    from stratagem.controller import ControllerDistribution
    from stratagem.domains import ctf
    from stratagem.engine import simulate
    from stratagem.engine.rng import Draw, Stream

    n, seed = config.final_episodes, config.seed
    out = {}
    for kind in SCRIPTED_BASELINES if scripted else ():
        res = simulate(domain, ctf.scripted_controller(domain, kind), n, seed=seed,
                       iteration=Stream.FINAL, crn=True, backend=backend)
        out[f"scripted {kind}"] = session.versus(res.mean[0], res.stderr[0], value, value_se)
    dist = ControllerDistribution.uniform(domain.n_agents, config.n_nodes, domain.n_actions,
                                          domain.n_obs, domain.action_mask(), domain.obs_counts())
    batch = dist.sample(RANDOM_BASELINES, np.random.default_rng([seed, Draw.RANDOM_BASELINES]))
    means = simulate(domain, batch, n, seed=seed, iteration=Stream.FINAL, crn=True,
                     backend=backend).mean
    out[f"random ({RANDOM_BASELINES} controllers)"] = session.versus(
        means.mean(), means.std(ddof=1) / math.sqrt(means.size), value, value_se)
    return out


def stratagems_alone(stratagems, names, domains, config, result, backend) -> dict[str, dict]:
    """Each stratagem on the fused controller's final episodes of the training weights."""
    import numpy as np

    from stratagem.engine import simulate
    from stratagem.engine.rng import Stream

    out = {}
    for n, c in zip(names, stratagems, strict=True):
        r = np.concatenate([simulate(d, c, config.final_episodes, seed=config.seed,
                                     iteration=Stream.FINAL, backend=backend).returns[0]
                            for d in domains])
        out[f"{n} alone"] = session.versus(r.mean(), r.std(ddof=1) / math.sqrt(r.size),
                                           result.value, result.stderr)
    return out


def stratagem_name(opponent: str) -> str:
    """C1 for E1 (the paper's C^s answers E^s), C[NAME] for any other opponent."""
    m = re.fullmatch(r"E(\d+)", opponent)
    return f"C{m.group(1)}" if m else f"C[{opponent}]"


def save_ctf_controller(run: rundir.RunDir, controller, spec, *, name: str, opponent: str,
                        horizon: int, **meta: Any) -> None:
    """``controller.json`` with the game it was made in (``meta.domain_config``)."""
    from stratagem.controller_io import save_controller

    controller.meta.update(name=name, opponent=opponent, team_size=spec.ctf.n_blue,
                           opponents=spec.ctf.n_red, horizon=horizon,
                           domain_config=spec.to_doc(), **meta)
    save_controller(run.controller_path, controller)
