"""The private options of numba and Ray that stratagem relies on, in one place.

- numba ``_nrt=False`` (``NJIT_NO_NRT``): compile a function without numba's
  reference-counted runtime, for domain functions that never allocate (the
  capture-the-flag simulator, ``stratagem.domains.ctf.sim``), so the kernel loop
  carries no refcount operations.
- Ray, for a local runtime bound to the loopback address only
  (``ray_loopback``, ``stratagem.engine.backends``): ``ray.init(_node_ip_address=...)``
  alone is not enough, since Ray turns 127.0.0.1 into the machine's reachable address
  (``resolve_ip_for_localhost``) and its servers then listen on every interface. On
  Linux Ray does that because ``ray_constants.ENABLE_RAY_CLUSTER`` is true; with it
  false (its environment variable ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, read when
  ``ray`` is imported, so both are set) the node's address is the loopback one and the
  GCS, the raylet, the agents and the workers listen on 127.0.0.1 only.

Both are private to their libraries and could go in any release;
``tests/test_compat.py`` fails loudly, naming the option, when one does.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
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


RAY_CLUSTER_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"  # ray_constants.ENABLE_RAY_CLUSTERS_ENV_VAR


@contextlib.contextmanager
def ray_loopback() -> Iterator[None]:
    """While a local Ray runtime starts: its node address is loopback, so every server of
    it (and of the workers it starts later, which inherit the raylet's environment)
    listens on 127.0.0.1 only. Both settings are put back afterwards."""
    from ray._private import ray_constants

    saved_env = os.environ.get(RAY_CLUSTER_ENV)
    saved = ray_constants.ENABLE_RAY_CLUSTER
    os.environ[RAY_CLUSTER_ENV] = "0"
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = saved
        if saved_env is None:
            os.environ.pop(RAY_CLUSTER_ENV, None)
        else:
            os.environ[RAY_CLUSTER_ENV] = saved_env


def ray_loopback_still_works() -> bool:
    """Whether Ray still has the switch ``ray_loopback`` sets, and still reads it where a
    node's address is chosen (for the test)."""
    import inspect

    from ray._private import ray_constants, services

    return (hasattr(ray_constants, "ENABLE_RAY_CLUSTER")
            and getattr(ray_constants, "ENABLE_RAY_CLUSTERS_ENV_VAR", None) == RAY_CLUSTER_ENV
            and "ray_constants.ENABLE_RAY_CLUSTER" in inspect.getsource(
                services.get_node_ip_address))


def ray_init_source_mentions(option: str) -> bool:
    """Whether ``ray.init`` still reads the private keyword ``option`` (for the test)."""
    import inspect

    import ray

    return f'kwargs.pop("{option}"' in inspect.getsource(ray.init)
