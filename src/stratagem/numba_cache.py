"""Stale numba caches of a package whose jitted functions call each other across files.

numba's on-disk cache (``cache=True``) keys a compiled function on its own source
file only: when a jitted function calls one defined in another file and only that
other file changes, the cached caller still holds the old callee, compiled in.
The engine's rollout kernels avoid this with a hash of their sources in their file
names (``engine/kernel.py``); a package whose own modules are cached (capture the
flag: ``sim.py`` calls ``sim_layout.py`` and ``sim_tactics.py``, ``measure.py`` calls
``sim.py``) calls ``drop_stale`` when it is imported instead.

``drop_stale`` keeps a hash of the package's sources in its ``__pycache__``; when
the sources differ from the hash, it removes numba's cache files there (``*.nbi``,
``*.nbc``) and writes the new hash, so the next call recompiles every function of
the package once. Where ``__pycache__`` cannot be written (a read-only install),
or numba caches elsewhere (``NUMBA_CACHE_DIR``), it does nothing.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

STAMP = "stratagem-numba-sources"  # file in __pycache__ holding the sources' hash


def files_digest(paths) -> str:
    """A hash of the files ``paths``, in order: each one's path and contents (also what the
    engine's kernel file names hold, ``engine/kernel.py``)."""
    h = hashlib.sha256()
    for path in paths:
        h.update(str(path).encode())
        h.update(Path(path).read_bytes())
    return h.hexdigest()


def sources_digest(package_dir: Path) -> str:
    """A hash of every ``.py`` file of ``package_dir``."""
    return files_digest(sorted(Path(package_dir).resolve().glob("*.py")))


def drop_stale(package_dir: Path | str) -> bool:
    """Remove the package's numba cache files if its sources changed; True if it did."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return False
    package_dir = Path(package_dir)
    pycache = package_dir / "__pycache__"
    digest = sources_digest(package_dir)
    stamp = pycache / STAMP
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    try:
        pycache.mkdir(exist_ok=True)
        for path in list(pycache.glob("*.nbi")) + list(pycache.glob("*.nbc")):
            path.unlink(missing_ok=True)
        fd, tmp = tempfile.mkstemp(dir=pycache, prefix=f".{STAMP}-")
        with os.fdopen(fd, "w") as f:
            f.write(digest)
        os.replace(tmp, stamp)
    except OSError:
        return False
    return True
