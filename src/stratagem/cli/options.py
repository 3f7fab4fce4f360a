"""Command-line options generated from the run layer's spec dataclasses.

``add_spec(parser, SpecClass)`` adds one option per field of the spec (and per
G-DICE field it takes, from ``GDiceConfig``): the flag from ``option_label``,
the help from the field's doc with its default, the check from ``PARSERS``.
Every option defaults to None, so ``given`` returns exactly what the user
typed; the run layer fills in the defaults (new run) or the stored settings
(``--resume``). Adding a setting to a command is adding a field to its spec.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable
from dataclasses import MISSING, Field, fields
from typing import Any

from stratagem.runs.checks import CHECKS
from stratagem.runs.specs import field_docs, nested, nested_fields, option_label


def _number(kind: type, check: str) -> Callable[[str], Any]:
    """Text to ``kind``, then the check ``check`` of ``stratagem.runs.checks`` (the same one
    ``--resume`` applies to the stored settings)."""
    noun = "an integer" if kind is int else "a number"

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {noun}, got {text!r}") from None
        try:
            return CHECKS[check](value, shown=text if kind is float else None)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return parse


def _names(text: str) -> list[str]:
    return [n.strip() for n in text.split(",")]


def _domain_arg(text: str) -> str:
    from stratagem.runs.pydomain import parse_args

    try:
        parse_args([text])  # its value too: nan, inf and 1e400 are refused here
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--domain-arg ")) from None
    return text


def _variant(text: str) -> str:
    from stratagem.runs.pydomain import parse_variant

    try:
        parse_variant(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _update(text: str) -> str:
    try:
        return CHECKS["update"](text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


_INTEGERS = ("positive_int", "nonneg_int", "count2", "seed")

# the checks a spec field names in its ``parse``: the value checks of stratagem.runs.checks
# (numbers), and the text-only ones
PARSERS: dict[str, Callable[[str], Any]] = {
    **{name: _number(int if name in _INTEGERS else float, name) for name in CHECKS
       if name != "update"},
    "names": _names,
    "domain_arg": _domain_arg,
    "variant": _variant,
    "update": _update,
}


def _help(doc: str, default: Any, flag: str) -> str:
    if (default is None or default == [] or flag.startswith("--no-") or default is False
            or "required" in doc or "(default" in doc):
        return doc
    shown = f"{default:g}" if isinstance(default, float) else str(default)
    return f"{doc} (default {shown})"


def _add(group, f: Field, doc: str, default: Any, parse: str | None = None,
         metavar: str | None = None) -> None:
    meta = f.metadata
    parse = meta.get("parse") or parse
    metavar = meta.get("metavar") or metavar
    kwargs: dict[str, Any] = {"default": None}
    if meta.get("positional"):
        kwargs.update(metavar=metavar, help=doc)
        if meta.get("nargs"):
            kwargs["nargs"] = meta["nargs"]
        if meta.get("nargs") in ("*", "+"):
            kwargs.pop("default")
        group.add_argument(f.name, **kwargs)
        return
    flag = option_label(f)
    if f.type in ("bool", bool):
        kwargs.update(action="store_const", const=not default, dest=f.name, help=doc)
        group.add_argument(flag, **kwargs)
        return
    kwargs.update(dest=f.name, help=_help(doc, default, flag), metavar=metavar)
    if parse:
        kwargs["type"] = PARSERS[parse]
    if meta.get("choices"):
        kwargs["choices"] = meta["choices"]
        kwargs.pop("metavar")
    if meta.get("nargs"):
        kwargs["nargs"] = meta["nargs"]
    if meta.get("repeat"):
        kwargs["action"] = "append"
    if meta.get("required"):
        kwargs["required"] = True
    group.add_argument(flag, **kwargs)


def add_spec(parser: argparse.ArgumentParser, cls: type, *, exclude: Iterable[str] = (),
             gdice_help: dict[str, str] | None = None) -> None:
    """One option per command-line field of ``cls`` (and its G-DICE fields), in groups."""
    exclude = set(exclude)
    groups: dict[str | None, Any] = {None: parser}

    def group(name: str | None):
        if name not in groups:
            groups[name] = parser.add_argument_group(name)
        return groups[name]

    docs = field_docs(cls)
    own = [f for f in fields(cls) if f.metadata.get("cli", True) and f.name not in exclude]
    for f in [f for f in own if f.metadata.get("positional")]:
        _add(parser, f, docs[f.name], None)
    nests = {nest.attr: nest for nest, _ in nested(cls)}
    for g in nested_fields(cls):
        if g.name in exclude:
            continue
        nest, name = nests[g.metadata["nested"]], g.metadata["field"]
        doc = field_docs(nest.cls)[name]
        if nest.attr == "gdice":
            doc = (gdice_help or {}).get(name, doc)
        if g.type in ("bool", bool) and g.default is True:  # the comment says what it does
            doc = f"{doc}; on by default, this flag switches it off"
        _add(group(nest.group), g, doc, g.default)
    for f in [f for f in own if not f.metadata.get("positional")]:
        default = f.default if f.default is not MISSING else None
        _add(group(f.metadata.get("group")), f, docs[f.name], default)


def given(args: argparse.Namespace, cls: type) -> dict[str, Any]:
    """The settings of ``cls`` (and its G-DICE fields) the command line gave; None: not given."""
    names = [f.name for f in fields(cls)] + [f.name for f in nested_fields(cls)]
    return {k: getattr(args, k) for k in names if hasattr(args, k)}


def check_utf8(given: dict[str, Any], cls: type) -> None:
    """Every name given is UTF-8 text: a file name with a stray byte (``\\xff``)
    cannot be stored in config.toml or result.json, nor printed; refuse it before any work."""
    from stratagem.errors import show_path
    from stratagem.runs.session import UsageError

    by_name = {f.name: f for f in fields(cls)}
    for key, value in given.items():
        values = value if isinstance(value, list | tuple) else [value]
        for v in values:
            if not isinstance(v, str):
                continue
            try:
                v.encode("utf-8")
            except UnicodeEncodeError:
                label = _label(key, by_name.get(key))
                try:
                    shown = show_path(v)
                except UnicodeError:
                    shown = v.encode("utf-8", "backslashreplace").decode("utf-8")
                raise UsageError(f"argument {label}: '{shown}' is not UTF-8 text (a byte the "
                                 f"file system name holds cannot be decoded); stratagem stores "
                                 f"the names it is given in UTF-8 files (config.toml, "
                                 f"result.json): use a UTF-8 name") from None


def check_not_empty(given: dict[str, Any], cls: type) -> None:
    """No name or value given is empty text: ``--out ''`` would write into the current
    directory, ``--config ''`` read it as a file; refuse before any work."""
    from stratagem.runs.session import UsageError

    by_name = {f.name: f for f in fields(cls)}
    for key, value in given.items():
        values = value if isinstance(value, list | tuple) else [value]
        if any(isinstance(v, str) and not v.strip() for v in values):
            raise UsageError(f"argument {_label(key, by_name.get(key))}: an empty value "
                             f"({value!r}); give a name")


def _label(key: str, f: Field | None) -> str:
    """How a message names the option of field ``key``: ``--out``, or ``FILE`` if positional."""
    if f is not None and f.metadata.get("positional"):
        return f.metadata.get("metavar") or key.upper()
    return option_label(f) if f is not None else f"--{key.replace('_', '-')}"


def add_output_options(p: argparse.ArgumentParser, quiet: bool = True) -> None:
    """``--json`` (one JSON object on stdout, nothing else) and ``--quiet``."""
    p.add_argument("--json", action="store_true",
                   help="print exactly one JSON object on stdout"
                   + (" (implies --quiet)" if quiet else ""))
    if quiet:
        p.add_argument("--quiet", action="store_true", help="no progress display")
