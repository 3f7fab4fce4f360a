"""The private numba and Ray options of ``stratagem.compat`` still exist (a release that
drops one fails here, by name, instead of somewhere deep in a run)."""

from __future__ import annotations

import pytest

from stratagem import compat


def test_numba_still_takes_nrt_false():
    try:
        f = compat.njit_no_nrt(cache=False)(lambda x: x + 1)
        assert f(1) == 2
    except KeyError as exc:  # numba: "Unrecognized options: {...}"
        pytest.fail(f"numba no longer accepts the private option _nrt of compat.NJIT_NO_NRT "
                    f"(used by stratagem.domains.ctf.sim): {exc}")
    assert f.targetoptions.get("_nrt") is False, f.targetoptions


def test_ray_init_still_reads_node_ip_address():
    pytest.importorskip("ray")
    for option in compat.ray_local_init_options():
        assert compat.ray_init_source_mentions(option), (
            f"ray.init no longer reads the private keyword {option} of "
            f"compat.ray_local_init_options (used by stratagem.engine.backends for a "
            f"loopback-only local runtime)")


def test_ray_still_has_the_switch_of_a_loopback_runtime():
    pytest.importorskip("ray", reason="the Ray extra is not installed (pip install 'stratagem[ray]')")
    assert compat.ray_loopback_still_works(), (
        "Ray no longer has ray_constants.ENABLE_RAY_CLUSTER (env "
        f"{compat.RAY_CLUSTER_ENV}) or no longer reads it in services.get_node_ip_address: "
        "compat.ray_loopback (a local runtime on 127.0.0.1 only) needs another way")
