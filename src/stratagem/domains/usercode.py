"""The user's code, imported and called in isolation: the one loader of ``--domain`` specs.

A spec is ``"module:attr"`` (an importable module) or ``"path/file.py:attr"``.
A file is loaded from that path under a name of its own (``stratagem_user_*``),
never by its stem, so a file called ``json.py``, ``numpy.py`` or
``stratagem.py`` is the file given, not the installed module of that name; its
folder is appended to ``sys.path`` (after every installed package) so that it
can import the files beside it.

Whatever the user's code does wrong is reported as the user's (``UserCodeError``,
exit 2 on the command line, naming the file and line): a file that is not
UTF-8 text, a syntax error, an exception raised while the module is imported or
the factory called, and ``sys.exit()`` from either.
"""

from __future__ import annotations

import hashlib
import importlib
import sys
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import Any

from stratagem.errors import ConfigError

MAX_SOURCE_BYTES = 16 * 2**20  # a simulator's source file larger than this is refused
PREFIX = "stratagem_user_"  # module names of files loaded by path

_FILES: dict[str, tuple[str, ModuleType]] = {}  # resolved path -> (sha256, its module)


class UserCodeError(ConfigError):
    """The user's module or factory failed: names the spec, the file and the line."""


def split_spec(spec: str) -> tuple[str, str]:
    """``(module or file, attribute)`` of ``"WHERE:ATTR"``, or a clear error."""
    where, sep, attr = spec.rpartition(":") if isinstance(spec, str) else ("", "", "")
    if not sep or not where or not attr or not attr.replace(".", "_").isidentifier():
        raise ConfigError(f"--domain {spec}: expected MODULE:FACTORY, e.g. "
                          "'examples/mpe_tag.py:make_domain' or 'mypkg.sim:make_domain'")
    return where, attr


def is_file_spec(spec: str) -> bool:
    """The spec names a ``.py`` file (not an importable module)."""
    return spec.rpartition(":")[0].endswith(".py")


def stored_spec(spec: str) -> str:
    """The spec as a run stores it: a ``.py`` file by its absolute path."""
    where, attr = split_spec(spec)
    return f"{Path(where).resolve()}:{attr}" if where.endswith(".py") else spec


def file_sha256(spec: str) -> str | None:
    """The content hash of a file spec's source (None: a module spec)."""
    if not is_file_spec(spec):
        return None
    return hashlib.sha256(_read(Path(split_spec(spec)[0]).resolve(), spec)).hexdigest()


def load_attr(spec: str) -> Any:
    """The object ``ATTR`` of ``"WHERE:ATTR"`` (a dotted ATTR walks into the module)."""
    where, attr = split_spec(spec)
    module = import_file(where, spec) if where.endswith(".py") else _import_module(where, spec)
    obj: Any = module
    for part in attr.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            public = sorted(n for n in dir(module)
                            if not n.startswith("_") and callable(getattr(module, n)))
            raise ConfigError(f"--domain {spec}: module {_shown(module)!r} has no {attr!r} "
                              f"(callables there: {public[:8]})")
    return obj


def import_file(where: str, spec: str) -> ModuleType:
    """The module of the file ``where``, loaded from its bytes (again only if they changed)."""
    path = Path(where).resolve()
    if not path.is_file():
        raise ConfigError(f"--domain {spec}: no file {where}")
    source = _read(path, spec)
    digest = hashlib.sha256(source).hexdigest()
    cached = _FILES.get(str(path))
    if cached is not None and cached[0] == digest:
        return cached[1]
    try:
        text = source.decode("utf-8")
    except UnicodeDecodeError as err:
        line = source[: err.start].count(b"\n") + 1
        raise UserCodeError(f"{path}:{line}: --domain {spec}: the file is not UTF-8 text "
                            f"(byte 0x{source[err.start]:02x} at offset {err.start})") from None
    try:
        code = compile(text, str(path), "exec", dont_inherit=True)
    except SyntaxError as err:
        raise UserCodeError(f"{path}:{err.lineno}: --domain {spec}: syntax error: "
                            f"{err.msg}") from None
    name = f"{PREFIX}{digest[:12]}_{path.stem if path.stem.isidentifier() else 'file'}"
    module = ModuleType(name)
    module.__file__ = str(path)
    folder = str(path.parent)
    if folder not in sys.path:
        sys.path.append(folder)  # after the installed packages: its neighbours, never a shadow
    sys.modules[name] = module  # classes defined there name their module (pickle, dataclasses)
    try:
        with user_code(f"--domain {spec}: importing {path.name}", str(path)):
            exec(code, module.__dict__)  # noqa: S102 - the user's own simulator, as `import` would
    except BaseException:
        sys.modules.pop(name, None)
        raise
    _FILES[str(path)] = (digest, module)
    return module


