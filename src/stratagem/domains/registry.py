"""The domain registry: every domain by name, and the recipe that rebuilds it.

``make(name, **args)`` builds a domain and returns it with its ``Recipe``; one
registry holds the shipped tabular problems (``stratagem problems``; arguments
``horizon``, ``discount``, ``validate``), capture the flag (``"ctf"``; arguments
``opponent``, ``game`` or ``config``, ``team_size``, ``horizon``, ``seed``) and
the factories a user adds with ``register(name, factory)``. A name that is not
registered may be an import spec, ``"module:factory"`` or
``"path/file.py:factory"`` (loaded by ``stratagem.domains.usercode``), or a
``.dpomdp`` file. As gymnax's ``make`` / ``registered_envs``::

    from stratagem import domains

    domain, recipe = domains.make("dectiger", horizon=20)
    again, _ = domains.make(recipe)           # the same domain, rebuilt
    domains.register("coin", my_factory)      # then make("coin", bias=0.8), --domain coin

The recipe is what a run stores (config.toml ``[domain]``, a controller's
``meta.domain_spec`` / ``domain_args`` / ``domain_sha256``): the name or spec,
the arguments, and the content hash of the file it reads (a ``.py`` spec, a
tabular problem, a ``config`` file), checked when it is rebuilt. Arguments are
what those files can hold: bools, integers, finite floats, strings, and lists or
tables of them.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stratagem.engine.domain import Domain
from stratagem.errors import ConfigError

CTF = "ctf"  # capture the flag's registered name
TABULAR_SUFFIX = ".dpomdp"
DEFAULT_HORIZON = 100  # primitive steps per episode of a tabular problem

_USER: dict[str, Callable[..., Domain]] = {}  # name -> factory, from register()


@dataclass(frozen=True)
class Recipe:
    """What rebuilds a domain: ``make(recipe)``, or ``make(recipe.name, **recipe.args)``."""

    name: str  # registered name ("ctf", "dectiger", "coin") or import spec ("pkg.sim:make")
    args: dict[str, Any] = field(default_factory=dict)  # keyword arguments of its factory
    sha256: str | None = None  # hash of the file it reads, checked on rebuild (None: none)

    def to_doc(self) -> dict[str, Any]:
        """The recipe as a TOML / JSON table (``[domain]`` of config.toml)."""
        doc: dict[str, Any] = {"name": self.name, "args": dict(self.args)}
        return doc if self.sha256 is None else doc | {"sha256": self.sha256}

    @classmethod
    def from_doc(cls, doc: Mapping[str, Any], where: str) -> Recipe:
        """The recipe of a stored table (``name``, or ``python`` as runs stored it before)."""
        name = doc.get("name", doc.get("python"))
        args, sha = doc.get("args") or {}, doc.get("sha256")
        if not isinstance(name, str) or not isinstance(args, Mapping) or not (
                sha is None or isinstance(sha, str)):
            raise ConfigError(f"{where}: a domain recipe needs name (a string), args (a table) "
                              f"and optionally sha256 (a string)")
        return cls(name, check_args(args, where), sha)

    def with_args(self, **args: Any) -> Recipe:
        """The same domain with some arguments changed."""
        return Recipe(self.name, {**self.args, **args}, self.sha256)


def register(name: str, factory: Callable[..., Domain], *, overwrite: bool = False) -> None:
    """Make ``factory(**args)`` buildable as ``make(name, **args)`` (and ``--domain name``)."""
    if not isinstance(name, str) or not name.strip() or name != name.strip() or ":" in name \
            or name.endswith((".py", TABULAR_SUFFIX)):
        raise ConfigError(f"register({name!r}): a domain name is a non-empty word without ':' "
                          f"that does not end in .py or {TABULAR_SUFFIX}")
    if not callable(factory):
        raise ConfigError(f"register({name!r}): the factory must be callable, got "
                          f"{type(factory).__name__}")
    if name == CTF or _tabular_path(name) is not None:
        raise ConfigError(f"register({name!r}): {name} is a shipped domain; pick another name")
    if _USER.get(name, factory) is not factory and not overwrite:
        raise ConfigError(f"register({name!r}): a domain of that name is registered already "
                          f"(overwrite=True replaces it)")
    _USER[name] = factory


def unregister(name: str) -> None:
    """Forget a domain added by ``register``."""
    _USER.pop(name, None)


def registered() -> list[str]:
    """Every registered name: ``ctf``, the shipped tabular problems, then the user's."""
    from stratagem.domains.dpomdp import builtin_problems

    return [CTF, *builtin_problems(), *sorted(_USER)]


