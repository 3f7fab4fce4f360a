"""Build the rollout kernels of a domain from the one template (DESIGN.md §5).

numba caches a compiled function on disk only when it is a module-level function
whose callees are module globals: a kernel made by a closure, or one that takes
jitted functions as arguments, is recompiled in every process (probed: 0.6-1 s
per kernel per process, every time). So the factory writes a copy of
``kernel_template.py`` whose import line names the domain's module into the
kernel cache directory, and imports it; numba then caches it like any module.

The copy's file name holds a hash of the template, the domain module's source
and the whole ``stratagem`` package, so editing any of them gives a fresh kernel
(numba alone would keep a stale kernel when only a callee changed).

The cache directory is ``$STRATAGEM_KERNEL_DIR``, else
``$XDG_CACHE_HOME/stratagem/kernels`` (``~/.cache/stratagem/kernels``).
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

_TEMPLATE = Path(__file__).with_name("kernel_template.py")
_PLACEHOLDER = "\nfrom DOMAIN_MODULE import"
_LOCK = threading.Lock()
_LOADED: dict[str, ModuleType] = {}


def kernel_dir() -> Path:
    """Where generated kernel modules (and numba's cache of them) live."""
    env = os.environ.get("STRATAGEM_KERNEL_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "stratagem" / "kernels"


def _package_digest() -> str:
    """A hash of every source file of the stratagem package."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


_DIGEST: str | None = None


def kernels_for(module_name: str) -> ModuleType:
    """The kernel module (``evaluate``, ``evaluate_stochastic``, ``trace``) of a domain."""
    global _DIGEST
    with _LOCK:
        if module_name in _LOADED:
            return _LOADED[module_name]
        if _DIGEST is None:
            _DIGEST = _package_digest()
        domain_mod = importlib.import_module(module_name)
        source = _TEMPLATE.read_text()
        if _PLACEHOLDER not in source:  # pragma: no cover - guards the template itself
            raise RuntimeError("kernel template lost its DOMAIN_MODULE import line")
        source = source.replace(_PLACEHOLDER, f"\nfrom {module_name} import", 1)
        h = hashlib.sha256(source.encode())
        h.update(_DIGEST.encode())
        domain_file = getattr(domain_mod, "__file__", None)
        if domain_file:
            h.update(Path(domain_file).read_bytes())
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
