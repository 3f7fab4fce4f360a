"""Build the rollout kernels of a domain from the one template (DESIGN.md §5).

numba caches a compiled function on disk only when it is a module-level function
whose callees are module globals: a kernel made by a closure, or one that takes
jitted functions as arguments, is recompiled in every process (probed: 0.6-1 s
per kernel per process, every time). So the factory writes a copy of
``kernel_template.py`` whose import line names the domain's module into the
kernel cache directory, and imports it; numba then caches it like any module.

The copy's file name holds a hash of the template, the engine's sources and
every module of the domain's package (the folder of the domain module), so
editing any of them gives a fresh kernel (numba alone would keep a stale kernel
when only a callee changed). A domain whose jitted functions live outside its
own folder should keep them there, or the hash will miss their edits.

The cache directory is ``$STRATAGEM_KERNEL_DIR``, else
``$XDG_CACHE_HOME/stratagem/kernels`` (``~/.cache/stratagem/kernels``).

The template's last part, ``regime_episodes`` (episodes that also follow the opponents'
hidden regimes: the measurements of detection and the informed team), is kept only for a
domain module that defines the three functions of ``REGIME_HOOKS``; for any other it is
cut, so its import line never names what the domain lacks.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import sys
import tempfile
import threading
from pathlib import Path
from types import ModuleType

from stratagem.errors import ConfigError
from stratagem.numba_cache import files_digest

_TEMPLATE = Path(__file__).with_name("kernel_template.py")
_PLACEHOLDER = "\nfrom DOMAIN_MODULE import"
_REGIMES = "\n# === regimes:"  # the template's optional last part (``regime_episodes``)
REGIME_HOOKS = ("regime_counts", "opponent_regime", "opponent_behaviour")
_LOCK = threading.Lock()
_LOADED: dict[str, ModuleType] = {}


def kernel_dir() -> Path:
    """Where generated kernel modules (and numba's cache of them) live."""
    env = os.environ.get("STRATAGEM_KERNEL_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "stratagem" / "kernels"


def _source_digest(domain_file: str | None) -> str:
    """A hash of what a kernel is compiled from: the engine and the domain's package."""
    engine = Path(__file__).resolve().parent
    files = sorted(engine.glob("*.py")) + [engine.parent / "domains" / "base.py"]
    if domain_file:
        files += sorted(Path(domain_file).resolve().parent.glob("*.py"))
    return files_digest(files)


def kernels_for(module_name: str) -> ModuleType:
    """The kernel module (``evaluate``, ``evaluate_stochastic``, ``trace``, ``count_reads``,
    and ``regime_episodes`` where the domain has regimes) of a domain."""
    with _LOCK:
        if module_name in _LOADED:
            return _LOADED[module_name]
        domain_mod = importlib.import_module(module_name)
        source = _TEMPLATE.read_text()
        if _PLACEHOLDER not in source or source.count(_REGIMES) != 1:  # pragma: no cover
            raise RuntimeError("kernel template lost its DOMAIN_MODULE import line or its "
                               "one regimes part")
        hooks = [name for name in REGIME_HOOKS if hasattr(domain_mod, name)]
        if hooks and len(hooks) < len(REGIME_HOOKS):
            raise ConfigError(f"domain module {module_name} defines {', '.join(hooks)} but "
                              f"not {', '.join(n for n in REGIME_HOOKS if n not in hooks)}: "
                              f"the regime loop needs all of {', '.join(REGIME_HOOKS)}")
        if not hooks:
            source = source[:source.index(_REGIMES)] + "\n"  # no regimes: no regime loop
        source = source.replace(_PLACEHOLDER, f"\nfrom {module_name} import")
        h = hashlib.sha256(source.encode())
        h.update(_source_digest(getattr(domain_mod, "__file__", None)).encode())
        safe = module_name.replace(".", "_")
        name = f"stratagem_kernel_{safe}_{h.hexdigest()[:16]}"
        directory = kernel_dir()
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / f"{name}.py"
        if not path.exists() or path.read_text() != source:
            fd, tmp = tempfile.mkstemp(dir=directory, suffix=".tmp")
            with os.fdopen(fd, "w") as f:
                f.write(source)
            os.replace(tmp, path)
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        _LOADED[module_name] = module
        return module
