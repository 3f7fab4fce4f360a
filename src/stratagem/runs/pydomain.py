"""Domains named on the command line (``--domain NAME``) other than capture the flag.

``train``, ``fuse`` and ``evaluate-matrix`` play capture the flag by default;
``--domain NAME`` names instead any domain of the registry
(``stratagem.domains.make``): a shipped tabular problem, a name a user
registered, ``MODULE:FACTORY`` or ``FILE.py:FACTORY`` (a function that returns a
Python or numba ``Domain``), called with the ``--domain-arg KEY=VALUE`` keyword
arguments. A run stores the domain's recipe in the ``[domain]`` table of
``config.toml`` (``name``, ``args``, ``sha256`` of the file it reads), and every
controller it writes stores it in ``meta.domain_spec`` / ``domain_args`` /
``domain_sha256``, so ``--resume`` and later commands on the controller rebuild
the same domain without being told again (and refuse a file that changed).

Values of ``KEY=VALUE``: ``true`` / ``false`` (any case) are bools, then an int,
then a finite float, else the text as a string (``tactic=flee``, ``period=4``,
``stay=8.0``, ``noisy=true``); ``nan``, ``inf`` and numbers too large for a
float are refused, and so is a key given twice. A variant or column
``KEY=VALUE[,KEY=VALUE]`` is several at once.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from stratagem.domains import registry
from stratagem.domains.registry import Recipe
from stratagem.errors import ConfigError

_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


class DomainArgError(ConfigError, ValueError):
    """A ``--domain-arg`` that is not ``KEY=VALUE`` with a storable value, or a repeated key."""


def parse_value(text: str) -> bool | int | float | str:
    """``true``/``false`` -> bool, then int, then finite float, else the string itself."""
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        return text
    if not math.isfinite(value):
        raise DomainArgError(f"{text!r} is not a finite number (config.toml and controller "
                             f"files store a domain's arguments; nan and inf cannot be stored)")
    return value


def parse_args(items: Iterable[Any] | Mapping[str, Any] | None) -> dict[str, Any]:
    """``KEY=VALUE`` texts (or a dict, for the Python API) as keyword arguments, checked."""
    from stratagem.domains.registry import check_args

    if items is None:
        return {}
    if isinstance(items, Mapping):
        return check_args(items, "--domain-arg")
    out: dict[str, Any] = {}
    for item in items:
        if isinstance(item, tuple) and len(item) == 2:
            key, value = str(item[0]), item[1]
        else:
            key, sep, text = str(item).partition("=")
            key = key.strip()
            if not sep or not _KEY.match(key):
                raise DomainArgError(f"expected KEY=VALUE with KEY a Python name, got {item!r}")
            try:
                value = parse_value(text.strip())
            except DomainArgError as err:
                raise DomainArgError(f"--domain-arg {item}: {err}") from None
        if key in out:
            raise DomainArgError(f"--domain-arg: {key} given twice ({key}={out[key]!r} and "
                                 f"{key}={value!r}); give each argument once")
        out[key] = value
    return check_args(out, "--domain-arg")


def parse_variant(text: str) -> dict[str, Any]:
    """``KEY=VALUE[,KEY=VALUE]`` as keyword arguments."""
    if not isinstance(text, str):
        return parse_args(text)
    return parse_args([part for part in text.split(",") if part.strip()] or [text])


def is_factory(domain: str | None) -> bool:
    """``--domain`` names a domain of the registry other than capture the flag."""
    return domain is not None and not registry.is_ctf(domain)


def check_domain(given: Mapping[str, Any]) -> None:
    """``--domain`` is a registered name or spec, and ``--domain-arg`` goes with one."""
    from stratagem.runs.session import UsageError

    domain = given.get("domain")
    if domain is not None:
        registry.check_name(domain)
    args = parse_args(given.get("domain_arg"))
    if args and registry.is_ctf(domain):
        raise UsageError(f"--domain-arg {', '.join(args)}: capture the flag (--domain ctf) takes "
                         f"no domain arguments; its options set the game (--opponent, --config, "
                         f"--team-size, --horizon)")


def build(recipe: Recipe) -> tuple[Any, Recipe]:
    """The domain of ``recipe`` and its full recipe (the registry checks and names what fails)."""
    return registry.make(recipe)


def refuse_ctf_options(given: Mapping[str, Any], names: Sequence[str]) -> None:
    """A domain of the registry takes none of the capture-the-flag options ``names``."""
    from stratagem.runs.session import UsageError

    for key in names:
        value = given.get(key)
        if value is not None and value != []:
            flag = "--" + key.replace("_", "-")
            domain = given.get("domain")
            hint = (f"; 'stratagem solve {domain} --nodes K' optimises a tabular problem with "
                    f"exact scores" if registry.is_tabular(domain) else "")
            raise UsageError(f"{flag} is not an option of a factory domain (--domain "
                             f"{domain or 'stored in the controller'}): the "
                             f"domain's arguments set the game, its horizon and its opponent "
                             f"(--domain-arg KEY=VALUE){hint}")


def from_controllers(controllers: Sequence[tuple[str, Any]]) -> Recipe | None:
    """The recipe stored in the first controller's meta; None: a capture-the-flag one."""
    for path, c in controllers[:1]:
        meta = getattr(c, "meta", None) or {}
        if meta.get("domain_spec") is None:
            return None
        return Recipe.from_doc({"name": meta.get("domain_spec"), "args": meta.get("domain_args"),
                                "sha256": meta.get("domain_sha256")}, f"{path}: meta")
    return None


