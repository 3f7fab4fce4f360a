"""The Ray backend gives the numbers of local threads, and survives a lost worker."""

from __future__ import annotations

import os

import numpy as np
import pytest

from conftest import load_problem, ray_turn

ray = pytest.importorskip("ray", reason="the Ray extra is not installed (pip install 'stratagem[ray]')")

from stratagem import gdice  # noqa: E402
from stratagem.engine import simulate  # noqa: E402
from stratagem.engine.backends import KILL_ONCE_ENV, RayBackend, make_backend  # noqa: E402
from stratagem.errors import ConfigError  # noqa: E402
from stratagem.training import train  # noqa: E402

pytestmark = pytest.mark.ray  # one Ray cluster at a time on this machine (conftest.ray_turn)


@pytest.fixture(scope="module")
def backend(tmp_path_factory):
    with ray_turn():  # the module's cluster lives across its tests
        marker = tmp_path_factory.mktemp("ray") / "killed-once"
        os.environ[KILL_ONCE_ENV] = str(marker)  # the first task kills its worker (see below)
        b = RayBackend(num_cpus=2, chunks=3)
        yield b, marker
        os.environ.pop(KILL_ONCE_ENV, None)
        b.shutdown()


@pytest.mark.slow  # over a second (docs/testing.md)
def test_same_seed_same_numbers_as_local_threads_and_a_lost_worker_is_retried(backend):
    b, marker = backend
    model = load_problem("dectiger", 0.9)
    domain = model.to_domain(horizon=30)
    config = gdice.GDiceConfig(n_nodes=2, iterations=3, n_samples=12, n_elites=3,
                               n_episodes=40, final_episodes=100, seed=4)
    remote = train(domain, config, backend=b)
    # the first chunk task killed its own worker process mid-run; Ray retried it
    assert marker.exists()
    assert int(marker.read_text()) != os.getpid()
    local = train(domain, config)
    np.testing.assert_array_equal(remote.controller.action, local.controller.action)
    np.testing.assert_array_equal(remote.controller.next, local.controller.next)
    assert remote.value == local.value
    batch = gdice.ask(remote.state, config)
    np.testing.assert_array_equal(simulate(domain, batch, 30, seed=2, backend=b).returns,
                                  simulate(domain, batch, 30, seed=2).returns)


@pytest.mark.slow  # over a second (docs/testing.md)
def test_unknown_backend_is_refused():
    with pytest.raises(ConfigError, match="unknown backend"):
        make_backend("mpi")


def _negate(x):
    return -x


@pytest.mark.skipif(not os.path.isdir("/proc/net"), reason="reads sockets from /proc (Linux)")
def test_the_local_runtime_listens_on_loopback_only(backend):
    """Every server of the runtime ``RayBackend`` starts (the GCS, the raylet, its agents,
    the workers, this driver's own) accepts connections on 127.0.0.1 only."""
    from conftest import listening_addresses, not_loopback

    b, _ = backend
    assert b.run_tasks(_negate, [(1,), (2,)]) == [-1, -2]  # workers started
    found = listening_addresses(os.getpid())
    assert len(found) >= 4, found  # the GCS, the raylet's two, a worker's: we see them
    assert not not_loopback(found), f"Ray listens beyond loopback: {not_loopback(found)}"
    from test_validation import row_phrase

    assert all(a.startswith(row_phrase("ray-loopback") + ":") for a in found), found
