"""The private options of numba and Ray that stratagem relies on, in one place.

- numba ``_nrt=False`` (``NJIT_NO_NRT``): compile a function without numba's
  reference-counted runtime, for domain functions that never allocate (the
  capture-the-flag simulator, ``stratagem.domains.ctf.sim``), so the kernel loop
  carries no refcount operations.
- Ray ``ray.init(_node_ip_address=...)`` (``ray_local_init_options``): bind a
  local runtime to the loopback address only (``stratagem.engine.backends``).

Both are private to their libraries and could go in any release;
``tests/test_compat.py`` fails loudly, naming the option, when one does.
"""

from __future__ import annotations

from typing import Any

NJIT_NO_NRT: dict[str, Any] = {"_nrt": False}  # numba.njit(**NJIT_NO_NRT): no refcounting
LOOPBACK = "127.0.0.1"


def njit_no_nrt(**options: Any):
    """``numba.njit`` without the reference-counted runtime (plus ``options``)."""
    from numba import njit

    return njit(**NJIT_NO_NRT, **options)


def ray_local_init_options() -> dict[str, Any]:
    """The private ``ray.init`` options of a loopback-only local runtime."""
    return {"_node_ip_address": LOOPBACK}


def ray_init_source_mentions(option: str) -> bool:
    """Whether ``ray.init`` still reads the private keyword ``option`` (for the test)."""
    import inspect

    import ray

    return f'kwargs.pop("{option}"' in inspect.getsource(ray.init)