def game_of(given: Mapping[str, Any], controllers: Sequence[tuple[str, Any]] = ()):
    """The recipe of this command's domain, or None for capture the flag.

    ``--domain NAME``: it, with the ``--domain-arg`` arguments. No ``--domain``:
    the first controller's stored recipe, the ``--domain-arg`` ones on top.
    """
    check_domain(given)
    domain = given.get("domain")
    args = parse_args(given.get("domain_arg"))
    if is_factory(domain):
        return Recipe(registry.stored_name(domain), args)
    if domain is not None:
        return None
    stored = from_controllers(controllers)
    if stored is None:
        if args:
            from stratagem.runs.session import UsageError

            raise UsageError("--domain-arg needs --domain NAME (a registered domain or "
                             "MODULE:FACTORY, or a controller file that stores its domain)")
        return None
    return stored.with_args(**args)


def domain_doc(recipe: Recipe, **extra: Any) -> dict[str, Any]:
    """The ``[domain]`` table of config.toml for a domain of the registry."""
    return {**recipe.to_doc(), **extra}


def is_doc(doc: Any) -> bool:
    """A stored ``[domain]`` table is a recipe (``python``: as runs stored one before)."""
    return isinstance(doc, dict) and isinstance(doc.get("name", doc.get("python")), str)


def recipe_of(doc: Mapping[str, Any], where: str) -> Recipe:
    """The recipe of a stored ``[domain]`` table."""
    return Recipe.from_doc(doc, where)


def check_same(given: Mapping[str, Any], recipe: Recipe, where: str) -> None:
    """On resume: a given ``--domain`` / ``--domain-arg`` agrees with the stored ones."""
    from stratagem.runs.session import UsageError

    check_domain(given)
    if given.get("domain") is not None and (
            not is_factory(given["domain"])
            or registry.stored_name(given["domain"]) != recipe.name):
        raise UsageError(f"{where}: --domain {given['domain']} is not the run's domain "
                         f"{recipe.name}; leave it out to use the stored one")
    args = parse_args(given.get("domain_arg"))
    if args and args != dict(recipe.args):
        raise UsageError(f"{where}: --domain-arg {args} contradicts the run's stored "
                         f"{dict(recipe.args)}; leave it out to use the stored ones")


def save_controller(run, controller, recipe: Recipe, *, name: str, opponent: str, domain,
                    **meta: Any) -> None:
    """``controller.json`` with the recipe of its domain (``meta.domain_spec`` ...)."""
    from stratagem.controller_io import save_controller as save

    stored = {"domain_sha256": recipe.sha256} if recipe.sha256 is not None else {}
    controller.meta.update(name=name, opponent=opponent, team_size=domain.n_agents,
                           horizon=domain.horizon, domain_spec=recipe.name,
                           domain_args=dict(recipe.args), **stored, **meta)
    save(run.controller_path, controller)
