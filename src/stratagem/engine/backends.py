"""Where simulations run: local numba threads (default) or a Ray cluster.

Both backends run the same numba kernel, and every episode's random stream is
indexed by its *global* (seed, iteration, sample, episode), so the same seed
gives bit-identical returns on both, whatever the chunking.

The Ray backend splits a batch of samples into chunks; each Ray task evaluates
one whole chunk with the kernel (on the worker, the kernel is built from the
domain's module and loaded from the on-disk cache). A task whose worker dies is
retried by Ray (``max_retries``); since a chunk's result depends only on its
inputs, a retried run gives the same numbers.

Point it at an existing cluster with ``RayBackend(address="ray://head:10001")``
or ``--backend ray --address auto`` (inside a cluster node); without an address
a local runtime is started (``num_cpus`` CPUs, no dashboard, loopback only).
"""

from __future__ import annotations

import os
import sys

import numpy as np

from stratagem.compat import ray_local_init_options, ray_loopback
from stratagem.controller import SampleBatch
from stratagem.engine.domain import Domain
from stratagem.engine.simulate import SimResult, simulate_local
from stratagem.errors import ConfigError

# Test hook: if this names a file that does not exist, the first chunk task to
# see it creates it and kills its own worker process (a lost worker mid-run).
KILL_ONCE_ENV = "STRATAGEM_TEST_KILL_WORKER_ONCE"


# The driver's extra import folders, for a Ray worker's setup hook to append.
WORKER_PATH_ENV = "STRATAGEM_RAY_WORKER_PATH"


def _extend_worker_path() -> None:
    """Ray worker setup hook: append the driver's extra import folders, in its order."""
    for folder in os.environ.get(WORKER_PATH_ENV, "").split(os.pathsep):
        if folder and folder not in sys.path:
            sys.path.append(folder)


class LocalBackend:
    """Run in this process on numba's thread pool."""

    name = "local"

    def simulate(self, domain: Domain, batch: SampleBatch, n_episodes: int, seed: int,
                 iteration: int, crn: bool) -> SimResult:
        """Evaluate the whole batch here."""
        return simulate_local(domain, batch, n_episodes, seed, iteration, crn)


def _chunk_task(domain, action, nxt, start, n_episodes, seed, iteration, crn, offset):
    marker = os.environ.get(KILL_ONCE_ENV)
    if marker and not os.path.exists(marker):
        with open(marker, "w") as f:
            f.write(str(os.getpid()))
        os._exit(1)  # simulate a worker process lost mid-run
    res = simulate_local(domain, SampleBatch(action, nxt, start), n_episodes, seed, iteration,
                         crn, offset=offset)
    return res.returns, res.lengths


class RayBackend:
    """Evaluate chunks of samples as Ray tasks (``pip install 'stratagem[ray]'``)."""

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None,
                 chunks: int | None = None, max_retries: int = 3):
        try:
            import ray
        except ImportError:  # pragma: no cover - depends on the extra
            raise ConfigError(
                "the Ray backend needs Ray: pip install 'stratagem[ray]'"
            ) from None
        self._ray = ray
        if not ray.is_initialized():
            kwargs = dict(include_dashboard=False, log_to_driver=False,
                          configure_logging=False)
            if address:
                ray.init(address=address, **kwargs)
            else:
                env = {"env_vars": {k: v for k, v in os.environ.items()
                                    if k in (KILL_ONCE_ENV, "STRATAGEM_KERNEL_DIR",
                                             "NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}}
                # this process's import path, so tasks find modules put on sys.path at run
                # time (a python domain's file loaded by --domain FILE.py:FACTORY, tests).
                # Appended by the workers' setup hook, after their own path: as PYTHONPATH
                # these folders would come before the standard library, and a json.py
                # beside the user's simulator would break every worker at start.
                env["env_vars"][WORKER_PATH_ENV] = os.pathsep.join(
                    p for p in sys.path if p and os.path.isdir(p)
                    and not p.startswith((sys.prefix, sys.base_prefix)))
                env["worker_process_setup_hook"] = f"{__name__}.{_extend_worker_path.__name__}"
                with ray_loopback():
                    ray.init(num_cpus=num_cpus or os.cpu_count(), runtime_env=env,
                             **ray_local_init_options(), **kwargs)
        self._cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.chunks = chunks or self._cpus
        self._task = ray.remote(max_retries=max_retries, retry_exceptions=False)(_chunk_task)
        self._max_retries = max_retries

    def simulate(self, domain: Domain, batch: SampleBatch, n_episodes: int, seed: int,
                 iteration: int, crn: bool) -> SimResult:
        """Split the batch into chunks, evaluate them as tasks, put the pieces back."""
        ray = self._ray
        n = len(batch)
        bounds = np.linspace(0, n, min(self.chunks, n) + 1).astype(int)
        domain_ref = ray.put(domain)
        refs = [
            self._task.remote(domain_ref, batch.action[lo:hi], batch.next[lo:hi],
                              batch.start[lo:hi], n_episodes, seed, iteration, crn, int(lo))
            for lo, hi in zip(bounds[:-1], bounds[1:], strict=True) if hi > lo
        ]
        parts = ray.get(refs)
        return SimResult(np.concatenate([p[0] for p in parts]),
                         np.concatenate([p[1] for p in parts]))

    def run_tasks(self, fn, args: list[tuple]) -> list:
        """``fn(*a)`` for every ``a`` of ``args`` as Ray tasks (retried like chunks), in order."""
        task = self._ray.remote(max_retries=self._max_retries, retry_exceptions=False)(fn)
        return self._ray.get([task.remote(*a) for a in args])

    def shutdown(self) -> None:
        """Stop the local Ray runtime started by this backend."""
        self._ray.shutdown()


def make_backend(name: str = "local", address: str | None = None, **kwargs):
    """``local`` or ``ray`` (``stratagem.runs.session`` adds ``pool``, the worker processes of
    Python domains, which live above the engine in ``stratagem.domains.python_pool``)."""
    if name in (None, "local"):
        return None  # simulate() runs locally when no backend is given
    if name == "ray":
        return RayBackend(address=address, **kwargs)
    if name == "pool":
        raise ConfigError("make_backend builds 'local' and 'ray'; the worker processes of a "
                          "Python domain are stratagem.domains.python_pool.PythonPool(workers=N)")
    raise ConfigError(f"unknown backend {name!r}: expected 'local' or 'ray'")
