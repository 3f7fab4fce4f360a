"""The vector form of one node's sweep step (``engine.simd``) gives the scalar form's numbers
to the bit, on two and four states: random weights, signed zeros, nodes without edges."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from stratagem.engine.simd import node_step2, node_step4


@njit(cache=False, error_model="numpy")
def scalar_step(s, v, src, dst, lo, hi, wo, dof, tr, rr, r, gamma):
    """The step as ``engine.exact`` wrote it one state at a time (the reference)."""
    u = np.empty(s)
    for s2 in range(s):
        acc = 0.0
        for e in range(lo, hi):
            acc += wo[e * s + s2] * v[src + dof[e] + s2]
        u[s2] = acc
    for s1 in range(s):
        acc = 0.0
        for s2 in range(s):
            acc += tr[(r * s + s2) * s + s1] * u[s2]
        v[dst + r * s + s1] = rr[r * s + s1] + gamma * acc


@njit(cache=False, error_model="numpy")
def vector_step2(v, src, dst, lo, hi, wo, dof, tr, rr, r, gamma):
    node_step2(v, src, dst, lo, hi, wo, dof, tr, rr, r, gamma)


@njit(cache=False, error_model="numpy")
def vector_step4(v, src, dst, lo, hi, wo, dof, tr, rr, r, gamma):
    node_step4(v, src, dst, lo, hi, wo, dof, tr, rr, r, gamma)


def with_zeros(rng, x):
    """x with some entries +0.0 or -0.0 (products of zeros and the sign rules)."""
    x = x.copy()
    x[rng.random(x.shape) < 0.2] = 0.0
    x[rng.random(x.shape) < 0.2] = -0.0
    return x


@pytest.mark.parametrize("s, step", [(2, vector_step2), (4, vector_step4)])
def test_the_vector_step_is_the_scalar_step_to_the_bit(s, step):
    rng = np.random.default_rng(s)
    nodes, edges = 7, 23
    for trial in range(200):
        wo = with_zeros(rng, rng.random(edges * s))
        dof = (rng.integers(0, nodes, edges) * s).astype(np.uintp)
        tr = with_zeros(rng, rng.random(nodes * s * s))
        rr = with_zeros(rng, rng.normal(0, 10.0 ** rng.uniform(-3, 3), nodes * s))
        gamma = float(rng.choice([0.0, 0.9, 1.0, rng.random()]))
        n = nodes * s
        v0 = with_zeros(rng, rng.normal(0, 50, 2 * n))
        src = int(rng.choice([0, n]))
        r = int(rng.integers(nodes))
        lo = int(rng.integers(edges))
        hi = lo + int(rng.integers(0, min(6, edges - lo) + 1))  # 0 to 5 edges
        want, got = v0.copy(), v0.copy()
        scalar_step(s, want, src, n - src, lo, hi, wo, dof, tr, rr, r, gamma)
        step(got, src, n - src, lo, hi, wo, dof, tr, rr, r, gamma)
        assert np.array_equal(got.view(np.int64), want.view(np.int64)), trial


def test_the_engine_cache_is_stamped_with_the_engine_sources():
    """exact's cached kernels hold simd's code: they go when any engine file changes."""
    import os
    from pathlib import Path

    from stratagem.engine import exact
    from stratagem.numba_cache import STAMP, sources_digest

    engine = Path(exact.__file__).parent
    if os.environ.get("NUMBA_CACHE_DIR") or not os.access(engine / "__pycache__", os.W_OK):
        pytest.skip("numba caches elsewhere, or the engine's __pycache__ is not writable")
    assert (engine / "__pycache__" / STAMP).read_text() == sources_digest(engine)