def spec_of(obj: Any) -> str | None:
    """``"WHERE:QUALNAME"`` that ``load_attr`` turns back into ``obj`` (None: none does)."""
    module, qualname = getattr(obj, "__module__", None), getattr(obj, "__qualname__", "")
    if not module or not qualname or "<" in qualname or module == "__main__":
        return None
    if module.startswith(PREFIX):
        path = next((p for p, (_, m) in _FILES.items() if m.__name__ == module), None)
        return None if path is None else f"{path}:{qualname}"
    return f"{module}:{qualname}"


def call(factory: Callable, kwargs: dict[str, Any], what: str, where: str | None = None) -> Any:
    """``factory(**kwargs)`` with its failures reported as the user's (``what`` names it)."""
    with user_code(what, where or getattr(getattr(factory, "__code__", None), "co_filename",
                                          None)):
        return factory(**kwargs)


@contextmanager
def user_code(what: str, filename: str | None) -> Iterator[None]:
    """Run the user's code: an exception or ``sys.exit`` inside becomes a ``UserCodeError``
    naming the line of ``filename`` it came from (this package's own errors pass as they are)."""
    from stratagem.errors import StratagemError

    try:
        yield
    except (StratagemError, KeyboardInterrupt):
        raise
    except SystemExit as err:
        raise UserCodeError(f"{_where(err, filename)}{what}: called sys.exit({err.code!r}); "
                            f"a domain factory must return a Domain or raise") from None
    except SyntaxError as err:  # in a module it imports
        raise UserCodeError(f"{err.filename}:{err.lineno}: {what}: syntax error: "
                            f"{err.msg}") from None
    except Exception as err:
        raise UserCodeError(f"{_where(err, filename)}{what}: raised {type(err).__name__}: "
                            f"{err}") from err


def _where(err: BaseException, filename: str | None) -> str:
    """``FILE:LINE: `` of the innermost frame in ``filename`` (else in any file not ours)."""
    frames = traceback.extract_tb(err.__traceback__)
    mine = [f for f in frames if filename is not None and f.filename == filename]
    if not mine:
        here = str(Path(__file__).resolve().parents[1])
        mine = [f for f in frames if not f.filename.startswith(("<", here))]
    return f"{mine[-1].filename}:{mine[-1].lineno}: " if mine else ""


def _import_module(where: str, spec: str) -> ModuleType:
    if where in sys.modules:
        return sys.modules[where]
    try:
        with user_code(f"--domain {spec}: importing {where}", None):
            return importlib.import_module(where)
    except UserCodeError as err:
        cause = err.__cause__
        if isinstance(cause, ModuleNotFoundError) and cause.name and where.startswith(cause.name):
            raise ConfigError(f"--domain {spec}: cannot import {where!r} ({cause}); give an "
                              f"importable module or a path ending in .py") from None
        raise


def _read(path: Path, spec: str) -> bytes:
    with open(path, "rb") as handle:
        source = handle.read(MAX_SOURCE_BYTES + 1)
    if len(source) > MAX_SOURCE_BYTES:
        raise ConfigError(f"{path}: --domain {spec}: the file is larger than "
                          f"{MAX_SOURCE_BYTES // 2**20} MiB; not a simulator's source")
    return source


def _shown(module: ModuleType) -> str:
    return getattr(module, "__file__", None) if module.__name__.startswith(PREFIX) else \
        module.__name__
