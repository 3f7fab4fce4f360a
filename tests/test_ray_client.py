"""``--address ray://HOST:PORT`` (docs/cli.md, "Ray"): a real local Ray head, a solve through its client port.

Starts ``ray start --head --block`` on 127.0.0.1 with free ports and one CPU in
its own session and temp dir, runs a small G-DICE solve through the Ray client
address, checks it gives the numbers of local threads, and stops exactly the
processes it started (the head's process group), never ``ray stop``.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import load_problem

ray = pytest.importorskip("ray", reason="the Ray extra is not installed (pip install 'stratagem[ray]')")

from stratagem import gdice  # noqa: E402
from stratagem.compat import RAY_CLUSTER_ENV  # noqa: E402
from stratagem.engine.backends import RayBackend  # noqa: E402
from stratagem.training import train  # noqa: E402

SRC = str(Path(__file__).resolve().parents[1] / "src")


def _free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def _ray_cli() -> list[str]:
    exe = Path(sys.executable).with_name("ray")
    return [str(exe)] if exe.exists() else [shutil.which("ray") or "ray"]


def test_the_ray_extra_installs_the_client_that_ray_addresses_need():
    import tomllib

    doc = tomllib.loads((Path(SRC).parent / "pyproject.toml").read_text())
    assert any(r.replace(" ", "").startswith("ray[client]")
               for r in doc["project"]["optional-dependencies"]["ray"])
    try:
        import grpc  # noqa: F401  (what ray:// connections need)
    except ImportError:
        pytest.fail("Ray is installed without its client extra: pip install 'stratagem[ray]'")


@pytest.fixture()
def ray_head():
    if ray.is_initialized():
        ray.shutdown()
    gcs, client, node_manager, object_manager, agent, agent_grpc, runtime_env, metrics = (
        _free_ports(8))
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Unix socket paths are limited
    # Ray's cluster switch off (as stratagem's own local runtime, compat.ray_loopback): with
    # it on, Ray turns 127.0.0.1 into the machine's address and every server of the head,
    # its client server too, listens beyond loopback
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", ""),
           "RAY_USAGE_STATS_ENABLED": "0", RAY_CLUSTER_ENV: "0"}
    log = open(Path(temp) / "head.log", "w")
    head = subprocess.Popen(
        [*_ray_cli(), "start", "--head", "--block", "--node-ip-address", "127.0.0.1",
         "--port", str(gcs), "--ray-client-server-port", str(client), "--num-cpus", "1",
         "--node-manager-port", str(node_manager), "--object-manager-port", str(object_manager),
         "--dashboard-agent-listen-port", str(agent), "--dashboard-agent-grpc-port",
         str(agent_grpc), "--runtime-env-agent-port", str(runtime_env),
         "--metrics-export-port", str(metrics), "--include-dashboard", "false",
         "--disable-usage-stats", "--temp-dir", temp],
        env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while True:  # wait until the client server accepts connections
            if head.poll() is not None:
                pytest.fail(f"ray start exited {head.returncode}: "
                            f"{(Path(temp) / 'head.log').read_text()[-2000:]}")
            try:
                socket.create_connection(("127.0.0.1", client), timeout=1).close()
                break
            except OSError:
                if time.monotonic() > deadline:
                    pytest.fail("the Ray head did not open its client port in 120 s")
                time.sleep(0.5)
        yield f"ray://127.0.0.1:{client}", Path(temp), head.pid
    finally:
        if ray.is_initialized():
            ray.shutdown()
        with contextlib_suppress():
            os.killpg(head.pid, signal.SIGTERM)  # the head's own session: what we started
        try:  # Ray's head takes half a minute to stop on SIGTERM; its temp dir is ours
            head.wait(timeout=5)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
            head.wait(timeout=30)
        log.close()
        keep = os.environ.get("STRATAGEM_KEEP_RAY_LOGS")
        if keep:
            shutil.copytree(temp, Path(keep) / Path(temp).name, ignore_dangling_symlinks=True,
                            ignore=shutil.ignore_patterns("*.sock", "sockets"), dirs_exist_ok=True)
        shutil.rmtree(temp, ignore_errors=True)


class contextlib_suppress:
    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        return exc_type is not None and issubclass(exc_type, ProcessLookupError)


def _server_logs(temp: Path) -> str:
    """The tails of the head's client-server logs (the proxy's and each client's own)."""
    out = []
    for f in sorted(temp.glob("session_*/logs/ray_client_server*.err")):
        out.append(f"--- {f.name}\n{f.read_text(errors='replace')[-1500:]}")
    return "\n".join(out) or "(no client-server logs)"


def _connect(address: str, temp: Path) -> RayBackend:
    """A Ray client backend; one retry when the head fails to start this client's server.

    Ray's client proxy starts a server process per client and, under load, loses about
    one start in ten (``proxier.start_specific_server``: the new process is already a
    zombie when it reads its command line, "Initialization failure from server"). That is
    the head's, not stratagem's, so the connection is tried once more (the next client
    gets a new server) and the first failure is reported as a warning with the logs."""
    import warnings

    try:
        return RayBackend(address=address)
    except ConnectionError as exc:  # ConnectionAbortedError from the client's Init
        if ray.is_initialized():
            ray.shutdown()
        warnings.warn(f"the Ray head failed to start a client server, retrying once: "
                      f"{str(exc)[-300:]}\n{_server_logs(temp)}", stacklevel=2)
    try:
        return RayBackend(address=address)
    except ConnectionError as exc:
        pytest.fail(f"the Ray head failed to start a client server twice: {exc}\n"
                    f"{_server_logs(temp)}")


@pytest.mark.slow
@pytest.mark.ray
def test_a_solve_through_a_ray_client_address_gives_the_local_numbers(ray_head):
    from conftest import listening_addresses, not_loopback

    address, temp, head_pid = ray_head
    model = load_problem("dectiger", 0.9)
    domain = model.to_domain(horizon=20)
    config = gdice.GDiceConfig(n_nodes=2, iterations=2, n_samples=8, n_elites=2,
                               n_episodes=20, final_episodes=50, seed=3)
    backend = _connect(address, temp)
    try:
        assert ray.util.client.ray.is_connected(), "not a Ray client connection"
        remote = train(domain, config, backend=backend)
        # every server of the head (GCS, raylet, agents, the client proxy and this client's
        # own server, the workers) listens on 127.0.0.1 only
        found = listening_addresses(head_pid)
        assert len(found) >= 5, found
        assert not not_loopback(found), f"the Ray head listens beyond loopback: " \
                                        f"{not_loopback(found)}"
        from test_validation import row_phrase

        assert all(a.startswith(row_phrase("ray-client-loopback") + ":") for a in found), found
    finally:
        backend.shutdown()
    local = train(domain, config)
    np.testing.assert_array_equal(remote.controller.action, local.controller.action)
    np.testing.assert_array_equal(remote.controller.next, local.controller.next)
    assert remote.value == local.value