def is_ctf(name: str | Recipe | None) -> bool:
    """The name is capture the flag's."""
    return (name.name if isinstance(name, Recipe) else name) == CTF


def is_tabular(name: str | None) -> bool:
    """The name is a shipped tabular problem or a ``.dpomdp`` file."""
    return isinstance(name, str) and name not in _USER and name != CTF and (
        name.endswith(TABULAR_SUFFIX) or _tabular_path(name) is not None)


def check_name(name: str) -> None:
    """A registered name, an import spec or a ``.dpomdp`` file; else a clear error."""
    if not isinstance(name, str) or not name:
        raise ConfigError(f"--domain {name!r}: expected a domain name")
    if ":" in name or name.endswith(TABULAR_SUFFIX) or name in _USER or name == CTF:
        return
    if _tabular_path(name) is None:
        raise ConfigError(f"--domain {name}: not a registered domain ({', '.join(registered())}) "
                          f"nor MODULE:FACTORY (a function returning a domain, e.g. "
                          f"examples/mpe_tag.py:tag_domain)")


def stored_name(name: str) -> str:
    """The name as a recipe stores it: a ``.py`` spec or ``.dpomdp`` file by absolute path,
    a tabular problem by its shipped spelling."""
    from stratagem.domains import usercode

    if ":" in name:
        return usercode.stored_spec(name)
    if name.endswith(TABULAR_SUFFIX) and Path(name).is_file():
        return str(Path(name).resolve())
    path = _tabular_path(name) if name not in _USER and name != CTF else None
    return path.stem if path is not None else name


def make(name_or_recipe: str | Recipe, /, **args: Any) -> tuple[Domain, Recipe]:
    """The domain ``name(**args)`` and its recipe; a ``Recipe`` is rebuilt (its file checked)."""
    from stratagem.domains import usercode

    expected = None
    if isinstance(name_or_recipe, Recipe):
        expected = name_or_recipe.sha256
        args = {**name_or_recipe.args, **args}
        name_or_recipe = name_or_recipe.name
    name = name_or_recipe
    check_name(name)
    args = check_args(args, f"--domain {name}")
    if expected is not None and ":" in name and name.rpartition(":")[0].endswith(".py") \
            and not Path(name.rpartition(":")[0]).is_file():
        raise ConfigError(f"--domain {name}: the file {name.rpartition(':')[0]} is gone since "
                          f"this domain's recipe was stored; put it back as it was, or start a "
                          f"new run")
    factory, path, label = _factory(name)
    sha = _sha256(path) if path is not None else (
        _ctf_sha256(args) if name == CTF else None)
    if expected is not None and sha != expected:
        raise ConfigError(f"--domain {name}: the file {path or args.get('config')} changed since "
                          f"this domain's recipe was stored (sha256 {expected[:12]}..., now "
                          f"{(sha or 'none')[:12]}...); put it back as it was, or start a new run")
    shown = ", ".join(f"{k}={_short(v)}" for k, v in args.items())
    domain = usercode.call(factory, args, f"--domain {name}: {label}({shown})",
                           str(path) if path is not None and path.suffix == ".py" else None)
    if not isinstance(domain, Domain):
        raise ConfigError(f"--domain {name}: {label}() returned a {type(domain).__name__}, "
                          "expected a stratagem Domain (python_domain(...) or a numba Domain)")
    recipe = Recipe(stored_name(name), args, sha)
    _mark_for_workers(domain, name, factory, args)
    if domain.recipe is None:  # (a factory that builds its domain through make keeps that one)
        object.__setattr__(domain, "recipe", recipe.to_doc())
    return domain, recipe


def check_args(args: Mapping[str, Any], where: str) -> dict[str, Any]:
    """Keyword arguments a recipe can store: names, and values TOML and JSON can hold."""
    out = {}
    for key, value in args.items():
        if not isinstance(key, str) or not key.isidentifier():
            raise ConfigError(f"{where}: argument name {key!r} is not a Python name")
        _check_value(value, f"{where}: argument {key}")
        out[key] = value
    return out


def _check_value(value: Any, where: str) -> None:
    if isinstance(value, bool | int | str):
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ConfigError(f"{where} = {value!r}: not a finite number (a domain's arguments "
                              f"are stored in config.toml and controller files)")
        return
    if isinstance(value, list | tuple):
        for k, item in enumerate(value):
            _check_value(item, f"{where}[{k}]")
        return
    if isinstance(value, Mapping):
        for k, item in value.items():
            if not isinstance(k, str):
                raise ConfigError(f"{where}: table key {k!r} is not a string")
            _check_value(item, f"{where}.{k}")
        return
    raise ConfigError(f"{where} = {value!r}: a {type(value).__name__}; a domain's arguments are "
                      f"bools, integers, finite floats, strings and lists or tables of them "
                      f"(stored in config.toml and controller files)")


