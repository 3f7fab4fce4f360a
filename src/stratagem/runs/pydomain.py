"""Domains named on the command line by their factory (``--domain MODULE:FACTORY``).

``train``, ``fuse`` and ``evaluate-matrix`` play capture the flag by default;
``--domain MODULE:FACTORY`` (or ``FILE.py:FACTORY``) names instead any function
that returns a Python or numba ``Domain`` (``stratagem.domains.python.load_domain_spec``),
called with the ``--domain-arg KEY=VALUE`` keyword arguments. A run stores the
factory and its arguments in the ``[domain]`` table of ``config.toml``
(``python = "SPEC"``, ``[domain.args]``), and every controller it writes stores them
in ``meta.domain_spec`` / ``meta.domain_args``, so ``--resume`` and later commands
on the controller rebuild the same domain without being told again.

Values of ``KEY=VALUE``: ``true`` / ``false`` (any case) are bools, then an int,
then a float, else the text as a string (``tactic=flee``, ``period=4``,
``stay=8.0``, ``noisy=true``). A variant or column ``KEY=VALUE[,KEY=VALUE]`` is
several at once.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from stratagem.errors import StratagemError

CTF = "ctf"
_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def parse_value(text: str) -> bool | int | float | str:
    """``true``/``false`` -> bool, then int, then float, else the string itself."""
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_args(items: Iterable[Any] | Mapping[str, Any] | None) -> dict[str, Any]:
    """``KEY=VALUE`` texts (or a dict, for the Python API) as keyword arguments."""
    if items is None:
        return {}
    if isinstance(items, Mapping):
        return dict(items)
    out: dict[str, Any] = {}
    for item in items:
        if isinstance(item, tuple) and len(item) == 2:
            out[str(item[0])] = item[1]
            continue
        key, sep, value = str(item).partition("=")
        if not sep or not _KEY.match(key.strip()):
            raise ValueError(f"expected KEY=VALUE with KEY a Python name, got {item!r}")
        out[key.strip()] = parse_value(value.strip())
    return out


def parse_variant(text: str) -> dict[str, Any]:
    """``KEY=VALUE[,KEY=VALUE]`` as keyword arguments."""
    if not isinstance(text, str):
        return parse_args(text)
    return parse_args([part for part in text.split(",") if part.strip()] or [text])


def is_factory(domain: str | None) -> bool:
    """``--domain`` names a factory (``MODULE:FACTORY``), not capture the flag."""
    return domain is not None and domain != CTF


def check_name(domain: str | None, command: str) -> None:
    """``--domain`` is ``ctf`` or ``MODULE:FACTORY``."""
    from stratagem.runs.session import UsageError

    if domain is not None and domain != CTF and ":" not in domain:
        hint = (f"; for a tabular problem use 'stratagem solve {domain} --nodes K'"
                if command == "train" else "")
        raise UsageError(f"--domain {domain}: expected ctf (capture the flag) or MODULE:FACTORY "
                         f"(a function returning a domain, e.g. examples/mpe_tag.py:tag_domain)"
                         f"{hint}")


def stored_spec(spec: str) -> str:
    """The spec as a run stores it: a ``.py`` file by its absolute path."""
    where, _, attr = spec.rpartition(":")
    if where.endswith(".py"):
        return f"{Path(where).resolve()}:{attr}"
    return spec


def build(spec: str, args: Mapping[str, Any]):
    """``FACTORY(**args)``: the domain (``load_domain_spec`` checks and names what fails)."""
    from stratagem.domains.python import load_domain_spec

    return load_domain_spec(spec, **dict(args))


def refuse_ctf_options(given: Mapping[str, Any], names: Sequence[str]) -> None:
    """A factory domain takes none of the capture-the-flag options ``names``."""
    from stratagem.runs.session import UsageError

    for key in names:
        value = given.get(key)
        if value is not None and value != []:
            flag = "--" + key.replace("_", "-")
            raise UsageError(f"{flag} is not an option of a factory domain (--domain "
                             f"{given.get('domain') or 'stored in the controller'}): the "
                             f"factory's arguments set the game, its horizon and its opponent "
                             f"(--domain-arg KEY=VALUE)")


def from_controllers(controllers: Sequence[tuple[str, Any]]) -> tuple[str, dict] | None:
    """``(spec, args)`` stored in the first controller's meta; None: a capture-the-flag one."""
    for path, c in controllers[:1]:
        meta = getattr(c, "meta", None) or {}
        spec = meta.get("domain_spec")
        if spec is None:
            return None
        args = meta.get("domain_args") or {}
        if not isinstance(spec, str) or not isinstance(args, dict):
            raise StratagemError(f"{path}: meta.domain_spec must be a string and "
                                 f"meta.domain_args an object")
        return spec, dict(args)
    return None


def game_of(given: Mapping[str, Any], controllers: Sequence[tuple[str, Any]] = ()):
    """``(spec, base args)`` of a factory domain for this command, or None for capture the flag.

    ``--domain MODULE:FACTORY``: it, with the ``--domain-arg`` arguments. No
    ``--domain``: the first controller's stored factory and arguments, the
    ``--domain-arg`` ones on top.
    """
    domain = given.get("domain")
    args = parse_args(given.get("domain_arg"))
    if is_factory(domain):
        return stored_spec(domain), args
    if domain == CTF:
        return None
    stored = from_controllers(controllers)
    if stored is None:
        if args:
            from stratagem.runs.session import UsageError

            raise UsageError("--domain-arg needs --domain MODULE:FACTORY (or a controller file "
                             "that stores its domain factory)")
        return None
    return stored[0], stored[1] | args


def domain_doc(spec: str, args: Mapping[str, Any], **extra: Any) -> dict[str, Any]:
    """The ``[domain]`` table of config.toml for a factory domain."""
    return {"python": spec, "args": dict(args), **extra}


def is_doc(doc: Any) -> bool:
    """A stored ``[domain]`` table names a factory domain."""
    return isinstance(doc, dict) and isinstance(doc.get("python"), str)


def check_same(given: Mapping[str, Any], doc: Mapping[str, Any], where: str) -> None:
    """On resume: a given ``--domain`` / ``--domain-arg`` agrees with the stored ones."""
    from stratagem.runs.session import UsageError

    if given.get("domain") is not None and (
            not is_factory(given["domain"]) or stored_spec(given["domain"]) != doc["python"]):
        raise UsageError(f"{where}: --domain {given['domain']} is not the run's domain "
                         f"{doc['python']}; leave it out to use the stored one")
    args = parse_args(given.get("domain_arg"))
    if args and args != dict(doc.get("args") or {}):
        raise UsageError(f"{where}: --domain-arg {args} contradicts the run's stored "
                         f"{dict(doc.get('args') or {})}; leave it out to use the stored ones")


def save_controller(run, controller, spec: str, args: Mapping[str, Any], *, name: str,
                    opponent: str, domain, **meta: Any) -> None:
    """``controller.json`` with the factory that makes its domain (``meta.domain_spec``)."""
    from stratagem.controller_io import save_controller as save

    controller.meta.update(name=name, opponent=opponent, team_size=domain.n_agents,
                           horizon=domain.horizon, domain_spec=spec, domain_args=dict(args),
                           **meta)
    save(run.controller_path, controller)