def _factory(name: str) -> tuple[Callable[..., Domain], Path | None, str]:
    """(factory, the file it reads or None, its name for messages) of a checked name."""
    from stratagem.domains import usercode

    if ":" in name:
        factory = usercode.load_attr(name)
        if not callable(factory):
            raise ConfigError(f"--domain {name!r}: {name.rpartition(':')[2]!r} is a "
                              f"{type(factory).__name__}, not a function that returns a Domain")
        where = name.rpartition(":")[0]
        return factory, Path(where).resolve() if where.endswith(".py") else None, \
            name.rpartition(":")[2]
    if name in _USER:
        return _USER[name], None, name
    if name == CTF:
        return _ctf, None, CTF
    path = Path(name).resolve() if name.endswith(TABULAR_SUFFIX) and Path(name).is_file() \
        else _tabular_path(name)
    if path is None:
        from stratagem.errors import ParseError

        raise ParseError("no such file", name)

    def tabular_problem(horizon: int = DEFAULT_HORIZON, discount: float | None = None,
                        validate: bool = True) -> Domain:
        from stratagem.domains.dpomdp import load_dpomdp

        return load_dpomdp(path, validate=validate).to_domain(horizon, discount)

    return tabular_problem, path, path.stem


def _tabular_path(name: str) -> Path | None:
    """The shipped problem of that name (exact, else any case), or None."""
    from stratagem.domains.dpomdp import DATA_DIR, builtin_problems

    names = builtin_problems()
    found = [n for n in names if n == name] or [n for n in names if n.lower() == name.lower()]
    return DATA_DIR / f"{found[0]}{TABULAR_SUFFIX}" if len(found) == 1 else None


def _ctf(opponent: str = "E1", game: Mapping[str, Any] | None = None, config: str | None = None,
         team_size: int | None = None, horizon: int | None = None, seed: int = 0) -> Domain:
    """Capture the flag against ``opponent``: the game of ``game`` (a stored ``[domain]``
    table), else of the ``config`` file, else the default game; resized, then built."""
    from stratagem.domains.ctf import CTFConfig
    from stratagem.domains.ctf.configfile import (
        DomainSpec,
        load_domain_config,
        parse_domain_config,
    )

    if game is not None and config is not None:
        raise ConfigError("--domain ctf: give game or config, not both")
    spec = (parse_domain_config(game, "--domain ctf: game", stored=True) if game is not None
            else load_domain_config(config) if config is not None else DomainSpec(CTFConfig()))
    return spec.resize(team_size, horizon).opponent(opponent, seed)


def _ctf_sha256(args: Mapping[str, Any]) -> str | None:
    if args.get("config") is None:
        return None
    from stratagem.domains.ctf.configfile import resolve_config_path

    return _sha256(resolve_config_path(args["config"]))


def _short(value: Any, width: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."


def _sha256(path: Path) -> str:
    from stratagem.domains.usercode import MAX_SOURCE_BYTES

    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(2**20), b""):
            digest.update(block)
            if handle.tell() > 64 * MAX_SOURCE_BYTES:
                raise ConfigError(f"{path}: larger than {64 * MAX_SOURCE_BYTES // 2**20} MiB")
    return digest.hexdigest()


def _mark_for_workers(domain: Domain, name: str, factory: Callable, args: dict) -> None:
    """A domain whose episodes a runner hands to worker processes (``Domain.runner``: a
    Python domain, ``stratagem.domains.python_pool``) is rebuilt there from an import spec
    and its arguments: the workers share no registry with this process."""
    from stratagem.domains import usercode

    if domain.runner is None or not isinstance(domain.info, dict):
        return
    spec = usercode.stored_spec(name) if ":" in name else usercode.spec_of(factory)
    if spec is not None:
        domain.info["recipe"] = (spec, dict(args))


def load_domain_spec(spec: str, **kwargs: Any) -> Domain:
    """The domain ``FACTORY(**kwargs)`` of ``"MODULE:FACTORY"`` (numba or Python domain).

    MODULE is an importable module (``mypkg.sim``) or a ``.py`` file path
    (``examples/mpe_tag.py``), loaded by ``stratagem.domains.usercode``; the same as
    ``make(spec, **kwargs)`` without the recipe.
    """
    from stratagem.domains import usercode

    usercode.split_spec(spec)
    return make(spec, **kwargs)[0]
